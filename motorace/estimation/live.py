"""Message-by-message estimation as the telemetry and battery nodes run it, without ROS.

:class:`TelemetryCore` chains :class:`~motorace.estimation.imu.ImuToCog`,
:class:`~motorace.estimation.roll.RollEstimator` and
:class:`~motorace.estimation.trackpos.TrackPosition` the way the ``telemetry`` node's
callbacks do (IMU → CoG → lean EKF; GPS speed into the lean and track filters; motor speed
and torque as road speed, the rear slip taken out
(:class:`~motorace.estimation.wheel.WheelOdometry`); fixes map-matched into
``/lap/progress``). :class:`BatteryCore` is the
``battery_estimator`` callback on :class:`~motorace.estimation.battery_ekf.BatteryEKF`
(previous current held over the interval, a longer gap than ``dropout_after_s`` is a current
dropout, start SOC from the first voltage read through the R0 drop at its current). Both take
plain values (int ns, SI, REP-103 ``base_link``, ENU track plane) and return plain dicts; the
nodes run them in their callbacks and the offline replay (:mod:`motorace.replay.stages`)
over a bag, so both publish the same fields from the same code.

Robustness (the same in the nodes and the replay): every input passes its range gate
(:class:`~motorace.estimation.gates.InputGates` from the vehicle) first; a sample outside
it raises :class:`~motorace.estimation.gates.RejectedError` and touches no filter. After
every step the filter state is checked against its physical box
(:class:`~motorace.estimation.kalman.StateBox`); a non-finite or impossible state (or an
output that would be non-finite, time running backwards by more than
:data:`BACKWARDS_S`, or a track-filter prediction longer than :data:`TRACK_GAP_S`)
re-initialises that filter from the next good sample, is counted in
:attr:`FaultLog.counts` and the output is withheld (``None``).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from motorace.estimation.battery_ekf import (
    HYS,
    IRC,
    RHO,
    SOC,
    STATE_BOX,
    TEMP,
    BatteryEKF,
    BatteryEstimate,
)
from motorace.estimation.gates import InputGates
from motorace.estimation.imu import ImuToCog
from motorace.estimation.kalman import StateBox
from motorace.estimation.roll import BQ, BR, PITCH, ROLL, RollEstimator, RollState
from motorace.estimation.trackpos import CoursePath, TrackPosition, TrackPosState
from motorace.estimation.wheel import WheelOdometry
from motorace.model.atmosphere import Conditions
from motorace.model.battery import Pack, PackState
from motorace.model.powertrain import peak_torque_nm
from motorace.model.sensors import SensorParams
from motorace.model.track import Track
from motorace.model.vehicle import Vehicle
from motorace.units import NS_PER_S

__all__ = [
    'BACKWARDS_S',
    'ESTIMATE_FIELDS',
    'ESTIMATE_PERIOD_S',
    'NUMERIC_FAILURES',
    'PREDICTION_FIELDS',
    'PROGRESS_FIELDS',
    'TRACK_GAP_S',
    'BatteryCore',
    'CogChunks',
    'FaultLog',
    'PredictorCore',
    'TelemetryCore',
    'finite_values',
]

ESTIMATE_FIELDS = (
    'soc',
    'soc_std',
    'cell_temp_c',
    'cell_temp_std_c',
    'resistance_factor',
    'resistance_factor_std',
    'rc_current_a',
    'hysteresis',
)
"""The ``/battery/estimate`` fields (of :meth:`BatteryCore.measured`; then ``stamp_s``)."""
#: Sim time between two ``/battery/estimate`` messages [s] (the planner's learning).
ESTIMATE_PERIOD_S = 0.2
PROGRESS_FIELDS = (
    'lap',
    'distance_m',
    'distance_std_m',
    'speed_mps',
    'speed_std_mps',
    'lap_fraction',
    'lap_time_s',
    'stamp_s',
)
"""Fields of ``/lap/progress`` (labelled ``Float64MultiArray``), in order."""
PREDICTION_FIELDS = (
    'lap_time_s',
    'delta_to_plan_s',
    'energy_kwh',
    'delta_energy_kwh',
    'end_soc',
    'peak_temp_c',
    'delta_peak_temp_c',
    'plan_lap_time_s',
    'plan_elapsed_s',
    'elapsed_s',
    'distance_m',
    'stamp_s',
)
"""Fields of ``/lap/prediction`` (labelled ``Float64MultiArray``), in order."""
_S, _V = 0, 1  # TrackPosition state indices
BACKWARDS_S = 1.0
"""A sample this much older than the filter state means time restarted: re-initialise."""
TRACK_GAP_S = 60.0
"""A track input this much newer than the track filter re-initialises it instead of
predicting: its distance (and the lap crossings counted on the way) would be a guess, and a
far-future stamp would count millions of phantom laps (the box's distance variance limit
is reached after about 70 s at any rate)."""
NUMERIC_FAILURES = (ArithmeticError, ValueError, np.linalg.LinAlgError)
"""What a filter step on a broken state raises; the filter re-initialises instead."""
OPTIONAL_NAN = frozenset({'lap_time_s'})
"""Output fields that are NaN by contract when unknown (``lap_time_s`` before a crossing)."""


@dataclass
class FaultLog:
    """Filter re-initialisations of a core: count per filter and the last reason."""

    counts: Counter[str] = field(default_factory=Counter)
    last: str = ''

    def record(self, name: str, why: str) -> None:
        """Count a re-initialisation of filter ``name`` because of ``why``."""
        self.counts[name] += 1
        self.last = f'{name}: {why}'

    @property
    def total(self) -> int:
        """Re-initialisations so far, over every filter."""
        return sum(self.counts.values())


def finite_values(values: Mapping[str, Any], optional: frozenset[str] = OPTIONAL_NAN) -> str:
    """The first non-finite field of an output dict (arrays too), or ``''`` if all are finite.

    Fields in ``optional`` may be NaN (unknown by contract), never ±inf.
    """
    for key, value in values.items():
        if isinstance(value, float | int):  # the common case, without an array
            if not (math.isfinite(value) or (key in optional and math.isnan(value))):
                return key
            continue
        arr = np.asarray(value)
        if arr.dtype.kind not in 'fiu':
            continue
        if key in optional and arr.size == 1 and math.isnan(float(arr)):
            continue
        if not np.isfinite(arr).all():
            return key
    return ''


def _roll_box(v_max: float) -> StateBox:
    return StateBox(
        names=('roll', 'pitch', 'speed', 'roll-rate bias', 'pitch-rate bias', 'yaw-rate bias'),
        lower=(-1.5, -1.0, -0.2 * v_max, -1.0, -1.0, -1.0),
        upper=(1.5, 1.0, 1.2 * v_max, 1.0, 1.0, 1.0),
        max_var=(10.0, 10.0, 1e4, 1.0, 1.0, 1.0),
    )


def _track_box(v_max: float) -> StateBox:
    return StateBox(
        names=('distance', 'speed', 'acceleration', 'wheel scale'),
        lower=(-1e3, -1.0, -200.0, 0.2),
        upper=(1e9, 1.2 * v_max, 200.0, 5.0),
        max_var=(1e10, 1e4, 1e6, 10.0),
    )


def _course_rate(gyro_radps: np.ndarray, x: np.ndarray) -> float:
    """Course rate ψ̇ = (q sin φ + r cos φ) / cos θ of bias-corrected CoG rates (roll EKF)."""
    q, r = gyro_radps[1] - x[BQ], gyro_radps[2] - x[BR]
    phi, theta = x[ROLL], x[PITCH]
    return float((q * math.sin(phi) + r * math.cos(phi)) / math.cos(theta))


class CogChunks:
    """Whole-array ``ImuToCog.transform`` over consecutive chunks, continuous across them.

    The last ``window − 1`` samples are held as context, so every sample is output once with
    a full derivative window on both sides (the live :meth:`ImuToCog.step` result).
    """

    def __init__(self, core: TelemetryCore) -> None:
        self.cog = core.cog
        self.half = core.cog.window // 2
        self._t = np.empty(0)
        self._g = np.empty((0, 3))
        self._a = np.empty((0, 3))
        self._done = -np.inf

    def push(self, t_s: np.ndarray, gyro: np.ndarray, accel: np.ndarray, final: bool) -> Any:
        """CoG samples ready after these IMU samples: ``(t_s, gyro, accel, accel_std)``."""
        t = np.concatenate([self._t, t_s])
        g = np.concatenate([self._g, gyro])
        a = np.concatenate([self._a, accel])
        if not len(t):
            return t, g, a, g
        out = self.cog.transform(t, g, a)
        last = len(t) if final else max(len(t) - self.half, 0)
        sel = np.flatnonzero(t[:last] > self._done)
        sel = sel[np.isfinite(out.angular_accel_radps2[sel]).all(axis=1)]
        if len(sel):
            self._done = t[sel[-1]]
        keep = max(len(t) - (self.cog.window - 1) - self.half, 0)
        self._t, self._g, self._a = t[keep:], g[keep:], a[keep:]
        return t[sel], out.gyro_radps[sel], out.accel_mps2[sel], out.accel_std_mps2[sel]


class TelemetryCore:
    """IMU-to-CoG, lean EKF and track position fed one sample at a time.

    Parameters
    ----------
    sensors
        IMU/GPS rates, mounting and noise (the IMU rate must be the rate of the samples fed).
    vehicle
        CoG height; rear rolling radius, gear ratio, losses and rear tyre (motor speed and
        torque to road speed, :class:`~motorace.estimation.wheel.WheelOdometry`).
    track
        The course to map-match on.
    """

    def __init__(self, sensors: SensorParams, vehicle: Vehicle, track: Track) -> None:
        self.track = track
        self.cog = ImuToCog(sensors.imu)
        self.roll_ekf = RollEstimator(sensors, vehicle.chassis.h_cg_m)
        self.path = CoursePath.from_track(track)
        self.trackpos = TrackPosition(self.path, sensors.gps)
        self.odometry = WheelOdometry.from_vehicle(vehicle)
        self.wheel_m_per_rad = self.odometry.rim_m_per_rad
        self.gyro_std = sensors.imu.gyro_noise_radps
        self.gates = InputGates.from_vehicle(vehicle)
        v_max = self.gates.road_speed_mps.hi
        self.roll_box, self.track_box = _roll_box(v_max), _track_box(v_max)
        self.faults = FaultLog()
        self.buf = self.cog.initial()
        self.roll: RollState | None = None
        self.pos: TrackPosState | None = None
        self.gps_speed: float | None = None
        self.yaw = 0.0
        self.yaw_rate = 0.0
        self.course_rate = 0.0  # ψ̇ of the lean filter's attitude, bias-corrected
        self.rear_slip = 0.0  # κ of the last wheel update

    def imu(self, t_ns: int, gyro: np.ndarray, accel: np.ndarray) -> dict[str, Any] | None:
        """One IMU sample (``imu_link``); the CoG sample with the lean estimate, or None.

        None until the derivative window is full and a first GPS speed has started the lean
        filter, and while a filter re-initialises. The output is the ``/imu/cog`` content
        (``t_ns`` is the CoG sample time). Gated: :class:`RejectedError`.
        """
        gyro = self.gates.gyro_radps.check_all(gyro)
        accel = self.gates.accel_mps2.check_all(accel)
        self.buf, out = self.cog.step(self.buf, t_ns * 1e-9, gyro, accel)
        if out is None:
            return None
        return self.lean(float(out.t_s), out.gyro_radps, out.accel_mps2, out.accel_std_mps2)

    def lean(
        self, t_s: float, gyro_radps: np.ndarray, accel_mps2: np.ndarray, accel_std: np.ndarray
    ) -> dict[str, Any] | None:
        """One CoG sample (from :meth:`imu` or a whole-array ``ImuToCog.transform``)."""
        try:
            return self._lean(t_s, gyro_radps, accel_mps2, accel_std)
        except NUMERIC_FAILURES as exc:
            self._reset_roll(f'{type(exc).__name__}: {exc}')
            return None

    def _lean(
        self, t_s: float, gyro_radps: np.ndarray, accel_mps2: np.ndarray, accel_std: np.ndarray
    ) -> dict[str, Any] | None:
        if self.roll is not None and t_s < self.roll.t_s - BACKWARDS_S:
            self._reset_roll('time went backwards')
        if self.roll is None:
            if self.gps_speed is None:  # the lean filter needs a first speed
                return None
            self.roll = self.roll_ekf.initial(
                t_s, speed_mps=self.gps_speed, speed_std=3.0, gyro=gyro_radps
            )
        else:
            self.roll = self.roll_ekf.step(self.roll, t_s - self.roll.t_s, gyro_radps, accel_mps2)
        fault = self.roll_box.fault(self.roll.filt)
        if fault:
            self._reset_roll(fault)
            return None
        self.yaw_rate = float(gyro_radps[2])
        filt = self.roll.filt
        self.course_rate = _course_rate(gyro_radps, filt.x)
        out = {
            't_ns': round(t_s * NS_PER_S),
            'gyro_radps': gyro_radps,
            'accel_mps2': accel_mps2,
            'accel_std_mps2': accel_std,
            'gyro_std_radps': self.gyro_std,
            'roll_rad': float(filt.x[ROLL]),
            'pitch_rad': float(filt.x[PITCH]),
            'roll_pitch_cov': filt.P[:2, :2],
        }
        # the filter passed its box (finite); a finite sum of the inputs has no NaN/inf term
        sums = float(gyro_radps.sum() + accel_mps2.sum() + accel_std.sum())
        bad = '' if math.isfinite(sums) else finite_values(out, frozenset())
        if bad:  # a CoG sample out of a finite window: restart it (and the lean filter)
            self.buf = self.cog.initial()
            self._reset_roll(f'non-finite {bad}')
            return None
        return out

    def _reset_roll(self, why: str) -> None:
        self.roll = None
        self.faults.record('roll', why)

    def _reset_track(self, why: str) -> None:
        self.pos = None
        self.faults.record('track_position', why)

    def gps_speed_update(self, t_ns: int, speed_mps: float, v_enu: np.ndarray) -> None:
        """GPS ground speed into the lean and track filters; heading above 1 m/s."""
        speed_mps = self.gates.road_speed_mps.check(speed_mps)
        self.gps_speed = speed_mps
        if speed_mps > 1.0 and np.isfinite(v_enu[:2]).all():
            self.yaw = float(math.atan2(v_enu[1], v_enu[0]))
        if self.roll is not None:
            try:
                self.roll, _ = self.roll_ekf.update_gps_speed(self.roll, speed_mps)
                fault = self.roll_box.fault(self.roll.filt)
            except NUMERIC_FAILURES as exc:
                fault = f'{type(exc).__name__}: {exc}'
            if fault:
                self._reset_roll(fault)
        self._track_step(t_ns, self.trackpos.update_gps_speed, speed_mps)

    def wheel_update(self, t_ns: int, motor_speed_radps: float, torque_nm: float) -> None:
        """Motor speed and torque (``/motor/state``) as road speed into the track filter.

        The rim speed ``ω r / G`` less the rear slip of the drive torque at the course rate
        of the last lean estimate (:meth:`WheelOdometry.road_speed`).
        """
        motor_speed_radps = self.gates.motor_speed_radps.check(motor_speed_radps)
        torque_nm = self.gates.motor_torque_nm.check(torque_nm)
        speed, self.rear_slip = self.odometry.road_speed(
            motor_speed_radps, torque_nm, self.course_rate
        )
        self._track_step(t_ns, self.trackpos.update_wheel_speed, speed)

    def _track_step(self, t_ns: int, update: Any, value: float) -> None:
        """Predict the track filter to ``t_ns`` and apply ``update(state, value)``."""
        try:
            if self._predict(t_ns):
                self.pos, _ = update(self.pos, value)
                self._check_track()
        except NUMERIC_FAILURES as exc:
            self._reset_track(f'{type(exc).__name__}: {exc}')

    def fix(self, t_ns: int, east_m: float, north_m: float) -> tuple[dict, dict, str] | None:
        """Map-match a fix (track ENU plane): ``(progress, odometry, status)``, or None.

        ``progress`` has :data:`PROGRESS_FIELDS`; ``odometry`` the ``/vehicle/odom`` values;
        ``status`` is the track filter's update status (``'ok'``, ``'gated'``, ...). None
        when the track filter had to re-initialise (the next fix starts it again).
        """
        east_m = self.gates.plane_m.check(east_m)
        north_m = self.gates.plane_m.check(north_m)
        status = 'ok'
        if self.pos is not None and t_ns * 1e-9 < self.pos.t_s - BACKWARDS_S:
            self._reset_track('time went backwards')
        self._reset_after_gap(t_ns)
        if self.pos is None:
            self.pos = self.trackpos.initial(t_ns * 1e-9, east_m, north_m, self.gps_speed)
        else:
            try:
                if self._predict(t_ns):
                    self.pos, info = self.trackpos.update_gps_position(self.pos, east_m, north_m)
                    status = info.status
            except NUMERIC_FAILURES as exc:
                self._reset_track(f'{type(exc).__name__}: {exc}')
        if self.pos is None or not self._check_track():
            return None
        progress, odom = self._outputs(t_ns, self.pos)
        bad = finite_values(progress) or finite_values(odom, frozenset())
        if bad:
            self._reset_track(f'non-finite {bad}')
            return None
        return progress, odom, status

    def _outputs(self, t_ns: int, pos: TrackPosState) -> tuple[dict, dict]:
        x, std = pos.filt.x, pos.filt.std()
        s_lap = float(self.path.wrap(x[_S] - self.trackpos.opt.s_line_m))
        east, north = self.path.position(x[_S])
        roll, pitch = (0.0, 0.0) if self.roll is None else self.roll.filt.x[[ROLL, PITCH]]
        odom = {
            't_ns': t_ns,
            'east_m': float(east),
            'north_m': float(north),
            'yaw_rad': self.yaw,
            'roll_rad': float(roll),
            'pitch_rad': float(pitch),
            'speed_mps': float(x[_V]),
            'speed_std_mps': float(std[_V]),
            'yaw_rate_radps': self.yaw_rate,
            'position_std_m': float(std[_S]),
        }
        laps = pos.laps
        values = (
            float(len(laps)),
            s_lap,
            float(std[_S]),
            float(x[_V]),
            float(std[_V]),
            s_lap / self.path.length_m,
            t_ns * 1e-9 - laps[-1] if laps else math.nan,
            t_ns * 1e-9,
        )
        return dict(zip(PROGRESS_FIELDS, values, strict=True)), odom

    @property
    def crossings_s(self) -> tuple[float, ...]:
        """Lap-line crossing times so far [s]."""
        return () if self.pos is None else self.pos.laps

    def _predict(self, t_ns: int) -> bool:
        """Predict the track filter to ``t_ns``; False if it has not started (or restarts)."""
        self._reset_after_gap(t_ns)
        if self.pos is None:
            return False
        self.pos = self.trackpos.predict(self.pos, t_ns * 1e-9 - self.pos.t_s)
        return self._check_track()

    def _reset_after_gap(self, t_ns: int) -> None:
        """Re-initialise the track filter if ``t_ns`` is more than :data:`TRACK_GAP_S` ahead."""
        gap_s = t_ns * 1e-9 - self.pos.t_s if self.pos is not None else 0.0
        if gap_s > TRACK_GAP_S:
            self._reset_track(f'time jumped forward {gap_s:.0f} s')

    def _check_track(self) -> bool:
        if self.pos is None:
            return False
        fault = self.track_box.fault(self.pos.filt)
        if fault:
            self._reset_track(fault)
        return self.pos is not None


class BatteryCore:
    """The battery EKF driven by pack measurements (see the module docstring).

    Parameters
    ----------
    vehicle
        The pack (RC-1 + hysteresis + thermal).
    air_temp_c
        Ambient air temperature.
    initial_soc
        Start SOC; < 0: the SOC the first voltage implies at its current
        (:meth:`~motorace.model.battery.Pack.rested_state_for`).
    initial_soc_std
        Start SOC 1σ.
    dropout_after_s
        Longer measurement gaps are a current dropout.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        *,
        air_temp_c: float = 25.0,
        initial_soc: float = -1.0,
        initial_soc_std: float = 0.2,
        dropout_after_s: float = 0.5,
    ) -> None:
        self.pack = Pack.from_vehicle(vehicle)
        self.ekf = BatteryEKF(self.pack)
        self.gates = InputGates.from_vehicle(vehicle)
        self.capacity_ah = vehicle.battery.cell_capacity_ah * vehicle.battery.cells_parallel
        self.air_c = air_temp_c
        self.soc0, self.soc0_std, self.dropout_s = initial_soc, initial_soc_std, dropout_after_s
        self.est: BatteryEstimate | None = None
        self.faults = FaultLog()
        self.t_ns = 0
        self.current_a = 0.0
        self.speed_mps = 0.0
        self.voltage_status: dict[str, int] = {}

    def measured(
        self, t_ns: int, voltage_v: float, current_a: float, temperature_c: float
    ) -> dict[str, float] | None:
        """One pack measurement (current **positive while discharging**); the estimate.

        Returns SOC (clipped to [0, 1], the ``BatteryState.percentage`` range: the filter's
        own state may stray past a full pack by its noise) and cell temperature with their
        1σ, energy remaining ± 1σ [Wh], the resistance factor ρ ± 1σ, the cells' RC current
        and hysteresis (what the planner re-plans with); None when the filter had to
        re-initialise (from the next measurement's voltage). Gated (NaN temperature: not
        measured):
        :class:`RejectedError`.
        """
        g = self.gates
        voltage_v = g.pack_voltage_v.check(voltage_v)
        current_a = g.pack_current_a.check(current_a)
        if not math.isnan(temperature_c):
            temperature_c = g.temperature_c.check(temperature_c)
        if self.est is not None and t_ns < self.t_ns - BACKWARDS_S * NS_PER_S:
            self._reset('time went backwards')
        old_fault = None if self.est is None else STATE_BOX.fault(self.est.filt)
        if old_fault:
            self._reset(old_fault)
        try:
            est = self._step(t_ns, voltage_v, current_a, temperature_c)
        except NUMERIC_FAILURES as exc:  # a numerically hopeless step: start again
            self._reset(f'{type(exc).__name__}: {exc}')
            return None
        fault = STATE_BOX.fault(est.filt)
        out = None if fault else self._outputs(est)
        if out is not None and finite_values(out, frozenset()):
            fault = f'non-finite {finite_values(out, frozenset())}'
        if fault:
            self._reset(fault)
            return None
        return out

    def _step(
        self, t_ns: int, voltage_v: float, current_a: float, temperature_c: float
    ) -> BatteryEstimate:
        """Initialise or predict, then update the estimate; the new estimate."""
        if self.est is None:
            t0 = temperature_c if math.isfinite(temperature_c) else self.air_c
            soc0 = (
                self.soc0
                if self.soc0 >= 0.0 and not self.faults.total
                else self.pack.rested_state_for(voltage_v, current_a, t0).soc
            )
            self.est = self.ekf.initial(soc0, t0, soc_std=self.soc0_std)
        else:
            dt = max(t_ns - self.t_ns, 0) * 1e-9  # a slightly older sample: no predict
            held = self.current_a if dt <= self.dropout_s else math.nan
            self.est = self.ekf.predict(self.est, held, dt, self.air_c, self.speed_mps)
        self.t_ns, self.current_a = t_ns, current_a
        self.est, info = self.ekf.update_voltage(self.est, voltage_v, current_a)
        self.voltage_status[info.status] = self.voltage_status.get(info.status, 0) + 1
        if math.isfinite(temperature_c):
            self.est, _ = self.ekf.update_temperature(self.est, temperature_c)
        return self.est

    def _outputs(self, est: BatteryEstimate) -> dict[str, float]:
        x, P = est.filt.x, est.filt.P
        energy, energy_std = self.ekf.energy_remaining_wh(est)
        return {
            'soc': min(max(float(x[SOC]), 0.0), 1.0),
            'soc_std': float(math.sqrt(P[SOC, SOC])),
            'cell_temp_c': float(x[TEMP]),
            'cell_temp_std_c': float(math.sqrt(P[TEMP, TEMP])),
            'energy_remaining_wh': energy,
            'energy_remaining_std_wh': energy_std,
            'resistance_factor': float(x[RHO]),
            'resistance_factor_std': float(math.sqrt(P[RHO, RHO])),
            'rc_current_a': float(x[IRC]),
            'hysteresis': float(x[HYS]),
        }

    def _reset(self, why: str) -> None:
        """Drop the estimate: the next measurement starts it again from its voltage."""
        self.est = None
        self.faults.record('battery_ekf', why)


class PredictorCore:
    """The ``lap_predictor`` node's core: the active plan, the lap's start, one prediction.

    :meth:`set_plan` takes the plan's per-straight torque limits (``/strategy/torque_limits``;
    the planned lap is simulated once); :meth:`battery` tracks the SOC at the start of the
    lap in progress and its hottest cell since; :meth:`predict` runs
    :class:`~motorace.estimation.lap_predictor.LapPredictor` from the latest
    ``/lap/progress`` fields and pack state and returns the ``/lap/prediction`` fields
    (:data:`PREDICTION_FIELDS`). Before the first lap-line crossing the elapsed time is the
    plan's time to here.

    Parameters
    ----------
    vehicle
        The bike the predictor simulates (the planner's global power cap applied).
    track
        The course.
    initial_soc, initial_cell_temp_c
        Start of the planned lap.
    conditions
        The day's air (:class:`~motorace.model.atmosphere.Conditions`; ``None``: the
        vehicle file's).
    """

    def __init__(
        self,
        vehicle: Vehicle,
        track: Track,
        *,
        initial_soc: float = 1.0,
        initial_cell_temp_c: float = 25.0,
        conditions: Conditions | None = None,
    ) -> None:
        from motorace.model.lapsim import LapOptions, LapSimulator

        self.track = track
        self.sim = LapSimulator(vehicle)
        self.plan_options = LapOptions(
            initial_soc=initial_soc,
            initial_cell_temp_c=initial_cell_temp_c,
            conditions=Conditions() if conditions is None else conditions,
        )
        self.no_limit_nm = peak_torque_nm(vehicle)  # what the motor delivers (tt2018 257.5)
        self.capacity_kwh = self.sim.pack.capacity_wh / 1e3
        self.has_plan = False
        self.lap_start: tuple[float, float, float] | None = None  # lap, SOC, peak temp
        self.predictor = self._predictor(None)
        self.gates = self.predictor.gates

    def _predictor(self, straights: Sequence[tuple[float, float, float]] | None) -> Any:
        from motorace.estimation.lap_predictor import LapPredictor

        torque = None
        if straights is not None:
            s = self.track.s_m
            torque = np.full(s.shape, self.no_limit_nm)
            for start, end, limit in straights:
                torque[(s >= start) & (s < end)] = min(limit, self.no_limit_nm)
        return LapPredictor(
            self.sim.vehicle,
            self.track,
            torque_limit_nm=torque,
            plan_options=self.plan_options,
            simulator=self.sim,
        )

    def set_plan(self, straights: Sequence[tuple[float, float, float]]) -> None:
        """A new plan: its per-point torque caps, its whole lap simulated once."""
        self.predictor = self._predictor(straights)
        self.has_plan = True

    def battery(self, lap: float | None, soc: float, cell_temp_c: float) -> None:
        """One more pack state: SOC at the start of this lap and the hottest cell since."""
        if lap is None:
            return
        if self.lap_start is None or lap != self.lap_start[0]:
            self.lap_start = (lap, soc, cell_temp_c)
        else:
            self.lap_start = (lap, self.lap_start[1], max(self.lap_start[2], cell_temp_c))

    def predict(
        self, progress: Mapping[str, float], soc: float, cell_temp_c: float
    ) -> dict[str, float] | None:
        """The ``/lap/prediction`` fields from the latest progress and pack state.

        None before the lap's start is known (no pack state since a progress message).
        Gated (:class:`~motorace.estimation.gates.RejectedError`); a non-finite prediction
        raises :class:`~motorace.errors.DataError`.
        """
        if self.lap_start is None:
            return None
        plan = self.predictor.plan
        distance = progress['distance_m']
        elapsed = progress.get('lap_time_s', math.nan)
        if not math.isfinite(elapsed):  # before the first crossing: the plan's time to here
            elapsed = float(np.interp(distance, plan.s_m, plan.t_s))
        p = self.predictor.predict(
            s_m=distance,
            elapsed_s=elapsed,
            speed_mps=max(progress['speed_mps'], 0.0),
            pack_state=PackState(soc=soc, t_cell_c=cell_temp_c),
            energy_used_kwh=max(self.lap_start[1] - soc, 0.0) * self.capacity_kwh,
            peak_cell_temp_c=self.lap_start[2],
            session_distance_m=(progress.get('lap', 1.0) - 1.0) * self.predictor.track.length_m
            + distance,
        )
        values = (
            p.finish_time_s, p.delta_time_s, p.energy_kwh, p.delta_energy_kwh, p.final_soc,
            p.peak_cell_temp_c, p.delta_peak_temp_c, p.plan_finish_time_s, p.plan_elapsed_s,
            p.elapsed_s, p.s_m, progress['stamp_s'],
        )  # fmt: skip
        return dict(zip(PREDICTION_FIELDS, (float(v) for v in values), strict=True))
