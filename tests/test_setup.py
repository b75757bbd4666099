"""The build step (setup.py): every physics extension is optional, so an install without a C
compiler still succeeds and runs the physics as Python."""
from __future__ import annotations

import os
import runpy
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CYTHON_C = ROOT / "build" / "cython"          # where the install left Cython's C files


@pytest.fixture(scope="module")
def setup_module():
    pytest.importorskip("Cython")
    if not CYTHON_C.is_dir():
        pytest.skip("no build/cython here (not an in-tree install): translating again takes a minute")
    return runpy.run_path(str(ROOT / "setup.py"), run_name="ldevsim_setup")


def test_every_physics_module_is_an_optional_extension(setup_module):
    from components import compiled

    exts = setup_module["extensions"]()
    assert sorted(e.name for e in exts) == sorted(f"components.{m}" for m in compiled.MODULES)
    assert all(e.optional for e in exts)               # cythonize drops the flag: setup.py sets it
    assert all("-ffp-contract=off" in e.extra_compile_args for e in exts)


def test_a_build_without_a_c_compiler_succeeds_and_leaves_every_module_as_python(setup_module, tmp_path):
    skip = shutil.ignore_patterns("__pycache__", "*.so", "compiled.json")
    for name in ("components", "master", "fmus"):
        shutil.copytree(ROOT / name, tmp_path / name, ignore=skip)
    shutil.copytree(CYTHON_C, tmp_path / "build" / "cython")      # up to date: no translation again
    for name in ("setup.py", "pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, tmp_path / name)
    env = {**os.environ, "CC": "/bin/false"}
    proc = subprocess.run([sys.executable, "setup.py", "build_ext", "--inplace"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert 'building extension "components.tyre" failed' in proc.stderr + proc.stdout
    assert not list((tmp_path / "components").glob("*.so"))
    assert not (tmp_path / "components" / "compiled.json").exists()
    probe = "import components.compiled as c, components.tyre as t\nprint(t.__file__, c.STATUS['tyre'], sep='|')"
    out = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(tmp_path)},
                         capture_output=True, text=True)
    assert out.stdout.strip().split("|") == [str(tmp_path / "components" / "tyre.py"), "not built"]
