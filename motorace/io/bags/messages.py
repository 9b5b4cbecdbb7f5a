"""Message builders: ``rosbags`` Jazzy dataclasses of the node suite's inputs and outputs.

For importers and tests; :func:`imu_payloads` serialises many Imu messages at once.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from motorace.io.bags.core import (
    BATTERY,
    FLOAT64,
    IMU,
    JOINT,
    NAVSATFIX,
    NS_PER_S,
    TWIST,
    typestore,
)

__all__ = [
    'battery_msg',
    'float64_msg',
    'imu_msg',
    'imu_payloads',
    'joint_state_msg',
    'labelled_array_msg',
    'navsatfix_msg',
    'twist_msg',
]


def _header(stamp: int, frame_id: str) -> Any:
    t = typestore().types
    return t['std_msgs/msg/Header'](
        stamp=t['builtin_interfaces/msg/Time'](
            sec=int(stamp // NS_PER_S), nanosec=int(stamp % NS_PER_S)
        ),
        frame_id=frame_id,
    )


def _vec(values: Sequence[float]) -> Any:
    x, y, z = (float(v) for v in values)
    return typestore().types['geometry_msgs/msg/Vector3'](x=x, y=y, z=z)


def _cov(values: Sequence[float] | None, first: float = 0.0) -> np.ndarray:
    """Row-major 3x3 covariance; ``None`` gives zeros with ``first`` in element 0."""
    if values is None:
        out = np.zeros(9)
        out[0] = first
        return out
    return np.asarray(values, dtype=np.float64).reshape(9)


def imu_msg(
    stamp: int,
    *,
    frame_id: str = 'imu_link',
    angular_velocity_rad_s: Sequence[float],
    linear_acceleration_m_s2: Sequence[float],
    orientation_xyzw: Sequence[float] | None = None,
    orientation_covariance: Sequence[float] | None = None,
    angular_velocity_covariance: Sequence[float] | None = None,
    linear_acceleration_covariance: Sequence[float] | None = None,
) -> Any:
    """sensor_msgs/Imu; no orientation gives the REP-145 "unknown" (covariance[0] = -1)."""
    t = typestore().types
    q = (0.0, 0.0, 0.0, 1.0) if orientation_xyzw is None else orientation_xyzw
    return t[IMU](
        header=_header(stamp, frame_id),
        orientation=t['geometry_msgs/msg/Quaternion'](
            x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])
        ),
        orientation_covariance=_cov(
            orientation_covariance, -1.0 if orientation_xyzw is None else 0.0
        ),
        angular_velocity=_vec(angular_velocity_rad_s),
        angular_velocity_covariance=_cov(angular_velocity_covariance),
        linear_acceleration=_vec(linear_acceleration_m_s2),
        linear_acceleration_covariance=_cov(linear_acceleration_covariance),
    )


def navsatfix_msg(
    stamp: int,
    *,
    latitude_deg: float,
    longitude_deg: float,
    altitude_m: float = float('nan'),
    status: int = 0,
    frame_id: str = 'gps',
    position_covariance: Sequence[float] | None = None,
    covariance_type: int = 0,
) -> Any:
    """sensor_msgs/NavSatFix (status 0 = STATUS_FIX, -1 = no fix; service GPS)."""
    t = typestore().types
    return t[NAVSATFIX](
        header=_header(stamp, frame_id),
        status=t['sensor_msgs/msg/NavSatStatus'](status=int(status), service=1),
        latitude=float(latitude_deg),
        longitude=float(longitude_deg),
        altitude=float(altitude_m),
        position_covariance=_cov(position_covariance),
        position_covariance_type=int(covariance_type),
    )


def twist_msg(
    stamp: int,
    *,
    linear_m_s: Sequence[float],
    angular_rad_s: Sequence[float] = (0.0, 0.0, 0.0),
    frame_id: str = 'gps',
) -> Any:
    """geometry_msgs/TwistStamped."""
    t = typestore().types
    return t[TWIST](
        header=_header(stamp, frame_id),
        twist=t['geometry_msgs/msg/Twist'](linear=_vec(linear_m_s), angular=_vec(angular_rad_s)),
    )


def battery_msg(
    stamp: int,
    *,
    voltage_v: float,
    current_a: float,
    temperature_c: float = float('nan'),
    percentage: float = float('nan'),
    charge_ah: float = float('nan'),
    capacity_ah: float = float('nan'),
    cell_voltage_v: Sequence[float] | np.ndarray = (),
    cell_temperature_c: Sequence[float] | np.ndarray = (),
    frame_id: str = 'battery',
    location: str = '',
) -> Any:
    """sensor_msgs/BatteryState; ``current_a`` < 0 while discharging (BatteryState sign)."""
    t = typestore().types
    status = 2 if current_a < 0 else (1 if current_a > 0 else 0)
    return t[BATTERY](
        header=_header(stamp, frame_id),
        voltage=float(voltage_v),
        temperature=float(temperature_c),
        current=float(current_a),
        charge=float(charge_ah),
        capacity=float(capacity_ah),
        design_capacity=float(capacity_ah),
        percentage=float(percentage),
        power_supply_status=status,
        power_supply_health=0,
        power_supply_technology=2,
        present=True,
        cell_voltage=np.asarray(cell_voltage_v, dtype=np.float32),
        cell_temperature=np.asarray(cell_temperature_c, dtype=np.float32),
        location=location,
        serial_number='',
    )


def joint_state_msg(
    stamp: int,
    *,
    name: Sequence[str] = ('motor',),
    position: Sequence[float] = (),
    velocity: Sequence[float] = (),
    effort: Sequence[float] = (),
    frame_id: str = '',
) -> Any:
    """sensor_msgs/JointState (motor: velocity rad/s, effort N·m)."""
    return typestore().types[JOINT](
        header=_header(stamp, frame_id),
        name=list(name),
        position=np.asarray(position, dtype=np.float64),
        velocity=np.asarray(velocity, dtype=np.float64),
        effort=np.asarray(effort, dtype=np.float64),
    )


def float64_msg(value: float) -> Any:
    """std_msgs/Float64."""
    return typestore().types[FLOAT64](data=float(value))


def labelled_array_msg(labels: Sequence[str], values: Sequence[float]) -> Any:
    """std_msgs/Float64MultiArray, one dimension whose label lists the fields (with units)."""
    t = typestore().types
    dim = t['std_msgs/msg/MultiArrayDimension'](
        label=','.join(labels), size=len(labels), stride=len(labels)
    )
    return t['std_msgs/msg/Float64MultiArray'](
        layout=t['std_msgs/msg/MultiArrayLayout'](dim=[dim], data_offset=0),
        data=np.asarray(values, dtype=np.float64),
    )


def imu_payloads(
    stamps: np.ndarray, gyro: np.ndarray, acc: np.ndarray, frame_id: str
) -> list[bytes]:
    """CDR payloads of many Imu messages at once (the inverse of the fast decoder)."""
    template = typestore().serialize_cdr(
        imu_msg(
            0,
            frame_id=frame_id,
            angular_velocity_rad_s=(0, 0, 0),
            linear_acceleration_m_s2=(0, 0, 0),
        ),
        IMU,
    )
    size = len(template)
    floats_at = size - 37 * 8
    blob = np.tile(np.frombuffer(template, dtype=np.uint8), (len(stamps), 1))
    blob[:, 4:8] = (stamps // NS_PER_S).astype('<i4').view(np.uint8).reshape(-1, 4)
    blob[:, 8:12] = (stamps % NS_PER_S).astype('<u4').view(np.uint8).reshape(-1, 4)
    f = blob[:, floats_at:].copy().view('<f8')
    f[:, 13:16], f[:, 25:28] = gyro, acc
    blob[:, floats_at:] = f.view(np.uint8)
    return [row.tobytes() for row in blob]
