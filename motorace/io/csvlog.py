"""Import data-logger CSV exports through a column-mapping YAML (``params/logmaps/``).

A mapping names, for each input topic, the CSV column of each quantity and an affine
conversion to SI (``value = raw * scale + offset``), so RaceChrono, AiM or any logger's
export becomes the input topics of the node suite. A negative scale flips an axis into
REP-103 (x forward, y left, z up); BatteryState wants the current negative while
discharging. Each row gives one message per mapped topic; a row whose required cells are
empty or not numbers is rejected for that topic and counted by reason.
"""

from __future__ import annotations

import csv
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from motorace.config import build, load_yaml, param, resolve
from motorace.errors import DataError
from motorace.io import bags
from motorace.topics import BATTERY_MEASURED, GPS_FIX, GPS_VEL, IMU_RAW, MOTOR_STATE
from motorace.units import NS_PER_S

__all__ = [
    'Column',
    'CsvImport',
    'LogMap',
    'import_csv',
    'load_logmap',
    'read_csv_log',
]


@dataclass(frozen=True, kw_only=True)
class Column:
    """One CSV column and its conversion to SI: ``raw * scale + offset``."""

    column: str = param('header text of the column')
    scale: float = param('multiplier to SI units', default=1.0)
    offset: float = param('added after scaling, SI units', default=0.0)


@dataclass(frozen=True, kw_only=True)
class GpsFixMap:
    """``/gps/fix`` columns."""

    latitude_deg: Column = param('latitude [deg], north positive')
    longitude_deg: Column = param('longitude [deg], east positive')
    altitude_m: Column | None = param('altitude [m] (NaN when absent)', default=None)


@dataclass(frozen=True, kw_only=True)
class GpsVelMap:
    """``/gps/vel`` columns: speed over ground and course (x east, y north)."""

    speed_m_s: Column = param('speed over ground [m/s]')
    course_deg: Column | None = param('course over ground [deg from north, cw]', default=None)


@dataclass(frozen=True, kw_only=True)
class ImuMap:
    """``/imu/data_raw`` columns in REP-103 axes; a missing group is flagged unknown."""

    accel_x_m_s2: Column | None = param('longitudinal acceleration [m/s^2]', default=None)
    accel_y_m_s2: Column | None = param('lateral acceleration, left + [m/s^2]', default=None)
    accel_z_m_s2: Column | None = param('vertical acceleration, up + [m/s^2]', default=None)
    gyro_x_rad_s: Column | None = param('roll rate [rad/s]', default=None)
    gyro_y_rad_s: Column | None = param('pitch rate [rad/s]', default=None)
    gyro_z_rad_s: Column | None = param('yaw rate [rad/s]', default=None)


@dataclass(frozen=True, kw_only=True)
class BatteryMap:
    """``/battery/measured`` columns."""

    voltage_v: Column = param('pack voltage [V]')
    current_a: Column = param('pack current [A], negative while discharging')
    temperature_c: Column | None = param('pack temperature [degC]', default=None)


@dataclass(frozen=True, kw_only=True)
class MotorMap:
    """``/motor/state`` columns."""

    speed_rad_s: Column = param('motor speed [rad/s]')
    torque_nm: Column | None = param('motor torque [N m]', default=None)


@dataclass(frozen=True, kw_only=True)
class Topics:
    """Which input topics the CSV feeds."""

    gps_fix: GpsFixMap | None = param(GPS_FIX.path, default=None)
    gps_vel: GpsVelMap | None = param(GPS_VEL.path, default=None)
    imu: ImuMap | None = param(IMU_RAW.path, default=None)
    battery: BatteryMap | None = param(BATTERY_MEASURED.path, default=None)
    motor: MotorMap | None = param(MOTOR_STATE.path, default=None)


@dataclass(frozen=True, kw_only=True)
class LogMap:
    """A column-mapping file."""

    description: str = param('which logger export this reads', default='')
    delimiter: str = param('field separator', default=',')
    header_line: int = param('0-based line number of the column names', default=0, ge=0)
    skip_after_header: int = param('lines after the header to skip (units)', default=0, ge=0)
    time: Column = param('time column, converted to seconds')
    topics: Topics = param('the topics and their columns')


@dataclass(frozen=True, kw_only=True)
class CsvImport:
    """Messages of one CSV file with counts per topic and rejections per reason."""

    source: str
    messages: tuple[tuple[str, Any, int], ...]
    kept: dict[str, int]
    rejected: dict[str, int]
    duration_s: float


def load_logmap(name_or_path: str | Path) -> LogMap:
    """Load a mapping by shipped name (``racechrono``, ``aim``) or YAML path."""
    path = resolve('logmaps', name_or_path)
    return build(LogMap, load_yaml(path), str(path))


class _RowError(Exception):
    """A required cell is empty or not a number (``args[0]`` is the reason)."""


def _value(row: dict[str, str], col: Column | None, required: bool = True) -> float:
    if col is None:
        return math.nan
    text = (row.get(col.column) or '').strip()
    if not text:
        if required:
            raise _RowError('empty')
        return math.nan
    try:
        return float(text) * col.scale + col.offset
    except ValueError:
        raise _RowError('not_a_number') from None


def _check_columns(logmap: LogMap, header: list[str], source: str) -> None:
    missing = []
    for group in (logmap.time, logmap.topics):
        stack = [group]
        while stack:
            item = stack.pop()
            if isinstance(item, Column):
                if item.column not in header:
                    missing.append(item.column)
            elif item is not None:
                stack.extend(getattr(item, f) for f in item.__dataclass_fields__)
    if missing:
        raise DataError(f'{source}: columns not found: {", ".join(sorted(set(missing)))}')


def _gps_fix(m: GpsFixMap, row: dict[str, str], t: int) -> Any:
    return bags.navsatfix_msg(
        t,
        latitude_deg=_value(row, m.latitude_deg),
        longitude_deg=_value(row, m.longitude_deg),
        altitude_m=_value(row, m.altitude_m, required=False),
    )


def _gps_vel(m: GpsVelMap, row: dict[str, str], t: int) -> Any:
    speed = _value(row, m.speed_m_s)
    course = math.radians(_value(row, m.course_deg, required=False))
    if math.isnan(course):  # no course: speed along x, direction unknown
        return bags.twist_msg(t, linear_m_s=(speed, 0.0, 0.0))
    return bags.twist_msg(t, linear_m_s=(speed * math.sin(course), speed * math.cos(course), 0.0))


def _imu(m: ImuMap, row: dict[str, str], t: int) -> Any:
    acc = [_value(row, getattr(m, f'accel_{a}_m_s2'), required=False) for a in 'xyz']
    gyro = [_value(row, getattr(m, f'gyro_{a}_rad_s'), required=False) for a in 'xyz']
    if all(math.isnan(x) for x in acc + gyro):
        raise _RowError('empty')

    def known(values: list[float]) -> tuple[list[float], list[float] | None]:
        """Zeros and covariance[0] = -1 (REP-145 "unknown") for a group with gaps."""
        if any(math.isnan(x) for x in values):
            return [0.0 if math.isnan(x) else x for x in values], [-1.0] + [0.0] * 8
        return values, None

    (acc, acc_cov), (gyro, gyro_cov) = known(acc), known(gyro)
    return bags.imu_msg(
        t,
        angular_velocity_rad_s=gyro,
        linear_acceleration_m_s2=acc,
        angular_velocity_covariance=gyro_cov,
        linear_acceleration_covariance=acc_cov,
    )


def _battery(m: BatteryMap, row: dict[str, str], t: int) -> Any:
    return bags.battery_msg(
        t,
        voltage_v=_value(row, m.voltage_v),
        current_a=_value(row, m.current_a),
        temperature_c=_value(row, m.temperature_c, required=False),
    )


def _motor(m: MotorMap, row: dict[str, str], t: int) -> Any:
    torque = _value(row, m.torque_nm, required=False)
    return bags.joint_state_msg(t, velocity=[_value(row, m.speed_rad_s)], effort=[torque])


#: Builds one topic's message from its column mapping, the row and its time (ns).
_Builder = Callable[[Any, dict[str, str], int], Any]

_BUILDERS: dict[str, tuple[str, _Builder]] = {
    'gps_fix': (GPS_FIX.path, _gps_fix),
    'gps_vel': (GPS_VEL.path, _gps_vel),
    'imu': (IMU_RAW.path, _imu),
    'battery': (BATTERY_MEASURED.path, _battery),
    'motor': (MOTOR_STATE.path, _motor),
}


def _row_messages(
    topics: Topics, row: dict[str, str], t: int, rejected: Counter[str]
) -> list[tuple[str, Any, int]]:
    """Messages of one row, topic by topic, so a bad cell only loses its own topic."""
    out = []
    for name, (topic, make) in _BUILDERS.items():
        mapping = getattr(topics, name)
        if mapping is None:
            continue
        try:
            out.append((topic, make(mapping, row, t), t))
        except _RowError as exc:
            rejected[f'{name}_{exc.args[0]}'] += 1
    return out


def read_csv_log(path: str | Path, logmap: LogMap) -> CsvImport:
    """Read a logger CSV into input-topic messages (receive time = header stamp = CSV time).

    Raises
    ------
    DataError
        If the file is unreadable, too short or lacks a mapped column.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding='utf-8-sig', errors='replace').splitlines()
    except OSError as exc:
        raise DataError(f'{path}: cannot read ({exc.strerror or exc})') from exc
    if len(lines) <= logmap.header_line:
        raise DataError(f'{path}: no header at line {logmap.header_line + 1}')
    rows = csv.reader(lines[logmap.header_line :], delimiter=logmap.delimiter)
    header = [h.strip() for h in next(rows)]
    _check_columns(logmap, header, str(path))
    out: list[tuple[str, Any, int]] = []
    rejected: Counter[str] = Counter()
    times = []
    for i, cells in enumerate(rows):
        if i < logmap.skip_after_header or not any(c.strip() for c in cells):
            continue
        row = dict(zip(header, cells, strict=False))
        try:
            t_s = _value(row, logmap.time)
        except _RowError as exc:
            rejected[f'time_{exc.args[0]}'] += 1
            continue
        if t_s < 0:
            rejected['time_negative'] += 1
            continue
        t = round(t_s * NS_PER_S)
        times.append(t)
        out.extend(_row_messages(logmap.topics, row, t, rejected))
    if not times:
        raise DataError(f'{path}: no data rows after the header')
    if not out:
        reasons = ', '.join(f'{k} {v}' for k, v in rejected.most_common(3))
        raise DataError(
            f'{path}: no row gave a message (rejected: {reasons}); expected a logger CSV '
            'with the columns of the --map'
        )
    out.sort(key=lambda item: item[2])
    return CsvImport(
        source=str(path),
        messages=tuple(out),
        kept=dict(sorted(Counter(topic for topic, _, _ in out).items())),
        rejected=dict(sorted(rejected.items())),
        duration_s=(max(times) - min(times)) / NS_PER_S,
    )


def import_csv(
    path: str | Path, logmap: str | Path | LogMap, out: str | Path, *, overwrite: bool = False
) -> tuple[CsvImport, dict[str, int]]:
    """Convert a logger CSV to a rosbag2; returns the parse result and counts per topic."""
    mapping = logmap if isinstance(logmap, LogMap) else load_logmap(logmap)
    result = read_csv_log(path, mapping)
    return result, bags.write_bag(out, result.messages, overwrite=overwrite)
