"""The continuous truth of a simulated run: pose, rates, specific force, pack and motor.

A lap simulation gives speed, pack and motor states at the course points; the virtual bike
needs them at any instant (400 Hz IMU, 10 Hz GPS, 50 Hz battery). :class:`Trajectory`
interpolates the distance as a C¹ Hermite spline ``s(t)`` through the simulated points
(``ṡ = v``), places the CoG on a cubic spline of the course (east, north, elevation), and
derives everything else from that one path so that the signals are mutually consistent:

- velocity ``T v`` and acceleration ``T' v² + T a`` (``T`` the unit tangent);
- yaw and pitch from the tangent, roll from the lateral acceleration with the
  crown-radius correction of a round tyre (the thesis' 4.26 steady-turn balance for a
  point-mass lean, plus Cossalter's tyre-width term as in
  :func:`motorace.estimation.roll.kinematic_lean`), smoothed with σ = 50 ms for the
  bike's finite roll rate;
- body rates and angular acceleration from the Euler angles (a cubic spline on a 100 Hz
  grid, derivatives analytic); specific force ``Rᵀ (a + g ẑ)``.

Frames are REP-103 (ENU world, ``base_link`` x forward, y left, z up; roll right side
down positive, pitch nose down positive), as the sensors and estimators use them.
Neglected: the CoG's sideways offset from the contact line when leaning, side slip and
suspension pitch (the estimators neglect them too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicHermiteSpline, CubicSpline
from scipy.ndimage import gaussian_filter1d

from motorace.errors import ModelError
from motorace.frames import rotation_rpy
from motorace.model.effects import RealBike
from motorace.model.lapsim import LapResult
from motorace.model.track import EARTH_RADIUS_M, Track

__all__ = ['Trajectory', 'TruthSample', 'crown_lean', 'enu_to_latlon']

Array = NDArray[np.float64]
_GRID_HZ = 100.0
_ROLL_SMOOTH_S = 0.05


def crown_lean(a_left_mps2: ArrayLike, crown_m: float, h_cg_m: float, g: float) -> Array:
    """Lean (right side down +) of a bike on round tyres in a turn with lateral accel (left +).

    ``φ_eff = atan(−a/g)`` (4.26), ``φ = φ_eff + asin(t sin φ_eff / (h − t))``.
    """
    phi_eff = np.arctan2(-np.asarray(a_left_mps2, dtype=float), g)
    return phi_eff + np.arcsin(crown_m * np.sin(phi_eff) / (h_cg_m - crown_m))


def enu_to_latlon(
    east_m: ArrayLike, north_m: ArrayLike, lat0_deg: float, lon0_deg: float
) -> tuple[Array, Array]:
    """Inverse of :func:`motorace.model.track.azimuthal_equidistant` (spherical Earth)."""
    x = np.asarray(east_m, dtype=float)
    y = np.asarray(north_m, dtype=float)
    rho = np.hypot(x, y)
    c = rho / EARTH_RADIUS_M
    phi0, lam0 = math.radians(lat0_deg), math.radians(lon0_deg)
    sinc_over_rho = np.sinc(c / np.pi) / EARTH_RADIUS_M  # sin c / ρ, -> 1/R at the centre
    lat = np.arcsin(np.cos(c) * math.sin(phi0) + y * sinc_over_rho * math.cos(phi0))
    lon = lam0 + np.arctan2(
        x * sinc_over_rho * rho,
        rho * math.cos(phi0) * np.cos(c) - y * math.sin(phi0) * sinc_over_rho * rho,
    )
    at_centre = rho == 0.0
    lon = np.where(at_centre, lam0, lon)
    return np.degrees(lat), np.degrees(lon)


@dataclass(frozen=True, kw_only=True)
class TruthSample:
    """True states at the requested times (REP-103, SI; arrays (n,) or (n, 3))."""

    t_s: Array
    distance_m: Array
    lap: NDArray[np.int64]
    lap_distance_m: Array
    east_m: Array
    north_m: Array
    up_m: Array
    lat_deg: Array
    lon_deg: Array
    speed_mps: Array
    vel_enu_mps: Array
    accel_enu_mps2: Array
    roll_rad: Array
    pitch_rad: Array
    yaw_rad: Array
    gyro_radps: Array
    angular_accel_radps2: Array
    specific_force_mps2: Array
    soc: Array
    t_cell_c: Array
    pack_voltage_v: Array
    pack_current_a: Array
    cell_voltage_v: Array
    motor_speed_radps: Array
    rear_slip: Array  # rear longitudinal slip ratio κ: wheel speed = road speed (1 + κ)
    motor_torque_nm: Array
    winding_c: Array


class Trajectory:
    """Truth of one simulated run of ``result`` over ``track``, evaluated at any time.

    Parameters
    ----------
    result
        The lap simulation of the real bike on the course as ridden.
    track
        That course (``result`` distances wrap around its length when closed).
    bike
        That bike: its CoG height, tyre crown radius and g set the lean; its pack layout
        the per-cell terminal voltage ``(V + I R_DC) / N_s``.
    winding_c
        Motor winding temperature per point (default: NaN).
    t0_s
        Time of the first point (a live ride continues earlier runs).
    distance_offset_m
        Course distance of the first point (a run re-planned mid-race on ``track`` rotated
        to start there); positions and laps count from ``track``'s own start line.
    """

    def __init__(
        self,
        result: LapResult,
        track: Track,
        bike: RealBike,
        *,
        winding_c: ArrayLike | None = None,
        t0_s: float = 0.0,
        distance_offset_m: float = 0.0,
    ) -> None:
        t = np.asarray(result.t_s, dtype=float) + t0_s
        if t.size < 2 or np.any(np.diff(t) <= 0.0):
            raise ModelError('trajectory: the run needs increasing times at >= 2 points')
        self.result = result
        self.track = track
        self.t_start_s, self.t_end_s = float(t[0]), float(t[-1])
        self._t = t
        chassis, pack = bike.vehicle.chassis, bike.vehicle.battery
        self._g = chassis.gravity_mps2
        self._ns, self._r_dc = pack.cells_series, pack.r_dc_ohm
        self._winding = (
            np.full(t.size, np.nan) if winding_c is None else np.asarray(winding_c, dtype=float)
        )
        self._s = CubicHermiteSpline(t, result.s_m + distance_offset_m, result.v_mps)
        self._path = _path_spline(track)
        grid = np.linspace(t[0], t[-1], max(2, math.ceil((t[-1] - t[0]) * _GRID_HZ) + 1))
        k = self._kinematics(grid)
        tang, acc = k['tangent'], k['accel']
        yaw = np.unwrap(np.arctan2(tang[:, 1], tang[:, 0]))
        pitch = -np.arcsin(np.clip(tang[:, 2], -1.0, 1.0))
        horiz = np.hypot(tang[:, 0], tang[:, 1])
        a_left = (tang[:, 0] * acc[:, 1] - tang[:, 1] * acc[:, 0]) / horiz
        roll = crown_lean(a_left, bike.sensors.crown_radius_m, chassis.h_cg_m, self._g)
        sigma = _ROLL_SMOOTH_S * _GRID_HZ
        roll = gaussian_filter1d(roll, sigma, mode='nearest')
        self._euler = CubicSpline(grid, np.column_stack([roll, pitch, yaw]), axis=0)

    def _kinematics(self, t: Array) -> dict[str, Array]:
        s = self._s(t)
        v = self._s(t, 1)
        a = self._s(t, 2)
        lap_s = np.mod(s, self.track.length_m) if self.track.closed else s
        pos = self._path(lap_s)
        d1 = self._path(lap_s, 1)
        d2 = self._path(lap_s, 2)
        norm = np.linalg.norm(d1, axis=1, keepdims=True)
        tang = d1 / norm
        dtang = (d2 - tang * np.sum(tang * d2, axis=1, keepdims=True)) / norm**2
        return {
            's': s,
            'lap_s': lap_s,
            'v': v,
            'pos': pos,
            'tangent': tang,
            'vel': tang * v[:, None],
            'accel': dtang * (v**2)[:, None] + tang * a[:, None],
        }

    def _lap(self, s: Array) -> NDArray[np.int64]:
        if not self.track.closed:
            return np.zeros(s.size, dtype=np.int64)
        return np.floor(s / self.track.length_m + 1e-9).astype(np.int64)

    def _at_points(self, t: Array, values: ArrayLike, hold: bool) -> Array:
        """Per-point values at times ``t``: held over each step, or linear."""
        y = np.asarray(values, dtype=float)
        if hold:
            idx = np.clip(np.searchsorted(self._t, t, side='right') - 1, 0, y.size - 1)
            return y[idx]
        return np.interp(t, self._t, y)

    def sample(self, t_s: ArrayLike) -> TruthSample:
        """The true states at times ``t_s`` (clipped to the run)."""
        t = np.clip(np.asarray(t_s, dtype=float), self.t_start_s, self.t_end_s)
        k = self._kinematics(t)
        e = self._euler(t)
        de = self._euler(t, 1)
        dde = self._euler(t, 2)
        gyro, alpha = _body_rates(e, de, dde)
        R = rotation_rpy(e[:, 0], e[:, 1], e[:, 2])
        f_world = k['accel'] + np.array([0.0, 0.0, self._g])
        force = np.einsum('nji,nj->ni', R, f_world)
        r = self.result
        current = self._at_points(t, r.pack_current_a, True)
        voltage = self._at_points(t, r.pack_voltage_v, True)
        lat, lon = enu_to_latlon(
            k['pos'][:, 0], k['pos'][:, 1], self.track.centre_lat_deg, self.track.centre_lon_deg
        )
        return TruthSample(
            t_s=t,
            distance_m=k['s'],
            lap=self._lap(k['s']),
            lap_distance_m=k['lap_s'],
            east_m=k['pos'][:, 0],
            north_m=k['pos'][:, 1],
            up_m=k['pos'][:, 2],
            lat_deg=lat,
            lon_deg=lon,
            speed_mps=k['v'],
            vel_enu_mps=k['vel'],
            accel_enu_mps2=k['accel'],
            roll_rad=e[:, 0],
            pitch_rad=e[:, 1],
            yaw_rad=e[:, 2],
            gyro_radps=gyro,
            angular_accel_radps2=alpha,
            specific_force_mps2=force,
            soc=self._at_points(t, r.soc, False),
            t_cell_c=self._at_points(t, r.t_cell_c, False),
            pack_voltage_v=voltage,
            pack_current_a=current,
            cell_voltage_v=(voltage + current * self._r_dc) / self._ns,
            motor_speed_radps=self._at_points(t, r.motor_speed_rpm, False) * (math.pi / 30.0),
            rear_slip=self._at_points(t, r.rear_slip, False),
            motor_torque_nm=self._at_points(t, r.motor_torque_nm, True),
            winding_c=self._at_points(t, self._winding, False),
        )


def _path_spline(track: Track) -> CubicSpline:
    """Cubic spline of (east, north, elevation) over the course distance (periodic if closed)."""
    xyz = np.column_stack([track.east_m, track.north_m, track.elevation_m])
    if track.closed:
        s = np.append(track.s_m, track.length_m)
        return CubicSpline(s, np.vstack([xyz, xyz[:1]]), axis=0, bc_type='periodic')
    return CubicSpline(track.s_m, xyz, axis=0)


def _body_rates(e: Array, de: Array, dde: Array) -> tuple[Array, Array]:
    """Body rates ω and ω̇ (REP-103 base_link) from z-y-x Euler angles and their derivatives."""
    phi, theta = e[:, 0], e[:, 1]
    dphi, dtheta, dpsi = de[:, 0], de[:, 1], de[:, 2]
    ddphi, ddtheta, ddpsi = dde[:, 0], dde[:, 1], dde[:, 2]
    sf, cf, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
    p = dphi - dpsi * st
    q = dtheta * cf + dpsi * sf * ct
    r = -dtheta * sf + dpsi * cf * ct
    dp = ddphi - ddpsi * st - dpsi * dtheta * ct
    dq = (
        ddtheta * cf
        - dtheta * dphi * sf
        + ddpsi * sf * ct
        + dpsi * dphi * cf * ct
        - dpsi * dtheta * sf * st
    )
    dr = (
        -ddtheta * sf
        - dtheta * dphi * cf
        + ddpsi * cf * ct
        - dpsi * dphi * sf * ct
        - dpsi * dtheta * cf * st
    )
    return np.column_stack([p, q, r]), np.column_stack([dp, dq, dr])
