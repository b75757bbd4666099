"""The command line end to end: run (results, metadata, failures, NaN), validate, info, --set.

Scenarios are written to ``tmp_path``; units are the native ``sample_units`` and the C test
FMUs (``c_fmus``), whose lag has the same variables and the same exact step as
``sample_units:Lag``:  y(t+h) = k u + (y(t) - k u) exp(-h/T).
"""
from __future__ import annotations

import csv
import json
import math
import os
import platform
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import fmpy
import numpy
import pytest

import master
from master.cli import main

REPO = Path(master.__file__).resolve().parent.parent

H, N = 0.1, 10
SCENARIO = """\
description = "a step into a lag"
connections = ["src.y -> lag.u"]

[experiment]
stop = 1.0
step = 0.1

[units.src]
type = "sample_units:Source"
parameters = {{ amplitude = 2.0, step_time = 0.3 }}

[units.lag]
type = "{lag_type}"
parameters = {{ T = 0.5, k = 1.5{extra} }}

[outputs]
variables = ["src.t", "src.y", "lag.y"]
"""


def write(tmp_path: Path, lag_type: str = "sample_units:Lag", extra: str = "", name: str = "lag.toml") -> Path:
    path = tmp_path / name
    path.write_text(SCENARIO.format(lag_type=lag_type, extra=extra))
    return path


def source(t: float) -> float:
    return 2.0 if t >= 0.3 - 1e-12 else 0.0


def lag_series(T: float, k: float = 1.5, steps: int = N) -> list[float]:
    """lag.y at t = 0, h, ..., steps*h under Jacobi (u over [t, t+h] is src.y(t))."""
    y = [0.0]
    for j in range(steps):
        ku = k * source(j * H)
        y.append(ku + (y[-1] - ku) * math.exp(-H / T))
    return y


def read_csv(path: Path) -> tuple[list[str], list[list[float]]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], [[float(x) for x in row] for row in rows[1:]]


def column(header: list[str], rows: list[list[float]], name: str) -> list[float]:
    j = header.index(name)
    return [r[j] for r in rows]


def error_lines(err: str) -> list[str]:
    """The 'error:' lines of stderr (an FMU's own log may add WARNING lines before them)."""
    return [line for line in err.splitlines() if line.startswith("error:")]


# ------------------------------------------------------------------------- run

def test_run_writes_timeseries_and_metadata(tmp_path, capsys):
    path = write(tmp_path)
    out = tmp_path / "results"

    code = main(["run", str(path), "--out", str(out)])

    stdout = capsys.readouterr().out
    assert code == 0
    assert re.fullmatch(rf"{re.escape(str(path))}: 10 steps to t = 1 s in \d+\.\d\d s -> "
                        rf"{re.escape(str(out / 'timeseries.csv'))}\n", stdout)
    header, rows = read_csv(out / "timeseries.csv")
    assert header == ["time", "src.t", "src.y", "lag.y"]
    assert column(header, rows, "time") == [j / 10 for j in range(N + 1)]
    assert column(header, rows, "src.t") == pytest.approx([j / 10 for j in range(N + 1)], abs=1e-15)
    assert column(header, rows, "src.y") == [0.0, 0.0, 0.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0]
    assert column(header, rows, "lag.y") == pytest.approx(lag_series(T=0.5), rel=1e-12, abs=1e-15)

    meta = json.loads((out / "metadata.json").read_text())
    assert meta["columns"] == [
        {"name": "time", "unit": "s", "description": "simulation time"},
        {"name": "src.t", "unit": "s", "type": "Real", "description": ""},
        {"name": "src.y", "unit": "", "type": "Real", "description": ""},
        {"name": "lag.y", "unit": "", "type": "Real", "description": "output"},
    ]
    assert meta["scenario_file"] == str(path)
    assert meta["scenario"] == tomllib.loads(path.read_text())
    assert meta["units"] == {"src": {"kind": "native", "class": "sample_units.Source", "code": "python"},
                             "lag": {"kind": "native", "class": "sample_units.Lag", "code": "python"}}
    assert meta["experiment"] == {"start": 0.0, "stop": 1.0, "step": 0.1, "algorithm": "jacobi",
                                  "steps": 10, "output_every_steps": 1}
    assert meta["versions"] == {"ldevsim": master.__version__, "python": platform.python_version(),
                                "fmpy": fmpy.__version__, "numpy": numpy.__version__,
                                "platform": platform.platform()}
    run = meta["run"]
    assert {k: run[k] for k in ("status", "error", "steps_done", "time_reached", "rows_written",
                                "last_row_time", "nan_warnings")} == {
        "status": "completed", "error": "", "steps_done": 10, "time_reached": 1.0, "rows_written": 11,
        "last_row_time": 1.0, "nan_warnings": []}


def test_set_overrides_a_parameter_and_swaps_native_lag_for_the_fmu(tmp_path, c_fmus, capsys):
    path = write(tmp_path)
    override_t = "units.lag.parameters.T=0.25"

    native = main(["run", str(path), "-q", "--out", str(tmp_path / "native"), "--set", override_t])
    fmu = main(["run", str(path), "-q", "--out", str(tmp_path / "fmu"), "--set", override_t,
                "--set", f'units.lag.type="{c_fmus.lag}"'])

    assert (native, fmu) == (0, 0)
    assert capsys.readouterr().err == ""
    header_n, rows_n = read_csv(tmp_path / "native" / "timeseries.csv")
    header_f, rows_f = read_csv(tmp_path / "fmu" / "timeseries.csv")
    assert header_f == header_n == ["time", "src.t", "src.y", "lag.y"]
    assert len(rows_f) == len(rows_n) == N + 1
    assert numpy.allclose(rows_f, rows_n, rtol=0, atol=1e-9)
    # the override took effect (T = 0.25, not the file's 0.5) in both runs
    assert column(header_f, rows_f, "lag.y") == pytest.approx(lag_series(T=0.25), rel=1e-12, abs=1e-15)
    meta = json.loads((tmp_path / "fmu" / "metadata.json").read_text())
    assert meta["units"]["lag"] == {"kind": "fmu", "class": "master.fmu.FMUUnit", "fmu": str(c_fmus.lag)}
    assert meta["scenario"]["units"]["lag"] == {"type": str(c_fmus.lag), "parameters": {"T": 0.25, "k": 1.5}}


# ------------------------------------------------------------------- failures

@pytest.mark.parametrize("lag, message", [
    pytest.param("sample_units:Lag", "unit 'lag', do_step at t = 0.5 s: deliberate failure (fail_at)",
                 id="native-raises"),
    pytest.param("lag", "unit 'lag', fmi2DoStep at t = 0.5 s: fmi2DoStep returned Error: fmi2DoStep: "
                 "injected failure at t=0.5 (fail_at=0.45000000000000001)", id="fmi2-error-status"),
    pytest.param("lag3", "unit 'lag', fmi3DoStep at t = 0.5 s: fmi3DoStep returned Error: fmi3DoStep: "
                 "injected failure at t=0.5 (fail_at=0.45000000000000001)", id="fmi3-error-status"),
])
def test_a_unit_failing_mid_run_exits_1_and_keeps_every_row_so_far(lag, message, tmp_path, c_fmus, capsys):
    lag_type = lag if ":" in lag else str(c_fmus[lag])
    path = write(tmp_path, lag_type, extra=", fail_at = 0.45")
    out = tmp_path / "out"

    code = main(["run", str(path), "-q", "--out", str(out)])

    captured = capsys.readouterr()
    assert code == 1
    assert error_lines(captured.err) == [f"error: {message}; results so far kept"]
    assert captured.out == ""
    # the step that starts at t = 0.5 (the first one at or after fail_at) fails: rows 0.0 .. 0.5 are kept
    header, rows = read_csv(out / "timeseries.csv")
    assert len(rows) == 6
    assert rows[-1][0] == 0.5
    assert column(header, rows, "lag.y") == pytest.approx(lag_series(T=0.5, steps=5), rel=1e-12, abs=1e-15)
    run = json.loads((out / "metadata.json").read_text())["run"]
    assert {k: run[k] for k in ("status", "error", "steps_done", "time_reached", "rows_written",
                                "last_row_time")} == {
        "status": "failed", "error": message, "steps_done": 5, "time_reached": 0.5, "rows_written": 6,
        "last_row_time": 0.5}


NAN_SCENARIO = """\
connections = ["src.y -> lag.u", "lag.y -> p.u"]
[experiment]
stop = 1.0
step = 0.1
{on_nan}
[units.src]
type = "sample_units:Source"
[units.lag]
type = "{lag_type}"
parameters = {{ T = 0.5, nan_at = 0.35 }}
[units.p]
type = "sample_units:Probe"
[outputs]
variables = ["lag.y", "p.y"]
"""
NAN_ERROR = "unit 'lag', get outputs at t = 0.4 s: non-finite value on lag.y (NaN)"


def write_nan(tmp_path: Path, lag_type: str, in_file: str | None) -> Path:
    path = tmp_path / "nan.toml"
    path.write_text(NAN_SCENARIO.format(lag_type=lag_type, on_nan=f'on_nan = "{in_file}"' if in_file else ""))
    return path


@pytest.mark.parametrize("lag", ["native", "lag"])
@pytest.mark.parametrize("in_file, flag", [
    pytest.param(None, [], id="default"),
    pytest.param("warn", ["--on-nan", "error"], id="flag-error-beats-file-warn"),
])
def test_nan_on_a_connection_is_an_error_by_default(lag, in_file, flag, tmp_path, c_fmus, capsys):
    path = write_nan(tmp_path, "sample_units:Lag" if lag == "native" else str(c_fmus[lag]), in_file)
    out = tmp_path / "out"

    code = main(["run", str(path), "-q", "--out", str(out), *flag])

    assert code == 1
    assert error_lines(capsys.readouterr().err) == [f"error: {NAN_ERROR}; results so far kept"]
    header, rows = read_csv(out / "timeseries.csv")
    assert [r[0] for r in rows] == [0.0, 0.1, 0.2, 0.3]
    assert all(math.isfinite(x) for r in rows for x in r)
    run = json.loads((out / "metadata.json").read_text())["run"]
    assert (run["status"], run["error"], run["steps_done"], run["rows_written"]) == ("failed", NAN_ERROR, 3, 4)
    assert run["last_row_time"] == pytest.approx(0.3, abs=1e-12)


@pytest.mark.parametrize("lag", ["native", "lag"])
@pytest.mark.parametrize("in_file, flag", [
    pytest.param(None, ["--on-nan", "warn"], id="flag-warn"),
    pytest.param("warn", [], id="file-warn"),
])
def test_nan_on_a_connection_with_warn_runs_to_the_end(lag, in_file, flag, tmp_path, c_fmus, capsys):
    path = write_nan(tmp_path, "sample_units:Lag" if lag == "native" else str(c_fmus[lag]), in_file)
    out = tmp_path / "out"

    code = main(["run", str(path), "-q", "--out", str(out), *flag])

    assert code == 0
    assert error_lines(capsys.readouterr().err) == []
    header, rows = read_csv(out / "timeseries.csv")
    assert len(rows) == N + 1 and rows[-1][0] == 1.0
    lag_y, p_y = column(header, rows, "lag.y"), column(header, rows, "p.y")
    assert [math.isnan(x) for x in lag_y] == [False] * 4 + [True] * 7  # NaN from t = 0.4
    assert [math.isnan(x) for x in p_y] == [False] * 5 + [True] * 6   # one step later downstream
    run = json.loads((out / "metadata.json").read_text())["run"]
    assert (run["status"], run["error"], run["rows_written"]) == ("completed", "", 11)
    assert run["nan_warnings"] == [f"t = 0.4 s: non-finite value on lag.y (NaN)"]


def test_metadata_last_row_time_is_the_last_time_in_the_csv(tmp_path, capsys):
    path = write_nan(tmp_path, "sample_units:Lag", None)
    out = tmp_path / "out"

    assert main(["run", str(path), "-q", "--out", str(out)]) == 1

    header, rows = read_csv(out / "timeseries.csv")
    run = json.loads((out / "metadata.json").read_text())["run"]
    assert run["last_row_time"] == rows[-1][0] == 0.3
    assert run["time_reached"] == 0.3


# ------------------------------------------------------------------- validate, info, help

def test_validate_prints_ok_and_notes_about_unconnected_inputs(tmp_path, capsys):
    path = tmp_path / "v.toml"
    path.write_text(SCENARIO.format(lag_type="sample_units:Lag", extra="").replace(
        'connections = ["src.y -> lag.u"]', 'connections = ["src.y -> lag.u", "lag.y -> p.u"]')
        + '[units.p]\ntype = "sample_units:Probe"\n')

    code = main(["validate", str(path)])

    captured = capsys.readouterr()
    assert code == 0
    assert captured.err == ""
    assert captured.out.splitlines() == [
        "note: 1 input is not connected and keeps its start value: p.n = 0",
        f"{path}: OK (3 units, 2 connections, 10 steps of 0.1 s, jacobi)",
    ]
    assert not (tmp_path / "results").exists()


def test_validate_starts_the_units_so_a_bad_parameter_value_is_found_before_a_run(tmp_path, capsys):
    """occupancy 13 is a valid integer that only the vehicle, when it starts, can refuse."""
    root = Path(__file__).resolve().parents[2]
    code = main(["validate", str(root / "scenarios" / "in_udc.toml"), "--set", "units.vehicle.parameters.occupancy=13"])
    err = capsys.readouterr().err
    assert code == 2
    assert "unit 'vehicle'" in err and "unknown occupancy combination 13 (valid: 1, 2" in err



def test_validate_names_the_known_surfaces_for_a_bad_initial_surface_of_traction_control(capsys):
    """The message lists the friction map's surfaces (it once raised NameError instead)."""
    root = Path(__file__).resolve().parents[2]
    code = main(["validate", str(root / "scenarios" / "dlc.toml"),
                 "--set", "units.controller.parameters.initial_surface=mud"])
    err = capsys.readouterr().err
    assert code == 2
    assert "initial_surface 'mud' is not one of dry_asphalt" in err


# name, vr, causality, type, unit, start: the same for the FMU and the native unit
LAG_ROWS = [
    ["T", "0", "parameter", "Real", "s", "1.0"],
    ["k", "1", "parameter", "Real", "1", "1.0"],
    ["u", "2", "input", "Real", "", "0.0"],
    ["y", "3", "output", "Real", "", "0.0"],
    ["fail_at", "4", "parameter", "Real", "s", "1e+300"],
    ["nan_at", "5", "parameter", "Real", "s", "1e+300"],
    ["crash_at", "6", "parameter", "Real", "s", "1e+300"],
    ["hang_at", "7", "parameter", "Real", "s", "1e+300"],
    ["y0", "8", "parameter", "Real", "", "0.0"],
    ["discard_at", "9", "parameter", "Real", "s", "1e+300"],
]


def parse_info(text: str) -> tuple[str, list[list[str]], list[str]]:
    """(title, rows of [name, vr, causality, type, unit, start], descriptions) of ``info`` output,
    read at the column positions of the header line (unit and start may be blank)."""
    title, header, *lines = text.splitlines()
    assert header.split() == ["name", "vr", "causality", "type", "unit", "start", "description"]
    c, t, u = header.index("causality"), header.index("type"), header.index("unit")
    s_end, d = header.index("start") + len("start"), header.index("description")
    rows, descriptions = [], []
    for line in lines:  # parsing the table, one row per variable
        unit_start = line[u:s_end]
        unit = "" if unit_start.startswith(" ") else unit_start.split()[0]
        rows.append([*line[:c].split(), line[c:t].strip(), line[t:u].strip(), unit,
                     unit_start[len(unit):].strip()])
        descriptions.append(line[d:])
    return title, rows, descriptions


@pytest.mark.parametrize("target, title, extra_rows", [
    pytest.param("lag", "lag.fmu: FMI 2.0 co-simulation, model 'lag'", [], id="fmi2-fmu"),
    pytest.param("lag3", "lag3.fmu: FMI 3.0 co-simulation, model 'lag3'",
                 [["time", "10", "independent", "Real", "s", ""]], id="fmi3-fmu"),
    pytest.param("sample_units:Lag", "sample_units:Lag: native unit sample_units.Lag (python)", [], id="native"),
])
def test_info_lists_variables_with_causality_type_unit_and_start(target, title, extra_rows, c_fmus, capsys):
    arg = target if ":" in target else str(c_fmus[target])

    code = main(["info", arg])

    captured = capsys.readouterr()
    assert code == 0
    assert captured.err == ""
    got_title, rows, descriptions = parse_info(captured.out)
    assert got_title == title
    assert rows == LAG_ROWS + extra_rows
    assert descriptions[0].startswith("time constant")


def _python_m_master() -> list[str]:
    return [sys.executable, "-m", "master"]


def _console_script() -> list[str]:
    return [str(Path(sys.executable).with_name("ldevsim"))]


@pytest.mark.parametrize("command", [
    pytest.param(_python_m_master, id="python-m-master"),
    pytest.param(_console_script, id="ldevsim-console-script"),
])
def test_help_works(command, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO), "COLUMNS": "200"}

    proc = subprocess.run([*command(), "--help"], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=60)

    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert proc.stdout.startswith("usage: ldevsim ")
    commands = dict(re.findall(r"^ {4}(\w+) +(\S.*)$", proc.stdout, re.MULTILINE))
    assert {name: commands.get(name) for name in ("run", "validate", "info")} == {
        "run": "run a scenario, write timeseries.csv and metadata.json",
        "validate": "check a scenario and report every problem at once",
        "info": "list the variables of an FMU or a unit type",
    }
