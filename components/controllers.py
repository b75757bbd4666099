"""Torque-distribution controllers: split the driver's rear-wheel torque demand.

``EqualTorque`` ("ctd") is the conventional equal torque distribution the paper compares the
torque-allocation (TA) law against: each rear wheel gets half the demand.  ``TorqueAllocation``
("ta") looks the distribution coefficient p = T_left/T_d up in the offline-optimised table of
``components.ta`` (paper Sec. III, Figs. 5-7).  Both controllers declare the same inputs::

    inputs  = CONTROLLER_INPUTS + TA_INPUTS + TA_EXTRA_INPUTS

so that swapping them is one value (``units.controller.type``); CTD ignores what it does not use.
Both offer the traction control of ``components.slip_control`` (paper Sec. IV: friction estimator
eqs. 35-38 with the NOTES §3 corrections, a slip limiter on the wheel that loses grip, the other motor
making up the demand), off by default, so that "CTD + traction control" and "TA + traction control"
can be compared on equal terms.

Timing (both controllers): the traction caps applied in a step are those computed from the
measurements of the previous step (a one-step computation delay), so the torque outputs depend
directly only on the demand (CTD) or on the demand and the table-lookup inputs (TA).

Torques are N·m at the wheel (after the gear), the convention of ``drive.torque_request``.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Callable, Sequence

from master.errors import Problem, ScenarioError

from .base import ComponentUnit, Port, declare, param, port

TORQUE_MAX_PER_WHEEL_DEFAULT = 60.0 * 0.135 * 6.5 * 0.95
"""[N·m] i_max 60 A x Kt 0.135 x G 6.5 x eta_g 0.95 = 50.02 N·m at one wheel (NOTES §5/§8)."""

CONTROLLER_INPUTS: list[Port] = [
    port("torque_demand", "N.m", "total torque demand at the rear wheels (driver)"),
]
"""Inputs every torque-distribution controller has."""

TA_INPUTS: list[Port] = [
    port("omega_left", "rad/s", "left rear wheel speed (tyre_left)"),
    port("omega_right", "rad/s", "right rear wheel speed (tyre_right)"),
    port("fz_left", "N", "left rear normal load (vehicle.fz_rl)"),
    port("fz_right", "N", "right rear normal load (vehicle.fz_rr)"),
    port("slip_left", "1", "left rear longitudinal slip (tyre_left)"),
    port("slip_right", "1", "right rear longitudinal slip (tyre_right)"),
]
"""Extra inputs of the torque-allocation controller (not used by CTD without traction control)."""

TA_EXTRA_INPUTS: list[Port] = [
    port("v", "m/s", "vehicle speed (vehicle.v): TA table axis, traction-control gain schedule"),
    port("torque_wheel_left", "N.m", "measured left wheel torque (motor_left.torque_wheel), friction estimator"),
    port("torque_wheel_right", "N.m", "measured right wheel torque (motor_right.torque_wheel), friction estimator"),
]
"""Inputs added with the TA controller; wired like TA_INPUTS, ignored by CTD unless slip_control."""

ALL_CONTROLLER_INPUTS: list[Port] = CONTROLLER_INPUTS + TA_INPUTS + TA_EXTRA_INPUTS

CONTROLLER_OUTPUT_NAMES: tuple[str, str] = ("torque_left", "torque_right")


def torque_outputs(depends_on: Sequence[str] = ("torque_demand",)) -> list[Port]:
    """The outputs every controller has: per-wheel torque requests [N·m], with their feedthrough."""
    return [
        port("torque_left", "N.m", "left rear wheel torque request (drive_left.torque_request)",
             depends_on=depends_on),
        port("torque_right", "N.m", "right rear wheel torque request (drive_right.torque_request)",
             depends_on=depends_on),
    ]


def equal_split(torque_demand: float, torque_max_per_wheel: float) -> tuple[float, float]:
    """Conventional equal torque distribution: ``(left, right)`` = demand/2 each [N·m],
    clipped to ±torque_max_per_wheel."""
    half = 0.5 * torque_demand
    if half > torque_max_per_wheel:
        half = torque_max_per_wheel
    elif half < -torque_max_per_wheel:
        half = -torque_max_per_wheel
    return half, half


def coefficient_split(torque_demand: float, p: float, torque_max_per_wheel: float,
                      literal: bool = False) -> tuple[float, float]:
    """TA split [N·m]: T_L = p T_d, T_R = T_d - T_L (corrected eq. 31/33), each clipped to
    ±torque_max_per_wheel with the excess given to the other wheel (so the sum is the demand unless
    both wheels are at the limit).  ``literal``: the paper's eq. 33 as printed, T_L = T_R = p T_d/2."""
    tmax = torque_max_per_wheel
    if literal:
        t = p * torque_demand * 0.5
        t = tmax if t > tmax else (-tmax if t < -tmax else t)
        return t, t
    tl = p * torque_demand
    tr = torque_demand - tl
    if tl > tmax:
        tr = min(tr + (tl - tmax), tmax)
        tl = tmax
    elif tr > tmax:
        tl = min(tl + (tr - tmax), tmax)
        tr = tmax
    if tl < -tmax:
        tr = max(tr + (tl + tmax), -tmax)
        tl = -tmax
    elif tr < -tmax:
        tl = max(tl + (tr + tmax), -tmax)
        tr = -tmax
    return tl, tr


# ----------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class EqualTorqueParams:
    torque_max_per_wheel: float = param(TORQUE_MAX_PER_WHEEL_DEFAULT, "N.m",
                                        "per-wheel clip 60 A x 0.135 x 6.5 x 0.95, NOTES §5/§8")
    slip_control: bool = param(False, "", "traction control (paper Sec. IV, components.slip_control); "
                                          "assumption: off by default so the allocation alone is compared")
    mu_margin: float = param(0.02, "1", "assumption: reference slip s_ref = smallest slip where the estimated "
                                        "mu-s curve (eq. 37) reaches (1 - mu_margin) mu_max (eq. 38)")
    wheel_radius: float = param(0.26, "m", "NOTES §8 (TyreParams.radius)")
    inertia: float = param(0.456, "kg.m2", "wheel + G^2 J_rotor, NOTES §8/§5 (TyreParams.inertia)")
    kp_slip: float = param(8.0, "1/s", "assumption: slip PI, scheduled by J v/r (components.slip_control)")
    ki_slip: float = param(16.0, "1/s2", "assumption: slip PI, scheduled by J v/r (components.slip_control)")
    recovery_rate: float = param(50.0, "N.m/s", "assumption: cap recovery while the slip is below "
                                                "release_fraction x s_ref")
    release_fraction: float = param(0.5, "1", "assumption: see recovery_rate")
    initial_surface: str = param("dry_asphalt", "", "assumption: estimate held until the first update "
                                                    "(NOTES §3 pitfall (a))")
    torque_delay: int = param(1, "1", "assumption: 1 = the measured wheel torque of the previous step "
                                      "produced the wheel-speed change now read (Jacobi); 0 = simultaneous")


@dataclass(frozen=True)
class TorqueAllocationParams(EqualTorqueParams):
    table_file: str = param("", "", "TA table (components.ta); '' = packaged components/data/ta_table.json")


def ta_allocation(torque_demand: float, v: float, fz_left: float, fz_right: float,
                  lookup: Callable[[float, float, float, float], float], p_ctd: float,
                  torque_max_per_wheel: float, literal: bool) -> tuple[float, float, float]:
    """The TA law [N·m, N·m, 1]: p = lookup(T_d, v, Fz_L/(Fz_L+Fz_R), Fz_L+Fz_R) for a positive demand,
    else the table variant's equal-split coefficient; then ``coefficient_split``.  Returns
    (torque_left, torque_right, p).  Used by the TA unit and by the monolithic reference."""
    if torque_demand > 0.0:
        tot = fz_left + fz_right
        p = lookup(torque_demand, v, fz_left / tot if tot > 0.0 else 0.5, tot)
    else:
        p = p_ctd
    tl, tr = coefficient_split(torque_demand, p, torque_max_per_wheel, literal)
    return tl, tr, p


def ta_table_law(table_file: str = "") -> tuple[Callable[[float, float, float, float], float], float, bool]:
    """(lookup, p_ctd, literal) of a TA table file ('' = the packaged table), cached per file."""
    from .ta import DEFAULT_TABLE_FILE, ctd_coefficient

    interp = _table_interpolator(str(Path(table_file or str(DEFAULT_TABLE_FILE)).resolve()))
    return interp.lookup, ctd_coefficient(interp.variant), interp.variant == "eq33_literal"


# ----------------------------------------------------------------------------- shared machinery
class _TractionMixin:
    """Traction control shared by both controllers (state in ``self._tc``; None when off)."""

    def _tc_start(self) -> None:
        p = self.p
        self._tmax = p.torque_max_per_wheel
        self._tc = None
        self._vi = self.vr("torque_demand")
        if p.slip_control:
            from .slip_control import SlipLimiterParams, TractionControl, default_friction_map

            fmap = default_friction_map(p.mu_margin)
            if p.initial_surface not in fmap.names:
                raise ScenarioError(Problem(f"unit '{self.name}': initial_surface {p.initial_surface!r} is not "
                                            f"one of {', '.join(fmap.names)}", key=f"{self.name}.initial_surface"))
            lp = SlipLimiterParams(mu_margin=p.mu_margin, kp=p.kp_slip, ki=p.ki_slip,
                                   recovery_rate=p.recovery_rate, release_fraction=p.release_fraction,
                                   radius=p.wheel_radius, inertia=p.inertia, t_max=p.torque_max_per_wheel)
            self._tc = TractionControl(lp, p.initial_surface, p.torque_delay, fmap)

    def _tc_step(self, tl: float, tr: float, h: float) -> tuple[float, float]:
        """Caps from the previous step applied to (tl, tr), then this step's measurements fed in."""
        tc = self._tc
        out_l, out_r = tc.apply(tl, tr)
        v = self.values
        i = self._vi
        # inputs: demand, omega_l, omega_r, fz_l, fz_r, slip_l, slip_r, v, torque_wheel_l, torque_wheel_r
        tc.update(v[i + 5], v[i + 6], v[i + 1], v[i + 2], v[i + 8], v[i + 9], v[i + 3], v[i + 4], v[i + 7],
                  tl, tr, h)
        return out_l, out_r


# ----------------------------------------------------------------------------- CTD
class EqualTorque(_TractionMixin, ComponentUnit):
    """CTD: torque_left = torque_right = torque_demand/2 (direct feedthrough), optionally limited by
    the traction control (``slip_control``; the cut torque goes to the other wheel).

    It declares the TA controller's inputs too (and ignores them without traction control), so
    that either controller drops into the same wiring: swapping is one value, ``units.controller.type``."""

    PARAMS = EqualTorqueParams
    VARIABLES = declare(EqualTorqueParams, inputs=ALL_CONTROLLER_INPUTS, outputs=torque_outputs())

    def start(self) -> None:
        super().start()
        self._tc_start()

    def parameters_changed(self, names: list[str]) -> None:
        super().parameters_changed(names)
        self._tmax = self.p.torque_max_per_wheel

    def update_outputs(self) -> None:
        values = self.values
        tl, tr = equal_split(values[VR_DEMAND], self._tmax)
        if self._tc is not None:
            tl, tr = self._tc.apply(tl, tr)
        values[VR_LEFT], values[VR_RIGHT] = tl, tr

    def step(self, t: float, h: float) -> None:
        values = self.values
        tl, tr = equal_split(values[VR_DEMAND], self._tmax)
        if self._tc is not None:
            tl, tr = self._tc_step(tl, tr, h)
        values[VR_LEFT], values[VR_RIGHT] = tl, tr


VR_DEMAND = EqualTorque.vr("torque_demand")
VR_LEFT = EqualTorque.vr("torque_left")
VR_RIGHT = EqualTorque.vr("torque_right")


# ----------------------------------------------------------------------------- TA
@lru_cache(maxsize=8)
def _table_interpolator(path: str):
    from .ta import TableInterpolator, load_table

    try:
        table = load_table(path)
    except (OSError, ValueError, KeyError) as exc:
        raise ScenarioError(Problem(f"cannot read the TA table: {exc}", file=path)) from None
    return TableInterpolator(table)


TA_LOOKUP_INPUTS = ("torque_demand", "v", "fz_left", "fz_right")
TA_OUTPUTS = torque_outputs(depends_on=TA_LOOKUP_INPUTS) + [
    port("p", "1", "distribution coefficient used, T_left/T_demand (eq. 33 literal table: T_i = p T_d/2)",
         depends_on=TA_LOOKUP_INPUTS),
    port("slip_ref_left", "1", "reference slip of the left wheel: where the estimated mu-s curve reaches "
                               "(1 - mu_margin) mu_max, below lambda_d (0 without traction control)"),
    port("slip_ref_right", "1", "reference slip of the right wheel (0 without traction control)"),
    port("mu_max_left", "1", "estimated peak friction of the left wheel, eq. 38 (0 without traction control)"),
    port("mu_max_right", "1", "estimated peak friction of the right wheel, eq. 38 (0 without traction control)"),
    port("tc_active", "1", "1 while the traction control limits either wheel"),
    port("tc_left", "1", "1 while the left wheel is limited"),
    port("tc_right", "1", "1 while the right wheel is limited"),
]


class TorqueAllocation(_TractionMixin, ComponentUnit):
    """TA (paper Sec. III): p from the offline table at (T_d, v, Fz_L/(Fz_L+Fz_R), Fz_L+Fz_R), multilinear
    and clamped to the table range; T_L = p T_d, T_R = T_d - T_L (the eq. 33-literal table variant:
    T_L = T_R = p T_d/2), per-wheel limit with make-up by the other wheel; optional traction control.
    A demand <= 0 is split equally (the drives coast; no regenerative braking)."""

    PARAMS = TorqueAllocationParams
    VARIABLES = declare(TorqueAllocationParams, inputs=ALL_CONTROLLER_INPUTS, outputs=TA_OUTPUTS)

    def start(self) -> None:
        super().start()
        self._tc_start()
        self._lookup, self._p_ctd, self._literal = ta_table_law(self.p.table_file)

    def parameters_changed(self, names: list[str]) -> None:
        super().parameters_changed(names)
        self._tmax = self.p.torque_max_per_wheel

    def update_outputs(self) -> None:
        TorqueAllocation.step(self, self.time, None)

    def step(self, t: float, h: float | None) -> None:
        """Allocate the demand; ``h`` None (``update_outputs``): apply the traction caps without
        feeding this step's measurements to the traction control."""
        v = self.values
        fl, fr = v[_VR_FZ]
        tl, tr, p = ta_allocation(v[_VR_DEMAND], v[_VR_V], fl, fr, self._lookup, self._p_ctd, self._tmax,
                                  self._literal)
        tc = self._tc
        if tc is None:
            v[_VR_TA_OUT] = (tl, tr, p, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            return
        tl, tr = tc.apply(tl, tr) if h is None else self._tc_step(tl, tr, h)
        self._write(p, tl, tr)

    def _write(self, p: float, tl: float, tr: float) -> None:
        tc = self._tc
        a_l = 1.0 if tc.lim_l.active else 0.0
        a_r = 1.0 if tc.lim_r.active else 0.0
        self.values[_VR_TA_OUT] = (tl, tr, p, tc.slip_ref_l, tc.slip_ref_r, tc.est_l.mu_max, tc.est_r.mu_max,
                                 a_l if a_l > a_r else a_r, a_l, a_r)


_VR_DEMAND = TorqueAllocation.vr("torque_demand")
_VR_FZ = slice(TorqueAllocation.vr("fz_left"), TorqueAllocation.vr("fz_right") + 1)       # fz_left, fz_right
_VR_V = TorqueAllocation.vr("v")
_VR_TA_OUT = slice(TorqueAllocation.vr("torque_left"), TorqueAllocation.vr("torque_left") + len(TA_OUTPUTS))
