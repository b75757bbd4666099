"""The physics modules that run compiled (Cython, from their own ``.py``), and the guard against a
stale build.

Installing the package (``pip install -e .`` or a wheel; ``setup.py``) compiles ``MODULES`` with
Cython in pure-Python mode: the ``.py`` file is the one source of the equations; an optional
``.pxd`` beside it only declares C types for its hot functions.  The compiled module gives the same
numbers as the ``.py`` bit for bit (``tests/components/test_compiled.py`` runs whole scenarios both
ways), so an FMU or a machine without a C compiler runs the ``.py`` and gets the same results, only
slower.  A module that does not compile is left as Python (the build goes on).  The build writes
``compiled.json`` (``MANIFEST``) beside the extension modules: for each extension it built, the
file's SHA-256 and that of the ``.py`` and ``.pxd`` it was made from (taken before the build).

Python imports ``tyre.cpython-311-x86_64-linux-gnu.so`` in preference to ``tyre.py``, even after
``tyre.py`` was edited.  ``install()``, which ``components/__init__.py`` calls before any physics
module is imported, checks those records: an extension that is not recorded as a build of the
sources beside it (edited since, a failed rebuild that left an old file, no record) is not used,
and its module is imported from the ``.py`` with one warning naming it and the rebuild command.
The environment variable ``LDEVSIM_PURE_PYTHON=1`` (read at that first import) imports every
module from its ``.py``.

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


def file_digest(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def read_manifest(package_dir: str | Path) -> dict[str, dict[str, str]]:
    """{extension file name: {"module", "source_sha256", "sha256"}} from ``compiled.json``; {} if
    absent or unreadable."""
    try:
        data = json.loads((Path(package_dir) / MANIFEST).read_text(encoding="utf-8"))
        return {str(k): {f: str(v[f]) for f in ("module", "source_sha256", "sha256")}
                for k, v in data["extensions"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return {}


def write_manifest(out_dir: str | Path, built: dict[str, str]) -> Path:
    """Record in ``out_dir/compiled.json`` the extensions just built there, ``built`` = {module:
    digest of the sources it was made from, taken before the build}; each with its file's own
    SHA-256.  Records of other interpreters' extensions (other file names) are kept."""
    path = Path(out_dir) / MANIFEST
    records = read_manifest(out_dir)
    for module, source in sorted(built.items()):
        ext = extension_file(out_dir, module)
        if ext is not None:
            records[ext.name] = {"module": module, "source_sha256": source, "sha256": file_digest(ext)}
    path.write_text(json.dumps({"extensions": dict(sorted(records.items()))}, indent=2) + "\n",
                    encoding="utf-8")
    return path


def plan(package_dir: str | Path, pure: bool = False) -> dict[str, str]:
    """How each of ``MODULES`` present in ``package_dir`` will run (see ``STATUS``).  An extension
    runs only if ``compiled.json`` records that very file (its SHA-256) as built from the ``.py``
    and ``.pxd`` there now; any other extension is STALE (no record, another build, edited since)."""
    built = read_manifest(package_dir)
    out: dict[str, str] = {}
    for m in MODULES:
        if not (Path(package_dir) / f"{m}.py").is_file():
            continue                                   # an FMU carries only the modules it needs
        ext = extension_file(package_dir, m)
        record = built.get(ext.name) if ext is not None else None
        if ext is None:
            out[m] = NOT_BUILT
        elif pure:
            out[m] = DISABLED
        elif (record is None or record["module"] != m or record["source_sha256"] != source_digest(package_dir, m)
              or record["sha256"] != file_digest(ext)):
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
        log.warning("%s: the compiled module is not a build of this source (edited since, or no record "
                    "of the build): running it as Python (the same numbers, slower); rebuild with `%s` "
                    "(or reinstall)", ", ".join(f"{package}/{m}.py" for m in stale), REBUILD)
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
