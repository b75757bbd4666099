"""The one unit interface that the master steps: native Python units and FMUs alike.

Call order (the base class enforces it and raises ``LifecycleError`` otherwise)::

    1. unit = SomeUnit(name, ...)                  # instantiate
    2. unit.setup_experiment(start, stop)
    3. unit.enter_initialization()
         set parameters / start values, get initial outputs (by name or value reference)
    4. unit.exit_initialization()
    5. repeated:  set inputs -> unit.do_step(t, h) -> get outputs
    6. unit.terminate()

Values are read and written in batches by value reference.  In the step loop the master
never calls ``get_real`` with a fresh list: it asks once for a ``reader(vrs)`` and a
``writer(vrs)`` (closures bound to preallocated buffers) and then calls those.  Times are
in seconds (SI), as every value of every built-in unit.
"""
from __future__ import annotations

import operator
from typing import Any, Callable, ClassVar, Mapping, Sequence

from .errors import LifecycleError, ScenarioError, Problem
from .variables import Variable, suggest

INSTANTIATED, EXPERIMENT_SET, INITIALIZING, STEPPING, TERMINATED = range(5)
_STATE_NAMES = ("instantiated", "experiment set up", "initialization mode", "stepping", "terminated")

Reader = Callable[[], Sequence[Any]]
Writer = Callable[[Sequence[Any]], None]


class Unit:
    """Base of every co-simulation unit: variables, lifecycle state machine, batch access.

    Subclasses implement the ``_``-prefixed hooks; only ``_do_step`` is mandatory.
    """

    #: whether the unit's ``_do_step`` may be given a step size other than the one it was
    #: set up with (multi-rate scheduling gives k*h)
    kind: ClassVar[str] = "unit"

    def __init__(self, name: str, variables: Sequence[Variable]):
        self.name = name
        self.variables: tuple[Variable, ...] = tuple(variables)
        self.by_name: dict[str, Variable] = {v.name: v for v in self.variables}
        self.by_vr: dict[tuple[str, int], Variable] = {(v.type, v.vr): v for v in self.variables}
        self.state = INSTANTIATED
        self.time = 0.0

    # ----------------------------------------------------------------- lookup
    def variable(self, name: str) -> Variable:
        """The variable called ``name``; ``ScenarioError`` suggesting a close match if none."""
        try:
            return self.by_name[name]
        except KeyError:
            raise ScenarioError(Problem(
                f"unit '{self.name}' has no variable '{name}'{suggest(name, self.by_name)}")) from None

    # -------------------------------------------------------------- lifecycle
    def _require(self, call: str, *allowed: int) -> None:
        if self.state not in allowed:
            wanted = " or ".join(_STATE_NAMES[s] for s in allowed)
            raise LifecycleError(f"unit '{self.name}': {call}() is not allowed while "
                                 f"{_STATE_NAMES[self.state]} (allowed when {wanted})")

    def setup_experiment(self, start: float = 0.0, stop: float | None = None) -> None:
        self._require("setup_experiment", INSTANTIATED)
        self.time = float(start)
        self._setup_experiment(float(start), stop)
        self.state = EXPERIMENT_SET

    def enter_initialization(self) -> None:
        self._require("enter_initialization", EXPERIMENT_SET)
        self._enter_initialization()
        self.state = INITIALIZING

    def exit_initialization(self) -> None:
        self._require("exit_initialization", INITIALIZING)
        self._exit_initialization()
        self.state = STEPPING

    def do_step(self, t: float, h: float) -> None:
        """Advance from ``t`` to ``t + h`` [s] using the inputs set before the call."""
        if self.state != STEPPING:
            self._require("do_step", STEPPING)
        self._do_step(t, h)
        self.time = t + h

    def stepper(self) -> Callable[[float, float], None]:
        """The callable the master's step loop calls instead of ``do_step``: the same step
        without the per-call state check, obtained once when stepping starts (the master
        owns the state from then on).  ``unit.time`` is not updated through it."""
        self._require("stepper", STEPPING)
        return self._do_step

    def terminate(self) -> None:
        """End the unit's life; allowed from any state, idempotent, frees resources."""
        if self.state == TERMINATED:
            return
        try:
            self._terminate()
        finally:
            self.state = TERMINATED

    # ---------------------------------------------------------- batch access
    def _check_access(self, call: str) -> None:
        if self.state in (INSTANTIATED, TERMINATED):
            self._require(call, EXPERIMENT_SET, INITIALIZING, STEPPING)

    def get_real(self, vrs: Sequence[int]) -> list[float]:
        self._check_access("get_real")
        return list(self.reader(vrs, "Real")())

    def set_real(self, vrs: Sequence[int], values: Sequence[float]) -> None:
        self._check_access("set_real")
        self.writer(vrs, "Real")(values)

    def get_integer(self, vrs: Sequence[int]) -> list[int]:
        self._check_access("get_integer")
        return list(self.reader(vrs, "Integer")())

    def set_integer(self, vrs: Sequence[int], values: Sequence[int]) -> None:
        self._check_access("set_integer")
        self.writer(vrs, "Integer")(values)

    def get_boolean(self, vrs: Sequence[int]) -> list[bool]:
        self._check_access("get_boolean")
        return list(self.reader(vrs, "Boolean")())

    def set_boolean(self, vrs: Sequence[int], values: Sequence[bool]) -> None:
        self._check_access("set_boolean")
        self.writer(vrs, "Boolean")(values)

    def get_string(self, vrs: Sequence[int]) -> list[str]:
        self._check_access("get_string")
        return list(self.reader(vrs, "String")())

    def set_string(self, vrs: Sequence[int], values: Sequence[str]) -> None:
        self._check_access("set_string")
        self.writer(vrs, "String")(values)

    # by name -------------------------------------------------------------
    def get(self, name: str) -> Any:
        """Value of one variable by name, whatever its type."""
        v = self.variable(name)
        self._check_access("get")
        return self.reader((v.vr,), v.type)()[0]

    def set(self, name: str, value: Any) -> None:
        """Set one variable by name; checks causality and variability against the state."""
        v = self.variable(name)
        self._check_access("set")
        self.check_settable(v)
        self.writer((v.vr,), v.type)((coerce(v, value),))

    def check_settable(self, v: Variable) -> None:
        """Raise ``LifecycleError`` unless FMI 2.0 allows setting ``v`` in the current state."""
        if v.causality == "input":
            return
        if v.causality == "parameter" and (v.variability == "tunable" or self.state != STEPPING):
            return
        if v.causality == "local" and self.state != STEPPING and v.initial == "exact":
            return
        raise LifecycleError(f"unit '{self.name}': variable '{v.name}' ({v.causality}, {v.variability}) "
                             f"cannot be set while {_STATE_NAMES[self.state]}")

    def update(self) -> None:
        """In initialization mode: recompute outputs from the inputs set so far.  FMUs do
        this inside their get calls, so the default is nothing; the master calls it while
        propagating initial values, never in the step loop."""

    # hooks for subclasses ---------------------------------------------------
    def reader(self, vrs: Sequence[int], type_: str = "Real") -> Reader:
        """A no-argument callable returning the current values of ``vrs`` (a sequence)."""
        raise NotImplementedError

    def buffer(self) -> list[Any] | None:
        """The list that holds the unit's values indexed by value reference, which the
        master may read and assign between steps instead of calling readers and writers
        (inputs only; parameters always go through ``set``), or ``None`` (the default:
        values move through ``reader``/``writer`` only, as for FMUs)."""
        return None

    def writer(self, vrs: Sequence[int], type_: str = "Real") -> Writer:
        """A callable taking a sequence of values for ``vrs`` and setting them."""
        raise NotImplementedError

    def _setup_experiment(self, start: float, stop: float | None) -> None:
        pass

    def _enter_initialization(self) -> None:
        pass

    def _exit_initialization(self) -> None:
        pass

    def _do_step(self, t: float, h: float) -> None:
        raise NotImplementedError

    def _terminate(self) -> None:
        pass

    def __repr__(self) -> str:
        return f"<{type(self).__name__} '{self.name}' {_STATE_NAMES[self.state]}>"


def coerce(v: Variable, value: Any) -> Any:
    """Convert a scenario value to the variable's type; ``ScenarioError`` if impossible."""
    try:
        if v.type == "Real":
            if isinstance(value, bool):
                raise TypeError
            return float(value)
        if v.type == "Integer":
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise TypeError
            return int(value)
        if v.type == "Boolean":
            if not isinstance(value, bool):
                raise TypeError
            return value
        if not isinstance(value, str):
            raise TypeError
        return value
    except (TypeError, ValueError):
        raise ScenarioError(Problem(f"variable '{v.name}' is {v.type}, got {value!r}")) from None


class NativeUnit(Unit):
    """A unit written in Python.  Subclasses declare ``VARIABLES`` and implement ``step``.

    All values live in one list ``self.values`` indexed by value reference (so value
    references of a native unit are 0..n-1, pinned by the declaration).  The list is made once
    and never rebound: the master's generated step, the readers and writers, and the C shim of
    an FMU (``fmus/shim.c``) hold it.  Hooks, in call order:

    - ``start()``: after parameters are applied, at ``enter_initialization`` and again at
      each (re)initialisation; set up internal state from parameters;
    - ``update_outputs()``: compute outputs that follow from inputs/state without advancing
      time (called by the master while initialising, so t0 values are consistent);
    - ``step(t, h)``: advance the state over [t, t+h] and write outputs;
    - ``parameters_changed(names)``: a tunable parameter was set during the run.
    """

    kind = "native"
    VARIABLES: ClassVar[tuple[Variable, ...]] = ()

    def __init__(self, name: str, parameters: Mapping[str, Any] | None = None):
        super().__init__(name, self.VARIABLES)
        for i, v in enumerate(self.variables):
            if v.vr != i:
                raise TypeError(f"{type(self).__name__}: variable {v.name!r} has vr {v.vr}, expected {i}"
                                " (native value references are 0..n-1 in declaration order)")
        self.values: list[Any] = [v.start if v.start is not None else _ZERO[v.type] for v in self.variables]
        for key, value in (parameters or {}).items():
            self.values[self.variable(key).vr] = coerce(self.variable(key), value)

    # value access ------------------------------------------------------------
    def reader(self, vrs: Sequence[int], type_: str = "Real") -> Reader:
        self._check_vrs(vrs, type_)
        values = self.values
        if len(vrs) == 0:
            return lambda: ()
        if len(vrs) == 1:
            i = vrs[0]
            return lambda: (values[i],)
        get = operator.itemgetter(*vrs)
        return lambda: get(values)

    def buffer(self) -> list[Any] | None:
        """``self.values``: the master moves inputs and outputs by item assignment.  A subclass
        whose ``reader`` or ``writer`` does more than index ``values`` returns None here."""
        return self.values

    def writer(self, vrs: Sequence[int], type_: str = "Real") -> Writer:
        self._check_vrs(vrs, type_)
        values = self.values
        vrs = tuple(vrs)
        params = [self.variables[i].name for i in vrs if self.variables[i].is_parameter]
        if params:
            def write_params(vals: Sequence[Any]) -> None:
                for i, x in zip(vrs, vals):
                    values[i] = x
                if self.state == STEPPING:
                    self.parameters_changed(params)
            return write_params
        # one generated assignment ``values[a], values[b], ... = vals``: the fastest way to
        # scatter a batch into the list (vrs are integers checked above)
        if not vrs:
            return lambda vals: None
        targets = ", ".join(f"values[{int(i)}]" for i in vrs)
        namespace: dict[str, Any] = {"values": values}
        exec(f"def write(vals):\n    {targets}{',' if len(vrs) == 1 else ''} = vals\n", namespace)  # noqa: S102
        return namespace["write"]

    def _check_vrs(self, vrs: Sequence[int], type_: str) -> None:
        for i in vrs:
            if not (0 <= i < len(self.variables)) or self.variables[i].type != type_:
                raise LifecycleError(f"unit '{self.name}': no {type_} variable with value reference {i}")

    def get_real(self, vrs: Sequence[int]) -> list[float]:
        if self.state == INITIALIZING:
            self.update_outputs()
        return super().get_real(vrs)

    def update(self) -> None:
        if self.state == INITIALIZING:
            self.update_outputs()

    def get(self, name: str) -> Any:
        if self.state == INITIALIZING:
            self.update_outputs()
        return super().get(name)

    # lifecycle -------------------------------------------------------------------
    def _enter_initialization(self) -> None:
        self.start()

    def _exit_initialization(self) -> None:
        self.start()
        self.update_outputs()

    def _do_step(self, t: float, h: float) -> None:
        self.step(t, h)

    def stepper(self) -> Callable[[float, float], None]:
        self._require("stepper", STEPPING)
        return self.step

    # hooks for subclasses -----------------------------------------------------------
    def start(self) -> None:
        """Set up internal state from parameters and start values."""

    def update_outputs(self) -> None:
        """Compute outputs from inputs and state without advancing time."""

    def step(self, t: float, h: float) -> None:
        raise NotImplementedError

    def parameters_changed(self, names: list[str]) -> None:
        """A tunable parameter changed during the run; the default re-runs ``start``-free
        bookkeeping: nothing.  Override when derived quantities must be recomputed."""


_ZERO = {"Real": 0.0, "Integer": 0, "Boolean": False, "String": ""}
