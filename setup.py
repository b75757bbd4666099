"""Build step of ldevsim beyond pyproject.toml: compile the physics modules with Cython.

The modules listed in ``components/compiled.py`` (``MODULES``) are compiled from their own ``.py``
files (Cython pure-Python mode; a ``.pxd`` beside a ``.py`` declares C types for its hot
functions).  Each extension is optional: without a C compiler the install still succeeds and the
modules run as Python, with the same numbers.  After the build, ``compiled.json`` records the
source digest of every module that compiled, so that an edited ``.py`` is never shadowed by its
old build (``components/compiled.py``).  FMA contraction is off (``-ffp-contract=off``), so the C
code rounds every operation as Python does.
"""
import importlib.util
import logging
import os
from pathlib import Path

from setuptools import setup
from setuptools.command.build_ext import build_ext

HERE = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("_ldevsim_compiled", HERE / "components" / "compiled.py")
compiled = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(compiled)
log = logging.getLogger("ldevsim.setup")


#: {module: digest of its .py and .pxd}, taken before anything is compiled, so that a source edited
#: during the build is not recorded as built
SOURCES = {m: compiled.source_digest(HERE / "components", m) for m in compiled.MODULES}


def extensions():
    try:
        from Cython.Build import cythonize
    except ImportError:                   # building without Cython: everything runs as Python
        log.warning("Cython is not available: the physics modules will run as Python")
        return []
    from setuptools import Extension

    exts = [Extension(f"components.{m}", [f"components/{m}.py"],
                      extra_compile_args=["-ffp-contract=off", "-g0"]) for m in compiled.MODULES]
    # a module Cython cannot translate is left out (it runs as Python), as one that fails to compile
    out = cythonize(exts, language_level=3, quiet=True, build_dir="build/cython", exclude_failures=True,
                    compiler_directives={"embedsignature": True})
    for ext in out:
        ext.optional = True               # set here: cythonize's extensions do not keep it
    return out


class BuildExt(build_ext):
    """build_ext on all cores that records the extensions it built (``compiled.json``)."""

    def finalize_options(self):
        super().finalize_options()
        if self.parallel is None:
            self.parallel = os.cpu_count() or 1
        self._built = []

    def build_extension(self, ext):
        super().build_extension(ext)      # raises if it failed: an optional one is then skipped
        self._built.append(ext)

    def run(self):
        super().run()
        by_dir: dict[Path, dict[str, str]] = {}
        for ext in self._built:
            module = ext.name.rpartition(".")[2]
            by_dir.setdefault(Path(self.get_ext_fullpath(ext.name)).parent, {})[module] = SOURCES[module]
        for directory, built in by_dir.items():
            compiled.write_manifest(directory, built)


if __name__ == "__main__":               # how setuptools runs this file (tests import it)
    setup(ext_modules=extensions(), cmdclass={"build_ext": BuildExt})
