"""The compiled physics modules (components/compiled.py, setup.py): the same numbers as the .py,
bit for bit, and never a stale build.

Whole scenarios are run twice in fresh interpreters, compiled and with LDEVSIM_PURE_PYTHON=1, and
their timeseries.csv compared byte for byte.  .ci/run sets LDEVSIM_EXPECT_COMPILED=1: there, a
module that did not compile is a failure, not a skip.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from importlib.machinery import EXTENSION_SUFFIXES
from pathlib import Path

import pytest

from components import compiled

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "components"
EXPECT = os.environ.get("LDEVSIM_EXPECT_COMPILED", "") not in ("", "0")


def _require_compiled(*modules: str) -> None:
    missing = [m for m in modules or compiled.MODULES if compiled.STATUS.get(m) != compiled.COMPILED]
    if missing:
        if EXPECT:
            pytest.fail(f"not compiled: {', '.join(missing)} ({compiled.describe()})")
        pytest.skip(f"not compiled here: {compiled.describe()}")


def test_every_listed_module_is_compiled_in_this_install():
    _require_compiled()
    import components.tyre

    assert components.tyre.__file__.endswith(compiled.extension_file(PACKAGE, "tyre").name)


def _run(scenario: str, out: Path, pure: bool, *sets: str) -> dict:
    env = {**os.environ, compiled.PURE_ENV: "1" if pure else "0"}
    args = [sys.executable, "-m", "master", "run", str(ROOT / "scenarios" / scenario), "--out", str(out), "--quiet"]
    for s in sets:
        args += ["--set", s]
    proc = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return json.loads((out / "metadata.json").read_text())


@pytest.mark.parametrize("scenario,sets", [
    ("in_udc.toml", ()),                                     # TA, occupancy 6, the whole IDC
    ("dlc.toml", ()),                                        # TA with traction control, split-mu
    ("in_udc.toml", ("units.controller.type='ctd'", "experiment.stop=200.0",
                     "units.tyre_left.parameters.model='burckhardt'",
                     "units.tyre_right.parameters.model='burckhardt'")),
], ids=["in_udc_ta", "dlc", "in_udc_ctd_burckhardt"])
def test_compiled_and_python_runs_are_identical_byte_for_byte(tmp_path, scenario, sets):
    _require_compiled()
    fast = _run(scenario, tmp_path / "compiled", False, *sets)
    slow = _run(scenario, tmp_path / "python", True, *sets)
    assert {u["code"] for u in fast["units"].values()} == {"compiled"}
    assert {u["code"] for u in slow["units"].values()} == {"python"}
    a = (tmp_path / "compiled" / "timeseries.csv").read_bytes()
    b = (tmp_path / "python" / "timeseries.csv").read_bytes()
    assert len(a) > 10_000 and a == b


# --------------------------------------------------------------- the guard against stale builds
def _fake_package(tmp_path: Path, record: bool = True) -> Path:
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "tyre.py").write_text("X = 1\n")
    (pkg / "motor.py").write_text("Y = 2\n")
    (pkg / f"tyre{EXTENSION_SUFFIXES[0]}").write_bytes(b"not really a build")
    if record:
        compiled.write_manifest(pkg, {"tyre": compiled.source_digest(pkg, "tyre")})
    return pkg


def test_plan_tells_compiled_stale_disabled_and_not_built(tmp_path):
    pkg = _fake_package(tmp_path)
    assert compiled.plan(pkg) == {"motor": compiled.NOT_BUILT, "tyre": compiled.COMPILED}
    assert compiled.plan(pkg, pure=True) == {"motor": compiled.NOT_BUILT, "tyre": compiled.DISABLED}
    (pkg / "tyre.pxd").write_text("cpdef int f(int x)\n")          # a .pxd is part of the source
    assert compiled.plan(pkg)["tyre"] == compiled.STALE
    (pkg / "tyre.pxd").unlink()
    assert compiled.plan(pkg)["tyre"] == compiled.COMPILED
    (pkg / "tyre.py").write_text("X = 2\n")
    assert compiled.plan(pkg)["tyre"] == compiled.STALE


def test_an_extension_without_a_record_of_its_build_is_not_used(tmp_path):
    pkg = _fake_package(tmp_path, record=False)
    assert compiled.plan(pkg)["tyre"] == compiled.STALE                 # no compiled.json at all
    (pkg / compiled.MANIFEST).write_text("{not json")
    assert compiled.plan(pkg)["tyre"] == compiled.STALE
    compiled.write_manifest(pkg, {"tyre": compiled.source_digest(pkg, "tyre")})
    assert compiled.plan(pkg)["tyre"] == compiled.COMPILED
    # a failed rebuild leaves an older file behind: its bytes are not the ones recorded
    (pkg / f"tyre{EXTENSION_SUFFIXES[0]}").write_bytes(b"another build")
    assert compiled.plan(pkg)["tyre"] == compiled.STALE


def test_the_manifest_keeps_the_records_of_other_interpreters(tmp_path):
    pkg = _fake_package(tmp_path)
    other = "tyre.cpython-312-x86_64-linux-gnu.so"
    data = json.loads((pkg / compiled.MANIFEST).read_text())
    data["extensions"][other] = {"module": "tyre", "source_sha256": "0" * 64, "sha256": "1" * 64}
    (pkg / compiled.MANIFEST).write_text(json.dumps(data))
    compiled.write_manifest(pkg, {"tyre": compiled.source_digest(pkg, "tyre")})
    assert set(compiled.read_manifest(pkg)) == {other, f"tyre{EXTENSION_SUFFIXES[0]}"}


def test_an_edited_module_runs_from_its_source_with_a_warning_and_the_others_stay_compiled(tmp_path):
    _require_compiled("tyre", "motor")
    for pkg in ("components", "master"):
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    with open(tmp_path / "components" / "tyre.py", "a") as fh:
        fh.write("\nEDITED = True\n")
    probe = ("import components.tyre as t, components.motor as m, components.compiled as c\n"
             "print(t.__file__, t.EDITED, m.__file__, c.STATUS['tyre'], c.STATUS['motor'], sep='|')")
    env = {**os.environ, "PYTHONPATH": str(tmp_path), compiled.PURE_ENV: "0"}
    proc = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    tyre, edited, motor, how_tyre, how_motor = proc.stdout.strip().split("|")
    assert tyre == str(tmp_path / "components" / "tyre.py") and edited == "True"
    assert motor.endswith(compiled.extension_file(tmp_path / "components", "motor").name)
    assert (how_tyre, how_motor) == (compiled.STALE, compiled.COMPILED)
    assert "components/tyre.py: the compiled module is not a build of this source" in proc.stderr
    assert "rebuild with `pip install -e .`" in proc.stderr


def test_without_its_build_record_a_compiled_module_runs_from_source(tmp_path):
    _require_compiled("tyre")
    for pkg in ("components", "master"):
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "components" / compiled.MANIFEST).unlink()
    probe = "import components.tyre as t, components.compiled as c\nprint(t.__file__, c.STATUS['tyre'], sep='|')"
    env = {**os.environ, "PYTHONPATH": str(tmp_path), compiled.PURE_ENV: "0"}
    proc = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().split("|") == [str(tmp_path / "components" / "tyre.py"), compiled.STALE]
    assert "no record of the build" in proc.stderr


def test_the_pure_python_switch_imports_every_module_from_source():
    env = {**os.environ, compiled.PURE_ENV: "1"}
    probe = ("import components.tyre as t, components.compiled as c\n"
             "print(t.__file__, c.describe(), sep='|')")
    proc = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    path, line = proc.stdout.strip().split("|")
    assert path.endswith("components/tyre.py")
    assert "compiled:" not in line
