"""Run a scenario and keep its results: ``run_scenario(path, out_dir, overrides)``.

Writes ``OUT/timeseries.csv`` (streamed row by row, ``master.recorder``) and ``OUT/metadata.json``
(the scenario as resolved, columns with their units, versions, timings and the status:
completed, failed or interrupted, with the error and the time reached).  Returns a
``RunResult`` whose ``timeseries`` is a pandas DataFrame.
"""
from __future__ import annotations

import json
import logging
import platform
import signal
import sys
import tempfile
import time as _time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

from . import __version__
from .registry import code_form
from .errors import InterruptedRun, LdevsimError
from .execution import Execution, RunInfo
from .recorder import CsvRecorder
from .scenario import Scenario, load_scenario

log = logging.getLogger(__name__)

#: post-processing hooks run after a completed run: f(scenario, out_dir, metadata) -> None;
#: besides these, every entry point of the group ``ldevsim.post`` (e.g. the EV metrics)
POST_PROCESSORS: list[Callable[[Scenario, Path, dict[str, Any]], None]] = []


def post_processors() -> list[Callable[[Scenario, Path, dict[str, Any]], None]]:
    from .registry import entry_point_group

    return POST_PROCESSORS + [ep.load() for ep in entry_point_group("ldevsim.post")]


@dataclass
class RunResult:
    out_dir: Path
    info: RunInfo
    metadata: dict[str, Any]

    @property
    def timeseries(self):
        """The recorded results as a pandas DataFrame (index: time [s])."""
        import pandas as pd

        return pd.read_csv(self.out_dir / "timeseries.csv", index_col="time")


def run_scenario(scenario: str | Path | Scenario, out_dir: str | Path | None = None,
                 overrides: list[str] | tuple[str, ...] = (), *, on_nan: str | None = None,
                 progress: Callable[[int, int], None] | None = None,
                 unit_factory: Callable | None = None, post: bool = True) -> RunResult:
    """Load, build and run a scenario; results go to ``out_dir`` (a temporary directory
    when ``None``).  Raises ``ScenarioError`` before anything runs, ``SimulationError``
    after a failure (the rows so far and metadata.json are kept), ``InterruptedRun`` on
    SIGINT/SIGTERM."""
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario, overrides)
    out = Path(out_dir) if out_dir is not None else Path(tempfile.mkdtemp(prefix="ldevsim-run-"))
    out.mkdir(parents=True, exist_ok=True)
    ex = sc.build(unit_factory=unit_factory, on_nan=on_nan, progress=progress)
    meta = _metadata(sc, ex)
    rec = CsvRecorder(out / "timeseries.csv", ex.record)
    started = _time.time()
    try:
        with signals_as_interrupt():
            ex.run(rec)
    except KeyboardInterrupt as exc:
        sig = exc.signal_name if isinstance(exc, InterruptedRun) else "SIGINT"
        ex.info.error = f"interrupted by {sig} at t = {ex.info.time_reached:.6g} s"
        rec.recount()
        _finish(meta, ex.info, rec, out, started)
        raise InterruptedRun(ex.info.time_reached, sig) from None
    except LdevsimError:
        _finish(meta, ex.info, rec, out, started)
        raise
    _finish(meta, ex.info, rec, out, started)
    if post:
        for hook in post_processors():
            hook(sc, out, meta)
        (out / "metadata.json").write_text(json.dumps(meta, indent=2, default=str) + "\n")
    return RunResult(out, ex.info, meta)


def _metadata(sc: Scenario, ex: Execution) -> dict[str, Any]:
    import fmpy
    import numpy

    units = ex.system.units
    columns = [{"name": "time", "unit": "s", "description": "simulation time"}]
    for name in ex.record:
        unit, _, var = name.partition(".")
        v = units[unit].by_name[var]
        columns.append({"name": name, "unit": v.unit, "type": v.type, "description": v.description})
    return {
        "scenario_file": str(sc.file),
        "scenario": sc.data,
        "units": {n: {"kind": u.kind, "class": f"{type(u).__module__}.{type(u).__name__}",
                      **({"fmu": str(getattr(u, "path"))} if u.kind == "fmu" else {"code": code_form(type(u))})}
                  for n, u in units.items()},
        "columns": columns,
        "experiment": {"start": ex.t0, "stop": ex.stop, "step": ex.h, "algorithm": ex.algorithm,
                       "steps": ex.n_steps, "output_every_steps": ex.record_every},
        "notes": ex.info.notes,
        "versions": {"ldevsim": __version__, "python": sys.version.split()[0], "fmpy": fmpy.__version__,
                     "numpy": numpy.__version__, "platform": platform.platform()},
    }


def _finish(meta: dict[str, Any], info: RunInfo, rec: CsvRecorder, out: Path, started: float) -> None:
    rec.close()
    meta["run"] = {"status": info.status, "error": info.error, "steps_done": info.steps_done,
                   "time_reached": round(info.time_reached, 12), "rows_written": rec.rows, "last_row_time": rec.last_time,
                   "wall_time_s": round(info.wall_time, 6), "init_wall_time_s": round(info.init_wall_time, 6),
                   "started": _time.strftime("%Y-%m-%dT%H:%M:%S%z", _time.localtime(started)),
                   "nan_warnings": info.nan_warnings}
    (out / "metadata.json").write_text(json.dumps(meta, indent=2, default=str) + "\n")


@contextmanager
def signals_as_interrupt() -> Iterator[None]:
    """SIGTERM (and SIGINT) raise ``InterruptedRun`` in the main thread while running."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise InterruptedRun(float("nan"), signal.Signals(signum).name)

    old = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
