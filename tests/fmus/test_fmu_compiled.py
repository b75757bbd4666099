"""FMUs carry the compiled physics modules and run them from one shared copy per build
(fmus/sources.py _compiled_files, fmus/runtime.py shared_sources)."""
from __future__ import annotations

import gc
import os
import zipfile
from importlib.machinery import EXTENSION_SUFFIXES
from pathlib import Path

import pytest

from components import compiled
from master.fmu import FMUUnit


def _compiled_or_skip(module: str) -> None:
    if compiled.STATUS.get(module) != compiled.COMPILED:
        if os.environ.get("LDEVSIM_EXPECT_COMPILED", "") not in ("", "0"):
            pytest.fail(f"{module} is not compiled: {compiled.describe()}")
        pytest.skip(f"not compiled here: {compiled.describe()}")


def _stepped(path: Path, name: str = "u") -> FMUUnit:
    u = FMUUnit(name, path)
    u.setup_experiment(0.0, 1.0)
    u.enter_initialization()
    u.exit_initialization()
    u.do_step(0.0, 0.01)
    return u


def _mapped(fragment: str) -> set[str]:
    with open("/proc/self/maps") as fh:
        return {line.split()[-1] for line in fh if fragment in line}


def test_the_tyre_fmu_carries_its_compiled_module_and_the_manifest(plant_fmus):
    _compiled_or_skip("tyre")
    names = zipfile.ZipFile(plant_fmus.paths["tyre"]).namelist()
    ext = compiled.extension_file(Path(compiled.__file__).parent, "tyre").name
    assert f"resources/ldevsim_src/components/{ext}" in names
    assert "resources/ldevsim_src/components/compiled.json" in names
    assert "resources/ldevsim_src/components/tyre.pxd" in names           # the digest covers it
    assert not any(n.endswith(".so") and "/components/motor" in n for n in names)   # only what it needs


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="reads /proc/self/maps")
def test_instances_of_one_build_load_one_shared_copy_of_the_compiled_module(plant_fmus, fmu_source_cache):
    _compiled_or_skip("tyre")
    units = [_stepped(plant_fmus.paths["tyre"], f"t{k}") for k in range(3)]
    for u in units:
        u.terminate()
    del units
    gc.collect()
    loaded = _mapped(f"components/tyre{EXTENSION_SUFFIXES[0]}")
    ours = {p for p in loaded if p.startswith(str(fmu_source_cache))}
    assert len(ours) == 1                                           # not one per instance
    copy = Path(next(iter(ours))).parents[1]
    assert (copy / ".complete").read_text().strip() == copy.name    # named by the build's source hash


def test_an_unwritable_cache_falls_back_to_the_instance_copy(plant_fmus, monkeypatch, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("LDEVSIM_CACHE_DIR", str(blocker / "cache"))
    u = _stepped(plant_fmus.paths["battery"])
    assert u.get_real([u.variable("voltage").vr])[0] > 0.0
    u.terminate()
    assert not (blocker / "cache").exists()


def test_instances_of_one_build_share_one_unit_class(plant_fmus, fmu_source_cache):
    import sys

    units = [_stepped(plant_fmus.paths["tyre"], f"s{k}") for k in range(2)]
    for u in units:
        u.terminate()
    keys = [k for k in sys.modules["_ldevsim_fmu_bridge"].classes
            if k[2] == "Tyre" and k[0].startswith(str(fmu_source_cache))]
    assert len(keys) == 1


def test_pruning_keeps_the_most_recently_used_copies_and_removes_half_made_ones(tmp_path):
    from fmus import runtime

    for k, name in enumerate(["old", "mid", "new"]):
        (tmp_path / name).mkdir()
        (tmp_path / name / "m.py").write_text("x = 1\n")
        (tmp_path / name / ".complete").write_text(name + "\n")
        os.utime(tmp_path / name / ".complete", (1000.0 + k, 1000.0 + k))
    (tmp_path / ".half-made").mkdir()
    os.utime(tmp_path / ".half-made", (1000.0, 1000.0))            # its process died long ago
    (tmp_path / ".in-progress").mkdir()                              # another process, right now
    runtime._prune(str(tmp_path), keep=2)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".in-progress", "mid", "new"]


def test_a_cache_writable_by_others_is_not_used(plant_fmus, monkeypatch, tmp_path):
    from fmus import runtime

    shared = tmp_path / "shared"
    (shared / "fmu-src").mkdir(parents=True)
    (shared / "fmu-src").chmod(0o777)
    monkeypatch.setenv("LDEVSIM_CACHE_DIR", str(shared))
    assert runtime.shared_sources(str(tmp_path), "0" * 64) == str(tmp_path)
    u = _stepped(plant_fmus.paths["battery"])
    u.terminate()
    assert list((shared / "fmu-src").iterdir()) == []
