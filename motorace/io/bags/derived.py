"""The node suite's derived messages as CDR, laid out as the nodes publish them (no ROS).

One serialiser per derived layout, shared by the replay's lap stages and the in-process
closed loop, so that both write what the DDS nodes would: ``/imu/cog`` (roll/pitch in
``orientation``, yaw variance 1e6, frame ``base_link``), ``/vehicle/odom`` (``map`` →
``base_link``), ``/battery/state`` (SOC in ``percentage``, clipped to [0, 1]) and the
labelled ``Float64MultiArray`` topics (``/lap/progress``, ``/lap/prediction``,
``/battery/estimate``). Fixed layouts are written by :class:`~.cdr.CdrEncoder` (numbers into a
template built once).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from motorace.frames import quaternion_rpy
from motorace.io.bags.cdr import CdrEncoder
from motorace.io.bags.core import Cdr, typestore
from motorace.io.bags.messages import battery_msg, imu_msg, labelled_array_msg
from motorace.units import NS_PER_S

__all__ = ['UNKNOWN_VAR', 'cog_cdr', 'labelled_cdr', 'odometry_cdr', 'state_cdr']

UNKNOWN_VAR = 1e6
"""Variance of what is not estimated (yaw of ``/imu/cog``, the odometry's unused axes)."""

_XYZ, _XYZW = ('x', 'y', 'z'), ('x', 'y', 'z', 'w')
_STAMP = ('header.stamp.sec', 'header.stamp.nanosec')


@functools.cache
def _cog_encoder() -> CdrEncoder:
    template = imu_msg(
        0,
        frame_id='base_link',
        angular_velocity_rad_s=(0, 0, 0),
        linear_acceleration_m_s2=(0, 0, 0),
        orientation_xyzw=(0, 0, 0, 1),
    )
    paths = (
        *_STAMP,
        *(f'orientation.{c}' for c in _XYZW),
        'orientation_covariance',
        *(f'angular_velocity.{c}' for c in _XYZ),
        'angular_velocity_covariance',
        *(f'linear_acceleration.{c}' for c in _XYZ),
        'linear_acceleration_covariance',
    )
    return CdrEncoder(template, paths)


@functools.cache
def _odom_encoder() -> CdrEncoder:
    t = typestore().types
    vec = functools.partial(t['geometry_msgs/msg/Vector3'], x=0.0, y=0.0, z=0.0)
    template = t['nav_msgs/msg/Odometry'](
        header=t['std_msgs/msg/Header'](
            stamp=t['builtin_interfaces/msg/Time'](sec=0, nanosec=0), frame_id='map'
        ),
        child_frame_id='base_link',
        pose=t['geometry_msgs/msg/PoseWithCovariance'](
            pose=t['geometry_msgs/msg/Pose'](
                position=t['geometry_msgs/msg/Point'](x=0.0, y=0.0, z=0.0),
                orientation=t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            covariance=np.zeros(36),
        ),
        twist=t['geometry_msgs/msg/TwistWithCovariance'](
            twist=t['geometry_msgs/msg/Twist'](linear=vec(), angular=vec()),
            covariance=np.zeros(36),
        ),
    )
    paths = (
        *_STAMP,
        *(f'pose.pose.position.{c}' for c in _XYZ),
        *(f'pose.pose.orientation.{c}' for c in _XYZW),
        'pose.covariance',
        *(f'twist.twist.{part}.{c}' for part in ('linear', 'angular') for c in _XYZ),
        'twist.covariance',
    )
    return CdrEncoder(template, paths)


@functools.cache
def _labelled_encoder(fields: tuple[str, ...]) -> CdrEncoder:
    return CdrEncoder(labelled_array_msg(fields, [0.0] * len(fields)), ('data',))


@functools.cache
def _state_encoder() -> CdrEncoder:
    floats = ('voltage', 'temperature', 'current', 'charge', 'capacity', 'design_capacity')
    return CdrEncoder(
        battery_msg(0, voltage_v=0.0, current_a=0.0),
        (*_STAMP, *floats, 'percentage', 'power_supply_status'),
    )


def cog_cdr(c: Mapping[str, Any]) -> Cdr:
    """``/imu/cog`` of a :meth:`~motorace.estimation.live.TelemetryCore.imu` output."""
    cov = np.zeros((3, 3))
    cov[:2, :2] = c['roll_pitch_cov']
    cov[2, 2] = UNKNOWN_VAR
    return _cog_encoder().encode(
        *divmod(int(c['t_ns']), NS_PER_S), *quaternion_rpy(c['roll_rad'], c['pitch_rad'], 0.0),
        cov.ravel(), *c['gyro_radps'], (np.eye(3) * c['gyro_std_radps'] ** 2).ravel(),
        *c['accel_mps2'], np.diag(np.asarray(c['accel_std_mps2']) ** 2).ravel(),
    )  # fmt: skip


def odometry_cdr(o: Mapping[str, float]) -> Cdr:
    """``/vehicle/odom`` of a :meth:`~motorace.estimation.live.TelemetryCore.fix` output."""
    pose_cov = np.diag([o['position_std_m'] ** 2] * 2 + [UNKNOWN_VAR] * 4).ravel()
    twist_cov = np.diag([o['speed_std_mps'] ** 2] + [UNKNOWN_VAR] * 5).ravel()
    q = quaternion_rpy(o['roll_rad'], o['pitch_rad'], o['yaw_rad'])
    return _odom_encoder().encode(
        *divmod(int(o['t_ns']), NS_PER_S), o['east_m'], o['north_m'], 0.0, *q, pose_cov,
        o['speed_mps'], 0.0, 0.0, 0.0, 0.0, o['yaw_rate_radps'], twist_cov,
    )  # fmt: skip


def state_cdr(
    t_ns: int, measured: tuple[float, float], est: Mapping[str, float], capacity_ah: float
) -> Cdr:
    """``/battery/state``; ``measured`` = (voltage, current in the BatteryState sign)."""
    voltage_v, current_a = measured
    soc = min(max(est['soc'], 0.0), 1.0)
    status = 2 if current_a < 0 else (1 if current_a > 0 else 0)  # as battery_msg
    return _state_encoder().encode(
        *divmod(int(t_ns), NS_PER_S), voltage_v, est['cell_temp_c'], current_a,
        soc * capacity_ah, capacity_ah, capacity_ah, soc, status,
    )  # fmt: skip


def labelled_cdr(fields: Sequence[str], values: Sequence[float]) -> Cdr:
    """A labelled ``Float64MultiArray`` of a fixed field list (one encoder per list)."""
    return _labelled_encoder(tuple(fields)).encode(list(values))
