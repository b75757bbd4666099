"""What runs inside an exported FMU: a pythonfmu slave that wraps one native ldevsim unit.

This file is the template of every FMU's slave script.  ``fmus.export`` copies it into the
FMU's ``resources/`` with two lines replaced: the ``CONFIG = None`` line (which unit, its
source hash and GUID) and the ``class UnitSlave(Fmi2Slave):`` line (renamed to the model
identifier, e.g. ``Motor``: pythonfmu finds the slave class by that line).  It imports only
the standard library and pythonfmu, never an installed ldevsim.

The unit's code (the ``components`` and ``master`` modules it imports, compiled physics modules
where the build had them, and the data files) is shipped in ``resources/ldevsim_src/`` and run
from one shared copy per build in the user's cache (``shared_sources``).  It is imported
*privately*, once per process and build: the host's own ``components``/``master`` modules (an
ldevsim master running this FMU in-process) are set aside while the FMU's copies are imported and
put back afterwards, so the FMU always runs the code it was built from, whatever is installed in
the host process.  Later instances of the same build reuse that unit class (as native units of
one class share their module); when the cache cannot be written, each instance imports its own
unpacked copy as before.

Each FMI call goes straight to the native unit: the lifecycle calls to its lifecycle methods
(which own the state machine and reject out-of-order calls), ``do_step`` to its ``do_step``,
and get/set to its ``values`` list by value reference (value references are the unit's own:
variables are registered in value-reference order and checked).

No exception ever leaves a slave method: pythonfmu 0.7.0 answers one with fmi2Fatal after
destroying its Python object, and any later call (fmi2FreeInstance included) then crashes or
corrupts the interpreter.  A failed call instead logs its message with status fmi2Error and
returns (a failed ``do_step`` returns False, which pythonfmu reports as fmi2Discard); the C shim
of the linux64 binary (``fmus/shim.c``) sees the error message and returns fmi2Error for that
call.  A failed ``do_step`` leaves the instance unable to step again.  Differences from the native
interface that FMI 2.0 asks for: values may be set before ``fmi2SetupExperiment`` (state
"instantiated"), variables may be read after ``fmi2Terminate``, and setting a variable that
FMI does not allow to be set (an output, a fixed parameter after initialisation) is an error.

The shim's fast path.  pythonfmu's C++ wrapper costs more per call than the unit's own get/set,
so the shim serves the calls of every step itself when it can (see ``fmus/shim.c``).  The
protocol between the two: at the end of ``__init__`` the slave puts a weak reference to itself
into the dict ``pending`` of the module ``_ldevsim_fmu_bridge`` in ``sys.modules`` (created if
missing), keyed by ``_thread.get_ident()`` of the constructing thread (pythonfmu constructs the
slave on the thread that calls fmi2Instantiate or fmi2Reset; the key keeps concurrent
instantiations in other threads apart, the weak reference keeps a slave that no shim takes,
pythonfmu's own build-time instance, from being kept alive).  The shim pops its thread's entry
after the inner call (and drops a stale one before it) and reads the slave's attribute
``shim_fast_path = (1, values, unit, flags)``: protocol version 1, the unit's ``values`` list
(never rebound), the unit (its ``state`` attribute: INITIALIZING = 2, STEPPING = 3) and a bytes
object of one byte per value reference, bit 0 set for a Real, bit 1 for a Real input.  It
calls the slave's ``do_step`` and drains its log queue (``_get_log_queue()``) as pythonfmu's
wrapper does.  With the fast path, fmi2GetReal/fmi2SetReal do in C exactly what the inline fast
paths of ``get_real``/``set_real`` below do, and fall back to these methods in every other case;
so both must keep the same conditions (state, value references, Python floats in ``values``).
"""
from __future__ import annotations

import _imp
import _thread
import importlib
import os
import shutil
import sys
import tempfile
import time
import types
import weakref

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status
from pythonfmu.default_experiment import DefaultExperiment

CONFIG = None  # replaced at export: dict(module=, cls=, source_hash=, guid=, src=, packages=, description=)

#: lifecycle states of master.unit (INSTANTIATED, EXPERIMENT_SET, INITIALIZING, STEPPING, TERMINATED)
INSTANTIATED, EXPERIMENT_SET, INITIALIZING, STEPPING, TERMINATED = range(5)
_PY_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
_FALLBACK = {"Real": float("nan"), "Integer": 0, "Boolean": False, "String": ""}
#: the shim's fast path (see the module docstring): module name, protocol version, flag bits
_BRIDGE, _SHIM_PROTOCOL, _REAL, _REAL_INPUT = "_ldevsim_fmu_bridge", 1, 1, 2


def _guarded(fallback):
    """Run a slave method; on any exception log it as an fmi2Error and return ``fallback(args)``."""
    def wrap(method):
        def call(self, *args):
            try:
                return method(self, *args)
            except BaseException as exc:     # noqa: BLE001 - see the module docstring
                self._fail(method.__name__, exc)
                return fallback(*args)
        call.__name__ = method.__name__
        call.__doc__ = method.__doc__
        return call
    return wrap


def _none(*args):
    return None


def _values_of(type_):
    return lambda vrs, *rest: [_FALLBACK[type_]] * len(vrs)


def cache_dir() -> str:
    """Where FMUs keep the shared copies of their sources: ``$LDEVSIM_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/ldevsim`` (``~/.cache/ldevsim``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.environ.get("LDEVSIM_CACHE_DIR") or os.path.join(base, "ldevsim")


def shared_sources(src_dir: str, digest: str) -> str:
    """The FMU's sources as one copy per build shared by all its instances and runs:
    ``cache_dir()/fmu-src/<digest>``, made once and atomically (renamed into place complete, with
    a ``.complete`` marker).  ``src_dir`` itself (this instance's unpacked copy) when the cache
    cannot be written.

    Why: a compiled module (an extension) cannot be unloaded, so importing it from each
    instance's own unpacked directory would keep one more copy in memory per instance (0.6 MB
    measured); from one path it is loaded once per process.  The pure modules' bytecode is
    cached there too."""
    base = cache_dir()
    if not os.path.isabs(base):
        return src_dir                             # no home directory to put the cache in
    target = os.path.join(base, "fmu-src", digest)
    marker = os.path.join(target, ".complete")
    if not _private(os.path.dirname(target)):
        return src_dir
    if os.path.isfile(marker):
        try:
            os.utime(marker)                       # last used: what pruning keeps
        except OSError:
            pass
        return target
    try:
        parent = os.path.dirname(target)
        os.makedirs(parent, mode=0o700, exist_ok=True)
        tmp = tempfile.mkdtemp(prefix=f".{digest[:16]}-", dir=parent)
        try:
            shutil.copytree(src_dir, tmp, dirs_exist_ok=True)
            with open(os.path.join(tmp, ".complete"), "w", encoding="utf-8") as fh:
                fh.write(digest + "\n")
            os.rename(tmp, target)                 # fails if another process was first: fine
        except OSError:
            shutil.rmtree(tmp, ignore_errors=True)
        _prune(parent, KEEP_BUILDS)
    except OSError:
        pass
    return target if os.path.isfile(marker) else src_dir


def _private(directory: str) -> bool:
    """Whether code in ``directory`` can be trusted: owned by this user and writable by nobody
    else (or not there yet: it is then made with mode 0700)."""
    try:
        st = os.stat(directory)
    except FileNotFoundError:
        return True
    except OSError:
        return False
    return st.st_uid == os.getuid() and not st.st_mode & 0o022


#: shared source copies kept in the cache (the most recently used; about 1-3 MB each)
KEEP_BUILDS = 32


def _prune(parent: str, keep: int) -> None:
    """Remove all but the ``keep`` most recently used copies in ``parent``, and copies left half
    made (by a process that died) over an hour ago."""
    def used(name: str) -> float:
        try:
            return os.path.getmtime(os.path.join(parent, name, ".complete"))
        except OSError:
            return 0.0
    names = os.listdir(parent)
    builds = sorted((n for n in names if not n.startswith(".")), key=used, reverse=True)
    old = [n for n in names if n.startswith(".") and time.time() - os.path.getmtime(os.path.join(parent, n)) > 3600]
    for name in builds[keep:] + old:
        # out of the way in one rename first: a prune that dies half-way (or two at once) never
        # leaves a copy that has its .complete marker but not all of its files
        trash = os.path.join(parent, f".trash-{os.getpid()}-{name.lstrip('.')}")
        try:
            os.rename(os.path.join(parent, name), trash)
        except OSError:
            continue
        shutil.rmtree(trash, ignore_errors=True)


def load_unit_class(src_dir: str, module: str, cls: str, packages: tuple[str, ...]) -> type:
    """Import ``module`` from ``src_dir`` with the host's modules of ``packages`` set aside;
    returns ``module.cls`` and leaves ``sys.modules`` and ``sys.path`` as they were."""
    def ours(name: str) -> bool:
        return name.partition(".")[0] in packages

    # The global import lock keeps other threads (a threaded host, another FMU instance) from
    # importing while the host's modules are set aside; it is reentrant for this thread.
    _imp.acquire_lock()
    try:
        saved = {name: sys.modules.pop(name) for name in list(sys.modules) if ours(name)}
        sys.path.insert(0, src_dir)
        importlib.invalidate_caches()
        try:
            return getattr(importlib.import_module(module), cls)
        finally:
            sys.path.remove(src_dir)
            for name in [n for n in sys.modules if ours(n)]:
                del sys.modules[name]
            sys.modules.update(saved)
    finally:
        _imp.release_lock()


class UnitSlave(Fmi2Slave):
    """FMI 2.0 co-simulation slave around one native ldevsim unit (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        cfg = CONFIG
        if cfg is None:
            raise RuntimeError("fmus/runtime.py is a template; export it with fmus.export")
        self.guid = cfg["guid"]
        self.description = cfg["description"]
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.01)
        own = os.path.join(self.resources, cfg["src"])
        src = shared_sources(own, cfg["source_hash"])
        key = (src, cfg["module"], cfg["cls"])
        classes = _bridge().classes
        unit_cls = classes.get(key) if src != own else None
        if unit_cls is None:
            unit_cls = load_unit_class(src, cfg["module"], cfg["cls"], tuple(cfg["packages"]))
            if src != own:
                classes[key] = unit_cls
        self.unit = unit = unit_cls(self.instance_name)
        self._raw = False          # True while pythonfmu reads start values at build time
        self._broken = ""          # why the last do_step failed ("" = it did not)
        by_type: dict[str, set[int]] = {t: set() for t in _PY_TYPES}
        self._inputs = {t: set() for t in _PY_TYPES}
        for v in unit.variables:
            values = unit.values
            var = _PY_TYPES[v.type](
                v.name, start=v.start if v.causality in ("parameter", "input") else None,
                causality=getattr(Fmi2Causality, v.causality), variability=getattr(Fmi2Variability, v.variability),
                initial=getattr(Fmi2Initial, v.initial) if v.initial else None, description=v.description or None,
                getter=lambda i=v.vr: values[i], setter=None)
            self.register_variable(var, nested=False)
            if var.value_reference != v.vr:
                raise RuntimeError(f"{v.name}: pythonfmu gave value reference {var.value_reference}, "
                                   f"the unit has {v.vr}")
            by_type[v.type].add(v.vr)
            if v.causality == "input":
                self._inputs[v.type].add(v.vr)
        self._by_type = by_type
        self._real_vrs, self._real_inputs = by_type["Real"], self._inputs["Real"]
        flags = bytearray(len(unit.values))
        for i in self._real_vrs:
            flags[i] |= _REAL
        for i in self._real_inputs:
            flags[i] |= _REAL_INPUT
        self.shim_fast_path = (_SHIM_PROTOCOL, unit.values, unit, bytes(flags))
        _offer_to_shim(self)

    def _fail(self, call: str, exc: BaseException) -> None:
        """Log a failed call as fmi2Error (the shim turns that into the call's status); at build
        time (pythonfmu reading start values) the exception goes to the builder instead."""
        if self._raw:
            raise exc
        text = str(exc) if type(exc).__name__ in ("LifecycleError", "SimulationError", "ScenarioError") \
            else f"{type(exc).__name__}: {exc}"
        self.log(f"{call}: {text}", Fmi2Status.error)

    # ------------------------------------------------------------------ lifecycle
    @_guarded(_none)
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        # pythonfmu put the resources folder first on the host's sys.path to import this script;
        # it is not needed any more (the unit's code was imported privately), and the host would
        # otherwise collect one entry per instance, pointing at folders that are deleted later
        if self.resources in sys.path:
            sys.path.remove(self.resources)
        self.unit.setup_experiment(start_time, stop_time)

    @_guarded(_none)
    def enter_initialization_mode(self):
        self.unit.enter_initialization()

    @_guarded(_none)
    def exit_initialization_mode(self):
        self.unit.exit_initialization()
        self._stepper = self.unit.stepper()    # the unit's step without its per-call state check

    def do_step(self, current_time, step_size):     # guarded inline (a call of every step)
        try:
            if self._broken:
                raise _lifecycle_error(self.unit, f"do_step() after a failed step ({self._broken})")
            u = self.unit
            try:
                if u.state == STEPPING:            # what Unit.do_step does, two calls shorter
                    self._stepper(current_time, step_size)
                    u.time = current_time + step_size
                else:
                    u.do_step(current_time, step_size)      # raises the lifecycle error
            except BaseException as exc:
                if self.unit.state == STEPPING:      # the physics failed: the state is not trustworthy
                    self._broken = str(exc) or type(exc).__name__
                raise
            return True
        except BaseException as exc:     # noqa: BLE001 - see the module docstring
            self._fail("do_step", exc)
            return False

    @_guarded(_none)
    def terminate(self):
        self.unit.terminate()

    def to_xml(self, model_options=dict()):
        self._raw = True           # pythonfmu reads start values from a fresh instance
        try:
            return super().to_xml(model_options)
        finally:
            self._raw = False

    # ------------------------------------------------------------------ values
    def _get(self, vrs, type_):
        u = self.unit
        if u.state == STEPPING and self._by_type[type_].issuperset(vrs):
            values = u.values
            return [values[i] for i in vrs]
        if self._raw or u.state == TERMINATED:
            self._check_type(vrs, type_)
            return [u.values[i] for i in vrs]
        return getattr(u, "get_" + type_.lower())(list(vrs))   # state checks, update in init mode

    def _set(self, vrs, values, type_):
        u = self.unit
        state = u.state
        if (state == STEPPING or state == INITIALIZING) and self._inputs[type_].issuperset(vrs):
            vals = u.values
            for i, x in zip(vrs, values):
                vals[i] = x
            return
        if state == TERMINATED:
            raise _lifecycle_error(u, f"fmi2Set{type_}() is not allowed while terminated")
        self._check_type(vrs, type_)
        for i in vrs:
            u.check_settable(u.variables[i])
        if state == INSTANTIATED:      # FMI 2.0 allows setting start values before setup
            for i, x in zip(vrs, values):
                u.values[i] = x
        else:
            getattr(u, "set_" + type_.lower())(list(vrs), list(values))

    def _check_type(self, vrs, type_):
        bad = [i for i in vrs if i not in self._by_type[type_]]
        if bad:
            raise _lifecycle_error(self.unit, f"no {type_} variable with value reference {bad[0]}")

    # The four getters and setters are the calls of every step: each tries the fast path (the
    # unit stepping, every value reference of the type and, for setters, an input) inline and
    # falls back to _get/_set; an exception is logged as fmi2Error exactly as _guarded does.
    def get_real(self, vrs):
        try:
            u = self.unit
            if u.state == STEPPING and self._real_vrs.issuperset(vrs):
                values = u.values
                return [values[i] for i in vrs]
            return self._get(vrs, "Real")
        except BaseException as exc:     # noqa: BLE001 - see the module docstring
            self._fail("get_real", exc)
            return [_FALLBACK["Real"]] * len(vrs)

    @_guarded(_values_of("Integer"))
    def get_integer(self, vrs):
        return self._get(vrs, "Integer")

    @_guarded(_values_of("Boolean"))
    def get_boolean(self, vrs):
        return self._get(vrs, "Boolean")

    @_guarded(_values_of("String"))
    def get_string(self, vrs):
        return self._get(vrs, "String")

    def set_real(self, vrs, values):
        try:
            u = self.unit
            state = u.state
            if (state == STEPPING or state == INITIALIZING) and self._real_inputs.issuperset(vrs):
                vals = u.values
                for i, x in zip(vrs, values):
                    vals[i] = x
                return
            self._set(vrs, values, "Real")
        except BaseException as exc:     # noqa: BLE001 - see the module docstring
            self._fail("set_real", exc)

    @_guarded(_none)
    def set_integer(self, vrs, values):
        self._set(vrs, values, "Integer")

    @_guarded(_none)
    def set_boolean(self, vrs, values):
        self._set(vrs, [bool(x) for x in values], "Boolean")

    @_guarded(_none)
    def set_string(self, vrs, values):
        self._set(vrs, values, "String")


def _bridge() -> types.ModuleType:
    """The process-wide module ``_ldevsim_fmu_bridge`` (made on first use): ``pending`` (slaves
    offered to their shim, see the module docstring) and ``classes`` (the unit class of each
    build's shared sources, imported once per process)."""
    bridge = sys.modules.get(_BRIDGE)
    if bridge is None:
        module = types.ModuleType(_BRIDGE, "Hands each new ldevsim FMU slave to its C shim (fmus/runtime.py).")
        module.pending = {}
        bridge = sys.modules.setdefault(_BRIDGE, module)
    if not hasattr(bridge, "classes"):
        bridge.classes = {}
    return bridge


def _offer_to_shim(slave: Fmi2Slave) -> None:
    """Leave ``slave`` for the shim of the fmi2Instantiate running on this thread (see the module
    docstring); without a shim nobody takes it and the weak reference dies with the slave."""
    _bridge().pending[_thread.get_ident()] = weakref.ref(slave)


def _lifecycle_error(unit, message: str) -> Exception:
    """A LifecycleError of the unit's own (privately imported) master.errors."""
    cls = type(unit)._require.__globals__.get("LifecycleError", RuntimeError)
    return cls(f"unit '{unit.name}': {message}")
