"""Export a bag as tables: one per topic, Parquet (pyarrow) or CSV, columns named with units.

Each table has ``log_time_ns`` (int64: the bag's receive time) and, for stamped messages,
``stamp_ns`` (int64: the header stamp), then the message's numeric fields flattened: nested
fields joined by ``_`` (``angular_velocity_x``), arrays one column per element
(``cell_voltage_v_0`` ..., padded with NaN to the longest message of the topic), a labelled
``Float64MultiArray`` one column per label, a JointState one column per joint and quantity.
A field whose unit the contract knows carries it in its name (``voltage_v``,
``velocity_rad_s_motor``) and, in Parquet, in the column's metadata (``unit``). The output
directory (``tables.json`` indexes topic -> file, rows and columns) is written atomically.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np

from motorace.atomic import replacing
from motorace.errors import UsageError
from motorace.io import bags

__all__ = ['INDEX', 'export_tables', 'topic_table']

INDEX = 'tables.json'
"""The index file of an export directory (topic -> file, rows, columns with units)."""

_UNITS: Mapping[str, Mapping[str, tuple[str, str]]] = {
    'sensor_msgs/msg/BatteryState': {
        'voltage': ('voltage_v', 'V'),
        'current': ('current_a', 'A'),
        'temperature': ('temperature_c', 'degC'),
        'charge': ('charge_ah', 'Ah'),
        'capacity': ('capacity_ah', 'Ah'),
        'design_capacity': ('design_capacity_ah', 'Ah'),
        'percentage': ('percentage', '1'),
        'cell_voltage': ('cell_voltage_v', 'V'),
        'cell_temperature': ('cell_temperature_c', 'degC'),
    },
    'sensor_msgs/msg/JointState': {
        'position': ('position_rad', 'rad'),
        'velocity': ('velocity_rad_s', 'rad/s'),
        'effort': ('effort_nm', 'Nm'),
    },
    'sensor_msgs/msg/Imu': {
        'angular_velocity': ('angular_velocity_rad_s', 'rad/s'),
        'linear_acceleration': ('linear_acceleration_m_s2', 'm/s^2'),
    },
    'sensor_msgs/msg/NavSatFix': {
        'latitude': ('latitude_deg', 'deg'),
        'longitude': ('longitude_deg', 'deg'),
        'altitude': ('altitude_m', 'm'),
    },
    'sensor_msgs/msg/Temperature': {'temperature': ('temperature_c', 'degC')},
    'geometry_msgs/msg/TwistStamped': {'twist': ('twist', '')},
    'nav_msgs/msg/Odometry': {},
}
_LINEAR = {'linear': ('linear_m_s', 'm/s'), 'angular': ('angular_rad_s', 'rad/s')}


def _flat(
    msg: Any, prefix: str, units: Mapping[str, tuple[str, str]]
) -> Iterator[tuple[str, str, Any]]:
    """``(column, unit, value)`` of a message's numeric fields (module docstring)."""
    for name in msg.__dataclass_fields__:
        if name in ('header', '__msgtype__'):
            continue
        value = getattr(msg, name)
        column, unit = units.get(name, (name, ''))
        key = f'{prefix}{column}'
        if hasattr(value, '__dataclass_fields__'):
            inner = _LINEAR if name == 'twist' else {}
            for sub, u, v in _flat(value, f'{key}_', inner):
                yield sub, u or unit, v
        elif isinstance(value, bool | int | float | np.integer | np.floating):
            yield key, unit, float(value) if not isinstance(value, bool) else int(value)
        elif isinstance(value, np.ndarray) and value.dtype.kind in 'fiu':
            for k, v in enumerate(value.ravel()):
                yield f'{key}_{k}', unit, float(v)


def _row(msg: Any) -> dict[str, tuple[str, Any]]:
    """One message as ``column -> (unit, value)``."""
    msgtype = msg.__msgtype__
    if msgtype == 'std_msgs/msg/Float64MultiArray':
        dims = msg.layout.dim
        labels = [s.strip() for s in dims[0].label.split(',')] if dims else []
        return {
            (labels[k] if k < len(labels) and labels[k] else f'data_{k}'): ('', float(v))
            for k, v in enumerate(msg.data)
        }
    units = _UNITS.get(msgtype, {})
    if msgtype == 'sensor_msgs/msg/JointState':
        out = {}
        for q in ('position', 'velocity', 'effort'):
            column, unit = units[q]
            for k, v in enumerate(getattr(msg, q)):
                joint = msg.name[k] if k < len(msg.name) else str(k)
                out[f'{column}_{joint}'] = (unit, float(v))
        return out
    return {c: (u, v) for c, u, v in _flat(msg, '', units)}


def topic_table(
    reader: bags.BagReader, topic: str
) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """The columns of one topic (name -> array, time columns int64) and their units."""
    times, stamps, rows = [], [], []
    for raw in reader.raw_messages({topic: reader.topics[topic]}):
        msg = raw.decode()
        times.append(raw.log_time_ns)
        if hasattr(msg, 'header'):
            stamps.append(bags.stamp_ns(msg))
        rows.append(_row(msg))
    columns: dict[str, np.ndarray] = {'log_time_ns': np.array(times, dtype=np.int64)}
    units = {'log_time_ns': 'ns'}
    if stamps:
        columns['stamp_ns'] = np.array(stamps, dtype=np.int64)
        units['stamp_ns'] = 'ns'
    names: dict[str, str] = {}
    for row in rows:
        for name, (unit, _) in row.items():
            names.setdefault(name, unit)
    for name, unit in names.items():
        columns[name] = np.array([r[name][1] if name in r else math.nan for r in rows])
        units[name] = unit
    return columns, units


def _file_name(topic: str) -> str:
    return topic.strip('/').replace('/', '__') or 'root'


def _write_parquet(
    path: Path, columns: Mapping[str, np.ndarray], units: Mapping[str, str]
) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    fields = [
        pa.field(n, pa.from_numpy_dtype(a.dtype), metadata={'unit': units[n]})
        for n, a in columns.items()
    ]
    table = pa.Table.from_arrays([pa.array(a) for a in columns.values()], schema=pa.schema(fields))
    pq.write_table(table, path)


def _write_csv(path: Path, columns: Mapping[str, np.ndarray], units: Mapping[str, str]) -> None:
    with path.open('w', newline='', encoding='utf-8') as fh:
        writer = csv.writer(fh)
        writer.writerow(list(columns))
        arrays = list(columns.values())
        for k in range(len(arrays[0]) if arrays else 0):
            writer.writerow([repr(a[k].item()) for a in arrays])


def export_tables(
    bag: str | Path, out: str | Path, fmt: Literal['parquet', 'csv'], *, overwrite: bool = False
) -> dict[str, Any]:
    """Write one table per topic of ``bag`` into the directory ``out``; the index written."""
    if fmt not in ('parquet', 'csv'):
        raise UsageError(f'--to {fmt}: use parquet or csv')
    index: dict[str, Any] = {'bag': str(bag), 'format': fmt, 'tables': {}}
    with (
        bags.BagReader(bag) as reader,
        replacing(out, directory=True, overwrite=overwrite, marker=INDEX) as work,
    ):
        for topic in sorted(reader.topics):
            columns, units = topic_table(reader, topic)
            name = f'{_file_name(topic)}.{fmt}'
            (_write_parquet if fmt == 'parquet' else _write_csv)(work / name, columns, units)
            index['tables'][topic] = {
                'file': name,
                'type': reader.topics[topic],
                'rows': len(columns['log_time_ns']),
                'columns': units,
            }
        (work / INDEX).write_text(json.dumps(index, indent=1) + '\n', encoding='utf-8')
    return index
