"""What the benchmark scripts share: the machine description, the other engines' set-up, timing
one of our executions, and the figures of the suite (``python -m benchmarks``).

The scripts import it as ``benchmarks.common`` after putting the repository root on ``sys.path``
(the two lines at the top of each), so ``python benchmarks/bench_x.py`` and ``python -m
benchmarks`` both work.
"""
from __future__ import annotations

import gc
import json
import math
import os
import platform
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = Path(__file__).resolve().parent
#: packages whose versions every machine description names (missing ones are "-")
VERSIONED = ("ldevsim", "fmpy", "pythonfmu", "numpy", "scipy", "pandas", "libcosimpy", "ecospy", "dask",
             "distributed")
NOISY_LOAD = 0.3          # above this 1-minute load average the timings are marked noisy
perf = time.perf_counter


def add_paths(*extra: str) -> None:
    """Put the repository root (and ``ROOT/extra`` folders, e.g. "tests") first on ``sys.path``."""
    for p in (ROOT, *(ROOT / e for e in extra)):
        if str(p) not in sys.path:
            sys.path.insert(0, str(p))


# ----------------------------------------------------------------------------- the machine
def load_average() -> list[float] | None:
    """The 1-, 5- and 15-minute load averages (None where the OS has none)."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def load_1min() -> float | None:
    la = load_average()
    return la[0] if la else None


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _ram_gib() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return round(int(line.split()[1]) / 2**20, 1)
    except OSError:
        pass
    return None


def _os_name() -> str:
    try:
        for line in Path("/etc/os-release").read_text().splitlines():
            if line.startswith("PRETTY_NAME="):
                return line.split("=", 1)[1].strip().strip('"')
    except OSError:
        pass
    return platform.system()


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.rstrip() if out.returncode == 0 else None


def git_state() -> dict[str, Any]:
    """HEAD's commit and the files that differ from it (the benchmark measures the working tree)."""
    status = _git("status", "--porcelain", "--untracked-files=normal")
    changed = [line[3:] for line in status.splitlines() if line.strip()] if status else []
    return {"git_commit": _git("rev-parse", "HEAD"), "git_commit_date": _git("log", "-1", "--format=%cI"),
            "git_changed_files": changed}


def versions(names: tuple[str, ...] = VERSIONED) -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in names:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "-"
    return out


def machine() -> dict[str, Any]:
    """What the figures were measured on: CPU, cores, RAM, OS, Python, package versions, the load
    average now (``finish`` adds it at the end), the date and the git state."""
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    la = load_average()
    return {"cpu": _cpu_model(), "cores": os.cpu_count(), "usable_cores": usable, "ram_gib": _ram_gib(),
            "os": _os_name(), "platform": platform.platform(), "python": sys.version.split()[0],
            "implementation": platform.python_implementation(), "versions": versions(),
            "physics": _physics(),
            "load_1min_at_start": la[0] if la else None, "load_average_at_start": la,
            "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), **git_state()}


def _physics() -> str:
    """Which physics modules ran compiled (``components/compiled.py``; LDEVSIM_PURE_PYTHON=1 to
    measure the Python ones)."""
    from components import compiled

    return compiled.describe()


def _spin(n: int) -> int:
    s = 0
    for i in range(n):
        s += i
    return s


def parallel_probe(tasks: int = 4, n: int = 1_000_000) -> float:
    """Speed-up of ``tasks`` pure-Python loops on 2 processes over 1 (about 2 when two cores are
    free, about 1 when another job holds one: the 1-minute load average inside a VM does not
    always show that).  Interleaved 1, 2, 1, 2; about 2 s."""
    from concurrent.futures import ProcessPoolExecutor

    walls: dict[int, list[float]] = {1: [], 2: []}
    for w in (1, 2, 1, 2):
        with ProcessPoolExecutor(max_workers=w) as ex:
            list(ex.map(_spin, [1000] * w))          # start the workers outside the timing
            t = perf()
            list(ex.map(_spin, [n] * tasks))
            walls[w].append(perf() - t)
    return round(min(walls[1]) / min(walls[2]), 2)


def describe(mach: dict[str, Any]) -> str:
    """One line: CPU, cores, RAM, Python, OS."""
    ram = f", {mach['ram_gib']:g} GiB RAM" if mach.get("ram_gib") else ""
    return (f"{mach['cpu']}, {mach['cores']} cores ({mach['usable_cores']} usable){ram}, "
            f"{mach['implementation']} {mach['python']}, {mach.get('os', '')} ({mach['platform']})")


def print_machine(mach: dict[str, Any], keys: tuple[str, ...] | None = None) -> None:
    """The machine, the versions (all, or ``keys``), the git state and the load average at the start."""
    vs = mach["versions"] if keys is None else {k: mach["versions"].get(k, "-") for k in keys}
    print(f"machine: {describe(mach)}")
    print("versions: " + ", ".join(f"{k} {v}" for k, v in vs.items()))
    if mach.get("physics"):
        print(f"physics modules: {mach['physics']}")
    commit = (mach.get("git_commit") or "?")[:10]
    dirty = len(mach.get("git_changed_files") or [])
    print(f"date {mach.get('date_utc', '?')}, commit {commit}"
          + (f" + {dirty} changed file(s) in the working tree" if dirty else ""))
    la = mach.get("load_1min_at_start")
    if la is not None:
        print(f"load average (1 min) at start: {la:.2f}"
              + ("  WARNING: other processes are using the CPU; timings will be noisy" if la > NOISY_LOAD else ""))


def finish(mach: dict[str, Any], notes: list[str] = ()) -> None:
    """Print the notes and the load average at the end (also stored in ``mach``)."""
    for note in notes:
        print("NOTE: " + note)
    la = load_average()
    if la:
        mach["load_1min_at_end"], mach["load_average_at_end"] = la[0], la
        print(f"load average (1 min) at end: {la[0]:.2f}")


def print_header(head: str, blank: bool = True) -> None:
    """A table's header line and a rule under it (after a blank line unless not ``blank``)."""
    if blank:
        print()
    print(head)
    print("-" * len(head))


def write_json(path: str | Path | None, data: dict[str, Any]) -> None:
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(data, indent=2, default=str) + "\n")
        print(f"JSON written to {path}")


# --------------------------------------------------------------------- the other engines
def load_engines() -> tuple[bool, bool, list[str]]:
    """(libcosimpy usable, ecospy usable, notes on what is skipped), with their logging quietened."""
    notes: list[str] = []
    try:
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        log_output_level(CosimLogLevel.ERROR)
        have_cosim = True
    except Exception as exc:  # pragma: no cover - depends on the machine
        have_cosim = False
        notes.append(f"libcosimpy skipped: cannot load ({type(exc).__name__}: {exc})")
    try:
        from ecospy.lib import EcosLib
        EcosLib.set_log_level("warn")
        have_ecos = True
    except Exception as exc:  # pragma: no cover - libtbb12 missing, typically
        have_ecos = False
        notes.append(f"ecospy skipped: cannot load ({type(exc).__name__}: {exc}); "
                     "on Debian: apt-get install -y libtbb12")
    for note in notes:
        print("NOTE: " + note)
    return have_cosim, have_ecos, notes


class Pinned:
    """Pin the calling thread (and the threads it starts meanwhile) to one core."""

    def __enter__(self):
        self.old = os.sched_getaffinity(0)
        os.sched_setaffinity(0, {min(self.old)})

    def __exit__(self, *exc):
        os.sched_setaffinity(0, self.old)


def timed_run(ex: Any, read: Callable[[], Any] = lambda: None) -> tuple[float, Any, Any]:
    """Run our ``Execution`` through its public ``run()`` (nothing recorded) and time its step loop
    only; ``read()`` is called right after the loop, before the units terminate.  Returns
    (wall of the loop, what ``read`` returned, the RunInfo).  Without the private ``_loop`` hook
    the wall is ``run()``'s minus its initialisation."""
    loop = getattr(ex, "_loop", None)
    out: dict[str, Any] = {}
    if loop is not None:
        def timed(recorder):
            gc.collect()
            t = perf()
            loop(recorder)
            out["wall"] = perf() - t
            out["read"] = read()
        ex._loop = timed
    gc.collect()
    info = ex.run(None)
    if "wall" not in out:
        out["wall"], out["read"] = info.wall_time - info.init_wall_time, None
    return out["wall"], out["read"], info


def median(xs: list[float]) -> float:
    import statistics

    return statistics.median(xs) if xs else math.nan


# ------------------------------------------------------------------------ suite figures
@dataclass
class Figure:
    """One row of the suite's table: a measured value (the median of ``values``) against its
    reference measured in the same run, their ratio, and whether the issue's target is met.

    ``ratio`` is whatever the target is stated on (e.g. real time / wall, pool-1 / pool-2);
    ``ratio_label`` says which; ``met`` is None when the figure could not be measured."""

    key: str                      # "a", "b", "c1", ...
    name: str
    value: float | None
    unit: str
    reference: float | None
    reference_label: str
    ratio: float | None
    ratio_label: str
    target: str
    met: bool | None
    values: list[float] = field(default_factory=list)   # every repetition
    note: str = ""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def failed_figure(key: str, name: str, target: str, why: str) -> Figure:
    return Figure(key, name, None, "", None, "", None, "", target, None, note=why)
