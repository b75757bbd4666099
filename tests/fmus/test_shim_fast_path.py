"""The shim's fast path (fmus/shim.c, point 3): fmi2GetReal / fmi2SetReal / fmi2DoStep served in C on
the slave's own objects, and every case it does not cover forwarded to pythonfmu with the old
behaviour and messages.

Which way a call went is seen on the slave: it is found in this process (pythonfmu runs it here)
and its get_real / set_real / do_step are wrapped to count the calls that reach Python by name
(pythonfmu's way); the fast path calls nothing by name.  A bridge that swallows the offer gives
an instance without the fast path, as an FMU of an older build: the reference."""
from __future__ import annotations

import ctypes
import gc
import itertools
import sys
import threading
import types
import weakref
from collections import Counter

import pytest

from fmus.export import read_manifest
from master.fmu import FMUUnit
from master.registry import resolve

H = 0.01
_names = itertools.count()
COUNTED = ("get_real", "set_real", "do_step")


@pytest.fixture(autouse=True)
def _needs_the_shim(plant_fmus):
    if not read_manifest(plant_fmus.paths["motor"]).get("shim"):
        pytest.skip("FMUs built without the C shim (no C compiler)")


class _Swallow(dict):
    def __setitem__(self, key, value):
        pass


def _without_fast_path(monkeypatch):
    """Slaves instantiated from now on find a bridge that drops their offer: no fast path."""
    bridge = types.ModuleType("_ldevsim_fmu_bridge")
    bridge.pending = _Swallow()
    monkeypatch.setitem(sys.modules, "_ldevsim_fmu_bridge", bridge)


class Raw:
    """An FMUUnit instance driven by raw FMI calls, with its Python slave at hand."""

    def __init__(self, path, unit_type="motor", name=None):
        self.name = name or f"fast{next(_names)}"
        self.u = FMUUnit(self.name, path)
        self.f, self.c = self.u.slave._functions, self.u._c
        self.vr = {v.name: v.vr for v in self.u.variables}
        self.unit_type = unit_type
        self.calls: Counter = Counter()
        self.find_slave()

    def find_slave(self):
        """The instance's slave, its calls by name counted in ``calls``."""
        self.slave = _slave_named(self.name)
        for m in COUNTED:                         # reached only by pythonfmu's call by name
            orig = getattr(self.slave, m)

            def counted(*args, _m=m, _orig=orig):
                self.calls[_m] += 1
                return _orig(*args)
            setattr(self.slave, m, counted)

    @property
    def message(self) -> str:
        return self.u.last_message

    def get(self, vrs):
        n = len(vrs)
        buf = (ctypes.c_double * n)()
        st = self.f["fmi2GetReal"](self.c, (ctypes.c_uint * n)(*vrs), n, buf)
        return st, list(buf)

    def set(self, vrs, values):
        n = len(vrs)
        return self.f["fmi2SetReal"](self.c, (ctypes.c_uint * n)(*vrs), n, (ctypes.c_double * n)(*values))

    def step(self, k):
        return self.f["fmi2DoStep"](self.c, k * H, H, 1)

    def start(self, **inputs):
        """Up to stepping, with the inputs set in initialisation mode."""
        assert self.f["fmi2SetupExperiment"](self.c, 0, 0.0, 0.0, 0, 0.0) == 0
        assert self.f["fmi2EnterInitializationMode"](self.c) == 0
        for name, value in inputs.items():
            assert self.set([self.vr[name]], [value]) == 0
        assert self.f["fmi2ExitInitializationMode"](self.c) == 0

    def statuses(self):
        r, b = ctypes.c_double(), ctypes.c_int()
        return (self.f["fmi2GetRealStatus"](self.c, 2, ctypes.byref(r)), r.value,
                self.f["fmi2GetBooleanStatus"](self.c, 3, ctypes.byref(b)), b.value)

    def close(self):
        self.u._initialized = True                # terminate + free, whatever state the raw calls left
        self.u.terminate()
        self.slave = None


def _slave_named(name):
    gc.collect()                                  # freed instances' slaves (the counters make cycles)
    found = [o for o in gc.get_objects()
             if str(type(o).__module__).startswith("ldevsim_") and "shim_fast_path" in getattr(o, "__dict__", {})
             and o.instance_name == name]
    assert len(found) == 1, found
    return found[0]


@pytest.fixture
def raw(plant_fmus, request):
    made = []

    def make(unit_type="motor"):
        r = Raw(plant_fmus.paths[unit_type], unit_type)
        made.append(r)
        return r
    yield make
    for r in made:
        r.close()


# --------------------------------------------------------------------------------- the fast path
def test_values_set_through_the_fast_path_are_the_units(raw):
    r = raw()
    vin = r.vr["voltage"]
    r.start(voltage=11.5)                         # initialisation mode: fast too
    assert r.slave.unit.values[vin] == 11.5
    assert r.set([vin, r.vr["omega_wheel"]], [12.25, 3.0]) == 0
    values = r.slave.unit.values
    assert values[vin] == 12.25 and type(values[vin]) is float and values[r.vr["omega_wheel"]] == 3.0
    assert r.step(0) == 0
    assert r.calls == Counter()                   # nothing went through pythonfmu's wrapper


def test_reads_come_from_the_values_list(raw):
    r = raw()
    r.start(voltage=12.0)
    assert r.step(0) == 0
    cur, spd = r.vr["current"], r.vr["speed"]
    r.slave.unit.values[cur] = 3.25
    assert r.get([cur, spd, cur, r.vr["voltage"]]) == (0, [3.25, r.slave.unit.values[spd], 3.25, 12.0])
    assert r.get([]) == (0, [])
    assert r.calls == Counter()


def test_two_instances_keep_separate_values(raw):
    a, b = raw(), raw()
    a.start(voltage=6.0)
    b.start(voltage=12.0)
    native = {}
    for volts in (6.0, 12.0):
        m = resolve("motor")("m")
        m.setup_experiment(0.0, None)
        m.enter_initialization()
        m.set("voltage", volts)
        m.exit_initialization()
        for k in range(20):
            m.do_step(k * H, H)
        native[volts] = m.get("current")
    for k in range(20):
        assert a.step(k) == 0 and b.step(k) == 0
    cur = a.vr["current"]
    assert a.get([cur]) == (0, [native[6.0]]) and b.get([cur]) == (0, [native[12.0]])
    assert native[6.0] != native[12.0]
    assert a.calls == b.calls == Counter()


def test_the_fast_path_gives_the_forwarded_numbers(plant_fmus, monkeypatch):
    def run():
        r = Raw(plant_fmus.paths["motor"])
        try:
            r.start(voltage=1.0)
            outs = [v.vr for v in r.u.variables if v.causality == "output"]
            rows = []
            for k in range(100):
                assert r.set([r.vr["voltage"], r.vr["omega_wheel"]], [12.0 * (k % 7) / 6, 0.1 * k]) == 0
                assert r.step(k) == 0
                st, row = r.get(outs)
                assert st == 0
                rows.append(row)
            return rows, r.calls
        finally:
            r.close()
    fast, fast_calls = run()
    _without_fast_path(monkeypatch)
    slow, slow_calls = run()
    assert fast == slow
    assert fast_calls == Counter()
    assert slow_calls == Counter(set_real=101, do_step=100, get_real=100)   # + the one in init mode


# ------------------------------------------------------------------------ fallbacks and errors
def test_a_wrong_value_reference_falls_back_with_the_old_message(raw):
    r = raw()
    r.start(voltage=12.0)
    st, _ = r.get([r.vr["current"], 9999])
    assert st == 3 and "no Real variable with value reference 9999" in r.message
    assert r.set([9999], [1.0]) == 3 and "no Real variable with value reference 9999" in r.message
    assert r.get([2**32 - 1])[0] == 3 and "no Real variable with value reference -1" in r.message   # as pythonfmu has it
    assert r.calls == Counter(get_real=2, set_real=1)
    assert r.get([r.vr["current"]])[0] == 0                  # and the instance goes on


def test_a_non_real_value_reference_falls_back(raw):
    t = raw("tyre")
    t.start()
    model = t.vr["model"]                                     # a String parameter
    assert t.get([model])[0] == 3 and f"no Real variable with value reference {model}" in t.message
    assert t.set([model], [1.0]) == 3 and f"no Real variable with value reference {model}" in t.message
    assert t.calls == Counter(get_real=1, set_real=1)


def test_setting_an_output_or_a_fixed_parameter_while_stepping_is_an_error(raw):
    r = raw()
    r.start(voltage=12.0)
    assert r.step(0) == 0
    assert r.set([r.vr["current"]], [1.0]) == 3
    assert "variable 'current' (output, continuous) cannot be set while stepping" in r.message
    fixed = next(v for v in r.u.variables if v.causality == "parameter" and v.variability == "fixed")
    before = r.slave.unit.values[fixed.vr]
    assert r.set([fixed.vr], [before * 2 + 1]) == 3 and "cannot be set while stepping" in r.message
    assert r.set([r.vr["voltage"], r.vr["current"]], [5.0, 1.0]) == 3    # one output spoils the batch
    assert r.slave.unit.values[fixed.vr] == before
    assert r.calls["set_real"] == 3


def test_an_output_cannot_be_set_in_initialisation_mode(raw):
    r = raw()
    assert r.f["fmi2SetupExperiment"](r.c, 0, 0.0, 0.0, 0, 0.0) == 0
    assert r.f["fmi2EnterInitializationMode"](r.c) == 0
    assert r.set([r.vr["current"]], [1.0]) == 3 and "cannot be set" in r.message
    assert r.calls["set_real"] == 1


def test_reading_in_initialisation_mode_falls_back_and_updates_the_outputs(raw):
    r = raw()
    assert r.f["fmi2SetupExperiment"](r.c, 0, 0.0, 0.0, 0, 0.0) == 0
    assert r.f["fmi2EnterInitializationMode"](r.c) == 0
    assert r.set([r.vr["voltage"]], [12.0]) == 0              # an input: fast
    outs = [v.vr for v in r.u.variables if v.causality == "output"]
    st, got = r.get(outs)
    native = resolve("motor")("m")
    native.setup_experiment(0.0, None)
    native.enter_initialization()
    native.set("voltage", 12.0)
    assert st == 0 and got == native.get_real(outs)           # update_outputs ran: the unit's get_real
    assert r.calls == Counter(get_real=1)


def test_get_and_set_before_setup_and_after_terminate_are_forwarded(raw):
    r = raw()
    p = next(v for v in r.u.variables if v.causality == "parameter" and v.type == "Real")
    assert r.set([p.vr], [p.start * 1.5]) == 0                # FMI 2.0: start values before setup
    assert r.slave.unit.values[p.vr] == p.start * 1.5
    assert r.get([p.vr])[0] == 3 and "not allowed while instantiated" in r.message
    assert r.f["fmi2SetupExperiment"](r.c, 0, 0.0, 0.0, 0, 0.0) == 0
    assert r.get([p.vr]) == (0, [p.start * 1.5])
    assert r.calls == Counter(set_real=1, get_real=2)
    assert r.f["fmi2EnterInitializationMode"](r.c) == 0
    assert r.f["fmi2ExitInitializationMode"](r.c) == 0
    assert r.step(0) == 0
    assert r.f["fmi2Terminate"](r.c) == 0
    assert r.get([r.vr["current"]]) == (0, [r.slave.unit.values[r.vr["current"]]])
    assert r.set([r.vr["voltage"]], [1.0]) == 3 and "not allowed while terminated" in r.message
    assert r.calls == Counter(set_real=2, get_real=3)


def test_a_failing_step_reports_as_before(plant_fmus, monkeypatch):
    def drain(r):
        assert r.f["fmi2SetupExperiment"](r.c, 0, 0.0, 0.0, 0, 0.0) == 0
        assert r.set([r.vr["capacity"], r.vr["soc0"]], [0.05, 0.2]) == 0
        assert r.f["fmi2EnterInitializationMode"](r.c) == 0
        assert r.set([r.vr["p_left"]], [1500.0]) == 0
        assert r.f["fmi2ExitInitializationMode"](r.c) == 0
        seen = [r.statuses()]
        for k in range(1000):
            st = r.step(k)
            if k == 3:
                seen.append(r.statuses())
            if st:
                break
        seen += [(k, st, r.message), r.statuses(), r.step(k + 1), r.message, r.statuses(),
                 r.get([r.vr["soc"]])]
        return seen
    _without_fast_path(monkeypatch)
    slow = Raw(plant_fmus.paths["battery"], "battery", "b")   # pythonfmu's fmi2DoStep and statuses
    try:
        reference = drain(slow)
    finally:
        slow.close()
    monkeypatch.undo()                                        # the real bridge again
    fast = Raw(plant_fmus.paths["battery"], "battery", "b")
    try:
        got = drain(fast)
    finally:
        fast.close()
    assert reference[2][1] == 3 and "exhausted" in reference[2][2]
    assert reference[3][3] == 1 and reference[4] == 3 and "after a failed step" in reference[5]
    assert reference[1][1] == pytest.approx(0.04) and reference[0][1] != reference[0][1]   # NaN before a step
    assert repr(got) == repr(reference)                       # statuses, times, messages, values (NaN too)
    assert fast.calls["do_step"] == 0 and slow.calls["do_step"] > 100


def test_a_queued_message_is_passed_on_in_the_same_call(raw):
    from pythonfmu.enums import Fmi2Status
    from pythonfmu.logmsg import LogMsg

    r = raw()
    r.start(voltage=12.0)
    for call, counted in ((lambda: r.get([r.vr["current"]])[0], "get_real"),
                          (lambda: r.set([r.vr["voltage"]], [12.0]), "set_real"),
                          (lambda: r.step(0), None)):
        r.u.last_message = ""
        r.slave.log_queue.append(LogMsg(Fmi2Status.warning, "logStatusWarning", f"queued before {counted}"))
        assert call() == 1 and r.message == f"queued before {counted}"     # fmi2Warning, in this call
        assert r.slave.log_queue == []
        if counted:
            assert r.calls[counted] == 1                       # pythonfmu's wrapper drained it
    assert r.calls["do_step"] == 0                             # the shim drained it after do_step
    assert r.get([r.vr["current"]])[0] == 0 and r.calls["get_real"] == 1


def test_reset_moves_the_fast_path_to_the_new_slave(raw):
    r = raw()
    r.start(voltage=12.0)
    assert r.step(0) == 0
    old = weakref.ref(r.slave)
    assert r.f["fmi2Reset"](r.c) == 0
    r.slave = None
    gc.collect()
    assert old() is None                                      # pythonfmu and the shim let go of it
    r.find_slave()                                            # the new one
    r.calls.clear()
    new_values = r.slave.unit.values
    r.start(voltage=6.0)
    assert new_values[r.vr["voltage"]] == 6.0
    for k in range(5):
        assert r.step(k) == 0
    assert r.get([r.vr["voltage"]]) == (0, [6.0])
    assert r.get([r.vr["current"]]) == (0, [new_values[r.vr["current"]]])
    assert r.calls == Counter()                               # all of it on the fast path


# ----------------------------------------------------------------------------------- references
def test_freeing_an_instance_releases_its_references(plant_fmus):
    refs = []
    for i in range(50):
        r = Raw(plant_fmus.paths["motor"])
        r.start(voltage=float(i))
        assert r.step(0) == 0
        assert r.get([r.vr["voltage"]]) == (0, [float(i)])
        refs.append((weakref.ref(r.slave), weakref.ref(r.slave.unit)))
        r.slave = None
        r.close()
    gc.collect()
    assert [(slave(), unit()) for slave, unit in refs] == [(None, None)] * 50


def test_instances_made_in_threads_get_their_own_slaves(plant_fmus):
    n = 4
    barrier = threading.Barrier(n)
    results, errors = {}, []

    def work(i):
        try:
            barrier.wait()
            u = FMUUnit(f"thread{i}", plant_fmus.paths["motor"])
            try:
                results[i] = _ten_steps_at(u, 3.0 * (i + 1))
            finally:
                u.terminate()
        except BaseException as exc:                          # noqa: BLE001 - reported below
            errors.append(exc)
    threads = [threading.Thread(target=work, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert not errors
    currents = set()
    for i in range(n):
        voltage, current = _ten_steps_at(resolve("motor")("m"), 3.0 * (i + 1))
        assert results[i] == (voltage, current) and voltage == 3.0 * (i + 1)
        currents.add(current)
    assert len(currents) == n


def _ten_steps_at(unit, voltage: float) -> tuple[float, float]:
    """(voltage, current) of a motor unit (native or FMU) after 10 steps at ``voltage``."""
    unit.setup_experiment(0.0, None)
    unit.enter_initialization()
    unit.set("voltage", voltage)
    unit.exit_initialization()
    for k in range(10):
        unit.do_step(k * H, H)
    return unit.get("voltage"), unit.get("current")
