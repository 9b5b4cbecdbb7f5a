"""PMSM motor, drive and driveline parameters and the dq current-vector model.

Thesis ch. 5.1 and appendix C, peak-value convention: ``T = 3/2 p (ψe iq + (Ld − Lq) id iq)``
(5.4) with ``Vq = Rs iq + ωe (Ld id + ψe)``, ``Vd = Rs id − ωe Lq iq`` (5.1–5.3) and the
voltage limit ``Vs,lim = Vdc·A_mod/√3`` (C.7). Magnetic saturation makes ψe, Ld and Lq
polynomials of the stator current magnitude i_s, so on a circle of constant i_s the machine
is linear: every operating point is found on the *trajectory* of the best current angle for
each i_s (MTPA (C.5–C.6), else the voltage-limit ellipse (C.10–C.14)), and a scalar search
over i_s gives the current-limited field-weakening and the MTPV (C.15–C.17) points. Unlike
the thesis' control model the voltage limit here includes the Rs drop, so the returned
operating point never exceeds it.

Winding-turns scaling (ch. 5.1): with k = N/N_ref the polynomial coefficients of ψe scale
by k and those of Ld, Lq by k² (the convention of thesis Appendix B, whose Pikes Peak table
is the TT one scaled this way); Rs and the current limit are given for this motor.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from motorace.config import param

__all__ = [
    'REGION_NAMES',
    'CurrentVector',
    'DrivelineParams',
    'InverterParams',
    'MotorParams',
    'bisect_current',
    'envelope_current',
    'flux_linkage_wb',
    'inductances_h',
    'knee_speed_rad_s',
    'stator_resistance_ohm',
    'stator_voltage_v',
    'torque_nm',
    'trajectory',
    'voltage_limit_v',
]

#: Names of the region codes in :attr:`CurrentVector.region`.
REGION_NAMES = ('MTPA', 'FW', 'MTPV')
_NEWTON_STEPS = 5
_GRID_POINTS = 33
_GOLDEN_STEPS = 30


@dataclass(frozen=True, kw_only=True)
class DrivelineParams:
    """Chain drive, inertias and drive layout (ch. 4.3, 5.4)."""

    motor_sprocket_teeth: int = param('motor (front) sprocket teeth N1', gt=0, le=100)
    wheel_sprocket_teeth: int = param('rear-wheel sprocket teeth N2', gt=0, le=200)
    rotor_inertia_kgm2: float = param('motor rotor inertia', ge=0.0, le=1.0)
    layout: Literal['rear', 'two_wheel'] = param('driven wheels', default='rear')
    regen_torque_fraction: float = param('regen torque as a fraction of drive', ge=0.0, le=1.0)
    chain_pitch_m: float = param('chain pitch (530: 5/8 in)', gt=0.005, le=0.05)
    chain_link_mass_kg: float = param('mass of one chain link', gt=0.0, le=0.2)
    chain_joint_radius_m: float = param('mean pin/bush articulation radius (5.21)', gt=0.0)
    chain_joint_friction: float = param('pin-joint friction coefficient μp (5.21)', ge=0.0)

    @property
    def gear_ratio(self) -> float:
        """Motor turns per wheel turn, N2/N1."""
        return self.wheel_sprocket_teeth / self.motor_sprocket_teeth


@dataclass(frozen=True, kw_only=True)
class MotorParams:
    """Permanent-magnet synchronous motor, dq model, peak-value convention, its losses."""

    pole_pairs: int = param('pole pairs p', gt=0, le=50)
    turns: int = param('winding turns N of this motor', gt=0, le=10000)
    reference_turns: int = param('turns N of the motor the polynomials were measured on', gt=0)
    stator_resistance_ohm: float = param('phase resistance Rs at 20 °C', gt=0.0, le=1.0)
    psi_e_poly_wb: tuple[float, ...] = param('ψe(i_s) polynomial, highest power first')
    l_d_poly_h: tuple[float, ...] = param('Ld(i_s) polynomial, highest power first')
    l_q_poly_h: tuple[float, ...] = param('Lq(i_s) polynomial, highest power first')
    rotor_type: Literal['ipm', 'spm'] = param('ipm, or spm to force Lq = Ld', default='ipm')
    max_speed_rpm: float = param('maximum motor speed', gt=0.0, le=40000.0)
    current_limit_a: float = param('drive phase current limit (peak)', gt=0.0, le=5000.0)
    modulation_index: float = param('A_mod in Vs,lim = Vdc·A_mod/√3 (C.7)', gt=0.0, le=1.2)
    demand_speed_rpm: tuple[float, ...] = param('torque demand map: speed breakpoints')
    demand_torque_nm: tuple[float, ...] = param('torque demand map: torque at breakpoints')
    copper_alpha_per_k: float = param('Rs temperature coefficient (5.11)', default=0.00393)
    resistance_reference_c: float = param('temperature of stator_resistance_ohm', default=20.0)
    mech_k_windage: float = param('k1 of ω² in (5.10), N·m·s²', ge=0.0)
    mech_k_bearing: float = param('k2 of ω^0.6 in (5.10), N·m·s^0.6', ge=0.0)
    mech_k_seal_nm: float = param('k3, constant seal drag in (5.10)', ge=0.0)
    bearing_friction: float = param('μ of the chain-loaded bearing (5.8)', ge=0.0, le=0.1)
    bearing_bore_m: float = param('bearing inner diameter D_b (5.8)', gt=0.0, le=0.5)
    iron_b_full_t: float = param('core flux density at full load (5.15)', gt=0.0, le=3.0)
    iron_b_no_load_t: float = param('core flux density at no load (5.15)', gt=0.0, le=3.0)
    iron_full_load_current_a: float = param('|iq| at which B reaches full load', gt=0.0)
    iron_k_h: float = param('hysteresis constant, W/Hz, whole core (5.13)', ge=0.0)
    iron_k_e: float = param('eddy-current constant, W/Hz², whole core (5.14)', ge=0.0)
    iron_beta: float = param('Steinmetz exponent β (5.13)', gt=1.0, le=3.0)

    def validate(self) -> tuple[str, str] | None:
        """The demand map needs matching, increasing breakpoints."""
        speeds = self.demand_speed_rpm
        if len(speeds) != len(self.demand_torque_nm):
            return 'demand_torque_nm', 'must have as many values as demand_speed_rpm'
        if any(b <= a for a, b in itertools.pairwise(speeds)):
            return 'demand_speed_rpm', 'breakpoints must be strictly increasing'
        for name in ('psi_e_poly_wb', 'l_d_poly_h', 'l_q_poly_h'):
            if not getattr(self, name):
                return name, 'needs at least one coefficient'
        return None

    @property
    def turns_ratio(self) -> float:
        """Turns ratio k = N/N_ref of the scaling (ψ ∝ N, L ∝ N²)."""
        return self.turns / self.reference_turns


@dataclass(frozen=True, kw_only=True)
class InverterParams:
    """Motor drive (Sevcon Gen4 Size 10): switching devices (appendix D) and DC limits."""

    device: Literal['igbt', 'sic'] = param('switch type; sic sets u_CE0 = 0 (ch. 5.3.1)')
    switching_frequency_hz: float = param('PWM switching frequency f_sw', gt=0.0, le=1e6)
    devices_parallel: int = param('switching devices in parallel per phase', gt=0, le=20)
    u_ce0_v: float = param('IGBT on-state zero-current voltage u_CE0', ge=0.0, le=5.0)
    u_d0_v: float = param('diode on-state zero-current voltage u_D0', ge=0.0, le=5.0)
    r_c_ohm: float = param('IGBT on-state resistance r_C', ge=0.0, le=1.0)
    r_d_ohm: float = param('diode on-state resistance r_D', ge=0.0, le=1.0)
    e_on_j: float = param('switch-on energy at the reference point', ge=0.0, le=10.0)
    e_off_j: float = param('switch-off energy at the reference point', ge=0.0, le=10.0)
    e_d_on_j: float = param('diode switch-on energy at the reference point', ge=0.0, le=10.0)
    v_ref_v: float = param('datasheet reference voltage of the energies', gt=0.0)
    i_ref_a: float = param('datasheet reference current of the energies', gt=0.0)
    max_dc_voltage_v: float = param('highest DC-link voltage of the drive', gt=0.0, le=2000.0)
    dc_current_limit_a: float = param('drive DC-link current limit (both directions)', gt=0.0)
    dc_power_limit_w: float = param('drive DC input power limit (both directions)', gt=0.0)

    @property
    def u_ce0_effective_v(self) -> float:
        """u_CE0 as used by (D.3): zero for a SiC MOSFET (ch. 5.3.1)."""
        return 0.0 if self.device == 'sic' else self.u_ce0_v


def _poly(coeffs: tuple[float, ...], x: np.ndarray) -> np.ndarray:
    return np.polyval(np.asarray(coeffs, dtype=float), x)


def flux_linkage_wb(motor: MotorParams, i_s: np.ndarray | float) -> np.ndarray:
    """Magnet flux linkage ψe(i_s) of this motor (saturation polynomial × N/N_ref)."""
    return motor.turns_ratio * _poly(motor.psi_e_poly_wb, np.asarray(i_s, dtype=float))


def inductances_h(motor: MotorParams, i_s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """(Ld, Lq)(i_s) of this motor (polynomials × (N/N_ref)²); SPM forces Lq = Ld."""
    i_s = np.asarray(i_s, dtype=float)
    k2 = motor.turns_ratio**2
    l_d = k2 * _poly(motor.l_d_poly_h, i_s)
    l_q = l_d if motor.rotor_type == 'spm' else k2 * _poly(motor.l_q_poly_h, i_s)
    return l_d, l_q


def stator_resistance_ohm(motor: MotorParams, t_winding_c: float | np.ndarray) -> np.ndarray:
    """Rs at winding temperature, ``Rs = Rs0 (1 + α (T − Tref))`` (5.11)."""
    dt = np.asarray(t_winding_c, dtype=float) - motor.resistance_reference_c
    return motor.stator_resistance_ohm * (1.0 + motor.copper_alpha_per_k * dt)


def voltage_limit_v(motor: MotorParams, v_dc: float | np.ndarray) -> np.ndarray:
    """Peak phase voltage limit ``Vs,lim = Vdc·A_mod/√3`` (C.7)."""
    return np.asarray(v_dc, dtype=float) * motor.modulation_index / math.sqrt(3.0)


def torque_nm(motor: MotorParams, i_d: np.ndarray, i_q: np.ndarray) -> np.ndarray:
    """Electromagnetic torque ``3/2 p (ψe iq + (Ld − Lq) id iq)`` (5.4)."""
    i_s = np.hypot(i_d, i_q)
    l_d, l_q = inductances_h(motor, i_s)
    return 1.5 * motor.pole_pairs * (flux_linkage_wb(motor, i_s) + (l_d - l_q) * i_d) * i_q


def stator_voltage_v(
    motor: MotorParams,
    i_d: np.ndarray,
    i_q: np.ndarray,
    omega_e: np.ndarray,
    r_s: np.ndarray | float,
) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state (Vd, Vq) of (5.1–5.2); ``omega_e`` electrical rad/s, ``r_s`` ohm."""
    i_s = np.hypot(i_d, i_q)
    l_d, l_q = inductances_h(motor, i_s)
    v_d = r_s * i_d - omega_e * l_q * i_q
    v_q = r_s * i_q + omega_e * (l_d * i_d + flux_linkage_wb(motor, i_s))
    return v_d, v_q


@dataclass(frozen=True, kw_only=True)
class CurrentVector:
    """Arrays of one set of dq operating points (peak A, V, electromagnetic N·m)."""

    i_d_a: np.ndarray
    i_q_a: np.ndarray
    v_d_v: np.ndarray
    v_q_v: np.ndarray
    torque_nm: np.ndarray
    voltage_limited: np.ndarray
    feasible: np.ndarray

    @property
    def i_s_a(self) -> np.ndarray:
        """Stator current magnitude (peak)."""
        return np.hypot(self.i_d_a, self.i_q_a)

    @property
    def v_s_v(self) -> np.ndarray:
        """Stator voltage magnitude (peak) (5.3)."""
        return np.hypot(self.v_d_v, self.v_q_v)

    @property
    def power_factor(self) -> np.ndarray:
        """Power factor cos φ between voltage and current (signed: < 0 when generating)."""
        denom = self.v_s_v * self.i_s_a
        dot = self.v_d_v * self.i_d_a + self.v_q_v * self.i_q_a
        return np.divide(dot, denom, out=np.ones_like(dot), where=denom > 0.0)


def trajectory(
    motor: MotorParams,
    i_s: np.ndarray | float,
    omega_e: np.ndarray | float,
    v_lim: np.ndarray | float,
    r_s: np.ndarray | float,
    sign: np.ndarray | float = 1.0,
) -> CurrentVector:
    """The best current vector of magnitude ``i_s`` within the voltage limit.

    The angle β (id = −i_s sin β, iq = ±i_s cos β) is the MTPA angle (C.5–C.6) unless the
    voltage limit (with the Rs drop) needs more negative id; then it is the smallest β on
    the voltage ellipse: the Rs-free root of (C.13)/(C.14), refined by Newton steps on
    Vs² − Vs,lim² with Rs. ``sign`` −1 gives the generating (regen) vector. Points where
    even id = −i_s cannot meet the limit are returned with ``feasible`` False.
    """
    i_s, omega_e, v_lim, r_s, sign = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (i_s, omega_e, v_lim, r_s, sign))
    )
    i_safe = np.maximum(i_s, 1e-9)
    psi = flux_linkage_wb(motor, i_s)
    l_d, l_q = inductances_h(motor, i_s)
    dl = l_d - l_q
    # MTPA (C.6) in a form that stays finite as Ld − Lq → 0
    i_d_mtpa = 2.0 * dl * i_s**2 / (psi + np.sqrt(psi**2 + 8.0 * dl**2 * i_s**2))
    beta_mtpa = np.arcsin(np.clip(-i_d_mtpa / i_safe, -1.0, 1.0))

    def state(beta: np.ndarray) -> tuple[np.ndarray, ...]:
        i_d, i_q = -i_s * np.sin(beta), sign * i_s * np.cos(beta)
        v_d = r_s * i_d - omega_e * l_q * i_q
        v_q = r_s * i_q + omega_e * (l_d * i_d + psi)
        return i_d, i_q, v_d, v_q

    def excess(beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        i_d, i_q, v_d, v_q = state(beta)
        # d/dβ: di_d = −i_q·sign, di_q = i_d·sign
        dv_d = sign * (r_s * -i_q + omega_e * l_q * -i_d)
        dv_q = sign * (r_s * i_d - omega_e * l_d * i_q)
        return v_d**2 + v_q**2 - v_lim**2, 2.0 * (v_d * dv_d + v_q * dv_q)

    # Rs-free voltage-ellipse root of (C.13): a id² + b id + c = 0, stable root form
    lam2 = (v_lim / np.maximum(omega_e, 1e-9)) ** 2
    a = l_d**2 - l_q**2
    b = 2.0 * l_d * psi
    c = l_q**2 * i_s**2 + psi**2 - lam2
    disc = np.maximum(b**2 - 4.0 * a * c, 0.0)
    i_d_v = -2.0 * c / (b + np.sqrt(disc))
    beta_v = np.arcsin(np.clip(-i_d_v / i_safe, 0.0, 1.0))
    binding = excess(np.zeros_like(beta_v))[0] > 0.0  # the limit binds at id = 0
    if np.any(binding):
        for _ in range(_NEWTON_STEPS):
            f, df = excess(beta_v)
            step = np.divide(f, df, out=np.zeros_like(f), where=df < 0.0)
            beta_v = np.clip(beta_v - step, 0.0, 0.5 * math.pi)
    beta_v = np.where(binding, beta_v, 0.0)
    beta = np.maximum(beta_mtpa, beta_v)
    i_d, i_q, v_d, v_q = state(beta)
    feasible = v_d**2 + v_q**2 - v_lim**2 <= 1e-9 * v_lim**2
    torque = 1.5 * motor.pole_pairs * (psi + dl * i_d) * i_q
    torque = np.where(feasible, torque, -np.inf * sign)
    return CurrentVector(
        i_d_a=i_d,
        i_q_a=i_q,
        v_d_v=v_d,
        v_q_v=v_q,
        torque_nm=torque,
        voltage_limited=beta_v > beta_mtpa,
        feasible=feasible,
    )


def bisect_current(
    too_high: Callable[[np.ndarray], np.ndarray],
    lo: np.ndarray,
    hi: np.ndarray,
    steps: int = 34,
) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised bisection for the boundary of a predicate monotone in current.

    ``too_high(i)`` is False below and True above the boundary; returns the final
    (lo, hi) bracket, ``lo`` on the False side.
    """
    lo, hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        up = too_high(mid)
        hi = np.where(up, mid, hi)
        lo = np.where(up, lo, mid)
    return lo, hi


def envelope_current(
    motor: MotorParams,
    omega_e: np.ndarray,
    v_lim: np.ndarray,
    r_s: np.ndarray,
    sign: np.ndarray | float = 1.0,
) -> np.ndarray:
    """Current magnitude of the maximum-|torque| point at each speed.

    ``current_limit_a`` where the current limit binds (MTPA, current-limited field
    weakening), or the interior maximum of |T| along the trajectory (MTPV, C.15–C.17):
    where |T| falls towards the limit, a coarse grid in i_s, then a golden-section
    search in the bracketing cells.
    """
    arrays = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (omega_e, v_lim, r_s, sign))
    )
    shape = arrays[0].shape
    omega_e, v_lim, r_s, sign = (a.ravel() for a in arrays)
    i_max = motor.current_limit_a
    # |T| still rising at the current limit: the maximum is there (T is unimodal in i_s).
    # Past the MTPV speed of a motor whose characteristic current ψ/Ld is inside the current
    # limit, the limit itself is beyond the voltage ellipse (|T| = −inf there): interior.
    top = np.full_like(omega_e, i_max)
    t_top = _abs_torque(motor, top, omega_e, v_lim, r_s, sign)
    t_below = _abs_torque(motor, top * (1.0 - 1e-4), omega_e, v_lim, r_s, sign)
    rising = np.isfinite(t_top) & (t_top >= t_below)
    result = top
    mtpv = ~rising
    if np.any(mtpv):
        result[mtpv] = _interior_maximum(motor, omega_e[mtpv], v_lim[mtpv], r_s[mtpv], sign[mtpv])
    return result.reshape(shape)


def _interior_maximum(
    motor: MotorParams,
    omega_e: np.ndarray,
    v_lim: np.ndarray,
    r_s: np.ndarray,
    sign: np.ndarray,
) -> np.ndarray:
    i_max = motor.current_limit_a
    grid = np.linspace(0.0, i_max, _GRID_POINTS)
    cols = [x[..., None] for x in (omega_e, v_lim, r_s, sign)]
    k = np.argmax(_abs_torque(motor, grid, *cols), axis=-1)
    lo = np.maximum(grid[k] - grid[1], 0.0)
    hi = np.minimum(grid[k] + grid[1], i_max)

    def f(i: np.ndarray) -> np.ndarray:
        return _abs_torque(motor, i, omega_e, v_lim, r_s, sign)

    r = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = hi - r * (hi - lo), lo + r * (hi - lo)
    fc, fd = f(c), f(d)
    for _ in range(_GOLDEN_STEPS):
        left = fc >= fd
        hi = np.where(left, d, hi)
        lo = np.where(left, lo, c)
        c_new = np.where(left, hi - r * (hi - lo), d)
        d_new = np.where(left, c, lo + r * (hi - lo))
        f_new = f(np.where(left, c_new, d_new))
        fc, fd = np.where(left, f_new, fd), np.where(left, fc, f_new)
        c, d = c_new, d_new
    return 0.5 * (lo + hi)


def _abs_torque(
    motor: MotorParams,
    i_s: np.ndarray,
    omega_e: np.ndarray,
    v_lim: np.ndarray,
    r_s: np.ndarray,
    sign: np.ndarray,
) -> np.ndarray:
    return sign * trajectory(motor, i_s, omega_e, v_lim, r_s, sign).torque_nm


def knee_speed_rad_s(
    motor: MotorParams, v_dc: float, t_winding_c: float = 40.0, i_s: float | None = None
) -> float:
    """Motor speed (mechanical rad/s) where the MTPA point at ``i_s`` meets the voltage limit.

    The base speed of (C.9) with the Rs drop: Vd² + Vq² = Vs,lim² is a quadratic in ωe.
    ``i_s`` defaults to the current limit (the knee at full torque).
    """
    i = motor.current_limit_a if i_s is None else i_s
    r_s = float(stator_resistance_ohm(motor, t_winding_c))
    vec = trajectory(motor, np.array(i), 0.0, 1e12, 0.0)
    i_d, i_q = float(vec.i_d_a), float(vec.i_q_a)
    l_d, l_q = (float(x) for x in inductances_h(motor, i))
    psi = float(flux_linkage_wb(motor, i))
    x_d, x_q = -l_q * i_q, l_d * i_d + psi  # V per electrical rad/s
    a = x_d**2 + x_q**2
    b = 2.0 * r_s * (i_d * x_d + i_q * x_q)
    c = r_s**2 * i**2 - float(voltage_limit_v(motor, v_dc)) ** 2
    omega_e = (-b + math.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)
    return omega_e / motor.pole_pairs
