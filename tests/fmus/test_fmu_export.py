"""The exporter's parts: unit strings, source collection, the slave script."""
from __future__ import annotations

import sys

import pytest

from fmus.export import ExportError, FmuSpec, slave_script
from fmus.sources import collect_sources
from fmus.siunits import UnitError, base_unit
from master.registry import resolve


@pytest.mark.parametrize("text, exps, factor", [
    ("1", {}, 1.0),
    ("m/s2", {"m": 1, "s": -2}, 1.0),
    ("N.m", {"kg": 1, "m": 2, "s": -2}, 1.0),
    ("N.m/A", {"kg": 1, "m": 2, "s": -2, "A": -1}, 1.0),
    ("V.s/rad", {"kg": 1, "m": 2, "s": -2, "A": -1, "rad": -1}, 1.0),
    ("N.m.s2/rad2", {"kg": 1, "m": 2, "rad": -2}, 1.0),
    ("N.m/(m/s)", {"kg": 1, "m": 1, "s": -1}, 1.0),
    ("Ohm", {"kg": 1, "m": 2, "s": -3, "A": -2}, 1.0),
    ("H", {"kg": 1, "m": 2, "s": -2, "A": -2}, 1.0),
    ("rad/s", {"rad": 1, "s": -1}, 1.0),
    ("1/m", {"m": -1}, 1.0),
    ("Ah", {"A": 1, "s": 1}, 3600.0),
    ("V/Ah", {"kg": 1, "m": 2, "s": -4, "A": -2}, 1 / 3600.0),
    ("1/Ah", {"A": -1, "s": -1}, 1 / 3600.0),
    ("kg/m3", {"kg": 1, "m": -3}, 1.0),
])
def test_unit_strings_to_si_base_units(text, exps, factor):
    got_exps, got_factor = base_unit(text)
    assert got_exps == exps and got_factor == pytest.approx(factor, rel=1e-15)


@pytest.mark.parametrize("text", ["furlong", "m/", "(m", "", "m..s"])
def test_bad_unit_strings_are_refused(text):
    with pytest.raises(UnitError):
        base_unit(text)


def test_every_unit_of_every_registered_unit_parses():
    from master.registry import builtin_names

    for name in builtin_names():
        for v in resolve(name).VARIABLES:
            if v.type == "Real" and v.unit:
                base_unit(v.unit)


@pytest.fixture
def fake_project(tmp_path, monkeypatch):
    pkg = tmp_path / "fakepkg"
    (pkg / "data").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "data" / "table.csv").write_text("a,b\n1,2\n")
    (pkg / "base.py").write_text("import math\nfrom .helpers import twice\n")
    (pkg / "helpers.py").write_text("def twice(x):\n    return 2 * x\n")
    (pkg / "unused.py").write_text("X = 1\n")
    (pkg / "good.py").write_text("from fakepkg.base import twice\nfrom . import helpers\n")
    (pkg / "third_party.py").write_text("import numpy\n")
    (pkg / "lazy.py").write_text("def f():\n    from fakepkg import helpers\n    return helpers\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield pkg
    for name in [n for n in sys.modules if n.startswith("fakepkg")]:
        del sys.modules[name]


def test_sources_are_the_import_closure_plus_data(fake_project):
    files = collect_sources("fakepkg.good", packages=("fakepkg",))
    assert list(files) == ["fakepkg/__init__.py", "fakepkg/base.py", "fakepkg/data/table.csv",
                           "fakepkg/good.py", "fakepkg/helpers.py"]


@pytest.mark.parametrize("module, message", [
    ("fakepkg.third_party", "imports numpy, which is not in the standard library"),
    ("fakepkg.lazy", "imports fakepkg inside a function"),
])
def test_sources_that_would_not_run_inside_the_fmu_are_refused(fake_project, module, message):
    with pytest.raises(ExportError, match=message):
        collect_sources(module, packages=("fakepkg",))


def test_plant_sources_do_not_include_the_master_machinery():
    files = collect_sources("components.vehicle")
    assert "components/occupancy.py" in files and "master/errors.py" in files
    assert not {"master/fmu.py", "master/execution.py", "master/scenario.py"} & set(files)


def test_slave_script_names_the_class_and_the_configuration():
    text = slave_script(FmuSpec("Motor", "components.motor:Motor"), "ab" * 32, "doc")
    assert "\nclass Motor(Fmi2Slave):\n" in text and "\nclass UnitSlave" not in text
    assert "'module': 'components.motor'" in text and "\nCONFIG = None" not in text
    compile(text, "slave.py", "exec")
