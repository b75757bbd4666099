"""Resolve a scenario's unit ``type`` to a unit class.

A type is one of: a built-in name declared in the ``ldevsim.units`` entry-point group
(``pyproject.toml``), a ``package.module:Class`` path to a user's own ``Unit`` subclass, or
a path to an ``.fmu`` file (handled by the scenario loader, not here).
"""
from __future__ import annotations

import importlib
from functools import lru_cache
from importlib.metadata import EntryPoint, entry_points

from .errors import Problem, ScenarioError
from .variables import suggest

GROUP = "ldevsim.units"


@lru_cache(maxsize=None)
def entry_point_group(group: str) -> tuple[EntryPoint, ...]:
    """The installed entry points of ``group``, read once per process: the lookup scans the
    metadata of every installed distribution (about 5 ms; it was 40 % of a short sweep run)."""
    return tuple(entry_points(group=group))


def builtin_names() -> dict[str, str]:
    """Built-in unit names -> 'module:Class', from the installed entry points."""
    return {ep.name: ep.value for ep in entry_point_group(GROUP)}


def resolve(type_: str) -> type:
    """The unit class named by ``type_`` (a built-in name or 'module:Class')."""
    from .unit import Unit

    builtins = builtin_names()
    target = builtins.get(type_, type_)
    if ":" not in target:
        raise ScenarioError(Problem(f"unknown unit type '{type_}'{suggest(type_, builtins)}; "
                                    f"built-in types: {', '.join(sorted(builtins))}"))
    module_name, _, attr = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ScenarioError(Problem(f"unit type '{type_}': cannot import module '{module_name}' ({exc})")) from None
    except Exception as exc:  # a user's module that fails while importing
        raise ScenarioError(Problem(f"unit type '{type_}': cannot import module '{module_name}' "
                                    f"({type(exc).__name__}: {exc})")) from None
    cls = getattr(module, attr, None)
    if cls is None:
        names = [n for n, c in vars(module).items() if isinstance(c, type) and issubclass(c, Unit)]
        raise ScenarioError(Problem(f"unit type '{type_}': module '{module_name}' has no class '{attr}'"
                                    f"{suggest(attr, names)}"))
    if not (isinstance(cls, type) and issubclass(cls, Unit)):
        raise ScenarioError(Problem(f"unit type '{type_}': '{attr}' in module '{module_name}' is not a Unit class"))
    return cls


def code_form(cls: type) -> str:
    """How the class's module runs: "compiled" (an extension module, e.g. built by Cython from
    its .py) or "python"."""
    import sys
    from importlib.machinery import EXTENSION_SUFFIXES

    origin = getattr(sys.modules.get(cls.__module__), "__file__", None) or ""
    return "compiled" if origin.endswith(tuple(EXTENSION_SUFFIXES)) else "python"
