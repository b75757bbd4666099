"""Reproducible builds: same sources -> byte-identical FMUs; the stale check follows the sources."""
from __future__ import annotations

import hashlib
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import fmus

from fmu_signals import PLANT_TYPES
from fmus.build import is_fresh, plant_specs
from fmus.export import read_manifest, source_hash, write_reproducible_zip
from fmus.sources import collect_sources
from fmus.plant import PLANT_FMUS


@pytest.fixture(scope="module")
def second_build(plant_fmus, tmp_path_factory):
    """The same build again, in a fresh interpreter (nothing cached, other temporary folders)."""
    out = tmp_path_factory.mktemp("second_build")
    code = f"from fmus.build import build_plant_fmus; build_plant_fmus({str(out)!r}, force=True)"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300, cwd=Path(fmus.__file__).parents[1])
    return out


@pytest.mark.parametrize("unit_type", PLANT_TYPES)
def test_building_twice_gives_byte_identical_fmus(unit_type, plant_fmus, second_build):
    a = plant_fmus.paths[unit_type].read_bytes()
    b = (second_build / plant_fmus.paths[unit_type].name).read_bytes()
    assert hashlib.sha256(a).hexdigest() == hashlib.sha256(b).hexdigest()


@pytest.mark.parametrize("unit_type", PLANT_TYPES)
def test_archive_is_normalised(unit_type, plant_fmus):
    with zipfile.ZipFile(plant_fmus.paths[unit_type]) as zf:
        infos = zf.infolist()
    names = [i.filename for i in infos]
    assert names == sorted(names)
    assert all(i.date_time == (1980, 1, 1, 0, 0, 0) for i in infos)
    assert all((i.external_attr >> 16) in (0o100644, 0o100755) for i in infos)
    assert not any("__pycache__" in n or n.endswith(".pyc") for n in names)


@pytest.mark.parametrize("unit_type", PLANT_TYPES)
def test_fmu_carries_exactly_the_collected_sources(unit_type, plant_fmus):
    spec = plant_specs()[PLANT_FMUS[unit_type]]
    sources = collect_sources(spec.module)
    manifest = read_manifest(plant_fmus.paths[unit_type])
    assert manifest["source_hash"] == source_hash(spec)
    assert set(manifest["files"]) == set(sources)
    with zipfile.ZipFile(plant_fmus.paths[unit_type]) as zf:
        for rel, path in sources.items():
            assert zf.read(f"resources/ldevsim_src/{rel}") == path.read_bytes(), rel
    assert "components/data/occupancy.toml" in sources and "master/unit.py" in sources
    assert not any(rel.startswith("fmus/") or rel == "master/fmu.py" for rel in sources)


def test_a_changed_source_changes_the_hash_and_makes_the_fmu_stale(plant_fmus, tmp_path, monkeypatch):
    spec = plant_specs()["Motor"]
    sources = collect_sources(spec.module)
    changed = dict(sources)
    copy = tmp_path / "motor.py"
    copy.write_bytes(sources["components/motor.py"].read_bytes() + b"\n# a comment\n")
    changed["components/motor.py"] = copy
    assert source_hash(spec, changed) != source_hash(spec, sources)
    path = plant_fmus.paths["motor"]
    assert is_fresh(spec, path)
    import fmus.build

    monkeypatch.setattr(fmus.build, "source_hash", lambda s: source_hash(s, changed))
    assert not is_fresh(spec, path)


def test_write_reproducible_zip_does_not_depend_on_insertion_order(tmp_path):
    a, b = tmp_path / "a.zip", tmp_path / "b.zip"
    write_reproducible_zip(a, {"x/1.txt": b"one", "binaries/y.so": b"\x7fELF", "m.xml": b"<m/>"})
    write_reproducible_zip(b, {"m.xml": b"<m/>", "x/1.txt": b"one", "binaries/y.so": b"\x7fELF"})
    assert a.read_bytes() == b.read_bytes()
    with zipfile.ZipFile(a) as zf:
        assert zf.getinfo("binaries/y.so").external_attr >> 16 == 0o100755
