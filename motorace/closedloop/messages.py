"""The pipeline's derived topics as CDR, laid out as the nodes publish them (no ROS).

What the in-process loop records in its bag, so that the report reads it exactly as it
reads a DDS rehearsal's recording: ``/imu/cog`` (roll/pitch in ``orientation``, yaw variance
1e6), ``/vehicle/odom`` (``map`` → ``base_link``), ``/lap/progress`` and ``/lap/prediction``
(labelled ``Float64MultiArray``), ``/battery/state`` (SOC in ``percentage``, clipped to
[0, 1]), ``/strategy/torque_limits`` (``S<k>:<start_m>-<end_m>``) and
``/strategy/torque_limit``. Fixed layouts are written by :class:`motorace.io.bags.CdrEncoder`
(numbers into a template); the plan's labels vary, so it is serialised by ``rosbags``.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from motorace.estimation.live import ESTIMATE_FIELDS, PREDICTION_FIELDS, PROGRESS_FIELDS
from motorace.frames import quaternion_rpy
from motorace.io import bags
from motorace.topics import (
    BATTERY_ESTIMATE,
    BATTERY_STATE,
    IMU_COG,
    LAP_PREDICTION,
    LAP_PROGRESS,
    TORQUE_LIMIT,
    TORQUE_LIMITS,
    VEHICLE_ODOM,
)

__all__ = ['cog', 'limit', 'odometry', 'plan', 'prediction', 'progress', 'state']

_NS = 1_000_000_000
_UNKNOWN = 1e6  # variance of what is not estimated
_STAMP = ('header.stamp.sec', 'header.stamp.nanosec')
_V3 = ('x', 'y', 'z')
_RATES = ('angular_velocity', 'linear_acceleration')


@functools.cache
def _cog_encoder() -> bags.CdrEncoder:
    msg = bags.imu_msg(
        0,
        frame_id='base_link',
        angular_velocity_rad_s=(0.0, 0.0, 0.0),
        linear_acceleration_m_s2=(0.0, 0.0, 0.0),
        orientation_xyzw=(0.0, 0.0, 0.0, 1.0),
    )
    vectors = [(f'{name}.{c}' for c in _V3) for name in _RATES]
    return bags.CdrEncoder(
        msg,
        (
            *_STAMP,
            *(f'orientation.{c}' for c in (*_V3, 'w')),
            'orientation_covariance',
            *vectors[0],
            'angular_velocity_covariance',
            *vectors[1],
            'linear_acceleration_covariance',
        ),
    )


@functools.cache
def _odom_encoder() -> bags.CdrEncoder:
    types = bags.typestore().types

    def make(kind: str, **fields: Any) -> Any:
        return types[kind](**fields)

    vec = functools.partial(make, 'geometry_msgs/msg/Vector3', x=0.0, y=0.0, z=0.0)
    msg = make(
        VEHICLE_ODOM.msgtype,
        header=make(
            'std_msgs/msg/Header',
            stamp=make('builtin_interfaces/msg/Time', sec=0, nanosec=0),
            frame_id='map',
        ),
        child_frame_id='base_link',
        pose=make(
            'geometry_msgs/msg/PoseWithCovariance',
            pose=make(
                'geometry_msgs/msg/Pose',
                position=make('geometry_msgs/msg/Point', x=0.0, y=0.0, z=0.0),
                orientation=make('geometry_msgs/msg/Quaternion', x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            covariance=np.zeros(36),
        ),
        twist=make(
            'geometry_msgs/msg/TwistWithCovariance',
            twist=make('geometry_msgs/msg/Twist', linear=vec(), angular=vec()),
            covariance=np.zeros(36),
        ),
    )
    return bags.CdrEncoder(
        msg,
        (
            *_STAMP,
            *(f'pose.pose.position.{c}' for c in _V3),
            *(f'pose.pose.orientation.{c}' for c in (*_V3, 'w')),
            'pose.covariance',
            *(f'twist.twist.{part}.{c}' for part in ('linear', 'angular') for c in _V3),
            'twist.covariance',
        ),
    )


@functools.cache
def _labelled_encoder(fields: tuple[str, ...]) -> bags.CdrEncoder:
    return bags.CdrEncoder(bags.labelled_array_msg(fields, [0.0] * len(fields)), ('data',))


@functools.cache
def _state_encoder() -> bags.CdrEncoder:
    numbers = ('voltage', 'temperature', 'current', 'charge', 'capacity', 'design_capacity')
    return bags.CdrEncoder(
        bags.battery_msg(0, voltage_v=0.0, current_a=0.0),
        (*_STAMP, *numbers, 'percentage', 'power_supply_status'),
    )


def cog(c: Mapping[str, Any], log_time_ns: int) -> bags.RawMessage:
    """``/imu/cog`` of a :meth:`~motorace.estimation.live.TelemetryCore.imu` output."""
    cov = np.zeros((3, 3))
    cov[:2, :2] = c['roll_pitch_cov']
    cov[2, 2] = _UNKNOWN
    t = int(c['t_ns'])
    data = _cog_encoder().encode(
        t // _NS, t % _NS, *quaternion_rpy(c['roll_rad'], c['pitch_rad'], 0.0), cov.ravel(),
        *c['gyro_radps'], (np.eye(3) * c['gyro_std_radps'] ** 2).ravel(),
        *c['accel_mps2'], np.diag(np.asarray(c['accel_std_mps2']) ** 2).ravel(),
    )  # fmt: skip
    return bags.serialized(IMU_COG.path, data, log_time_ns)


def odometry(o: Mapping[str, float], log_time_ns: int) -> bags.RawMessage:
    """``/vehicle/odom`` of a :meth:`~motorace.estimation.live.TelemetryCore.fix` output."""
    pose = np.diag([o['position_std_m'] ** 2] * 2 + [_UNKNOWN] * 4).ravel()
    twist = np.diag([o['speed_std_mps'] ** 2] + [_UNKNOWN] * 5).ravel()
    q = quaternion_rpy(o['roll_rad'], o['pitch_rad'], o['yaw_rad'])
    t = int(o['t_ns'])
    data = _odom_encoder().encode(
        t // _NS, t % _NS, o['east_m'], o['north_m'], 0.0, *q, pose,
        o['speed_mps'], 0.0, 0.0, 0.0, 0.0, o['yaw_rate_radps'], twist,
    )  # fmt: skip
    return bags.serialized(VEHICLE_ODOM.path, data, log_time_ns)


def progress(fields: Mapping[str, float], log_time_ns: int) -> bags.RawMessage:
    """``/lap/progress`` (:data:`~motorace.estimation.live.PROGRESS_FIELDS`)."""
    data = _labelled_encoder(PROGRESS_FIELDS).encode([fields[k] for k in PROGRESS_FIELDS])
    return bags.serialized(LAP_PROGRESS.path, data, log_time_ns)


def prediction(fields: Mapping[str, float], log_time_ns: int) -> bags.RawMessage:
    """``/lap/prediction`` (:data:`~motorace.estimation.live.PREDICTION_FIELDS`)."""
    data = _labelled_encoder(PREDICTION_FIELDS).encode([fields[k] for k in PREDICTION_FIELDS])
    return bags.serialized(LAP_PREDICTION.path, data, log_time_ns)


def estimate(t_ns: int, est: Mapping[str, float], log_time_ns: int) -> bags.RawMessage:
    """``/battery/estimate`` (:data:`~motorace.estimation.live.ESTIMATE_FIELDS`, ``stamp_s``)."""
    fields = (*ESTIMATE_FIELDS, 'stamp_s')
    values = [est[k] for k in ESTIMATE_FIELDS] + [t_ns / _NS]
    data = _labelled_encoder(fields).encode(values)
    return bags.serialized(BATTERY_ESTIMATE.path, data, log_time_ns)


def state(
    t_ns: int,
    measured: tuple[float, float],
    est: Mapping[str, float],
    capacity_ah: float,
    log_time_ns: int,
) -> bags.RawMessage:
    """``/battery/state``; ``measured`` = (voltage, current in the BatteryState sign)."""
    voltage_v, current_a = measured
    soc = min(max(est['soc'], 0.0), 1.0)
    status = 2 if current_a < 0 else (1 if current_a > 0 else 0)
    data = _state_encoder().encode(
        t_ns // _NS, t_ns % _NS, voltage_v, est['cell_temp_c'], current_a, soc * capacity_ah,
        capacity_ah, capacity_ah, soc, status,
    )  # fmt: skip
    return bags.serialized(BATTERY_STATE.path, data, log_time_ns)


def plan(segments: Sequence[Any], log_time_ns: int) -> bags.RawMessage:
    """``/strategy/torque_limits``: one limit per plan segment, labelled by its range."""
    labels = [f'S{k}:{g.start_m:.1f}-{g.end_m:.1f}' for k, g in enumerate(segments, start=1)]
    msg = bags.labelled_array_msg(labels, [g.torque_limit_nm for g in segments])
    return bags.serialized(TORQUE_LIMITS.path, msg, log_time_ns)


def limit(torque_nm: float, log_time_ns: int) -> bags.RawMessage:
    """``/strategy/torque_limit``."""
    return bags.serialized(TORQUE_LIMIT.path, bags.float64_cdr(torque_nm), log_time_ns)
