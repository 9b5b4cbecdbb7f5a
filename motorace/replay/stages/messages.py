"""The derived messages of the lap stages, serialised with the nodes' frame ids and layout."""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from motorace.estimation.live import PROGRESS_FIELDS
from motorace.frames import quaternion_rpy
from motorace.io import bags
from motorace.topics import BATTERY_STATE, IMU_COG, LAP_PROGRESS, VEHICLE_ODOM
from motorace.units import NS_PER_S

__all__ = ['cog_cdr', 'encoder', 'odometry_cdr', 'state_cdr']

COG, ODOM, PROGRESS = IMU_COG.path, VEHICLE_ODOM.path, LAP_PROGRESS.path
STATE = BATTERY_STATE.path
_UNKNOWN_VAR = 1e6  # variance of an angle that is not estimated (yaw of /imu/cog)


_XYZ, _XYZW = ('x', 'y', 'z'), ('x', 'y', 'z', 'w')
_STAMP = ('header.stamp.sec', 'header.stamp.nanosec')


@functools.cache
def encoder(topic: str) -> bags.CdrEncoder:
    """The serialiser of a derived topic (frame ids and field labels as the nodes')."""
    if topic == COG:
        template = bags.imu_msg(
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
    elif topic == ODOM:
        t = bags.typestore().types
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
                twist=t['geometry_msgs/msg/Twist'](
                    linear=t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
                    angular=t['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
                ),
                covariance=np.zeros(36),
            ),
        )
        paths = (
            *_STAMP,
            *(f'pose.pose.position.{c}' for c in _XYZ),
            *(f'pose.pose.orientation.{c}' for c in _XYZW),
            'pose.covariance',
            *(f'twist.twist.linear.{c}' for c in _XYZ),
            *(f'twist.twist.angular.{c}' for c in _XYZ),
            'twist.covariance',
        )
    elif topic == PROGRESS:
        template = bags.labelled_array_msg(PROGRESS_FIELDS, [0.0] * len(PROGRESS_FIELDS))
        paths = ('data',)
    else:
        template = bags.battery_msg(0, voltage_v=0.0, current_a=0.0)
        floats = ('voltage', 'temperature', 'current', 'charge', 'capacity', 'design_capacity')
        paths = (*_STAMP, *floats, 'percentage', 'power_supply_status')
    return bags.CdrEncoder(template, paths)


def odometry_cdr(o: dict[str, float]) -> bags.Cdr:
    """``nav_msgs/Odometry`` as the telemetry node publishes it (``map`` → ``base_link``)."""
    pose_cov = np.diag([o['position_std_m'] ** 2] * 2 + [_UNKNOWN_VAR] * 4).ravel()
    twist_cov = np.diag([o['speed_std_mps'] ** 2] + [_UNKNOWN_VAR] * 5).ravel()
    q = quaternion_rpy(o['roll_rad'], o['pitch_rad'], o['yaw_rad'])
    stamp = o['t_ns']
    return encoder(ODOM).encode(
        stamp // NS_PER_S, stamp % NS_PER_S, o['east_m'], o['north_m'], 0.0, *q, pose_cov,
        o['speed_mps'], 0.0, 0.0, 0.0, 0.0, o['yaw_rate_radps'], twist_cov,
    )  # fmt: skip


def cog_cdr(c: dict[str, Any]) -> bags.Cdr:
    """``/imu/cog`` as the telemetry node publishes it (roll/pitch in ``orientation``)."""
    cov = np.zeros((3, 3))
    cov[:2, :2] = c['roll_pitch_cov']
    cov[2, 2] = _UNKNOWN_VAR
    stamp = c['t_ns']
    return encoder(COG).encode(
        *divmod(stamp, NS_PER_S), *quaternion_rpy(c['roll_rad'], c['pitch_rad'], 0.0),
        cov.ravel(), *c['gyro_radps'], (np.eye(3) * c['gyro_std_radps'] ** 2).ravel(),
        *c['accel_mps2'], np.diag(np.asarray(c['accel_std_mps2']) ** 2).ravel(),
    )  # fmt: skip


def state_cdr(t_ns: int, voltage_v: float, current_a: float, est: dict, capacity_ah: float):
    """``/battery/state`` as the battery node publishes it (SOC clipped to [0, 1])."""
    soc = min(max(est['soc'], 0.0), 1.0)
    status = 2 if current_a < 0 else (1 if current_a > 0 else 0)  # as bags.battery_msg
    return encoder(STATE).encode(
        *divmod(t_ns, NS_PER_S), voltage_v, est['cell_temp_c'], current_a, soc * capacity_ah,
        capacity_ah, capacity_ah, soc, status,
    )  # fmt: skip
