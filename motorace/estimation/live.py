"""Message-by-message estimation as the telemetry and battery nodes run it, without ROS.

:class:`TelemetryCore` chains :class:`~motorace.estimation.imu.ImuToCog`,
:class:`~motorace.estimation.roll.RollEstimator` and
:class:`~motorace.estimation.trackpos.TrackPosition` the way the ``telemetry`` node's
callbacks do (IMU → CoG → lean EKF; GPS speed into the lean and track filters; motor speed
as wheel speed; fixes map-matched into ``/lap/progress``). :class:`BatteryCore` is the
``battery_estimator`` callback on :class:`~motorace.estimation.battery_ekf.BatteryEKF`
(previous current held over the interval, a longer gap than ``dropout_after_s`` is a current
dropout, start SOC from the first voltage read through the R0 drop at its current). Both take
plain values (int ns, SI, REP-103 ``base_link``, ENU track plane) and return plain dicts; the
nodes run them in their callbacks and the offline replay (:mod:`motorace.replay_stages`)
over a bag, so both publish the same fields from the same code.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from motorace.estimation.battery_ekf import SOC, TEMP, BatteryEKF, BatteryEstimate
from motorace.estimation.imu import ImuToCog
from motorace.estimation.roll import PITCH, ROLL, RollEstimator
from motorace.estimation.sensors import SensorParams
from motorace.estimation.trackpos import CoursePath, TrackPosition
from motorace.model.battery import Pack
from motorace.model.track import Track
from motorace.model.vehicle import Vehicle

__all__ = ['PREDICTION_FIELDS', 'PROGRESS_FIELDS', 'BatteryCore', 'TelemetryCore']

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


class TelemetryCore:
    """IMU-to-CoG, lean EKF and track position fed one sample at a time.

    Parameters
    ----------
    sensors
        IMU/GPS rates, mounting and noise (the IMU rate must be the rate of the samples fed).
    vehicle
        CoG height, rear rolling radius and gear ratio (motor speed to road speed).
    track
        The course to map-match on.
    """

    def __init__(self, sensors: SensorParams, vehicle: Vehicle, track: Track) -> None:
        self.track = track
        self.cog = ImuToCog(sensors.imu)
        self.roll_ekf = RollEstimator(sensors, vehicle.chassis.h_cg_m)
        self.path = CoursePath.from_track(track)
        self.trackpos = TrackPosition(self.path, sensors.gps)
        self.wheel_m_per_rad = vehicle.tyres.rear_rolling_radius_m / vehicle.driveline.gear_ratio
        self.gyro_std = sensors.imu.gyro_noise_radps
        self.buf = self.cog.initial()
        self.roll = None
        self.pos = None
        self.gps_speed: float | None = None
        self.yaw = 0.0
        self.yaw_rate = 0.0

    def imu(self, t_ns: int, gyro: np.ndarray, accel: np.ndarray) -> dict[str, Any] | None:
        """One IMU sample (``imu_link``); the CoG sample with the lean estimate, or None.

        None until the derivative window is full and a first GPS speed has started the lean
        filter. The output is the ``/imu/cog`` content (``t_ns`` is the CoG sample time).
        """
        self.buf, out = self.cog.step(self.buf, t_ns * 1e-9, gyro, accel)
        if out is None:
            return None
        return self.lean(float(out.t_s), out.gyro_radps, out.accel_mps2, out.accel_std_mps2)

    def lean(
        self, t_s: float, gyro_radps: np.ndarray, accel_mps2: np.ndarray, accel_std: np.ndarray
    ) -> dict[str, Any] | None:
        """One CoG sample (from :meth:`imu` or a whole-array ``ImuToCog.transform``)."""
        if self.roll is None:
            if self.gps_speed is None:  # the lean filter needs a first speed
                return None
            self.roll = self.roll_ekf.initial(
                t_s, speed_mps=self.gps_speed, speed_std=3.0, gyro=gyro_radps
            )
        else:
            self.roll = self.roll_ekf.step(self.roll, t_s - self.roll.t_s, gyro_radps, accel_mps2)
        self.yaw_rate = float(gyro_radps[2])
        filt = self.roll.filt
        return {
            't_ns': round(t_s * 1e9),
            'gyro_radps': gyro_radps,
            'accel_mps2': accel_mps2,
            'accel_std_mps2': accel_std,
            'gyro_std_radps': self.gyro_std,
            'roll_rad': float(filt.x[ROLL]),
            'pitch_rad': float(filt.x[PITCH]),
            'roll_pitch_cov': filt.P[:2, :2],
        }

    def gps_speed_update(self, t_ns: int, speed_mps: float, v_enu: np.ndarray) -> None:
        """GPS ground speed into the lean and track filters; heading above 1 m/s."""
        self.gps_speed = speed_mps
        if speed_mps > 1.0:
            self.yaw = float(math.atan2(v_enu[1], v_enu[0]))
        if self.roll is not None:
            self.roll, _ = self.roll_ekf.update_gps_speed(self.roll, speed_mps)
        if self.pos is not None:
            self._predict(t_ns)
            self.pos, _ = self.trackpos.update_gps_speed(self.pos, speed_mps)

    def wheel_update(self, t_ns: int, motor_speed_radps: float) -> None:
        """Motor speed (through the gearing and rolling radius) as wheel speed."""
        if self.pos is None:
            return
        self._predict(t_ns)
        self.pos, _ = self.trackpos.update_wheel_speed(
            self.pos, motor_speed_radps * self.wheel_m_per_rad
        )

    def fix(self, t_ns: int, east_m: float, north_m: float) -> tuple[dict, dict, str]:
        """Map-match a fix (track ENU plane): ``(progress, odometry, status)``.

        ``progress`` has :data:`PROGRESS_FIELDS`; ``odometry`` the ``/vehicle/odom`` values;
        ``status`` is the track filter's update status (``'ok'``, ``'gated'``, ...).
        """
        status = 'ok'
        if self.pos is None:
            self.pos = self.trackpos.initial(t_ns * 1e-9, east_m, north_m, self.gps_speed or 0.0)
        else:
            self._predict(t_ns)
            self.pos, info = self.trackpos.update_gps_position(self.pos, east_m, north_m)
            status = info.status
        x, std = self.pos.filt.x, self.pos.filt.std()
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
        laps = self.pos.laps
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
        return dict(zip(PROGRESS_FIELDS, values, strict=True)), odom, status

    @property
    def crossings_s(self) -> tuple[float, ...]:
        """Lap-line crossing times so far [s]."""
        return () if self.pos is None else self.pos.laps

    def _predict(self, t_ns: int) -> None:
        self.pos = self.trackpos.predict(self.pos, t_ns * 1e-9 - self.pos.t_s)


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
        self.capacity_ah = vehicle.battery.cell_capacity_ah * vehicle.battery.cells_parallel
        self.air_c = air_temp_c
        self.soc0, self.soc0_std, self.dropout_s = initial_soc, initial_soc_std, dropout_after_s
        self.est: BatteryEstimate | None = None
        self.t_ns = 0
        self.current_a = 0.0
        self.speed_mps = 0.0
        self.voltage_status: dict[str, int] = {}

    def measured(
        self, t_ns: int, voltage_v: float, current_a: float, temperature_c: float
    ) -> dict[str, float]:
        """One pack measurement (current **positive while discharging**); the estimate.

        Returns SOC (clipped to [0, 1], the ``BatteryState.percentage`` range: the filter's
        own state may stray past a full pack by its noise) and cell temperature with their
        1σ, energy remaining ± 1σ [Wh].
        """
        if self.est is None:
            t0 = temperature_c if math.isfinite(temperature_c) else self.air_c
            soc0 = (
                self.soc0
                if self.soc0 >= 0.0
                else self.pack.rested_state_for(voltage_v, current_a, t0).soc
            )
            self.est = self.ekf.initial(soc0, t0, soc_std=self.soc0_std)
        else:
            dt = (t_ns - self.t_ns) * 1e-9
            held = self.current_a if dt <= self.dropout_s else math.nan
            self.est = self.ekf.predict(self.est, held, dt, self.air_c, self.speed_mps)
        self.t_ns, self.current_a = t_ns, current_a
        self.est, info = self.ekf.update_voltage(self.est, voltage_v, current_a)
        self.voltage_status[info.status] = self.voltage_status.get(info.status, 0) + 1
        if math.isfinite(temperature_c):
            self.est, _ = self.ekf.update_temperature(self.est, temperature_c)
        x, P = self.est.filt.x, self.est.filt.P
        energy, energy_std = self.ekf.energy_remaining_wh(self.est)
        return {
            'soc': min(max(float(x[SOC]), 0.0), 1.0),
            'soc_std': float(math.sqrt(P[SOC, SOC])),
            'cell_temp_c': float(x[TEMP]),
            'cell_temp_std_c': float(math.sqrt(P[TEMP, TEMP])),
            'energy_remaining_wh': energy,
            'energy_remaining_std_wh': energy_std,
        }
