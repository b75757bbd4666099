"""Command line: ``ldevsim`` (or ``python -m master``).

Exit codes: 0 success; 2 bad input (one line per problem on stderr, each naming file and
key; no traceback unless ``--debug``); 1 failure during the run (names unit, call and
simulation time; the results so far are kept); 130 interrupted.
"""
from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Callable, Sequence

from .errors import InterruptedRun, LdevsimError, Problem, ScenarioError, SimulationError

log = logging.getLogger("ldevsim")
#: extra subcommands registered by other packages: name -> (configure(parser), run(args) -> int)
COMMANDS: dict[str, tuple[str, Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]]] = {}


def _progress_bar(quiet: bool, desc: str):
    """A tqdm progress callback on a terminal (None when quiet or not a terminal)."""
    if quiet or not sys.stderr.isatty():
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=100, desc=desc, unit="%", leave=False, delay=1.0, file=sys.stderr)
    state = {"last": 0}

    def update(k: int, n: int) -> None:
        pct = int(100 * k / n) if n else 100
        if pct > state["last"]:
            bar.update(pct - state["last"])
            state["last"] = pct
    return update, bar.close


def cmd_run(args: argparse.Namespace) -> int:
    from .run import run_scenario

    progress, close = _progress_bar(args.quiet, Path(args.scenario).stem)
    try:
        res = run_scenario(args.scenario, args.out, args.set or [], on_nan=args.on_nan, progress=progress,
                           unit_factory=_unit_factory(args))
    finally:
        close()
    if not args.quiet:
        i = res.info
        print(f"{args.scenario}: {i.steps_done} steps to t = {i.time_reached:g} s in {i.wall_time:.2f} s "
              f"-> {res.out_dir / 'timeseries.csv'}")
    return 0


def _unit_factory(args: argparse.Namespace):
    plant = getattr(args, "plant", "native")
    factory = None
    if plant != "native":
        from fmus.plant import fmu_unit_factory  # registered by the fmus package

        factory = fmu_unit_factory()
    if getattr(args, "isolate_fmus", False):
        from .isolation import IsolatingFactory

        factory = IsolatingFactory(factory)
    return factory


def cmd_validate(args: argparse.Namespace) -> int:
    from .scenario import load_scenario

    sc = load_scenario(args.scenario, args.set or [])
    ex = sc.build(unit_factory=_unit_factory(args))
    try:
        try:  # the units check their parameters when they start: initialise them, do not step
            ex.initialize()
        except ScenarioError as exc:
            raise ScenarioError([Problem(f"unit '{ex.current}', {ex.phase}: {p.message}", p.file, p.key)
                                 for p in exc.problems]) from None
        except LdevsimError as exc:
            raise SimulationError(ex.current, ex.phase, ex.t0, str(exc)) from exc
        for note in ex.info.notes:
            print(f"note: {note}")
        print(f"{args.scenario}: OK ({len(ex.system.units)} units, {len(ex.system.connections)} connection{'' if len(ex.system.connections) == 1 else 's'}, "
              f"{ex.n_steps} steps of {ex.h:g} s, {ex.algorithm})")
    finally:
        for u in ex.system.units.values():
            u.terminate()
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from .registry import code_form, resolve
    from .unit import Unit

    target = args.target
    if target.lower().endswith(".fmu"):
        from .fmu import FMUUnit, read_description, variables_of

        md = read_description(Path(target))
        variables = variables_of(md)
        title = f"{Path(target).name}: FMI {md.fmiVersion} co-simulation, model '{md.modelName}'"
    else:
        cls = resolve(target)
        unit: Unit = cls("info")
        variables = list(unit.variables)
        title = f"{target}: native unit {cls.__module__}.{cls.__name__} ({code_form(cls)})"
    print(title)
    print(f"{'name':24} {'vr':>4} {'causality':12} {'type':8} {'unit':8} {'start':>12}  description")
    for v in variables:
        start = "" if v.start is None else repr(v.start)
        print(f"{v.name:24} {v.vr:>4} {v.causality:12} {v.type:8} {v.unit:8} {start:>12}  {v.description}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ldevsim", description="Co-simulate a light-duty EV with two driven rear "
                                "wheels (FMI co-simulation master).")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", help="show tracebacks and debug logging")
    common.add_argument("-q", "--quiet", action="store_true", help="no progress bar or summary line")
    sub = p.add_subparsers(dest="command", required=True)
    add = sub.add_parser

    def add_parser(name: str, **kw):
        return add(name, parents=[common], **kw)
    sub.add_parser = add_parser  # every subcommand takes --debug and --quiet

    def scenario_args(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("scenario", help="scenario file (TOML)")
        sp.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="override a dotted scenario key with a TOML literal (repeatable)")
        sp.add_argument("--plant", choices=("native", "fmu"), default="native",
                        help="run the plant units as Python units (default) or as their exported FMUs")
        sp.add_argument("--isolate-fmus", action="store_true",
                        help="run every FMU in its own worker process (a crash or hang ends the run "
                             "with an error; per-call time limit: a unit's 'timeout', default 10 s)")

    r = sub.add_parser("run", help="run a scenario, write timeseries.csv and metadata.json")
    scenario_args(r)
    r.add_argument("--out", default="results/run", help="output directory (default: results/run)")
    r.add_argument("--on-nan", choices=("error", "warn"), default=None,
                   help="what a NaN or infinity on a connection does (default: error)")
    r.set_defaults(func=cmd_run)
    v = sub.add_parser("validate", help="check a scenario and report every problem at once")
    scenario_args(v)
    v.set_defaults(func=cmd_validate)
    i = sub.add_parser("info", help="list the variables of an FMU or a unit type")
    i.add_argument("target", help="path to an .fmu, a built-in unit name or module:Class")
    i.set_defaults(func=cmd_info)
    _load_plugins()
    for name, (help_, configure, func) in COMMANDS.items():
        sp = sub.add_parser(name, help=help_)
        configure(sp)
        sp.set_defaults(func=func)
    return p


def _load_plugins() -> None:
    from .registry import entry_point_group

    for ep in entry_point_group("ldevsim.commands"):
        try:
            ep.load()
        except ImportError as exc:  # a broken plugin must not break the core commands
            log.debug("command plugin %s not loaded: %s", ep.name, exc)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.debug else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:  # e.g. `ldevsim info motor | head`: the reader went away
        sys.stderr.close()
        return 0
    except ScenarioError as exc:
        if args.debug:
            raise
        for problem in exc.problems:
            print(f"error: {problem}", file=sys.stderr)
        return 2
    except InterruptedRun as exc:
        print(f"interrupted: {exc}; results so far kept", file=sys.stderr)
        return 130
    except SimulationError as exc:
        if args.debug:
            raise
        print(f"error: {exc}; results so far kept", file=sys.stderr)
        return 1
    except LdevsimError as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 1
