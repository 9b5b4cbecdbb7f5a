"""Forward models of the diagnosis: what the vehicle model predicts for each logged channel.

Each model is driven by what the log measured and predicts another measured signal, with the
hidden-effect parameters (:mod:`motorace.diagnosis.causes`) as explicit inputs, so the same
function gives the nominal baseline (nominal values) and every extended model. Channels come
in groups that share one computation (:data:`GROUPS`):

``battery``
    ``pack_voltage`` and ``cell_temperature`` from the measured pack current (5.22–5.29,
    RC-1 with hysteresis and entropic heat, :class:`~motorace.model.battery.Pack`); the ohmic
    heat uses the current's mean square over each grid step (a step's mean hides the ripple).
``longitudinal``
    ``acceleration``: road acceleration of the wheel speed ``ω r / G`` against the
    quasi-steady balance ``m_eq a = F(T) − ½ρC_dA (v + w cos β)|…| − F_rr − m g (θ + s θ_ref)``
    (4.37–4.41, 6.15) on driven samples (torque > 5 % of its peak, v > 5 m/s, no brakes,
    drive force clear of the GGV traction limit), both sides smoothed over 1.5 s and the
    driven spans eroded by 1 s at each end (the filter's reach);
    ``w`` blows from the course's start direction (β: heading − that bearing), θ is the
    course file's gradient and ``θ_ref`` the reference profile of ``road_gradient`` at the
    bike's place on the course (both need ``--track``; zero without).
``speed``
    ``motor_speed``: motor speed against ``G v_GPS(t + τ) (1 + κ) / r`` (a GPS fix stamped τ
    after its measurement; κ the nominal rear slip, samples of κ > 1 % left out).
``gps``
    ``gps_speed``: the GPS (Doppler) velocity against that of its own positions, along the
    track (both through one Savitzky–Golay derivative over 3 s, the velocity integrated
    first, so that the two see the same filter): a GPS speed scale moves the one and not
    the other, a wheel scale (motor speed sensor, rolling radius) neither.
``imu``
    ``lateral_acceleration``: body-frame lateral specific force of the leaning bike at the
    IMU (:func:`_imu`).
``grip``
    ``apex_lateral``: lateral acceleration ``v ψ̇`` (IMU yaw rate, else the GPS course
    rate) at the corner apexes against ``a_y,max(v)`` of the GGV at tyre grip
    scale λ (a_y,max tabulated over λ).
``motor``
    ``motor_ud``, ``motor_uq``: the controller's dq voltages against (5.1–5.2) of the
    motor parameters at the logged dq currents and speed (logs with controller signals).
``torque``
    ``motor_torque``: in every 10 s window the sample nearest the torque ceiling (demand map
    and voltage limit at the nominal voltage; kept above 80 % of it, so a torque sensor
    reading 15 % low still shows) against that ceiling capped by the winding
    derate of :class:`~motorace.model.effects.MotorThermal` (a rider asks for full torque at
    least once in 10 s of racing); the winding temperature is logged.

Approximations: rolling resistance at static loads; the rear slip is that of the logged
torque on the nominal tyre (:attr:`Context.rear_slip`, lateral force of the de-biased gyro);
the lean is the steady crown-corrected lean of the measured yaw rate; the rider takes a
steady apex at the lateral limit (a rider a few % off it, or a path tighter than the course
file's smoothed curvature, reads as grip: see ``Cause.resolution``).
"""

from __future__ import annotations

import dataclasses
import functools
from collections import OrderedDict
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray
from scipy.signal import savgol_filter

from motorace.diagnosis.battery import battery_predictions, scaled_battery
from motorace.diagnosis.log import DiagLog
from motorace.diagnosis.prediction import Prediction
from motorace.model.battery import Pack
from motorace.model.chassis import effective_mass, normal_loads
from motorace.model.effects import EFFECTS, MotorThermal
from motorace.model.track import Track
from motorace.model.tyre import tyres_of
from motorace.model.vehicle import Vehicle

__all__ = [
    'CHANNELS',
    'GROUPS',
    'Channel',
    'Context',
    'Prediction',
    'available_groups',
    'predict',
    'scaled_battery',
    'scaled_grip',
]

Array = NDArray[np.float64]
Effects = Mapping[str, float]
_GRIPS = np.linspace(0.5, 1.3, 9)
_TORQUE_WINDOW_S = 10.0
_FULL_TORQUE = 0.8  # a window's best sample above this share of the ceiling: full demand
_LONG_WINDOW_S = 1.5  # smoothing of the road acceleration, measured and predicted
_SLIP_WINDOW_S = 0.5  # s: the logged torque smoothed for the rear slip (its noise is white)
_STEADY_SLIP_WINDOW_S = 1.0  # s: the same for the motor-speed channel's steady slip
_SLIP_YAW_WINDOW_S = 1.5  # s: the de-biased yaw rate smoothed for the slip's lateral force
_STRAIGHT_RATE = 0.01  # rad/s: GPS course rates below this are straights (gyro bias read there)
_SLIP_ROUNDS = 2  # the slip's road speed: κ at the rim speed, then at rim / (1 + κ)
_SLIP_MAX = 0.01  # motor_speed: samples of a larger nominal rear slip are left out
_ERODE_S = 1.0  # driven spans lose this much at each end: the filter reaches over it
_GPS_WINDOW_S = 3.0  # gps_speed: the derivative's window (3 m position noise at 5 Hz)
_MEMO = 256  # forward-model results a Context remembers (see Context.remembered)
_T = TypeVar('_T')


@dataclass(frozen=True, kw_only=True)
class Channel:
    """One compared signal: name, unit, computing group and the log signals it needs."""

    name: str
    unit: str
    group: str
    requires: tuple[str, ...]
    doc: str


CHANNELS: dict[str, Channel] = {
    c.name: c
    for c in (
        Channel(
            name='pack_voltage',
            unit='V',
            group='battery',
            requires=('current_a', 'voltage_v'),
            doc='pack terminal voltage from measured current',
        ),
        Channel(
            name='cell_temperature',
            unit='°C',
            group='battery',
            requires=('current_a', 'temperature_c'),
            doc='cell temperature from measured current',
        ),
        Channel(
            name='acceleration',
            unit='m/s²',
            group='longitudinal',
            requires=('motor_speed_rad_s', 'torque_nm'),
            doc='road acceleration from measured motor torque',
        ),
        Channel(
            name='motor_speed',
            unit='rad/s',
            group='speed',
            requires=('motor_speed_rad_s', 'gps_speed_mps'),
            doc='motor speed from GPS speed (rolling radius, GPS latency)',
        ),
        Channel(
            name='gps_speed',
            unit='m/s',
            group='gps',
            requires=('gps_ve_mps', 'gps_vn_mps', 'east_m', 'north_m'),
            doc='GPS velocity against the rate of the GPS positions, along the track',
        ),
        Channel(
            name='lateral_acceleration',
            unit='m/s²',
            group='imu',
            requires=('imu_ay_mps2', 'imu_wy_radps', 'imu_wz_radps', 'imu_alpha_x_radps2'),
            doc='IMU lateral acceleration from speed and yaw rate',
        ),
        Channel(
            name='apex_lateral',
            unit='m/s²',
            group='grip',
            requires=('gps_speed_mps',),
            doc='apex lateral acceleration against the GGV limit',
        ),
        Channel(
            name='motor_ud',
            unit='V',
            group='motor',
            requires=('id_a', 'iq_a', 'ud_v', 'motor_speed_rad_s'),
            doc='controller d-axis voltage from the dq currents and speed (5.1)',
        ),
        Channel(
            name='motor_uq',
            unit='V',
            group='motor',
            requires=('id_a', 'iq_a', 'uq_v', 'motor_speed_rad_s'),
            doc='controller q-axis voltage from the dq currents and speed (5.2)',
        ),
        Channel(
            name='motor_torque',
            unit='N·m',
            group='torque',
            requires=('torque_nm', 'motor_speed_rad_s', 'motor_temperature_c'),
            doc='full-demand motor torque against the demand map and derate',
        ),
    )
}


def _filled(x: Array, value: float = 0.0) -> Array:
    return np.where(np.isfinite(x), x, value)


def _bridged(x: Array) -> Array:
    """Missing samples linearly interpolated between their neighbours (0 if none)."""
    ok = np.isfinite(x)
    if not ok.any():
        return np.zeros(x.shape)
    return np.interp(np.arange(x.size), np.flatnonzero(ok), x[ok])


def _smooth_derivative(x: Array, dt: float, window_s: float) -> Array:
    """Savitzky–Golay derivative; NaN wherever the window touches a missing sample."""
    n = max(5, round(window_s / dt) | 1)
    if x.size < n:
        return np.full(x.shape, np.nan)
    filled = np.interp(np.arange(x.size), np.flatnonzero(np.isfinite(x)), x[np.isfinite(x)])
    d = savgol_filter(filled, n, 2, deriv=1, delta=dt, mode='nearest')
    bad = np.convolve((~np.isfinite(x)).astype(float), np.ones(n), mode='same') > 0
    return np.where(bad, np.nan, d)


def _eroded(mask: NDArray[np.bool_], half: int) -> NDArray[np.bool_]:
    """``mask`` shrunk by ``half`` samples at both ends of every run."""
    if half < 1:
        return mask
    from scipy.ndimage import binary_erosion

    return binary_erosion(mask, np.ones(2 * half + 1, dtype=bool), border_value=0)


def _smooth(x: Array, dt: float, window_s: float) -> Array:
    n = max(5, round(window_s / dt) | 1)
    ok = np.isfinite(x)
    if x.size < n or ok.sum() < 2:
        return x
    filled = np.interp(np.arange(x.size), np.flatnonzero(ok), x[ok])
    return np.where(ok, savgol_filter(filled, n, 2, mode='nearest'), np.nan)


def scaled_grip(vehicle: Vehicle, grip: float) -> Vehicle:
    """The vehicle with both tyres' lateral friction λμy scaled by ``grip``."""
    t = vehicle.tyres
    tyres = dataclasses.replace(
        t, lambda_mu_y_front=t.lambda_mu_y_front * grip, lambda_mu_y_rear=t.lambda_mu_y_rear * grip
    )
    return dataclasses.replace(vehicle, tyres=tyres)


class Context:
    """A vehicle and a log, with the effect-independent tables computed once.

    Parameters
    ----------
    vehicle
        The nominal vehicle.
    log
        The measured log.
    track
        The course ridden (gradient, wind bearing, lap position), or None.
    fit
        Samples the start states a log leaves unknown are fitted on (the fit part of the
        split; default: all).
    """

    def __init__(
        self,
        vehicle: Vehicle,
        log: DiagLog,
        track: Track | None = None,
        fit: NDArray[np.bool_] | None = None,
    ) -> None:
        self.vehicle = vehicle
        self.log = log
        self.track = track
        self.fit = np.ones(log.t_s.size, dtype=bool) if fit is None else fit
        self.committed: Mapping[str, float] = {}
        """Effects of the model the diagnosis has accepted so far (sets the thermal SOC)."""
        self._memo: OrderedDict[Hashable, Any] = OrderedDict()

    def remembered(self, key: Hashable, compute: Callable[[], _T]) -> _T:
        """``compute()``, remembered under ``key`` (the :data:`_MEMO` most recent keys).

        A diagnosis asks the forward models again and again for effects they have seen (a
        candidate's fitted value and its score, the base of every candidate of a round, a
        voltage-only cause's unchanged thermal chain); ``key`` must hold every input of
        ``compute`` that can change over the context's life.
        """
        if key in self._memo:
            self._memo.move_to_end(key)
            return self._memo[key]
        value = compute()
        self._memo[key] = value
        if len(self._memo) > _MEMO:
            self._memo.popitem(last=False)
        return value

    @functools.cached_property
    def current(self) -> Array:
        """Logged pack current (discharge positive), gaps bridged."""
        return _bridged(self.log['current_a'])

    @functools.cached_property
    def current_sq(self) -> Array:
        """Logged mean square current over each grid step, gaps bridged."""
        return _bridged(self.log['current_sq_a2'])

    @functools.cached_property
    def temperature(self) -> Array:
        """Logged cell temperature (NaN where not logged)."""
        log = self.log
        return log['temperature_c'] if log.has('temperature_c') else np.full(log.t_s.size, np.nan)

    @functools.cached_property
    def speed_for_cooling(self) -> Array | float:
        """GPS road speed that drives the battery's cooling duct (0 without GPS)."""
        log = self.log
        return _filled(log['gps_speed_mps']) if log.has('gps_speed_mps') else 0.0

    def reference_start(self) -> tuple[float, float]:
        """Start SOC and hysteresis state the accepted model (:attr:`committed`) reads.

        From the log's voltage; the thermal chain's start state: it changes only when the
        diagnosis accepts a cause, never while a candidate is fitted, so a voltage-only
        cause cannot move the temperature prediction it is scored against.
        """
        from motorace.diagnosis.battery import reference_start

        return reference_start(self, self.committed)

    @functools.cached_property
    def pack(self) -> Pack:
        """The nominal RC-1 pack with hysteresis and entropic heat."""
        return Pack.from_vehicle(self.vehicle)

    @functools.cached_property
    def drive(self):
        """The vehicle's drive map."""
        from motorace.model.powertrain import build_drive_map

        return build_drive_map(self.vehicle)

    @functools.cached_property
    def grip_table(self) -> tuple[Array, Array]:
        """``(speeds, ay_max[grip, speed])`` of the GGV over :data:`_GRIPS`."""
        from motorace.model.ggv import build_ggv

        tables = [build_ggv(scaled_grip(self.vehicle, g)) for g in _GRIPS]
        return tables[0].speeds_mps, np.array([t.ay_max_mps2 for t in tables])

    @functools.cached_property
    def wheel_speed(self) -> Array:
        """Nominal road speed from the motor speed, ``ω r / (G (1 + κ))`` (:attr:`rear_slip`)."""
        return self._rim_speed / (1.0 + self.rear_slip)

    @functools.cached_property
    def _rim_speed(self) -> Array:
        """The rear rim's speed ``ω r / G`` (the road speed plus the slip)."""
        v = self.vehicle
        return (
            np.abs(self.log['motor_speed_rad_s'])
            * v.tyres.rear_rolling_radius_m
            / v.driveline.gear_ratio
        )

    @functools.cached_property
    def rear_slip(self) -> Array:
        """Nominal rear slip κ of the road speed: the lateral force of :attr:`_slip_yaw_rate`.

        The logged torque smoothed over :data:`_SLIP_WINDOW_S` (see :meth:`_slip`). The road
        acceleration differentiates ``rim / (1 + κ)``: a gyro bias in κ reads as acceleration.
        """
        return self._slip(self._slip_yaw_rate if self._has_gyro else None, _SLIP_WINDOW_S)

    @functools.cached_property
    def steady_slip(self) -> Array:
        """Rear slip κ of the ``motor_speed`` channel: the smoothed :attr:`yaw_rate`, 1 s torque.

        That channel compares speed scales (κ < :data:`_SLIP_MAX` only): the smoother
        estimate of a steady turn, whose residual the speed-scale causes' fits were sized on.
        """
        yaw = _filled(self.yaw_rate) if self._has_gyro else None
        return self._slip(yaw, _STEADY_SLIP_WINDOW_S)

    @property
    def _has_gyro(self) -> bool:
        return self.log.has('imu_wy_radps', 'imu_wz_radps')

    def _slip(self, yaw_rate: Array | None, torque_window_s: float) -> Array:
        """Rear slip κ of the logged drive force (:func:`~motorace.model.ggv.rear_slip`).

        At the rim speed and the steady lean of ``yaw_rate`` (upright without a gyro); the
        front rolls free, so the drive force is the tyres' whole longitudinal force. NaN where
        the torque is.
        """
        from motorace.estimation.roll import kinematic_lean
        from motorace.model.ggv import rear_slip
        from motorace.model.sensors import SensorParams

        rim = _filled(self._rim_speed)
        torque = _smooth(_filled(self.log['torque_nm']), self.log.dt_s, torque_window_s)
        force = self.drive.wheel_force_from_torque(rim, np.maximum(torque, 0.0))  # drive only
        kappa = np.zeros(rim.size)
        for _ in range(_SLIP_ROUNDS):  # the lean and the loads at the road speed rim/(1 + κ)
            v = rim / (1.0 + kappa)
            ay: Array | float = 0.0
            lean: Array | float = 0.0
            if yaw_rate is not None:
                crown, h_cg = SensorParams().crown_radius_m, self.vehicle.chassis.h_cg_m
                ay = v * yaw_rate
                lean = kinematic_lean(v, yaw_rate, crown, h_cg)
            kappa = rear_slip(self.vehicle, v, ay, lean, force)
        return kappa

    @functools.cached_property
    def _slip_yaw_rate(self) -> Array:
        """Yaw rate of the slip's lateral force: :attr:`yaw_rate` of the gyro less its bias.

        The bias of each gyro axis is its median on the straights (GPS course rate below
        :data:`_STRAIGHT_RATE`; none without GPS); smoothed over :data:`_SLIP_YAW_WINDOW_S`.
        A bias of 0.005 rad/s reads as 0.25 m/s² of lateral force at 50 m/s, and the slip's
        rate of change as road acceleration.
        """
        log = self.log
        wy, wz = log['imu_wy_radps'], log['imu_wz_radps']
        if log.has('gps_ve_mps', 'gps_vn_mps'):
            straight = np.abs(self.course_rate) < _STRAIGHT_RATE
            if np.count_nonzero(straight & np.isfinite(wy + wz)) > 10:
                wy = wy - np.nanmedian(wy[straight])
                wz = wz - np.nanmedian(wz[straight])
        rate = _filled(np.sign(wz) * np.hypot(wy, wz))
        return _smooth(rate, log.dt_s, _SLIP_YAW_WINDOW_S)

    @functools.cached_property
    def track_index(self) -> NDArray[np.intp] | None:
        """Nearest course point of every GPS fix (None without a track or GPS)."""
        log, track = self.log, self.track
        if track is None or not log.has('lat_deg', 'lon_deg'):
            return None
        from scipy.spatial import cKDTree

        from motorace.model.track import azimuthal_equidistant

        lat, lon = _bridged(log['lat_deg']), _bridged(log['lon_deg'])
        east, north = azimuthal_equidistant(lat, lon, track.centre_lat_deg, track.centre_lon_deg)
        _, idx = cKDTree(np.column_stack((track.east_m, track.north_m))).query(
            np.column_stack((east, north))
        )
        return idx

    @functools.cached_property
    def lap_position(self) -> Array | None:
        """Distance along the course of every grid sample, m (None without a track or GPS)."""
        track, idx = self.track, self.track_index
        return None if track is None or idx is None else np.asarray(track.s_m, dtype=float)[idx]

    @functools.cached_property
    def gradients(self) -> tuple[Array, Array]:
        """Course-file gradient and the reference profile of ``road_gradient`` along the log."""
        track, idx, n = self.track, self.track_index, self.log.t_s.size
        if track is None or idx is None:
            return np.zeros(n), np.zeros(n)
        from motorace.model.effects import reference_gradient

        return track.gradient[idx], reference_gradient(track)[idx]

    @functools.cached_property
    def wind_cosine(self) -> Array:
        """``cos(heading − wind bearing)``: the headwind share of a wind from the start line.

        The bearing is the course's start direction (``wind_from_deg``) with a track, else
        the GPS course of the first sample above 5 m/s; the heading is the GPS course.
        """
        log = self.log
        if not log.has('gps_ve_mps', 'gps_vn_mps'):
            return np.ones(log.t_s.size)
        ve, vn = _bridged(log['gps_ve_mps']), _bridged(log['gps_vn_mps'])
        heading = np.arctan2(ve, vn)
        if self.track is not None:
            from motorace.model.effects import wind_from_deg

            source = np.radians(wind_from_deg(self.track))
        else:
            moving = np.flatnonzero(np.hypot(ve, vn) > 5.0)
            source = heading[moving[0]] if moving.size else 0.0
        return np.cos(heading - source)

    @functools.cached_property
    def resistances(self) -> tuple[Array, Array, float]:
        """Rolling resistance (N), drive force of the measured torque (N), and m_eq."""
        v = _filled(self.wheel_speed)
        front, rear = tyres_of(self.vehicle.tyres)
        fz_f, fz_r = normal_loads(self.vehicle, v, 0.0, 0.0)
        frr = front.rolling_resistance(v, np.maximum(fz_f, 0.0)) + rear.rolling_resistance(
            v, np.maximum(fz_r, 0.0)
        )
        torque = _filled(self.log['torque_nm'])
        force = self.drive.wheel_force_from_torque(v, torque)
        return frr, force, float(effective_mass(self.vehicle))

    @functools.cached_property
    def traction_limited(self) -> NDArray[np.bool_]:
        """Samples whose drive force is within 5 % of the GGV traction limit X_max(v, a_y).

        There the tyre (or a wheelie) and not the motor sets the acceleration, and the
        logged motor torque says little about the force at the road.
        """
        from motorace.model.ggv import build_ggv

        ggv = build_ggv(self.vehicle)
        v = np.clip(_filled(self.wheel_speed), 0.0, ggv.speeds_mps[-1])
        if self.log.has('imu_wy_radps', 'imu_wz_radps'):
            ay = np.abs(_filled(v * self.yaw_rate))
        else:
            ay = np.zeros(v.size)
        ay = np.minimum(ay, 0.999 * ggv.ay_max(v))
        x_max = self.vehicle.chassis.mass_kg * ggv.ax_max(v, ay)
        return self.resistances[1] >= 0.95 * x_max

    @functools.cached_property
    def course_rate(self) -> Array:
        """Yaw rate of the GPS course (velocity bearing), rad/s; NaN below 3 m/s."""
        log = self.log
        ve, vn = log['gps_ve_mps'], log['gps_vn_mps']
        heading = np.unwrap(_filled(np.arctan2(ve, vn)))
        rate = -_smooth_derivative(np.where(np.isfinite(ve + vn), heading, np.nan), log.dt_s, 1.5)
        return np.where(np.hypot(ve, vn) > 3.0, rate, np.nan)

    @functools.cached_property
    def yaw_rate(self) -> Array:
        """Yaw rate of the leaning bike, ``sign(ω_z) · |(ω_y, ω_z)|`` (roll rate excluded)."""
        log = self.log
        wy, wz = log['imu_wy_radps'], log['imu_wz_radps']
        return _smooth(np.sign(wz) * np.hypot(wy, wz), log.dt_s, 0.5)


def _road_acceleration(ctx: Context, scale: float) -> tuple[Array, Array]:
    """Road speed ``ω r / G`` times ``scale`` and its smoothed derivative on driven spans."""
    log = ctx.log
    v = ctx.wheel_speed * scale
    measured = _smooth_derivative(v, log.dt_s, _LONG_WINDOW_S)
    torque = log['torque_nm']
    driven = (torque > 0.05 * np.nanmax(np.abs(torque))) & (v > 5.0) & ~ctx.traction_limited
    driven = _eroded(driven, round(_ERODE_S / log.dt_s))
    return v, np.where(driven, measured, np.nan)


def _longitudinal(ctx: Context, eff: Effects) -> dict[str, Prediction]:
    log, veh = ctx.log, ctx.vehicle
    radius = eff['rolling_radius']
    scale = radius / eff['motor_speed_gain']
    v, measured = ctx.remembered(
        ('road-acceleration', scale), functools.partial(_road_acceleration, ctx, scale)
    )  # the measured side moves only with the radius and the speed sensor
    frr, force, m_eq = ctx.resistances
    if eff['torque_gain'] != 1.0:  # the true torque is the logged one over the gain
        torque = _filled(log['torque_nm']) / eff['torque_gain']
        force = ctx.drive.wheel_force_from_torque(_filled(ctx.wheel_speed), torque)
    a = veh.aero
    air = _filled(v) + eff['headwind_mps'] * ctx.wind_cosine
    drag = 0.5 * a.air_density_kgpm3 * (a.cd_a_m2 + a.winglet_cd_a_m2) * eff['aero_drag']
    course, reference = ctx.gradients
    grade = course + eff['road_gradient'] * reference
    gravity = veh.chassis.mass_kg * veh.chassis.gravity_mps2 * grade
    balance = (force / radius - drag * air * np.abs(air) - frr - gravity) / m_eq
    predicted = _smooth(balance, log.dt_s, _LONG_WINDOW_S)  # as the measured derivative
    return {'acceleration': Prediction(measured=measured, predicted=predicted)}


def _gps_at_truth_time(log: DiagLog, latency_s: float) -> Array:
    """GPS speed of the instant each grid time measured: the fix stamped ``latency`` later.

    NaN where that instant falls in a GPS gap (a dropout is never bridged).
    """
    gps = log['gps_speed_mps']
    ok = np.isfinite(gps)
    if ok.sum() < 2:
        return np.full(gps.shape, np.nan)
    t = log.t_s + latency_s
    shifted = np.interp(t, log.t_s[ok], gps[ok], np.nan, np.nan)
    inside = np.interp(t, log.t_s, ok.astype(float), 0.0, 0.0) > 0.999
    return np.where(inside, shifted, np.nan)


def _speed(ctx: Context, eff: Effects) -> dict[str, Prediction]:
    log, veh = ctx.log, ctx.vehicle
    shifted = _gps_at_truth_time(log, eff['gps_latency_s']) / eff['gps_speed_gain']
    gain = veh.driveline.gear_ratio / (veh.tyres.rear_rolling_radius_m * eff['rolling_radius'])
    gain *= eff['motor_speed_gain']
    grip = ctx.steady_slip < _SLIP_MAX  # where the slip would dominate the residual: left out
    measured = np.where(grip, np.abs(log['motor_speed_rad_s']), np.nan)
    predicted = np.where(shifted > 3.0, shifted * gain * (1.0 + ctx.steady_slip), np.nan)
    return {'motor_speed': Prediction(measured=measured, predicted=predicted)}


def _gps(ctx: Context, eff: Effects) -> dict[str, Prediction]:
    """GPS velocity along the track against ``gps_speed_gain`` × the rate of the positions.

    Each axis: the Savitzky–Golay derivative over :data:`_GPS_WINDOW_S` of the position and
    of the integrated velocity (one filter for both: a derivative of positions is not a
    smoothing of velocities, and differs from it by ~1 % where the speed peaks); both
    projected on the direction of the filtered velocity, above 10 m/s.
    """

    def along() -> tuple[Array, Array]:
        log, dt = ctx.log, ctx.log.dt_s
        pos = [_smooth_derivative(log[k], dt, _GPS_WINDOW_S) for k in ('east_m', 'north_m')]
        vel = [
            _smooth_derivative(
                np.where(np.isfinite(log[k]), np.cumsum(_bridged(log[k])) * dt, np.nan),
                dt,
                _GPS_WINDOW_S,
            )
            for k in ('gps_ve_mps', 'gps_vn_mps')
        ]
        speed = np.hypot(*vel)
        unit = [np.divide(v, speed, out=np.zeros_like(v), where=speed > 0.0) for v in vel]
        measured = vel[0] * unit[0] + vel[1] * unit[1]
        return np.where(speed > 10.0, measured, np.nan), pos[0] * unit[0] + pos[1] * unit[1]

    measured, rate = ctx.remembered('gps-along-track', along)
    return {'gps_speed': Prediction(measured=measured, predicted=eff['gps_speed_gain'] * rate)}


def _road_speed(ctx: Context, eff: Effects) -> Array:
    """Road speed: the wheel speed when the motor speed is logged, else the GPS speed."""
    log = ctx.log
    if log.has('motor_speed_rad_s'):
        return ctx.wheel_speed * eff['rolling_radius'] / eff['motor_speed_gain']
    return _gps_at_truth_time(log, eff['gps_latency_s']) / eff['gps_speed_gain']


def _imu(ctx: Context, eff: Effects) -> dict[str, Prediction]:
    """Body-frame lateral specific force at the IMU (REP-103, the bike leaning).

    At the CoG ``f_y = a cos φ + g sin φ`` with ``a = v ψ̇`` and the crown-corrected steady
    lean φ (4.26); an IMU ``e`` higher than the parameters say adds
    ``e (ω_y ω_z − α_x)`` (``α × r + ω × (ω × r)`` with ``r = e ẑ``). The accelerometer's
    constant bias is a nuisance: the mean residual is removed.
    """
    from motorace.estimation.roll import kinematic_lean
    from motorace.model.sensors import SensorParams

    log, veh = ctx.log, ctx.vehicle
    v = _road_speed(ctx, eff)
    rate = ctx.yaw_rate
    g = veh.chassis.gravity_mps2
    phi = kinematic_lean(
        _filled(v), _filled(rate), SensorParams().crown_radius_m, veh.chassis.h_cg_m
    )
    f_cog = v * rate * np.cos(phi) + g * np.sin(phi)
    alpha = log['imu_alpha_x_radps2']
    lever = eff['imu_lever_arm_m'] * (log['imu_wy_radps'] * log['imu_wz_radps'] - alpha)
    measured = np.where(v > 5.0, log['imu_ay_mps2'], np.nan)
    predicted = f_cog + lever
    both = np.isfinite(measured) & np.isfinite(predicted)
    bias = float(np.mean(measured[both] - predicted[both])) if both.any() else 0.0
    return {'lateral_acceleration': Prediction(measured=measured, predicted=predicted + bias)}


def _apexes(ay: Array, limit: Array, ax: Array, dt: float) -> NDArray[np.bool_]:
    """Local maxima of |a_y| within ±1 s above half the nominal limit, not under power.

    An apex taken while accelerating harder than 2 m/s² or braking harder than 8 m/s² is
    on the combined (GGV) envelope, not at the pure-lateral limit, and is left out.
    """
    from scipy.ndimage import maximum_filter1d

    mag = _filled(np.abs(ay), -1.0)
    size = max(3, round(2.0 / dt) | 1)
    peak = maximum_filter1d(mag, size=size, mode='nearest')
    steady = (ax < 2.0) & (ax > -8.0)
    return (mag == peak) & (mag > 0.5 * _filled(limit, np.inf)) & steady


def _grip(ctx: Context, eff: Effects) -> dict[str, Prediction]:
    """Apex lateral acceleration ``v ψ̇`` against ``a_y,max(v)`` at grip scale λ."""
    log = ctx.log
    speeds, table = ctx.grip_table
    road = _road_speed(ctx, eff)
    v = np.clip(_filled(road), 0.0, speeds[-1])
    g = float(np.clip(eff['tyre_grip'], _GRIPS[0], _GRIPS[-1]))
    k = min(int(np.searchsorted(_GRIPS, g, side='right')) - 1, _GRIPS.size - 2)
    w = (g - _GRIPS[k]) / (_GRIPS[k + 1] - _GRIPS[k])
    row = table[k] * (1.0 - w) + table[k + 1] * w
    limit = np.interp(v, speeds, row)
    nominal = np.interp(v, speeds, table[int(np.argmin(np.abs(_GRIPS - 1.0)))])
    rate = np.abs(ctx.yaw_rate) if log.has('imu_wy_radps', 'imu_wz_radps') else ctx.course_rate
    ay = road * np.abs(rate)
    ax = _smooth_derivative(road, log.dt_s, 1.0)
    apex = _apexes(ay, nominal, _filled(ax, np.inf), log.dt_s)
    return {
        'apex_lateral': Prediction(
            measured=np.where(apex, np.abs(ay), np.nan), predicted=np.where(apex, limit, np.nan)
        )
    }


def _torque(ctx: Context, eff: Effects) -> dict[str, Prediction]:
    """Per 10 s window, the sample nearest full torque: its torque vs the derated ceiling."""
    log = ctx.log
    fast = ctx.drive.fast
    ceiling = np.interp(_filled(ctx.wheel_speed), fast.v_mps, fast.t_max_nm, right=0.0)
    ratio = np.where(ceiling > 1.0, log['torque_nm'] / np.maximum(ceiling, 1.0), np.nan)
    width = max(2, round(_TORQUE_WINDOW_S / log.dt_s))
    n = ratio.size // width * width
    blocks = _filled(ratio[:n], -np.inf).reshape(-1, width)
    k = np.arange(0, n, width) + np.argmax(blocks, axis=1)
    hot = log['motor_temperature_c'][k] > EFFECTS['motor_derate_c'].low
    keep = np.isfinite(ratio[k]) & ((ratio[k] > _FULL_TORQUE) | (hot & (ratio[k] > 0.1)))
    thermal = MotorThermal()
    excess = (log['motor_temperature_c'][k] - eff['motor_derate_c']) / thermal.derate_band_k
    frac = np.clip(1.0 - excess, thermal.min_torque_fraction, 1.0)
    peak = max(ctx.vehicle.motor.demand_torque_nm)
    cap = np.where(excess > 0.0, peak * frac, np.inf)
    measured = np.full(ratio.size, np.nan)
    predicted = np.full(ratio.size, np.nan)
    measured[k[keep]] = log['torque_nm'][k[keep]]
    predicted[k[keep]] = eff['torque_gain'] * np.minimum(ceiling[k], cap)[keep]
    return {'motor_torque': Prediction(measured=measured, predicted=predicted)}


def _motor(ctx: Context, eff: Effects) -> dict[str, Prediction]:
    """Dq voltages (5.1–5.2) from the logged currents and speed; Rs at the winding (5.11)."""
    from motorace.model.motor import stator_resistance_ohm, stator_voltage_v

    log, motor = ctx.log, ctx.vehicle.motor
    t_w = log['motor_temperature_c'] if log.has('motor_temperature_c') else 20.0
    r_s = stator_resistance_ohm(motor, _filled(np.asarray(t_w, dtype=float), 20.0))
    omega_e = motor.pole_pairs * log['motor_speed_rad_s']
    v_d, v_q = stator_voltage_v(motor, log['id_a'], log['iq_a'], omega_e, r_s)
    spinning = np.abs(omega_e) > 50.0
    return {
        'motor_ud': Prediction(measured=np.where(spinning, log['ud_v'], np.nan), predicted=v_d),
        'motor_uq': Prediction(measured=np.where(spinning, log['uq_v'], np.nan), predicted=v_q),
    }


GROUPS: dict[str, Callable[[Context, Effects], dict[str, Prediction]]] = {
    'battery': battery_predictions,
    'longitudinal': _longitudinal,
    'speed': _speed,
    'gps': _gps,
    'imu': _imu,
    'grip': _grip,
    'torque': _torque,
    'motor': _motor,
}
"""Channel group -> forward model ``(context, effects) -> {channel: Prediction}``."""


def available_groups(log: DiagLog) -> list[str]:
    """Groups with at least one channel whose required signals are all in the log."""
    return [
        g for g in GROUPS if any(log.has(*c.requires) for c in CHANNELS.values() if c.group == g)
    ]


def predict(ctx: Context, eff: Effects, groups: list[str] | None = None) -> dict[str, Prediction]:
    """Predictions of the channels of ``groups`` the log supports (default: all it supports)."""
    usable = available_groups(ctx.log)
    out: dict[str, Prediction] = {}
    committed = tuple(sorted(ctx.committed.items()))  # the thermal chain's start SOC
    for group in usable if groups is None else [g for g in groups if g in usable]:
        key = ('predict', group, tuple(sorted(eff.items())), committed)
        preds = ctx.remembered(key, functools.partial(GROUPS[group], ctx, eff))
        for name, pred in preds.items():
            if ctx.log.has(*CHANNELS[name].requires):
                out[name] = pred
    return out
