"""The drive map: rear-wheel force and DC-bus power of a vehicle's powertrain (ch. 4.3, 5).

Chain of the model, motor to road: the demand torque map (Appendix B) and the planner's
torque limit set the electromagnetic torque demand; the dq solver of
:mod:`motorace.model.motor` meets it within the phase-current and voltage limits (MTPA,
field weakening, MTPV); the drive's DC current and power limits (Sevcon Gen4 Size 10)
cap it further; mechanical (5.10) and chain (5.19–5.21) torque losses give the rear-wheel
force ``F = T_wheel / R_rw`` with ``T_wheel = (T_shaft − T_chain) N2/N1``; copper, iron
and inverter losses add to the electrical power drawn from the DC bus. Tyre slip κ makes
the motor speed ``v (1 + κ) N2 / (N1 R_rw)``.

:class:`DriveMap` offers the full per-point solver at any bus voltage and winding
temperature, and :attr:`DriveMap.fast`, an interpolated map at the nominal voltage
(3.85 V/cell) and 40 °C, refined in field weakening (thesis ch. 6, fast mode).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from motorace.errors import ModelError
from motorace.model import losses
from motorace.model.motor import (
    REGION_NAMES,
    CurrentVector,
    bisect_current,
    envelope_current,
    inductances_h,
    knee_speed_rad_s,
    stator_resistance_ohm,
    trajectory,
    voltage_limit_v,
)
from motorace.model.vehicle import Vehicle

__all__ = [
    'NOMINAL_CELL_VOLTAGE_V',
    'NOMINAL_WINDING_C',
    'RATED_CELL_VOLTAGE_V',
    'DriveMap',
    'FastMap',
    'PowertrainPoint',
    'Source',
    'build_drive_map',
    'peak_torque_nm',
]

#: Cell voltage of the nominal (fast) map, thesis ch. 6 (tt2018: 171 × 3.85 = 658.4 V).
NOMINAL_CELL_VOLTAGE_V = 3.85
#: Rated (nameplate) cell voltage: the thesis' TT pack is 633 V nominal for 171 cells in
#: series (3.702 V/cell, model-reference §10), the bus voltage its motor figures are quoted at.
RATED_CELL_VOLTAGE_V = 633.0 / 171
#: Winding temperature of the nominal map and default of the full solver.
NOMINAL_WINDING_C = 40.0
_RPM = 60.0 / (2.0 * math.pi)
_MTPA, _FW, _MTPV = (REGION_NAMES.index(n) for n in ('MTPA', 'FW', 'MTPV'))
_COARSE_STEP_MPS = 2.5
_FINE_STEP_MPS = 0.5
_FRACTIONS = np.linspace(-1.0, 1.0, 41)
_FAST_OVERSHOOT = 0.02  # forces up to 2 % beyond the interpolated envelope extrapolate
_LOADED_ROUNDS = 6  # fixed-point rounds of a loaded-voltage map (contracts to < 0.01 V)


@dataclass(frozen=True, kw_only=True)
class PowertrainPoint:
    """Operating points of motor and drive (arrays; W, N·m, peak A and V)."""

    speed_rpm: np.ndarray
    torque_nm: np.ndarray
    shaft_torque_nm: np.ndarray
    i_d_a: np.ndarray
    i_q_a: np.ndarray
    v_s_v: np.ndarray
    v_lim_v: np.ndarray
    region: np.ndarray
    saturated: np.ndarray
    copper_loss_w: np.ndarray
    iron_loss_w: np.ndarray
    inverter_loss_w: np.ndarray
    mechanical_loss_w: np.ndarray
    dc_power_w: np.ndarray

    @property
    def i_s_a(self) -> np.ndarray:
        """Stator current magnitude (peak)."""
        return np.hypot(self.i_d_a, self.i_q_a)

    @property
    def region_names(self) -> np.ndarray:
        """'MTPA', 'FW' or 'MTPV' per point."""
        return np.asarray(REGION_NAMES)[self.region]

    @property
    def efficiency(self) -> np.ndarray:
        """Motor + inverter efficiency: shaft/DC power motoring, DC/shaft generating."""
        shaft = self.shaft_torque_nm * self.speed_rpm / _RPM
        dc = self.dc_power_w
        motoring = np.divide(shaft, dc, out=np.zeros_like(dc), where=(dc > 0) & (shaft > 0))
        generating = np.divide(dc, shaft, out=np.zeros_like(dc), where=(dc < 0) & (shaft < 0))
        return motoring + generating


@dataclass(frozen=True, eq=False)
class _Conditions:
    """Where the full solver works (broadcast arrays): shaft speed, DC link, winding."""

    omega: np.ndarray  # motor shaft speed (rad/s)
    v_dc: np.ndarray  # DC-link voltage (V)
    v_lim: np.ndarray  # phase voltage limit of that link (peak V)
    r_s: np.ndarray  # stator resistance at the winding temperature (Ω)
    t_w: np.ndarray  # winding temperature (°C)


def _f(x: ArrayLike) -> np.ndarray:
    return np.asarray(x, dtype=float)


class DriveMap:
    """Wheel force and battery power of one vehicle's powertrain (road speed v in m/s).

    Build it with :func:`build_drive_map` (cached). Methods accept arrays and broadcast;
    ``v_dc`` is the DC-link voltage at the drive (defaults to the nominal voltage),
    ``slip`` the rear longitudinal slip ratio κ.
    """

    def __init__(self, vehicle: Vehicle, v_dc_nominal_v: float) -> None:
        self.vehicle = vehicle
        self.v_dc_nominal_v = float(v_dc_nominal_v)
        dl = vehicle.driveline
        self._wheel_gain = dl.gear_ratio / vehicle.tyres.rear_rolling_radius_m

    # ---- kinematics and torque losses (closed form) -----------------------------------
    def motor_speed_rad_s(self, v: ArrayLike, slip: ArrayLike = 0.0) -> np.ndarray:
        """Motor shaft speed (rad/s) at road speed v with rear slip κ."""
        v = _f(v)
        if np.any(v < 0.0) or not np.all(np.isfinite(v)):
            raise ModelError('road speed must be finite and >= 0 m/s for the drive map')
        return v * (1.0 + _f(slip)) * self._wheel_gain

    def motor_speed_rpm(self, v: ArrayLike, slip: ArrayLike = 0.0) -> np.ndarray:
        """Motor shaft speed (rpm) at road speed v with rear slip κ."""
        return self.motor_speed_rad_s(v, slip) * _RPM

    def _loss_coefficients(self, omega: np.ndarray):
        veh = self.vehicle
        m0, m1 = losses.mechanical_loss_coefficients(veh.motor, veh.driveline, omega)
        c0, c1 = losses.chain_loss_coefficients(veh.driveline, omega)
        return m0, m1, c0, c1

    def wheel_force_from_torque(
        self, v: ArrayLike, torque_nm: ArrayLike, slip: ArrayLike = 0.0
    ) -> np.ndarray:
        """Rear-wheel force (N) for an electromagnetic motor torque, after (5.10) and chain."""
        omega = self.motor_speed_rad_s(v, slip)
        m0, m1, c0, c1 = self._loss_coefficients(omega)
        t = _f(torque_nm)
        shaft = t - m0 - m1 * np.abs(t)
        return (shaft - c0 - c1 * np.abs(shaft)) * self._wheel_gain

    def torque_for_wheel_force(
        self, v: ArrayLike, wheel_force_n: ArrayLike, slip: ArrayLike = 0.0
    ) -> np.ndarray:
        """Electromagnetic motor torque (N·m) that gives this rear-wheel force."""
        omega = self.motor_speed_rad_s(v, slip)
        m0, m1, c0, c1 = self._loss_coefficients(omega)
        shaft = losses.invert_torque_loss(_f(wheel_force_n) / self._wheel_gain, c0, c1)
        return losses.invert_torque_loss(shaft, m0, m1)

    def demand_torque_nm(self, speed_rpm: ArrayLike) -> np.ndarray:
        """Torque demand map (Appendix B), zero at and above the maximum speed."""
        m = self.vehicle.motor
        rpm = _f(speed_rpm)
        t = np.interp(rpm, m.demand_speed_rpm, m.demand_torque_nm, right=0.0)
        return np.where(rpm >= m.max_speed_rpm, 0.0, t)

    # ---- the full solver --------------------------------------------------------------
    def _conditions(
        self, omega: ArrayLike, v_dc: ArrayLike | None, t_winding_c: ArrayLike
    ) -> _Conditions:
        v_dc = self.v_dc_nominal_v if v_dc is None else v_dc
        v_dc = _f(v_dc)
        if np.any(v_dc <= 0.0) or np.any(v_dc > self.vehicle.inverter.max_dc_voltage_v):
            raise ModelError(
                f'DC-link voltage must be in (0, {self.vehicle.inverter.max_dc_voltage_v}] V'
            )
        motor = self.vehicle.motor
        omega, v_dc, t_w = np.broadcast_arrays(_f(omega), v_dc, _f(t_winding_c))
        return _Conditions(
            omega=omega,
            v_dc=v_dc,
            v_lim=voltage_limit_v(motor, v_dc),
            r_s=stator_resistance_ohm(motor, t_w),
            t_w=t_w,
        )

    def _point(self, at: _Conditions, vec: CurrentVector, region, saturated) -> PowertrainPoint:
        veh = self.vehicle
        motor = veh.motor
        omega, v_dc = at.omega, at.v_dc
        omega_e = omega * motor.pole_pairs
        i_s = vec.i_s_a
        l_d, l_q = inductances_h(motor, i_s)
        t_mech = losses.mechanical_torque_loss_nm(motor, veh.driveline, omega, vec.torque_nm)
        p_cu = losses.copper_loss_w(motor, i_s, at.t_w)
        p_fe = losses.iron_loss_w(motor, omega_e, vec.i_q_a)
        p_inv = losses.inverter_loss_w(
            veh.inverter, i_s, vec.v_s_v, vec.power_factor, v_dc, 0.5 * (l_d + l_q)
        )
        return PowertrainPoint(
            speed_rpm=omega * _RPM,
            torque_nm=vec.torque_nm,
            shaft_torque_nm=vec.torque_nm - t_mech,
            i_d_a=vec.i_d_a,
            i_q_a=vec.i_q_a,
            v_s_v=vec.v_s_v,
            v_lim_v=at.v_lim,
            region=region,
            saturated=saturated,
            copper_loss_w=p_cu,
            iron_loss_w=p_fe,
            inverter_loss_w=p_inv,
            mechanical_loss_w=t_mech * omega,
            dc_power_w=vec.torque_nm * omega + p_cu + p_fe + p_inv,
        )

    def _solve(self, omega, torque, v_dc, t_winding_c, dc_limit: bool) -> PowertrainPoint:
        motor = self.vehicle.motor
        inv = self.vehicle.inverter
        omega, torque = np.broadcast_arrays(_f(omega), _f(torque))
        at = self._conditions(omega, v_dc, t_winding_c)
        omega, v_lim, r_s = at.omega, at.v_lim, at.r_s
        torque = np.broadcast_to(torque, omega.shape)
        sign = np.where(torque < 0.0, -1.0, 1.0)
        omega_e = omega * motor.pole_pairs

        def vector(i):
            return trajectory(motor, i, omega_e, v_lim, r_s, sign)

        i_env = envelope_current(motor, omega_e, v_lim, r_s, sign)
        t_env = sign * vector(i_env).torque_nm
        target = np.minimum(np.abs(torque), t_env)
        _, i_op = bisect_current(
            lambda i: sign * vector(i).torque_nm >= target, np.zeros_like(i_env), i_env
        )
        vec = vector(i_op)
        point = self._point(at, vec, _MTPA, False)
        if dc_limit:
            p_lim = np.minimum(inv.dc_power_limit_w, inv.dc_current_limit_a * at.v_dc)
            over = np.abs(point.dc_power_w) > p_lim
            if np.any(over):

                def too_much(i):
                    p = self._point(at, vector(i), _MTPA, False).dc_power_w
                    return np.abs(p) > p_lim

                i_dc, _ = bisect_current(too_much, np.zeros_like(i_op), i_op)
                i_op = np.where(over, i_dc, i_op)
                vec = vector(i_op)
        if not np.all(vec.feasible):
            bad = omega[~vec.feasible] * _RPM
            raise ModelError(
                f'{bad.size} operating point(s) beyond the voltage limit even with full '
                f'field weakening (from {bad.min():.0f} rpm)'
            )
        saturated = sign * vec.torque_nm < np.abs(torque) * (1.0 - 1e-9) - 1e-9
        at_envelope = np.isclose(i_op, i_env, rtol=1e-6, atol=1e-6)
        mtpv = at_envelope & saturated & (i_env < motor.current_limit_a * (1.0 - 1e-9))
        region = np.where(mtpv, _MTPV, np.where(vec.voltage_limited, _FW, _MTPA))
        return self._point(at, vec, region, saturated)

    def operating_point(
        self,
        speed_rpm: ArrayLike,
        torque_nm: ArrayLike,
        v_dc: ArrayLike | None = None,
        t_winding_c: ArrayLike = NOMINAL_WINDING_C,
    ) -> PowertrainPoint:
        """Full solver at (motor rpm, electromagnetic torque demand): id, iq, Vs, region, losses.

        A demand beyond the current/voltage envelope is met as far as possible
        (``saturated``); the drive's DC limits are not applied here.
        """
        omega = _f(speed_rpm) / _RPM
        if np.any(omega < 0.0):
            raise ModelError('motor speed must be >= 0 rpm')
        return self._solve(omega, torque_nm, v_dc, t_winding_c, dc_limit=False)

    def max_torque_nm(
        self,
        v: ArrayLike,
        v_dc: ArrayLike | None = None,
        t_winding_c: ArrayLike = NOMINAL_WINDING_C,
        torque_limit_nm: ArrayLike | None = None,
        slip: ArrayLike = 0.0,
        demand_map: bool = True,
    ) -> np.ndarray:
        """Largest electromagnetic torque: demand map, torque limit, current/voltage, DC limits.

        ``demand_map`` False drops the Appendix B strategy map (hardware limits only).
        """
        omega = self.motor_speed_rad_s(v, slip)
        if demand_map:
            demand = self.demand_torque_nm(omega * _RPM)
        else:
            demand = np.where(omega * _RPM < self.vehicle.motor.max_speed_rpm, np.inf, 0.0)
        if torque_limit_nm is not None:
            demand = np.minimum(demand, np.maximum(_f(torque_limit_nm), 0.0))
        return self._solve(omega, demand, v_dc, t_winding_c, dc_limit=True).torque_nm

    def min_torque_nm(
        self,
        v: ArrayLike,
        v_dc: ArrayLike | None = None,
        t_winding_c: ArrayLike = NOMINAL_WINDING_C,
        slip: ArrayLike = 0.0,
    ) -> np.ndarray:
        """Regen torque (≤ 0): ``regen_torque_fraction`` of the forward torque available."""
        omega = self.motor_speed_rad_s(v, slip)
        forward = self._solve(
            omega, self.demand_torque_nm(omega * _RPM), v_dc, t_winding_c, dc_limit=False
        ).torque_nm
        demand = -self.vehicle.driveline.regen_torque_fraction * forward
        return self._solve(omega, demand, v_dc, t_winding_c, dc_limit=True).torque_nm

    def wheel_force_max(
        self,
        v: ArrayLike,
        v_dc: ArrayLike | None = None,
        t_winding_c: ArrayLike = NOMINAL_WINDING_C,
        torque_limit_nm: ArrayLike | None = None,
        slip: ArrayLike = 0.0,
        demand_map: bool = True,
    ) -> np.ndarray:
        """Largest rear-wheel drive force (N) at road speed v (full solver)."""
        t = self.max_torque_nm(v, v_dc, t_winding_c, torque_limit_nm, slip, demand_map)
        return self.wheel_force_from_torque(v, t, slip)

    def wheel_force_min(
        self,
        v: ArrayLike,
        v_dc: ArrayLike | None = None,
        t_winding_c: ArrayLike = NOMINAL_WINDING_C,
        slip: ArrayLike = 0.0,
    ) -> np.ndarray:
        """Most negative rear-wheel force (N, ≤ 0) from regen plus driveline drag."""
        t = self.min_torque_nm(v, v_dc, t_winding_c, slip)
        return self.wheel_force_from_torque(v, t, slip)

    def battery_power(
        self,
        v: ArrayLike,
        wheel_force_n: ArrayLike,
        v_dc: ArrayLike | None = None,
        t_winding_c: ArrayLike = NOMINAL_WINDING_C,
        slip: ArrayLike = 0.0,
    ) -> np.ndarray:
        """DC-bus power (W, > 0 discharge, < 0 regen) for a rear-wheel force, all losses.

        Raises ModelError where the force is beyond the motor's current/voltage envelope.
        """
        omega = self.motor_speed_rad_s(v, slip)
        torque = self.torque_for_wheel_force(v, wheel_force_n, slip)
        point = self._solve(omega, torque, v_dc, t_winding_c, dc_limit=False)
        short = point.saturated & (np.abs(point.torque_nm - torque) > 1e-3 * np.abs(torque))
        if np.any(short):
            raise ModelError(
                f'{int(short.sum())} wheel force(s) beyond the motor envelope '
                f'(first at v = {np.broadcast_to(_f(v), short.shape)[short][0]:.2f} m/s)'
            )
        return point.dc_power_w

    def knee_rpm(self, v_dc: float | None = None, t_winding_c: float = NOMINAL_WINDING_C) -> float:
        """Field-weakening knee at full torque: MTPA at the current limit meets Vs,lim."""
        v_dc = self.v_dc_nominal_v if v_dc is None else float(v_dc)
        return knee_speed_rad_s(self.vehicle.motor, v_dc, t_winding_c) * _RPM

    def loaded_knee_rpm(
        self, v_open_v: float, r_source_ohm: float, t_winding_c: float = NOMINAL_WINDING_C
    ) -> tuple[float, float]:
        """Knee and bus voltage of a full-power launch from a source ``E − R·I``.

        Fixed point of: bus voltage → knee speed → DC power of the hardware-limited
        maximum torque there → bus voltage ``(E + √(E² − 4RP))/2``. Returns (rpm, V).
        """
        v_bus = float(v_open_v)
        v_road = 0.0
        for _ in range(30):
            v_road = self.knee_rpm(v_bus, t_winding_c) / _RPM / self._wheel_gain
            omega = self.motor_speed_rad_s(v_road)
            torque = self.max_torque_nm(v_road, v_bus, t_winding_c, demand_map=False)
            p = float(self._solve(omega, torque, v_bus, t_winding_c, False).dc_power_w)
            disc = v_open_v**2 - 4.0 * r_source_ohm * p
            if disc < 0.0:
                raise ModelError(f'the source cannot deliver {p / 1e3:.0f} kW')
            v_bus = 0.5 * (v_open_v + math.sqrt(disc))
        return self.knee_rpm(v_bus, t_winding_c), v_bus

    @functools.cached_property
    def fast(self) -> FastMap:
        """Interpolated map at the nominal voltage and 40 °C (built on first use)."""
        return FastMap(self)


@dataclass(frozen=True)
class Source:
    """A DC source ``V = E − R I`` feeding the drive: open-circuit E (V), resistance R (Ω)."""

    v_open_v: float
    r_source_ohm: float

    def bus_voltage_v(self, power_w: ArrayLike) -> np.ndarray:
        """Terminal voltage ``(E + √(E² − 4 R P)) / 2`` delivering ``power_w`` (at most E²/4R)."""
        e, r = self.v_open_v, self.r_source_ohm
        return 0.5 * (e + np.sqrt(np.maximum(e * e - 4.0 * r * _f(power_w), 0.0)))


class FastMap:
    """Interpolated drive map at one winding temperature and a bus voltage per speed.

    Road-speed breakpoints every 2.5 m/s while the full torque holds and every 0.5 m/s
    from where it starts to fall (demand map, DC limits, field weakening), plus the
    demand-map breakpoints; for each, the torque envelope (with DC limits) and regen
    torque, and the DC power on 41 torque fractions in [−1, 1] (linearly extrapolated up
    to 2 % beyond, for forces from the full solver).

    Without a ``source`` every speed is at the drive's nominal voltage (the thesis' nominal
    map: 3.85 V/cell, no IR drop). With one, each speed's row stands at the bus voltage
    that source gives while delivering the envelope's DC power there (the fixed point of
    voltage → envelope torque → DC power → ``E − R I``): a *loaded-voltage* map, whose
    field-weakening torque is that of the pack under full load (:attr:`v_dc_v`).
    """

    def __init__(self, drive: DriveMap, source: Source | None = None) -> None:
        self.drive = drive
        v_max = drive.vehicle.motor.max_speed_rpm / _RPM / drive._wheel_gain
        coarse = np.append(np.arange(0.0, v_max, _COARSE_STEP_MPS), v_max)
        t_coarse = drive.max_torque_nm(coarse, self._bus(drive, coarse, source))
        first_drop = int(np.argmax(t_coarse < t_coarse[0] * (1.0 - 1e-6)))
        v_fine = coarse[max(first_drop - 1, 0)]
        demand_v = np.asarray(drive.vehicle.motor.demand_speed_rpm) / _RPM / drive._wheel_gain
        v = np.concatenate(
            [coarse, np.arange(v_fine, v_max, _FINE_STEP_MPS), demand_v[demand_v <= v_max]]
        )
        self.v_mps = np.unique(v)
        self.v_dc_v = self._bus(drive, self.v_mps, source)
        self.t_max_nm = drive.max_torque_nm(self.v_mps, self.v_dc_v)
        self.t_min_nm = drive.min_torque_nm(self.v_mps, self.v_dc_v)
        torque = np.where(
            _FRACTIONS >= 0.0,
            _FRACTIONS * self.t_max_nm[:, None],
            -_FRACTIONS * self.t_min_nm[:, None],
        )
        omega = drive.motor_speed_rad_s(self.v_mps)[:, None]
        point = drive._solve(
            omega, torque, self.v_dc_v[:, None], NOMINAL_WINDING_C, dc_limit=False
        )
        self.dc_power_w = point.dc_power_w

    @staticmethod
    def _bus(drive: DriveMap, v: np.ndarray, source: Source | None) -> np.ndarray:
        """Bus voltage per road speed: nominal, or the source's under the envelope's power."""
        v_bus = np.full(v.shape, drive.v_dc_nominal_v if source is None else source.v_open_v)
        if source is None:
            return v_bus
        omega = drive.motor_speed_rad_s(v)
        for _ in range(_LOADED_ROUNDS):
            torque = drive.max_torque_nm(v, v_bus)
            power = drive._solve(omega, torque, v_bus, NOMINAL_WINDING_C, False).dc_power_w
            v_bus = source.bus_voltage_v(power)
        return v_bus

    def _locate(self, v: ArrayLike, slip: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        v_rim = _f(v) * (1.0 + _f(slip))
        k = np.clip(np.searchsorted(self.v_mps, v_rim) - 1, 0, self.v_mps.size - 2)
        w = np.clip((v_rim - self.v_mps[k]) / (self.v_mps[k + 1] - self.v_mps[k]), 0.0, 1.0)
        return k, w

    @staticmethod
    def _lerp(table: np.ndarray, k: np.ndarray, w: np.ndarray) -> np.ndarray:
        return table[k] * (1.0 - w) + table[k + 1] * w

    def wheel_force_max(
        self, v: ArrayLike, torque_limit_nm: ArrayLike | None = None, slip: ArrayLike = 0.0
    ) -> np.ndarray:
        """Largest rear-wheel force (N), interpolated, with an optional motor torque limit."""
        t_max = self._lerp(self.t_max_nm, *self._locate(v, slip))
        if torque_limit_nm is not None:
            t_max = np.minimum(t_max, np.maximum(_f(torque_limit_nm), 0.0))
        return self.drive.wheel_force_from_torque(v, t_max, slip)

    def wheel_force_min(self, v: ArrayLike, slip: ArrayLike = 0.0) -> np.ndarray:
        """Most negative rear-wheel force (N), interpolated."""
        t_min = self._lerp(self.t_min_nm, *self._locate(v, slip))
        return self.drive.wheel_force_from_torque(v, t_min, slip)

    def battery_power(
        self, v: ArrayLike, wheel_force_n: ArrayLike, slip: ArrayLike = 0.0
    ) -> np.ndarray:
        """DC-bus power (W) for a rear-wheel force, bilinear in (speed, torque fraction)."""
        k, wv = self._locate(v, slip)
        t_max, t_min = self._lerp(self.t_max_nm, k, wv), self._lerp(self.t_min_nm, k, wv)
        torque = self.drive.torque_for_wheel_force(v, wheel_force_n, slip)
        frac = np.where(
            torque >= 0.0,
            np.divide(torque, t_max, out=np.zeros_like(torque), where=t_max > 0.0),
            -np.divide(torque, t_min, out=np.zeros_like(torque), where=t_min < 0.0),
        )
        if np.any(np.abs(frac) > 1.0 + _FAST_OVERSHOOT):
            raise ModelError('wheel force beyond the nominal drive map envelope')
        u = (frac + 1.0) * 0.5 * (_FRACTIONS.size - 1)  # extrapolates the overshoot
        j = np.clip(u.astype(int), 0, _FRACTIONS.size - 2)
        wu = u - j
        p = self.dc_power_w
        low = p[k, j] * (1.0 - wu) + p[k, j + 1] * wu
        high = p[k + 1, j] * (1.0 - wu) + p[k + 1, j + 1] * wu
        return low * (1.0 - wv) + high * wv


@functools.lru_cache(maxsize=16)
def build_drive_map(vehicle: Vehicle, v_dc_nominal: float | None = None) -> DriveMap:
    """The (cached) drive map of a vehicle; nominal voltage defaults to 3.85 V per cell."""
    if v_dc_nominal is None:
        v_dc_nominal = NOMINAL_CELL_VOLTAGE_V * vehicle.battery.cells_series
    return DriveMap(vehicle, v_dc_nominal)


_PEAK_SPEED_POINTS = 32


@functools.lru_cache(maxsize=16)
def peak_torque_nm(vehicle: Vehicle) -> float:
    """The most motor torque the drive delivers at any speed (tt2018: 257.5 N·m).

    The demand map under the current, flux and DC limits at the nominal voltage: what a
    torque limit can ask of this motor. The demand map's own maximum (tt2018: 260 N·m, the
    Appendix B strategy map before saturation) is more than the motor gives.
    """
    drive = build_drive_map(vehicle)
    top = vehicle.motor.max_speed_rpm / float(drive.motor_speed_rpm(1.0))
    v = np.linspace(0.0, top, _PEAK_SPEED_POINTS)
    return float(np.max(drive.max_torque_nm(v)))
