"""A measured log on one uniform time grid: the signals the diagnosis compares against.

Every stream of the bag is put on a common grid of step ``dt_s`` (header stamps, s since the
first sample) by linear interpolation; a grid point further than ``gap_factor`` source
intervals from its nearest source sample is NaN, so a dropout is never bridged. Signal names
and sign conventions (SI, current positive = discharge):

``current_a``, ``voltage_v``, ``temperature_c`` (pack, ``/battery/measured``;
``current_sq_a2``: the current's mean square over a grid step, for the ohmic heat);
``motor_speed_rad_s``, ``torque_nm`` (``/motor/state``); ``gps_speed_mps``
(``/gps/vel``); ``east_m``, ``north_m``, ``altitude_m`` (``/gps/fix``, local tangent plane);
``imu_a{x,y,z}_mps2``, ``imu_w{x,y,z}_radps``, ``imu_alpha_x_radps2`` (roll acceleration,
differentiated at the IMU rate) (``/imu/data_raw``, ``imu_link``, REP-103);
``lat_deg``, ``lon_deg``, ``gps_ve_mps``, ``gps_vn_mps`` (``/gps``);
``motor_temperature_c``, ``id_a``, ``iq_a``, ``ud_v``, ``uq_v`` (``/emoto/controller``, when
present, or a ``/motor/temperature`` Temperature topic).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from motorace.errors import DataError
from motorace.topics import (
    BATTERY_MEASURED,
    EMOTO_CONTROLLER,
    GPS_FIX,
    GPS_VEL,
    IMU_RAW,
    MOTOR_STATE,
    MOTOR_TEMPERATURE,
)

__all__ = ['DiagLog', 'load_log', 'log_from_messages', 'on_grid']

_TOPICS = (
    BATTERY_MEASURED.path,
    MOTOR_STATE.path,
    GPS_VEL.path,
    GPS_FIX.path,
    IMU_RAW.path,
    MOTOR_TEMPERATURE.path,
    EMOTO_CONTROLLER.path,
)

Array = NDArray[np.float64]
#: One input signal: receive stamps (int ns) and values.
_Stream = tuple[NDArray[np.int64], Array]
_NS = 1e-9


@dataclass(frozen=True, kw_only=True)
class DiagLog:
    """Signals of one log on a uniform grid ``t_s`` (NaN where not measured)."""

    source: str
    t_s: Array
    signals: Mapping[str, Array] = field(repr=False)
    damage: str | None = None
    """The bag's damage (truncated, corrupt: only its intact part is here), else None."""

    @property
    def dt_s(self) -> float:
        """Grid step."""
        return float(self.t_s[1] - self.t_s[0]) if self.t_s.size > 1 else 0.0

    def has(self, *names: str) -> bool:
        """Whether every named signal is present with some finite samples."""
        return all(n in self.signals and np.isfinite(self.signals[n]).any() for n in names)

    def __getitem__(self, name: str) -> Array:
        if name not in self.signals:
            have = ', '.join(sorted(self.signals)) or 'none'
            raise DataError(f'{self.source}: no signal {name!r} in the log (have: {have})')
        return self.signals[name]

    def window(self, lo: int, hi: int) -> DiagLog:
        """The samples ``lo:hi`` as a log of their own (times unchanged)."""
        return DiagLog(
            source=self.source,
            t_s=self.t_s[lo:hi],
            signals={k: v[lo:hi] for k, v in self.signals.items()},
            damage=self.damage,
        )


def on_grid(t_src: Array, values: Array, t_grid: Array, gap_factor: float = 3.0) -> Array:
    """``values`` on the uniform ``t_grid``; NaN further than ``gap_factor`` intervals away.

    A source denser than half the grid step is averaged over each grid cell (centred on the
    grid time: white noise falls by the square root of the samples in it); a sparser one is
    interpolated linearly. Non-finite source samples are dropped first (a gap of their own).
    """
    t_src = np.asarray(t_src, dtype=float)
    values = np.asarray(values, dtype=float)
    ok = np.isfinite(t_src) & np.isfinite(values)
    t_src, values = t_src[ok], values[ok]
    out = np.full(t_grid.shape, np.nan)
    if t_src.size < 2 or t_grid.size < 2:
        return out
    order = np.argsort(t_src, kind='stable')
    t_src, values = t_src[order], values[order]
    median = float(np.median(np.diff(t_src)))
    step = float(t_grid[1] - t_grid[0])
    if median < 0.5 * step:
        cell = np.round((t_src - t_grid[0]) / step).astype(np.int64)
        inside = (cell >= 0) & (cell < t_grid.size)
        sums = np.bincount(cell[inside], values[inside], minlength=t_grid.size)
        counts = np.bincount(cell[inside], minlength=t_grid.size)
        full = counts >= max(1, int(0.5 * step / max(median, 1e-12)))
        out[full] = sums[full] / counts[full]
        return out
    k = np.clip(np.searchsorted(t_src, t_grid), 1, t_src.size - 1)
    near = np.minimum(np.abs(t_grid - t_src[k - 1]), np.abs(t_src[k] - t_grid))
    span = t_src[k] - t_src[k - 1]
    inside = (t_grid >= t_src[0]) & (t_grid <= t_src[-1])
    good = (inside & (span <= gap_factor * max(median, 1e-9))) | (near < 1e-9)
    out[good] = np.interp(t_grid[good], t_src, values)
    return out


def _local_plane(lat: Array, lon: Array) -> tuple[Array, Array]:
    ok = np.isfinite(lat) & np.isfinite(lon)
    if not ok.any():
        return lat * np.nan, lon * np.nan
    lat0, lon0 = float(np.median(lat[ok])), float(np.median(lon[ok]))
    r = 6_371_000.0
    north = np.radians(lat - lat0) * r
    east = np.radians(lon - lon0) * r * np.cos(np.radians(lat0))
    return east, north


def _series(raws: Mapping[str, list], topic: str):
    """Typed columns of one input topic (its type from the node-suite contract)."""
    from motorace.io import bags

    series, _ = bags.decode_series(raws[topic][0].msgtype, raws[topic])
    return series


def _streams(raws: Mapping[str, list], source: str) -> tuple[dict[str, _Stream], int]:
    """``name -> (stamp ns, values)`` of every signal found, and the first stamp (ns)."""
    out: dict[str, _Stream] = {}
    if raws.get(BATTERY_MEASURED.path):
        b = _series(raws, BATTERY_MEASURED.path)
        out['current_a'] = (b.stamp_ns, -b.current_a)
        out['current_sq_a2'] = (b.stamp_ns, b.current_a * b.current_a)
        out['voltage_v'] = (b.stamp_ns, b.voltage_v)
        out['temperature_c'] = (b.stamp_ns, b.temperature_c)
    if raws.get(MOTOR_STATE.path):
        m = _series(raws, MOTOR_STATE.path)
        if m.velocity.shape[1]:
            out['motor_speed_rad_s'] = (m.stamp_ns, m.velocity[:, 0])
        if m.effort.shape[1]:
            out['torque_nm'] = (m.stamp_ns, m.effort[:, 0])
    if raws.get(GPS_VEL.path):
        v = _series(raws, GPS_VEL.path)
        out['gps_speed_mps'] = (v.stamp_ns, v.speed_m_s)
        out['gps_ve_mps'] = (v.stamp_ns, v.linear_m_s[:, 0])
        out['gps_vn_mps'] = (v.stamp_ns, v.linear_m_s[:, 1])
    if raws.get(GPS_FIX.path):
        f = _series(raws, GPS_FIX.path)
        lat = np.where(f.valid, f.latitude_deg, np.nan)
        lon = np.where(f.valid, f.longitude_deg, np.nan)
        east, north = _local_plane(lat, lon)
        out['lat_deg'] = (f.stamp_ns, lat)
        out['lon_deg'] = (f.stamp_ns, lon)
        out['east_m'] = (f.stamp_ns, east)
        out['north_m'] = (f.stamp_ns, north)
        out['altitude_m'] = (f.stamp_ns, f.altitude_m)
    if raws.get(IMU_RAW.path):
        out.update(_imu_streams(_series(raws, IMU_RAW.path)))
    out.update(_extra_streams(raws))
    if not out:
        raise DataError(f'{source}: none of the input topics of the diagnosis is in the log')
    t0 = min(int(np.min(t)) for t, _ in out.values() if len(t))
    return out, t0


def _imu_streams(imu) -> dict[str, _Stream]:
    """Gyro, accelerometer and the roll acceleration (derivative at the native rate)."""
    from scipy.signal import savgol_filter

    t, w, f = imu.stamp_ns, imu.angular_velocity_rad_s, imu.linear_acceleration_m_s2
    out = {f'imu_w{a}_radps': (t, w[:, k]) for k, a in enumerate('xyz')}
    out |= {f'imu_a{a}_mps2': (t, f[:, k]) for k, a in enumerate('xyz')}
    if t.size > 25:
        dt = float(np.median(np.diff(t))) * _NS
        window = max(5, round(0.05 / dt) | 1)
        if t.size > window:
            alpha = savgol_filter(w[:, 0], window, 2, deriv=1, delta=dt)
            out['imu_alpha_x_radps2'] = (t, alpha)
    return out


def _extra_streams(raws: Mapping[str, list]) -> dict[str, _Stream]:
    """Controller signals of an eMoto import and the winding temperature topic."""
    out: dict[str, _Stream] = {}
    if raws.get(EMOTO_CONTROLLER.path):
        from motorace.io.emoto import CONTROLLER_LABELS

        msgs = raws[EMOTO_CONTROLLER.path]
        stamps = np.array([r.log_time_ns for r in msgs], dtype=np.int64)
        rows = [np.asarray(r.decode().data, dtype=float) for r in msgs]
        data = np.array(rows).reshape(len(rows), -1)
        for name in ('motor_temperature_c', 'id_a', 'iq_a', 'ud_v', 'uq_v'):
            col = CONTROLLER_LABELS.index(name)
            if data.shape[1] > col:
                out[name] = (stamps, data[:, col])
    if raws.get(MOTOR_TEMPERATURE.path):
        from motorace.io.bags import stamp_ns

        msgs = [r.decode() for r in raws[MOTOR_TEMPERATURE.path]]
        stamps = np.array([stamp_ns(m) for m in msgs], dtype=np.int64)
        out['motor_temperature_c'] = (stamps, np.array([float(m.temperature) for m in msgs]))
    return out


def log_from_messages(messages: Iterable, source: str, dt_s: float = 0.1) -> DiagLog:
    """A :class:`DiagLog` from serialised messages (:class:`~motorace.io.bags.RawMessage`)."""
    if not 0.0 < dt_s <= 5.0:
        raise DataError(f'grid step {dt_s!r} s out of (0, 5]')
    raws: dict[str, list] = {}
    for raw in messages:
        if raw.topic in _TOPICS:
            raws.setdefault(raw.topic, []).append(raw)
    streams, t0 = _streams(raws, source)
    t_end = max(float(np.max(t) - t0) * _NS for t, _ in streams.values() if len(t))
    grid = np.arange(0.0, t_end + 0.5 * dt_s, dt_s)
    signals = {
        name: on_grid((t - t0).astype(np.float64) * _NS, v, grid, gap_factor=3.0)
        for name, (t, v) in streams.items()
    }
    return DiagLog(source=source, t_s=grid, signals=signals)


def load_log(path: str | Path, dt_s: float = 0.1) -> DiagLog:
    """Read a bag into a :class:`DiagLog` on a grid of step ``dt_s``.

    Raises
    ------
    BagError, DataError
        Unreadable bag, or none of the signals the diagnosis uses.
    """
    from motorace.io.bags import BagReader

    with BagReader(path) as reader:
        topics = [t for t in _TOPICS if t in reader.topics]
        log = log_from_messages(list(reader.raw_messages(topics)), str(path), dt_s)
        return dataclasses.replace(log, damage=reader.damage) if reader.damage else log
