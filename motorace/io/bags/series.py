"""Typed, vectorised series of the node suite's input topics (issue 9).

Frozen dataclasses of numpy arrays, one per message type, decoded from a bag's serialised
messages.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from motorace.errors import BagError
from motorace.io.bags.cdr import columns_fast, columns_slow
from motorace.io.bags.core import (
    BATTERY,
    IMU,
    INPUT_TOPICS,
    JOINT,
    LOG_TIME,
    NAVSATFIX,
    NS_PER_S,
    TWIST,
    RawMessage,
)

if TYPE_CHECKING:
    from motorace.io.bags.reader import BagReader

__all__ = [
    'BatterySeries',
    'GpsFixSeries',
    'GpsVelSeries',
    'ImuSeries',
    'JointSeries',
    'Series',
    'decode_series',
    'read_series',
]


@dataclass(frozen=True, kw_only=True)
class Series:
    """Common columns: receive time and header stamp [ns], and a finite-values mask."""

    log_time_ns: np.ndarray
    stamp_ns: np.ndarray
    frame_id: str
    valid: np.ndarray = field(repr=False)

    def __len__(self) -> int:
        return len(self.log_time_ns)


@dataclass(frozen=True, kw_only=True)
class ImuSeries(Series):
    """``sensor_msgs/Imu`` columns (N,4 quaternion xyzw; N,3 vectors; N,9 covariances)."""

    orientation_xyzw: np.ndarray
    orientation_covariance: np.ndarray
    angular_velocity_rad_s: np.ndarray
    angular_velocity_covariance: np.ndarray
    linear_acceleration_m_s2: np.ndarray
    linear_acceleration_covariance: np.ndarray


@dataclass(frozen=True, kw_only=True)
class GpsFixSeries(Series):
    """``sensor_msgs/NavSatFix`` columns; ``valid`` also needs status >= 0."""

    status: np.ndarray
    latitude_deg: np.ndarray
    longitude_deg: np.ndarray
    altitude_m: np.ndarray
    position_covariance: np.ndarray
    covariance_type: np.ndarray


@dataclass(frozen=True, kw_only=True)
class GpsVelSeries(Series):
    """``geometry_msgs/TwistStamped`` columns (N,3)."""

    linear_m_s: np.ndarray
    angular_rad_s: np.ndarray

    @property
    def speed_m_s(self) -> np.ndarray:
        """Horizontal speed |(v_x, v_y)|."""
        return np.hypot(self.linear_m_s[:, 0], self.linear_m_s[:, 1])


@dataclass(frozen=True, kw_only=True)
class BatterySeries(Series):
    """``sensor_msgs/BatteryState`` columns; cell arrays (N, cells) padded with NaN."""

    voltage_v: np.ndarray
    current_a: np.ndarray
    temperature_c: np.ndarray
    percentage: np.ndarray
    charge_ah: np.ndarray
    capacity_ah: np.ndarray
    cell_voltage_v: np.ndarray
    cell_temperature_c: np.ndarray

    @property
    def discharge_power_w(self) -> np.ndarray:
        """Power out of the pack, V·(−I), positive while discharging."""
        return -self.voltage_v * self.current_a


@dataclass(frozen=True, kw_only=True)
class JointSeries(Series):
    """``sensor_msgs/JointState`` columns (N, joints) padded with NaN."""

    name: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


def _finite_rows(*arrays: np.ndarray) -> np.ndarray:
    n = len(arrays[0])
    ok = np.ones(n, dtype=bool)
    for a in arrays:
        ok &= np.isfinite(a.reshape(n, -1)).all(axis=1) if a.size else True
    return ok


_VEC = ('x', 'y', 'z')


def _f8(c: dict[str, Any], *paths: str) -> np.ndarray:
    """Columns stacked as float64 (N, len(paths)), or one column (N,)."""
    if len(paths) == 1:
        return np.asarray(c[paths[0]], dtype=np.float64)
    return np.column_stack([np.asarray(c[p], dtype=np.float64) for p in paths])


def _base(log_time_ns: np.ndarray, c: dict[str, Any]) -> dict[str, Any]:
    sec = c['header.stamp.sec'].astype(np.int64)
    return {
        'log_time_ns': log_time_ns,
        'stamp_ns': sec * NS_PER_S + c['header.stamp.nanosec'].astype(np.int64),
        'frame_id': c['header.frame_id'],
    }


def _imu(log_time_ns: np.ndarray, c: dict[str, Any]) -> ImuSeries:
    q = _f8(c, *(f'orientation.{k}' for k in ('x', 'y', 'z', 'w'))).reshape(-1, 4)
    w = _f8(c, *(f'angular_velocity.{k}' for k in _VEC)).reshape(-1, 3)
    a = _f8(c, *(f'linear_acceleration.{k}' for k in _VEC)).reshape(-1, 3)
    return ImuSeries(
        **_base(log_time_ns, c),
        valid=_finite_rows(q, w, a),
        orientation_xyzw=q,
        orientation_covariance=_f8(c, 'orientation_covariance'),
        angular_velocity_rad_s=w,
        angular_velocity_covariance=_f8(c, 'angular_velocity_covariance'),
        linear_acceleration_m_s2=a,
        linear_acceleration_covariance=_f8(c, 'linear_acceleration_covariance'),
    )


def _fix(log_time_ns: np.ndarray, c: dict[str, Any]) -> GpsFixSeries:
    status = c['status.status'].astype(np.int8)
    lat, lon = _f8(c, 'latitude'), _f8(c, 'longitude')
    return GpsFixSeries(
        **_base(log_time_ns, c),
        valid=_finite_rows(lat, lon) & (status >= 0),
        status=status,
        latitude_deg=lat,
        longitude_deg=lon,
        altitude_m=_f8(c, 'altitude'),
        position_covariance=_f8(c, 'position_covariance'),
        covariance_type=c['position_covariance_type'].astype(np.uint8),
    )


def _vel(log_time_ns: np.ndarray, c: dict[str, Any]) -> GpsVelSeries:
    lin = _f8(c, *(f'twist.linear.{k}' for k in _VEC)).reshape(-1, 3)
    ang = _f8(c, *(f'twist.angular.{k}' for k in _VEC)).reshape(-1, 3)
    return GpsVelSeries(
        **_base(log_time_ns, c), valid=_finite_rows(lin), linear_m_s=lin, angular_rad_s=ang
    )


def _battery(log_time_ns: np.ndarray, c: dict[str, Any]) -> BatterySeries:
    voltage, current = _f8(c, 'voltage'), _f8(c, 'current')
    return BatterySeries(
        **_base(log_time_ns, c),
        valid=_finite_rows(voltage, current),
        voltage_v=voltage,
        current_a=current,
        temperature_c=_f8(c, 'temperature'),
        percentage=_f8(c, 'percentage'),
        charge_ah=_f8(c, 'charge'),
        capacity_ah=_f8(c, 'capacity'),
        cell_voltage_v=_f8(c, 'cell_voltage'),
        cell_temperature_c=_f8(c, 'cell_temperature'),
    )


def _joint(log_time_ns: np.ndarray, c: dict[str, Any]) -> JointSeries:
    vel, eff = _f8(c, 'velocity'), _f8(c, 'effort')
    return JointSeries(
        **_base(log_time_ns, c),
        valid=_finite_rows(vel, eff),
        name=tuple(c['name']),
        position=_f8(c, 'position'),
        velocity=vel,
        effort=eff,
    )


_DECODERS = {IMU: _imu, NAVSATFIX: _fix, TWIST: _vel, BATTERY: _battery, JOINT: _joint}


def decode_series(
    msgtype: str, raws: Sequence[RawMessage], *, vectorised: bool = True
) -> tuple[Series, int]:
    """Typed columns of serialised messages of one input type.

    Messages sharing one CDR layout (same size, strings and sequence lengths: a sensor's
    stream) are decoded at once from their bytes; otherwise (or ``vectorised=False``) one by
    one, sequences padded with NaN to the longest.

    Returns
    -------
    series, undecodable
        The series of the decodable messages and how many could not be deserialised.
    """
    if msgtype not in _DECODERS:
        raise BagError(f'no typed reader for {msgtype} (have: {", ".join(_DECODERS)})')
    columns = columns_fast(msgtype, raws) if raws and vectorised else None
    kept = raws
    if columns is None:
        kept, msgs = [], []
        for raw in raws:
            try:
                msgs.append(raw.decode())
            except Exception:  # corrupt payloads are counted, not fatal
                continue
            kept.append(raw)
        columns = columns_slow(msgtype, msgs)
    log_time = np.fromiter(map(LOG_TIME, kept), dtype=np.int64, count=len(kept))
    return _DECODERS[msgtype](log_time, columns), len(raws) - len(kept)


def read_series(reader: BagReader, topic: str) -> Series:
    """Typed columns of one input topic of a bag (its type from :data:`INPUT_TOPICS`).

    Raises
    ------
    BagError
        If the topic is absent or has another type.
    """
    reader.require([topic])
    msgtype = reader.topics[topic]
    expected = INPUT_TOPICS.get(topic, msgtype)
    if msgtype != expected:
        raise BagError(f'{reader.path}: {topic} is {msgtype}, expected {expected}')
    series, bad = decode_series(msgtype, list(reader.raw_messages([topic])))
    if bad:
        reader.undecodable[topic] = reader.undecodable.get(topic, 0) + bad
    return series
