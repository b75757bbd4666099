"""An FMU runs the code it carries, never the ldevsim installed in the host process."""
from __future__ import annotations

import subprocess
import sys
import textwrap

from pathlib import Path

import components.motor
from master.fmu import FMUUnit

ROOT = Path(__file__).resolve().parents[2]      # the project root: the only path entry that could reveal ldevsim


def _current_after_steps(u, n=20):
    u.setup_experiment(0.0, 1.0)
    u.enter_initialization()
    u.set("voltage", 12.0)
    u.exit_initialization()
    for k in range(n):
        u.do_step(k * 0.01, 0.01)
    value = u.get("current")
    u.terminate()
    return value


def test_host_modules_and_path_are_left_alone(plant_fmus):
    before = {name: mod for name, mod in sys.modules.items() if name.partition(".")[0] in ("components", "master")}
    path_before = list(sys.path)
    u = FMUUnit("m", plant_fmus.paths["motor"])
    try:
        after = {name: mod for name, mod in sys.modules.items() if name.partition(".")[0] in ("components", "master")}
        assert after == before
        u.setup_experiment(0.0, 1.0)        # pythonfmu's sys.path entry for the resources goes here
        assert sys.path == path_before
    finally:
        u.terminate()


def test_patching_the_host_code_does_not_reach_the_fmu(plant_fmus, monkeypatch):
    expected = _current_after_steps(components.motor.Motor("m"))
    real_step = components.motor.Motor.step
    current = components.motor.Motor.vr("current")

    def wrong_step(self, t, h):
        real_step(self, t, h)
        self.values[current] *= 0.5
    monkeypatch.setattr(components.motor.Motor, "step", wrong_step)
    assert _current_after_steps(components.motor.Motor("m")) != expected        # the host changed
    assert _current_after_steps(FMUUnit("m", plant_fmus.paths["motor"])) == expected   # the FMU did not


def test_fmu_runs_in_a_python_without_ldevsim(plant_fmus, tmp_path):
    """fmpy in a fresh interpreter whose import system cannot see ldevsim (editable finder and
    project paths removed): the FMU still loads and steps, from its own resources."""
    script = textwrap.dedent(f"""
        import importlib.util, os, sys
        sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in getattr(f, "__module__", "")]
        sys.path_hooks[:] = [h for h in sys.path_hooks if "editable" not in getattr(h, "__module__", "")]
        root = {str(ROOT)!r}
        sys.path[:] = [p for p in sys.path if p and os.path.realpath(p) != root]
        for name in ("components", "master", "fmus"):
            assert importlib.util.find_spec(name) is None, name
        from fmpy import simulate_fmu
        res = simulate_fmu({str(plant_fmus.paths["vehicle"])!r}, stop_time=0.5, step_size=0.01,
                           start_values={{"fx_left": 300.0, "fx_right": 300.0, "occupancy": 4}})
        print(repr(float(res["v"][-1])), repr(float(res["mass"][-1])))
    """)
    out = subprocess.run([sys.executable, "-I", "-c", script], cwd=tmp_path, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    v, mass = map(float, out.stdout.split())
    assert mass == 540.0 and v > 0.0
