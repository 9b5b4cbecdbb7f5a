"""``telemetry``: IMU to the CoG, lean/pitch estimate, track position and laps.

Subscribes (SENSOR QoS, best-effort): ``/imu/data_raw`` (``sensor_msgs/Imu``, ``imu_link``),
``/gps/fix`` (``sensor_msgs/NavSatFix``), ``/gps/vel`` (``geometry_msgs/TwistStamped``, ENU),
``/motor/state`` (``sensor_msgs/JointState``, joint ``motor_joint``: velocity rad/s).

Publishes (STATE QoS, reliable):

- ``/imu/cog`` ``sensor_msgs/Imu`` in ``base_link`` at the CoG, one per IMU message once the
  derivative window is full and a first GPS speed has started the lean filter
  (:class:`motorace.estimation.imu.ImuToCog`, lagging half a window), stamped with the IMU
  stamp of that sample; ``orientation`` holds the roll/pitch of
  :class:`motorace.estimation.roll.RollEstimator` (REP-103, pitch nose down +, yaw 0) with
  their covariance (yaw variance 1e6 rad²: not estimated).
- ``/vehicle/odom`` ``nav_msgs/Odometry`` per GPS fix, stamped with the fix: pose on the
  track's ENU plane (frame ``map``, origin the course centre) at the map-matched distance of
  :class:`motorace.estimation.trackpos.TrackPosition`, yaw from the GPS velocity, speed
  along the track in ``twist.linear.x`` (``base_link``), gyro yaw rate in ``twist.angular.z``.
- ``/lap/progress`` ``std_msgs/Float64MultiArray`` per GPS fix, labelled (one layout
  dimension whose label lists the fields): ``lap`` (completed laps), ``distance_m`` (from
  the lap line), ``distance_std_m``, ``speed_mps``, ``speed_std_mps``, ``lap_fraction``,
  ``lap_time_s`` (since the last crossing; NaN before the first), ``stamp_s`` (GPS stamp).

Sensor mounting and noise are node parameters (``params/nodes/telemetry.yaml``), built into
:class:`motorace.model.sensors.SensorParams` and validated; ``vehicle`` gives the CoG
height, rolling radius and gear ratio, ``track`` the course to map-match on.

Robustness (:mod:`motorace.estimation.live`): samples outside the vehicle's gates (IMU
rates and accelerations, GPS and motor speeds; :mod:`motorace.estimation.gates`) are
rejected and counted (WARN); a lean, CoG or track filter whose state goes non-finite or
impossible re-initialises from the next good sample, its output is not published and the
beat says so (ERROR); no message with a non-finite field is published (``lap_time_s`` is
NaN before the first crossing by contract).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from geometry_msgs.msg import TwistStamped
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState, NavSatFix

from motorace.config import build
from motorace.estimation.live import TelemetryCore
from motorace.estimation.roll import ROLL, SPEED
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.sensors import SensorParams
from motorace.model.track import azimuthal_equidistant
from motorace.nodes._msgs import (
    cog_imu_msg,
    fix_in,
    imu_in,
    labelled_msg,
    motor_in,
    odometry_msg,
    speed_in,
)
from motorace.nodes._runtime import Health, NodeStatus, declare, declare_positive, spin_node
from motorace.nodes.qos import publisher, subscription
from motorace.topics import (
    GPS_FIX,
    GPS_VEL,
    IMU_COG,
    IMU_RAW,
    LAP_PROGRESS,
    MOTOR_STATE,
    VEHICLE_ODOM,
)

__all__ = ['Telemetry', 'create_node', 'main']

_IMU, _FIX, _VEL, _MOTOR = IMU_RAW.path, GPS_FIX.path, GPS_VEL.path, MOTOR_STATE.path
_S = 0  # TrackPosition state index of the distance


class Telemetry(Node):
    """IMU-to-CoG, roll EKF and track position, one callback per input topic."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('telemetry', **kwargs)
        vehicle = load_vehicle(declare(self, 'vehicle', 'tt2018', 'vehicle name or YAML path'))
        self.track = load_track(declare(self, 'track', 'isle_of_man_tt', 'track name or file'))
        self.joint = declare(self, 'motor_joint', 'motor', 'JointState name of the motor')
        sensors = build(SensorParams, self._sensor_params(), 'telemetry parameters')
        rate = declare_positive(self, 'diagnostics_rate_hz', 1.0, 'heartbeat on /diagnostics')
        stale = declare_positive(self, 'stale_after_s', 2.0, 'input silence that is STALE [s]')
        self.core = TelemetryCore(sensors, vehicle, self.track)
        self.pub_cog = publisher(self, IMU_COG)
        self.pub_odom = publisher(self, VEHICLE_ODOM)
        self.pub_progress = publisher(self, LAP_PROGRESS)
        self.health = Health(
            self, (_IMU, _FIX, _VEL), self._status, rate_hz=rate, stale_after_s=stale
        )
        self.health.watch('filters', self.core.faults)
        for topic, cb in (
            (IMU_RAW, self.on_imu),
            (GPS_FIX, self.on_fix),
            (GPS_VEL, self.on_vel),
            (MOTOR_STATE, self.on_motor),
        ):
            subscription(self, topic, self.health.guard(topic.path, cb))

    def _sensor_params(self) -> dict:
        d = SensorParams()
        imu, gps = d.imu, d.gps
        return {
            'imu': {
                'rate_hz': declare(self, 'imu_rate_hz', 400.0, 'IMU sample rate [Hz]'),
                'lever_arm_m': declare(
                    self, 'imu_lever_arm_m', list(imu.lever_arm_m), 'CoG -> IMU in base_link [m]'
                ),
                'mount_rpy_rad': declare(
                    self, 'imu_mount_rpy_rad', list(imu.mount_rpy_rad), 'imu_link in base_link'
                ),
                'gyro_noise_radps': declare(
                    self, 'gyro_noise_radps', imu.gyro_noise_radps, 'gyro noise per sample'
                ),
                'accel_noise_mps2': declare(
                    self, 'accel_noise_mps2', imu.accel_noise_mps2, 'accelerometer noise'
                ),
            },
            'gps': {
                'rate_hz': declare(self, 'gps_rate_hz', 10.0, 'GPS fix rate [Hz]'),
                'latency_s': declare(self, 'gps_latency_s', gps.latency_s, 'GPS latency [s]'),
                'position_noise_m': declare(
                    self, 'gps_position_noise_m', gps.position_noise_m, 'GPS position 1σ [m]'
                ),
                'speed_noise_mps': declare(
                    self, 'gps_speed_noise_mps', gps.speed_noise_mps, 'GPS speed 1σ [m/s]'
                ),
            },
            'crown_radius_m': declare(
                self, 'crown_radius_m', d.crown_radius_m, 'tyre crown radius [m]'
            ),
        }

    # ---- callbacks (the estimation is :class:`TelemetryCore`, as in the offline replay) ----
    def on_imu(self, msg: Imu) -> None:
        """CoG transform, roll EKF step, ``/imu/cog``."""
        t_ns, gyro, accel = imu_in(msg)
        if not self.health.accept(_IMU, t_ns):
            return
        out = self.core.imu(t_ns, gyro, accel)
        if out is not None:
            self.health.publish(self.pub_cog, IMU_COG.path, cog_imu_msg(out.pop('t_ns'), **out))

    def on_vel(self, msg: TwistStamped) -> None:
        """GPS speed into the roll EKF and the track filter; heading for the odometry."""
        t_ns, speed, v_enu = speed_in(msg)
        if self.health.accept(_VEL, t_ns):
            self.core.gps_speed_update(t_ns, speed, v_enu)

    def on_motor(self, msg: JointState) -> None:
        """Motor speed and torque as road speed (the rear slip out) into the track filter."""
        t_ns, omega, torque = motor_in(msg, self.joint)
        if self.health.accept(_MOTOR, t_ns):
            self.core.wheel_update(t_ns, omega, torque)

    def on_fix(self, msg: NavSatFix) -> None:
        """Map-match the fix; publish ``/vehicle/odom`` and ``/lap/progress``."""
        t_ns, lat, lon = fix_in(msg)
        if not self.health.accept(_FIX, t_ns):
            return
        east, north = azimuthal_equidistant(
            np.array(lat), np.array(lon), self.track.centre_lat_deg, self.track.centre_lon_deg
        )
        matched = self.core.fix(t_ns, float(east), float(north))
        if matched is None:  # the track filter re-initialises from the next fix (ERROR beat)
            return
        progress, odom, status = matched
        if status != 'ok':
            self.health.reject(_FIX, f'gps_{status}')
        self.health.publish(
            self.pub_odom, VEHICLE_ODOM.path, odometry_msg(odom.pop('t_ns'), **odom)
        )
        self.health.publish(self.pub_progress, LAP_PROGRESS.path, labelled_msg(progress))

    def _status(self) -> NodeStatus:
        values: dict[str, object] = {'track': self.track.name}
        roll, pos = self.core.roll, self.core.pos
        if roll is not None:
            x, std = roll.filt.x, roll.filt.std()
            values.update(
                roll_deg=math.degrees(x[ROLL]),
                roll_std_deg=math.degrees(std[ROLL]),
                ekf_speed_mps=float(x[SPEED]),
            )
        if pos is None:
            return 'WARN', 'waiting for the first GPS fix on the course', values
        values.update(laps=len(pos.laps), distance_m=float(pos.filt.x[_S]))
        if roll is None:
            return 'WARN', 'tracking; lean filter waiting for IMU and GPS speed', values
        return 'OK', 'tracking', values


def create_node() -> Node:
    """The node, for ``main`` and for ``motorace run --single-process``."""
    return Telemetry()


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run motorace telemetry``."""
    return spin_node(create_node, args)
