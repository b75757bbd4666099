"""What goes into an FMU of a unit: the sources it needs (``collect_sources``).

The unit's module and, transitively, every module of the vendored packages (``components``,
``master``) it imports, found by reading the import statements, not by importing; the packages'
``__init__.py`` and their ``data/`` files; and the physics modules that are compiled and fresh
(``components.compiled``) with their extension modules, so that the FMU runs the same compiled
code as the native unit.  A vendored module that imports a third-party package, or imports a
project module inside a function (such an import would not resolve inside the FMU), is refused.
``fmus.export`` builds the FMU from them.
"""
from __future__ import annotations

import ast
import functools
import importlib.util
import sys
from pathlib import Path

from components import compiled
from master.errors import LdevsimError

VENDORED = ("components", "master")
#: modules outside the standard library that vendored code may import (pythonfmu is in every FMU)
_ALLOWED_EXTERNAL = {"pythonfmu"}


class ExportError(LdevsimError, RuntimeError):
    """The unit cannot be exported (a source problem, a unit string, a pythonfmu mismatch)."""


def project_root(module: str) -> Path:
    """The directory holding the vendored packages (parent of ``components/``)."""
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None:
        raise ExportError(f"cannot find module {module!r}")
    path = Path(spec.origin).resolve()
    for _ in module.split("."):
        path = path.parent
    return path


def _module_file(root: Path, module: str) -> Path | None:
    base = root.joinpath(*module.split("."))
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    if base.with_suffix(".py").is_file():
        return base.with_suffix(".py")
    return None


def _imports(path: Path, module: str) -> list[tuple[str, bool, int]]:
    """(absolute module name, executed at import time?, line) of every import in a source file;
    an import inside a function (or lambda) runs later, when the function is called."""
    return list(_imports_of(path.read_bytes(), str(path), module))


@functools.lru_cache(maxsize=256)
def _imports_of(source: bytes, filename: str, module: str) -> tuple[tuple[str, bool, int], ...]:
    """``_imports`` of one file's bytes, parsed once per process (each FMU freshness check
    collects the sources again; parsing them was most of its time)."""
    path = Path(filename)
    tree = ast.parse(source, filename=filename)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: list[tuple[str, bool, int]] = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Import):
                out.extend((a.name, not in_function, child.lineno) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    parts = package.split(".")
                    base = ".".join(parts[:len(parts) - child.level + 1])
                    head = f"{base}.{child.module}" if child.module else base
                else:
                    head = child.module or ""
                # 'from pkg import name': name may be a module of pkg (checked by the caller)
                out.extend((n, not in_function, child.lineno)
                           for n in [head] + [f"{head}.{a.name}" for a in child.names])
            visit(child, in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)))
    visit(tree, False)
    return tuple(out)


def collect_sources(module: str, packages: tuple[str, ...] = VENDORED) -> dict[str, Path]:
    """{path relative to the project root (posix): file} of everything ``module`` needs."""
    root = project_root(module)
    files: dict[str, Path] = {}
    problems: dict[str, str] = {}                 # where -> what (the first problem of a line)
    todo = [module]
    seen: set[str] = set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        path = _module_file(root, name)
        if path is None:
            continue                               # 'from pkg import function' names no module
        files[path.relative_to(root).as_posix()] = path
        parts = name.split(".")
        todo += [".".join(parts[:k]) for k in range(1, len(parts))]   # parent packages
        for imp, module_level, line in _imports(path, name):
            top = imp.partition(".")[0]
            where = f"{path.relative_to(root).as_posix()}:{line}"
            if top in packages:
                if not module_level:
                    problems.setdefault(where, f"imports {imp} inside a function; move the import to "
                                               "module level (it would not resolve inside the FMU)")
                todo.append(imp)
            elif top and top not in sys.stdlib_module_names and top not in _ALLOWED_EXTERNAL:
                problems.setdefault(where, f"imports {top}, which is not in the standard library; "
                                           "the FMU carries only the standard library and pythonfmu")
    files.update(_compiled_files(root, files))
    for pkg in sorted({Path(p).parts[0] for p in files}):
        data = root / pkg / "data"
        if data.is_dir():
            for f in sorted(data.rglob("*")):
                if f.is_file() and "__pycache__" not in f.parts:
                    files[f.relative_to(root).as_posix()] = f
    if problems:
        raise ExportError(f"cannot export {module}: " + "; ".join(f"{w}: {m}" for w, m in problems.items()))
    return dict(sorted(files.items()))


def _compiled_files(root: Path, files: dict[str, Path]) -> dict[str, Path]:
    """The extension modules (and their manifest) of the collected ``components`` modules that
    are compiled and fresh (``components.compiled``): the FMU then runs them compiled too, in a
    Python of the same ABI (any other Python imports the ``.py``, with the same numbers)."""
    package = root / "components"
    fresh = [m for m, how in compiled.plan(package).items()
             if how == compiled.COMPILED and f"components/{m}.py" in files]
    out = {}
    for m in fresh:
        ext = compiled.extension_file(package, m)
        out[f"components/{ext.name}"] = ext
        pxd = package / f"{m}.pxd"                # part of the source its digest is taken of
        if pxd.is_file():
            out[f"components/{pxd.name}"] = pxd
    if out:
        out[f"components/{compiled.MANIFEST}"] = package / compiled.MANIFEST
    return out
