"""Permanent-magnet DC motor with a reduction gear, one per driven rear wheel.

Armature (paper eqs. 19-22, NOTES §5): L di/dt = E - Ra i - Kb w_m, T_em = Kt i,
|i| <= i_max, |E| <= e_max, w_m = G w_wheel.  Losses (paper eq. 24 without counting copper
twice, NOTES §5/§7): copper Ra i^2 (from the circuit itself), friction torque Kf (loss Kf |w|),
windage torque Kw w|w| (loss Kw |w|^3), constant loss C.  Shaft torque
T = Kt i - T_friction(w) - T_windage(w).

The motor is massless here: the rotor inertia is reflected to the wheel in the tyre unit.

Booking of the constant loss C (assumption, consistent with eq. 24 and NOTES §6): C (brushes
and converter) is drawn from the DC link by the drive electronics *at every instant*, standstill
and zero torque included; it does not flow through the armature (it changes neither current
nor torque).  So p_elec = (1/h) * integral(E i dt) + C, p_const = C, e_const = C t.

Step outputs: ``current`` and ``speed`` are the values at t+h; ``torque``, ``torque_wheel`` and
every ``p_*`` are averages over the step just taken (the gear efficiency follows the power
direction instant by instant, see ``wheel_torque_average``), so that e_* = sum(p_* h) exactly,
the energies do not depend on the step size for piecewise-constant inputs, and the balance
e_elec = e_mech + e_copper + e_friction + e_windage + e_const + L(i^2 - i0^2)/2 closes to
rounding (it requires kb == kt, true in SI units).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from master.errors import Problem, ScenarioError, SimulationError
from .base import ComponentUnit, declare, param, port

log = logging.getLogger(__name__)

#: assumption: below this motor speed [rad/s] the Coulomb friction torque is regularised
#: linearly (Kf w/eps) so that a wheel at rest is not kicked back and forth; loss < 0.08 W there.
OMEGA_FRICTION_EPS = 1.0


@dataclass(frozen=True)
class MotorParams:
    ra: float = param(0.25, "Ohm", "armature resistance; NOTES §5/§8")
    la: float = param(1.5e-3, "H", "armature inductance (tau_e = 6 ms); NOTES §5/§8")
    kb: float = param(0.135, "V.s/rad", "back-EMF constant, paper eq. 20; NOTES §5")
    kt: float = param(0.135, "N.m/A", "torque constant, paper eq. 21; NOTES §5")
    i_max: float = param(60.0, "A", "current limit (~3x rated), paper eq. 22; NOTES §5")
    e_max: float = param(48.0, "V", "armature voltage limit, paper eq. 22; NOTES §5")
    gear_ratio: float = param(6.5, "1", "reduction gear ratio G = w_m / w_wheel; NOTES §8")
    gear_efficiency: float = param(0.95, "1", "gear efficiency eta_g; NOTES §8")
    kf: float = param(0.08, "N.m", "friction torque (loss Kf w), paper eq. 24; NOTES §5")
    kw: float = param(3.2e-7, "N.m.s2/rad2", "windage coefficient (loss Kw w^3), paper eq. 24; NOTES §5")
    c_loss: float = param(15.0, "W", "constant loss C (brushes + converter), paper eq. 24; NOTES §5")
    i0: float = param(0.0, "A", "initial armature current; assumption: at rest")


# ---------------------------------------------------------------- pure physics (SI units)
def drag_torques(omega_m: float, p) -> tuple[float, float]:
    """(friction, windage) torques [N.m] at the motor speed ``omega_m`` [rad/s]: Coulomb friction Kf
    opposing the speed (loss Kf|w|), linear below OMEGA_FRICTION_EPS, and windage Kw w|w| (loss Kw |w|^3)."""
    if omega_m >= OMEGA_FRICTION_EPS:
        tf = p.kf
    elif omega_m <= -OMEGA_FRICTION_EPS:
        tf = -p.kf
    else:
        tf = p.kf * omega_m / OMEGA_FRICTION_EPS
    return tf, p.kw * omega_m * abs(omega_m)


def friction_torque(omega_m: float, p) -> float:
    """Coulomb friction torque [N.m] opposing the motor speed ``omega_m`` [rad/s] (loss Kf|w|)."""
    return drag_torques(omega_m, p)[0]


def windage_torque(omega_m: float, p) -> float:
    """Windage torque [N.m] = Kw w|w| (loss Kw |w|^3)."""
    return drag_torques(omega_m, p)[1]


def drag_torque(omega_m: float, p) -> float:
    """Friction + windage torque [N.m] between the air gap and the shaft."""
    tf, tw = drag_torques(omega_m, p)
    return tf + tw


def steady_state_current(voltage: float, omega_m: float, p) -> float:
    """Armature current [A] once di/dt = 0 at voltage [V] (clipped to +-e_max) and speed [rad/s],
    clipped to +-i_max (eqs. 19, 20, 22)."""
    e = min(max(voltage, -p.e_max), p.e_max)
    i = (e - p.kb * omega_m) / p.ra
    return min(max(i, -p.i_max), p.i_max)


def steady_state_torque(voltage: float, omega_m: float, p) -> float:
    """Shaft torque [N.m] in steady state: Kt i_ss - friction - windage."""
    return p.kt * steady_state_current(voltage, omega_m, p) - drag_torque(omega_m, p)


def current_for_torque(torque_motor: float, omega_m: float, p) -> float:
    """Armature current [A] that gives shaft torque ``torque_motor`` [N.m] at ``omega_m`` (no limit)."""
    tf, tw = drag_torques(omega_m, p)
    return (torque_motor + (tf + tw)) / p.kt      # + drag_torque(omega_m, p), one call fewer


def motor_losses(torque_motor: float, omega_motor: float, p) -> tuple[float, float, float, float]:
    """Steady-state losses [W] (copper, friction, windage, constant) at a shaft torque and speed.

    Copper loss Ra i^2 uses the current that also covers friction and windage (so it is a bit
    more than eq. 24's Kc T^2 with Kc = Ra/Kt^2)."""
    i = current_for_torque(torque_motor, omega_motor, p)
    tf, tw = drag_torques(omega_motor, p)
    return p.ra * i * i, tf * omega_motor, tw * omega_motor, p.c_loss


def electrical_input_power(torque_motor: float, omega_motor: float, p) -> float:
    """Steady-state electrical power [W] drawn from the DC link (incl. C) to deliver shaft torque
    ``torque_motor`` [N.m] at motor speed ``omega_motor`` [rad/s]: (Ra i + Kb w) i + C with
    i = (T + T_friction + T_windage)/Kt.  Exactly what ``Motor`` draws in steady state.
    Feasibility (|i| <= i_max, E <= e_max) is not checked here: see ``shaft_torque_limits``."""
    i = (torque_motor + drag_torque(omega_motor, p)) / p.kt
    return (p.ra * i + p.kb * omega_motor) * i + p.c_loss


def motor_efficiency(torque_motor: float, omega_motor: float, p) -> float:
    """Steady-state shaft efficiency T w / p_elec (gear excluded); 0 when not motoring."""
    pm = torque_motor * omega_motor
    pe = electrical_input_power(torque_motor, omega_motor, p)
    return pm / pe if pm > 0.0 and pe > 0.0 else 0.0


def paper_map_efficiency(torque_motor: float, omega_motor: float, p) -> float:
    """The paper's eq. 24 map, T w / (T w + Kc T^2 + Kf w + Kw w^3 + C), Kc = Ra/Kt^2 (NOTES §5);
    for comparison only (it books copper on the shaft torque, the model on the current)."""
    pm = torque_motor * omega_motor
    if pm <= 0.0:
        return 0.0
    w = abs(omega_motor)
    kc = p.ra / (p.kt * p.kt)
    return pm / (pm + kc * torque_motor ** 2 + p.kf * w + p.kw * w ** 3 + p.c_loss)


def shaft_torque_limits(omega_motor: float, p, v_supply: float = math.inf) -> tuple[float, float]:
    """(min, max) steady-state shaft torque [N.m] at ``omega_motor`` for currents within +-i_max and
    armature voltage within [0, min(e_max, v_supply)]."""
    e_hi = min(p.e_max, v_supply)
    i_hi = min(p.i_max, (e_hi - p.kb * omega_motor) / p.ra)
    i_lo = max(-p.i_max, -p.kb * omega_motor / p.ra)
    d = drag_torque(omega_motor, p)
    return p.kt * i_lo - d, p.kt * i_hi - d


def wheel_torque(torque_motor: float, omega_motor: float, p) -> float:
    """Wheel torque [N.m] after the gear: G eta T when the motor drives (T w >= 0), G T/eta when
    the wheel drives the motor; the gear efficiency is applied once, on the power flow."""
    g = p.gear_ratio
    if torque_motor * omega_motor >= 0.0:
        return g * p.gear_efficiency * torque_motor
    return g * torque_motor / p.gear_efficiency


def motor_torque_for_wheel(torque_wheel: float, omega_wheel: float, p) -> float:
    """Inverse of ``wheel_torque``: shaft torque [N.m] giving ``torque_wheel`` at ``omega_wheel``."""
    g = p.gear_ratio
    if torque_wheel * omega_wheel >= 0.0:
        return torque_wheel / (g * p.gear_efficiency)
    return torque_wheel * p.gear_efficiency / g


def wheel_electrical_power(torque_wheel: float, omega_wheel: float, p) -> float:
    """Steady-state DC-link power [W] (incl. C) for a wheel torque [N.m] at a wheel speed [rad/s]."""
    return electrical_input_power(motor_torque_for_wheel(torque_wheel, omega_wheel, p),
                                  p.gear_ratio * omega_wheel, p)


def wheel_torque_average(i0: float, i1: float, q: float, h: float, voltage: float, omega_m: float,
                         p, drag=None) -> float:
    """Step-average wheel torque [N.m] for an ``armature_step`` from i0 to i1 with int i dt = q.
    The gear efficiency follows the power direction at each instant: when the shaft torque
    Kt i(t) - drag crosses zero inside the step, the step is split at the crossing (exact).
    ``drag``: ``drag_torque(omega_m, p)`` [N.m] if the caller has it already (saves recomputing it),
    else None (untyped: components/motor.pxd declares the argument types for Cython)."""
    d = drag_torque(omega_m, p) if drag is None else drag
    kt = p.kt
    i_c = d / kt
    if omega_m == 0.0 or (i0 - i_c) * (i1 - i_c) >= 0.0:
        return wheel_torque(kt * q / h - d, omega_m, p)
    tau = p.la / p.ra                      # the crossing lies in the free exponential part
    i_ss = (voltage - p.kb * omega_m) / p.ra
    d0 = i0 - i_ss
    t_c = tau * math.log(d0 / (i_c - i_ss))
    q1 = i_ss * t_c + d0 * tau * (1.0 - math.exp(-t_c / tau))
    tt1 = kt * q1 - d * t_c                # integral of the shaft torque before / after t_c
    tt2 = kt * (q - q1) - d * (h - t_c)
    return (wheel_torque(tt1, omega_m, p) + wheel_torque(tt2, omega_m, p)) / h


def armature_step(i0: float, voltage: float, omega_m: float, h: float,
                  ra: float, la: float, kb: float, i_max: float) -> tuple[float, float, float, float]:
    """Exact solution of L di/dt = E - Ra i - Kb w over [0, h] for constant E [V] and w [rad/s],
    with the current held at +-i_max from the instant it reaches it (the limiter then lowers the
    effective voltage to Ra i_max + Kb w).  ``i0`` must lie within +-i_max.

    Returns (i(h) [A], int i dt [C], int i^2 dt [A^2 s], int E_eff i dt [J])."""
    tau = la / ra
    i_ss = (voltage - kb * omega_m) / ra
    d0 = i0 - i_ss
    s = h
    lim = 0.0
    if i_ss > i_max or i_ss < -i_max:
        lim = i_max if i_ss > 0.0 else -i_max
        ratio = (lim - i_ss) / d0          # in (0, 1]: the limit is between i_ss and i0
        t_hit = -tau * math.log(ratio)
        if t_hit < h:
            s = t_hit
    a = math.exp(-s / tau)
    g1 = tau * (1.0 - a)
    q = i_ss * s + d0 * g1
    q2 = i_ss * i_ss * s + 2.0 * i_ss * d0 * g1 + d0 * d0 * 0.5 * tau * (1.0 - a * a)
    w_in = voltage * q
    if s < h:                              # held at the limit for the rest of the step
        r = h - s
        q += lim * r
        q2 += lim * lim * r
        w_in += (ra * lim + kb * omega_m) * lim * r
        return lim, q, q2, w_in
    return i_ss + d0 * a, q, q2, w_in


# ---------------------------------------------------------------------------- unit
INPUTS = [port("voltage", "V", "armature voltage applied by the drive"),
          port("omega_wheel", "rad/s", "wheel speed (from the tyre unit)")]
_OUT = [("torque_wheel", "N.m", "wheel torque after the gear, step average"),
        ("torque", "N.m", "shaft torque, step average"),
        ("current", "A", "armature current at t+h"),
        ("speed", "rad/s", "motor speed G*omega_wheel"),
        ("p_elec", "W", "power drawn from the DC link incl. the constant loss C"),
        ("p_mech", "W", "shaft power out"),
        ("p_copper", "W", "Ra i^2"), ("p_friction", "W", "Kf w"), ("p_windage", "W", "Kw w^3"),
        ("p_const", "W", "constant loss C"), ("p_gear", "W", "gear loss"),
        ("efficiency", "1", "p_wheel/p_elec when driving, else 0")]
_E = ["e_elec", "e_mech", "e_copper", "e_friction", "e_windage", "e_const", "e_gear"]
OUTPUTS = [port(n, u, d) for n, u, d in _OUT] + [port(n, "J", "cumulative energy") for n in _E]


class Motor(ComponentUnit):
    """PMDC motor + reduction gear (paper eqs. 19-22, 24; NOTES §5): voltage, wheel speed -> torque."""

    PARAMS = MotorParams
    VARIABLES = declare(MotorParams, inputs=INPUTS, outputs=OUTPUTS)

    def start(self) -> None:
        super().start()
        p = self.p
        if not (p.ra > 0 and p.la > 0 and p.kt > 0 and p.i_max > 0 and p.gear_ratio > 0
                and 0 < p.gear_efficiency <= 1):
            raise ScenarioError(Problem(f"unit '{self.name}': motor needs ra, la, kt, i_max, gear_ratio > 0 "
                                        "and 0 < gear_efficiency <= 1"))
        if p.kb != p.kt:
            log.warning("unit '%s': kb != kt, the energy balance will not close", self.name)
        self._i = min(max(p.i0, -p.i_max), p.i_max)
        self.values[_VR_E] = [0.0] * len(_E)

    def update_outputs(self) -> None:
        Motor.step(self, self.time, None)

    def step(self, t: float, h: float | None) -> None:
        """Advance the armature over [t, t + h] and write the step averages and energies; ``h`` None
        (``update_outputs``): the instantaneous outputs at the current state, energies unchanged."""
        v = self.values
        p = self.p
        e, ww = v[_VR_IN]
        w = p.gear_ratio * ww
        i0 = self._i
        if h is None:
            e = min(max(e, -p.e_max), p.e_max)
            tf, tw = drag_torques(w, p)
            i1 = i_avg = i0
            i2_avg = i0 * i0
            p_arm = e * i0
            t_sh = p.kt * i_avg - tf - tw
            t_wh = wheel_torque(t_sh, w, p)            # instantaneous gear map
        else:
            em = p.e_max
            e = em if e > em else (-em if e < -em else e)
            i1, q, q2, w_in = armature_step(i0, e, w, h, p.ra, p.la, p.kb, p.i_max)
            if i1 != i1 or q2 != q2:
                raise SimulationError(self.name, "do_step", t, f"NaN current (voltage={e}, omega_wheel={ww})")
            inv = 1.0 / h
            tf, tw = drag_torques(w, p)
            t_wh = wheel_torque_average(i0, i1, q, h, e, w, p, tf + tw)     # tf + tw is drag_torque(w, p)
            self._i = i1
            i_avg = q * inv
            i2_avg = q2 * inv
            p_arm = w_in * inv
            t_sh = p.kt * i_avg - tf - tw
        p_mech = t_sh * w
        p_wheel = t_wh * ww
        p_fr = tf * w
        p_wi = tw * w
        p_cu = p.ra * i2_avg
        c = p.c_loss
        p_el = p_arm + c
        p_gear = p_mech - p_wheel
        eff = p_wheel / p_el if (p_wheel > 0.0 and p_el > 0.0) else 0.0
        if h is None:
            v[_VR_OUT] = (t_wh, t_sh, i1, w, p_el, p_mech, p_cu, p_fr, p_wi, c, p_gear, eff)
            return
        e_el, e_mech, e_cu, e_fr, e_wi, e_c, e_gear = v[_VR_E]
        v[_VR_ALL] = (t_wh, t_sh, i1, w, p_el, p_mech, p_cu, p_fr, p_wi, c, p_gear, eff,
                      e_el + p_el * h, e_mech + p_mech * h, e_cu + p_cu * h, e_fr + p_fr * h,
                      e_wi + p_wi * h, e_c + c * h, e_gear + p_gear * h)


_VR_IN = slice(Motor.vr("voltage"), Motor.vr("voltage") + len(INPUTS))             # voltage, omega_wheel
_VR_OUT = slice(Motor.vr("torque_wheel"), Motor.vr("torque_wheel") + len(_OUT))      # torque_wheel .. efficiency
_VR_E = slice(_VR_OUT.stop, _VR_OUT.stop + len(_E))                                  # e_elec .. e_gear (= _E)
_VR_ALL = slice(_VR_OUT.start, _VR_E.stop)
