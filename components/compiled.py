"""The physics modules that run compiled (Cython, from their own ``.py``), and the guard against a
stale build.

``pip install -e .`` (``setup.py``) compiles ``MODULES`` with Cython in pure-Python mode: the ``.py``
file is the one source of the equations; an optional ``.pxd`` beside it only declares C types for
its hot functions.  The compiled module gives the same numbers as the ``.py`` bit for bit
(``tests/components/test_compiled.py`` runs whole scenarios both ways), so an FMU or a machine
without a C compiler runs the ``.py`` and gets the same results, only slower.  A module that does not
compile is left as Python (the build goes on).  The build writes ``compiled.json`` (``MANIFEST``)
beside the extension modules: for each compiled module, the SHA-256 of its ``.py`` and ``.pxd``.

Python imports ``tyre.cpython-311-x86_64-linux-gnu.so`` in preference to ``tyre.py``, even after
``tyre.py`` was edited.  ``install()``, which ``components/__init__.py`` calls before any physics
module is imported, compares the hashes: a module whose source changed since it was built (and
every module when the environment variable ``LDEVSIM_PURE_PYTHON=1``) is imported from its ``.py``,
with one warning naming the stale modules and the command that rebuilds them.

This module uses the standard library only: ``setup.py`` loads it by file path at build time, and
FMUs carry it.
"""
from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import logging
import os
import sys
from pathlib import Path
from typing import Sequence

log = logging.getLogger(__name__)

#: modules of ``components`` compiled at install: the units' step code and what it calls every step
MODULES = ("battery", "controllers", "drive", "drive_cycle", "driver", "motor", "slip_control", "ta",
           "tyre", "vehicle")
MANIFEST = "compiled.json"
PURE_ENV = "LDEVSIM_PURE_PYTHON"
REBUILD = "pip install -e ."

COMPILED, STALE, DISABLED, NOT_BUILT = "compiled", "stale build", f"{PURE_ENV}=1", "not built"
#: module -> how it runs: COMPILED, or why it runs as Python (STALE, DISABLED, NOT_BUILT)
STATUS: dict[str, str] = {}


def source_digest(package_dir: str | Path, module: str) -> str:
    """SHA-256 (hex) of what the compiled ``module`` is made from: its ``.py`` and its ``.pxd``."""
    h = hashlib.sha256()
    for suffix in (".py", ".pxd"):
        f = Path(package_dir) / f"{module}{suffix}"
        data = f.read_bytes() if f.is_file() else b""
        h.update(suffix.encode() + len(data).to_bytes(8, "little") + data)
    return h.hexdigest()


def extension_file(package_dir: str | Path, module: str) -> Path | None:
    """The extension module that Python would import for ``module`` in this interpreter, if any."""
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        f = Path(package_dir) / f"{module}{suffix}"
        if f.is_file():
            return f
    return None


def read_manifest(package_dir: str | Path) -> dict[str, str]:
    """{module: source digest at build time} from ``compiled.json``; {} if absent or unreadable."""
    try:
        data = json.loads((Path(package_dir) / MANIFEST).read_text(encoding="utf-8"))
        return {str(k): str(v) for k, v in data["modules"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return {}


def write_manifest(out_dir: str | Path, modules: Sequence[str], source_dir: str | Path) -> Path:
    """Record in ``out_dir/compiled.json`` the digests of the sources in ``source_dir`` that
    ``modules`` (just compiled into ``out_dir``) were made from."""
    path = Path(out_dir) / MANIFEST
    digests = {m: source_digest(source_dir, m) for m in sorted(modules)}
    path.write_text(json.dumps({"modules": digests}, indent=2) + "\n", encoding="utf-8")
    return path


def plan(package_dir: str | Path, pure: bool = False) -> dict[str, str]:
    """How each of ``MODULES`` present in ``package_dir`` will run (see ``STATUS``)."""
    built = read_manifest(package_dir)
    out: dict[str, str] = {}
    for m in MODULES:
        if not (Path(package_dir) / f"{m}.py").is_file():
            continue                                   # an FMU carries only the modules it needs
        if extension_file(package_dir, m) is None or m not in built:
            out[m] = NOT_BUILT
        elif pure:
            out[m] = DISABLED
        elif built[m] != source_digest(package_dir, m):
            out[m] = STALE
        else:
            out[m] = COMPILED
    return out


class _FromSource(importlib.abc.MetaPathFinder):
    """Imports the named modules of one package directory from their ``.py`` files."""

    ldevsim_from_source = True                         # found again by the next install()

    def __init__(self, package: str, package_dir: str, modules: set[str]):
        self.package, self.dir, self.modules = package, package_dir, modules

    def find_spec(self, fullname, path, target=None):  # noqa: ANN001 - importlib's protocol
        parent, _, name = fullname.rpartition(".")
        if parent != self.package or name not in self.modules or not path:
            return None
        if not any(os.path.realpath(p) == self.dir for p in path):
            return None                                # another copy of the package (an FMU's)
        return importlib.util.spec_from_file_location(fullname, os.path.join(self.dir, name + ".py"))


def install(package: str, package_dir: str) -> dict[str, str]:
    """Decide, before they are imported, which of the package's ``MODULES`` run compiled; the
    others are imported from source.  Returns (and keeps in ``STATUS``) the decision."""
    package_dir = os.path.realpath(package_dir)
    decided = plan(package_dir, pure=os.environ.get(PURE_ENV, "") not in ("", "0"))
    STATUS.clear()
    STATUS.update(decided)
    from_source = {m for m, how in decided.items() if how in (STALE, DISABLED)}
    # one finder per package directory; an FMU's unpacked copy that is gone takes its finder along
    sys.meta_path[:] = [f for f in sys.meta_path if not getattr(f, "ldevsim_from_source", False)
                        or (f.dir != package_dir and os.path.isdir(f.dir))]
    if from_source:
        sys.meta_path.insert(0, _FromSource(package, package_dir, from_source))
    stale = sorted(m for m, how in decided.items() if how == STALE)
    if stale:
        log.warning("%s changed since they were compiled: running them as Python (the same numbers, "
                    "slower); rebuild with `%s`", ", ".join(f"{package}/{m}.py" for m in stale), REBUILD)
    return dict(decided)


def describe() -> str:
    """One line: which physics modules run compiled and which as Python, and why."""
    compiled = [m for m, how in STATUS.items() if how == COMPILED]
    rest = {m: how for m, how in STATUS.items() if how != COMPILED}
    parts = [f"compiled: {', '.join(compiled)}"] if compiled else []
    if rest:
        reasons = sorted(set(rest.values()))
        parts.append("Python: " + "; ".join(
            f"{', '.join(m for m, how in rest.items() if how == r)} ({r})" for r in reasons))
    return " | ".join(parts) if parts else "no physics modules found"
