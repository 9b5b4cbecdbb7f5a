"""The one place where ROS messages become plain values and plain values become messages.

Inputs are checked here: a message that cannot be used raises :class:`RejectedError` with a
short ``reason`` (``'nan'``, ``'malformed'``, ``'no_fix'``; the estimation cores add
``'range'`` from their gates, :mod:`motorace.estimation.gates`) that the nodes count on
``/diagnostics``. :func:`nonfinite_field` is the last check of every outgoing message.
Times are integer nanoseconds (``stamp_ns``) on the node side and float seconds inside
the estimators.

Axes: the estimators (:mod:`motorace.estimation`) already work in REP-103 ``base_link``
(x forward, y left, z up) and the ENU plane of the track (``east_m``, ``north_m``), so body
vectors pass through unchanged. Roll keeps its sign between REP-103 and the model's SAE
axes; pitch is REP-103 (nose down positive) in every message (:mod:`motorace.frames`).
Sign conventions:
``sensor_msgs/BatteryState.current`` is negative while discharging, the estimators' pack
current is **positive while discharging** (:func:`battery_in`, :func:`battery_state_msg`).

Labelled arrays (``/lap/progress``, ``/lap/prediction``, ``/strategy/torque_limits``) are
``std_msgs/Float64MultiArray`` with one layout dimension whose ``label`` is the
comma-separated list of field names with units (the convention of
:func:`motorace.io.bags.labelled_array_msg` and the dashboard). A straight's label is
``S<k>:<start_m>-<end_m>``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import BatteryState, Imu, JointState, NavSatFix
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from motorace.estimation.gates import RejectedError
from motorace.estimation.live import OPTIONAL_NAN
from motorace.frames import quaternion_rpy
from motorace.units import NS_PER_S

__all__ = [
    'LEVELS',
    'BatteryReading',
    'RejectedError',
    'battery_in',
    'battery_state_msg',
    'cog_imu_msg',
    'diagnostics_msg',
    'fix_in',
    'imu_in',
    'labelled_in',
    'labelled_msg',
    'motor_in',
    'nonfinite_field',
    'odometry_msg',
    'speed_in',
    'stamp_ns',
    'straights_in',
    'straights_msg',
    'time_msg',
]

UNKNOWN_VAR = 1e6
"""Variance [rad²] reported for an angle that is not estimated (yaw of ``/imu/cog``)."""

LEVELS = {
    'OK': DiagnosticStatus.OK,
    'WARN': DiagnosticStatus.WARN,
    'ERROR': DiagnosticStatus.ERROR,
    'STALE': DiagnosticStatus.STALE,
}
_STRAIGHT = re.compile(r'^\s*(?P<name>[^:]+):(?P<start>[-+0-9.eE]+)-(?P<end>[-+0-9.eE]+)\s*$')


# ---- time ---------------------------------------------------------------------------------
def stamp_ns(stamp: Time) -> int:
    """``builtin_interfaces/Time`` to integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def time_msg(t_ns: int) -> Time:
    """Integer nanoseconds to ``builtin_interfaces/Time``."""
    t_ns = int(t_ns)
    return Time(sec=t_ns // NS_PER_S, nanosec=t_ns % NS_PER_S)


def _finite(reason_name: str, *values: float) -> None:
    if not all(math.isfinite(v) for v in values):
        raise RejectedError('nan', f'{reason_name} has NaN/inf')


# ---- inputs -------------------------------------------------------------------------------
def imu_in(msg: Imu) -> tuple[int, np.ndarray, np.ndarray]:
    """``(t_ns, gyro_radps, accel_mps2)`` of a raw IMU message (``imu_link``, REP-103)."""
    w, a = msg.angular_velocity, msg.linear_acceleration
    gyro = np.array((w.x, w.y, w.z))
    accel = np.array((a.x, a.y, a.z))
    if not (np.isfinite(gyro).all() and np.isfinite(accel).all()):
        raise RejectedError('nan', 'IMU rate or acceleration has NaN/inf')
    return stamp_ns(msg.header.stamp), gyro, accel


def fix_in(msg: NavSatFix) -> tuple[int, float, float]:
    """``(t_ns, lat_deg, lon_deg)`` of a ``sensor_msgs/NavSatFix`` with a fix."""
    if msg.status.status < 0:
        raise RejectedError('no_fix', f'NavSatFix status {msg.status.status}')
    _finite('NavSatFix latitude/longitude', msg.latitude, msg.longitude)
    if not (-90.0 <= msg.latitude <= 90.0 and -180.0 <= msg.longitude <= 180.0):
        raise RejectedError('malformed', f'NavSatFix at {msg.latitude}, {msg.longitude}')
    return stamp_ns(msg.header.stamp), float(msg.latitude), float(msg.longitude)


def speed_in(msg: TwistStamped) -> tuple[int, float, np.ndarray]:
    """``(t_ns, ground_speed_mps, v_enu)`` of a ``geometry_msgs/TwistStamped`` GPS velocity."""
    v = msg.twist.linear
    vel = np.array((v.x, v.y, v.z))
    if not np.isfinite(vel).all():
        raise RejectedError('nan', 'GPS velocity has NaN/inf')
    return stamp_ns(msg.header.stamp), float(math.hypot(v.x, v.y)), vel


@dataclass(frozen=True, kw_only=True)
class BatteryReading:
    """One pack measurement; ``current_a`` is **positive while discharging**."""

    t_ns: int
    voltage_v: float
    current_a: float
    temperature_c: float


def battery_in(msg: BatteryState) -> BatteryReading:
    """Pack voltage, current (sign flipped to discharge-positive) and cell temperature.

    The temperature is ``temperature`` or, when that is NaN, the hottest of
    ``cell_temperature`` (NaN when neither is given: the estimator skips it).
    """
    _finite('BatteryState voltage/current', msg.voltage, msg.current)
    if msg.voltage <= 0.0:
        raise RejectedError('malformed', f'BatteryState voltage {msg.voltage} V')
    temp = float(msg.temperature)
    cells = np.asarray(msg.cell_temperature, dtype=float)
    cells = cells[np.isfinite(cells)]
    if not math.isfinite(temp) and cells.size:
        temp = float(cells.max())
    return BatteryReading(
        t_ns=stamp_ns(msg.header.stamp),
        voltage_v=float(msg.voltage),
        current_a=-float(msg.current),
        temperature_c=temp,
    )


def motor_in(msg: JointState, joint: str) -> tuple[int, float, float]:
    """``(t_ns, speed_radps, torque_nm)`` of joint ``joint`` in a ``sensor_msgs/JointState``."""
    names = list(msg.name)
    if joint not in names:
        raise RejectedError('malformed', f'JointState has no joint {joint!r} (has {names})')
    k = names.index(joint)
    if len(msg.velocity) <= k or len(msg.effort) <= k:
        raise RejectedError('malformed', f'JointState {joint!r} lacks velocity or effort')
    speed, torque = float(msg.velocity[k]), float(msg.effort[k])
    _finite('JointState velocity/effort', speed, torque)
    return stamp_ns(msg.header.stamp), speed, torque


def labelled_in(msg: Float64MultiArray) -> dict[str, float]:
    """``{label: value}`` of a labelled ``Float64MultiArray`` (see the module docstring)."""
    dims = msg.layout.dim
    labels = [s.strip() for s in dims[0].label.split(',')] if dims else []
    if len(labels) != len(msg.data) or len(set(labels)) != len(labels):
        raise RejectedError('malformed', f'{len(labels)} labels for {len(msg.data)} values')
    return dict(zip(labels, (float(v) for v in msg.data), strict=True))


def straights_in(msg: Float64MultiArray) -> list[tuple[float, float, float]]:
    """``(start_m, end_m, torque_limit_nm)`` of each straight of ``/strategy/torque_limits``."""
    out = []
    for label, value in labelled_in(msg).items():
        m = _STRAIGHT.match(label)
        try:
            if m is None:
                raise ValueError(label)
            out.append((float(m['start']), float(m['end']), value))
        except (TypeError, ValueError):  # no match, or '1.0--5.0'
            raise RejectedError(
                'malformed', f'straight label {label!r} is not S<k>:<start>-<end>'
            ) from None
    return out


# ---- outputs ------------------------------------------------------------------------------
def nonfinite_field(msg: Any, prefix: str = '') -> str:
    """The first non-finite float field of a ROS message (nested, arrays), or ``''``.

    A labelled ``Float64MultiArray`` names its values by label; the contract's unknown
    values (:data:`~motorace.estimation.live.OPTIONAL_NAN`, e.g. ``lap_time_s`` before the
    first crossing) may be NaN.
    """
    if isinstance(msg, Float64MultiArray):
        labels = [s.strip() for s in msg.layout.dim[0].label.split(',')] if msg.layout.dim else []
        for k, v in enumerate(msg.data):
            name = labels[k] if k < len(labels) else f'data[{k}]'
            if not math.isfinite(v) and not (name in OPTIONAL_NAN and math.isnan(v)):
                return f'{prefix}{name}'
        return ''
    for name in msg.get_fields_and_field_types():
        value = getattr(msg, name)
        if isinstance(value, float):
            bad = not math.isfinite(value)
        elif hasattr(value, 'get_fields_and_field_types'):
            inner = nonfinite_field(value, f'{prefix}{name}.')
            if inner:
                return inner
            continue
        elif isinstance(value, (str, bytes, int)) or not len(value):
            continue
        else:
            arr = np.asarray(value)
            bad = arr.dtype.kind == 'f' and not np.isfinite(arr).all()
        if bad:
            return f'{prefix}{name}'
    return ''


def _set_quaternion(target, roll: float, pitch: float, yaw: float) -> None:
    target.x, target.y, target.z, target.w = quaternion_rpy(roll, pitch, yaw)


def cog_imu_msg(
    t_ns: int,
    *,
    gyro_radps: np.ndarray,
    accel_mps2: np.ndarray,
    accel_std_mps2: np.ndarray,
    gyro_std_radps: float,
    roll_rad: float,
    pitch_rad: float,
    roll_pitch_cov: np.ndarray,
) -> Imu:
    """``/imu/cog``: CoG rate and specific force in ``base_link`` with the lean estimate.

    ``orientation`` is roll and pitch (REP-103: pitch positive nose down) with yaw 0; yaw is
    not estimated, so its variance is :data:`UNKNOWN_VAR`.
    """
    msg = Imu()
    msg.header.stamp = time_msg(t_ns)
    msg.header.frame_id = 'base_link'
    _set_quaternion(msg.orientation, roll_rad, pitch_rad, 0.0)
    cov = np.zeros((3, 3))
    cov[:2, :2] = roll_pitch_cov
    cov[2, 2] = UNKNOWN_VAR
    msg.orientation_covariance = cov.ravel()
    g = msg.angular_velocity
    g.x, g.y, g.z = (float(v) for v in gyro_radps)
    msg.angular_velocity_covariance = (np.eye(3) * gyro_std_radps**2).ravel()
    a = msg.linear_acceleration
    a.x, a.y, a.z = (float(v) for v in accel_mps2)
    msg.linear_acceleration_covariance = np.diag(np.asarray(accel_std_mps2) ** 2).ravel()
    return msg


def odometry_msg(
    t_ns: int,
    *,
    east_m: float,
    north_m: float,
    yaw_rad: float,
    roll_rad: float,
    pitch_rad: float,
    speed_mps: float,
    speed_std_mps: float,
    yaw_rate_radps: float,
    position_std_m: float,
) -> Odometry:
    """``/vehicle/odom``: position on the track's ENU plane (``map``), speed in ``base_link``."""
    msg = Odometry()
    msg.header.stamp = time_msg(t_ns)
    msg.header.frame_id = 'map'
    msg.child_frame_id = 'base_link'
    p = msg.pose.pose.position
    p.x, p.y = float(east_m), float(north_m)
    _set_quaternion(msg.pose.pose.orientation, roll_rad, pitch_rad, yaw_rad)
    pose_cov = np.diag([position_std_m**2] * 2 + [UNKNOWN_VAR] * 4)
    msg.pose.covariance = pose_cov.ravel()
    msg.twist.twist.linear.x = float(speed_mps)
    msg.twist.twist.angular.z = float(yaw_rate_radps)
    twist_cov = np.diag([speed_std_mps**2] + [UNKNOWN_VAR] * 5)
    msg.twist.covariance = twist_cov.ravel()
    return msg


def labelled_msg(fields: Mapping[str, float]) -> Float64MultiArray:
    """A labelled ``Float64MultiArray`` of ``{label: value}`` (see the module docstring)."""
    msg = Float64MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label=','.join(fields), size=len(fields), stride=len(fields))
    ]
    msg.data = [float(v) for v in fields.values()]
    return msg


def straights_msg(segments: Sequence[Any]) -> Float64MultiArray:
    """``/strategy/torque_limits``: one torque limit [N·m] per plan segment, by range.

    ``segments`` have ``start_m``, ``end_m`` and ``torque_limit_nm`` (a strategy ``Segment``).
    """
    return labelled_msg(
        {
            f'S{k}:{g.start_m:.1f}-{g.end_m:.1f}': g.torque_limit_nm
            for k, g in enumerate(segments, start=1)
        }
    )


def battery_state_msg(
    t_ns: int,
    *,
    soc: float,
    voltage_v: float,
    current_a: float,
    temperature_c: float,
    capacity_ah: float,
) -> BatteryState:
    """``/battery/state``: ``percentage`` = SOC on 0–1 (BatteryState), discharge current < 0."""
    msg = BatteryState()
    msg.header.stamp = time_msg(t_ns)
    msg.header.frame_id = 'battery'
    msg.voltage = float(voltage_v)
    msg.current = -float(current_a)
    msg.temperature = float(temperature_c)
    msg.percentage = float(min(max(soc, 0.0), 1.0))
    msg.capacity = msg.design_capacity = float(capacity_ah)
    msg.charge = float(msg.percentage * capacity_ah)
    msg.power_supply_status = (
        BatteryState.POWER_SUPPLY_STATUS_DISCHARGING
        if current_a > 0.0
        else BatteryState.POWER_SUPPLY_STATUS_CHARGING
        if current_a < 0.0
        else BatteryState.POWER_SUPPLY_STATUS_NOT_CHARGING
    )
    msg.power_supply_technology = BatteryState.POWER_SUPPLY_TECHNOLOGY_LION
    msg.present = True
    return msg


def diagnostics_msg(
    t_ns: int, name: str, level: str, message: str, values: Mapping[str, object]
) -> DiagnosticArray:
    """``/diagnostics`` with one status ``name`` at ``level`` (OK/WARN/ERROR/STALE)."""
    status = DiagnosticStatus(
        level=LEVELS[level],
        name=name,
        message=message,
        hardware_id='motorace',
        values=[KeyValue(key=k, value=_text(v)) for k, v in values.items()],
    )
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = time_msg(t_ns)
    return msg


def _text(value: object) -> str:
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)
