"""A bike's CAN description: its DBC (read with cantools) and the mapping to the input topics.

A mapping file (``params/can/<bike>.yaml``; README, "Bring your own bike") names the DBC
(``dbc:``, relative to the mapping file; ``--dbc`` overrides it), the assembly window
``window_s``, an optional named check set (``checks:``, :mod:`motorace.io.canchecks`) and,
per topic of the contract (:mod:`motorace.topics`), the message(s) that trigger a sample
(``trigger:``) and where each field comes from (``fields:``): a signal ``MESSAGE.signal`` or a
list of them (``signals:``, with ``{a..b}`` ranges; ``reduce: max|min|mean`` makes one value
of them, else they are a list such as the cell voltages), ``pair: hold|nearest`` (the
assembly rule of :mod:`motorace.io.candecode`), ``unit`` (checked against the DBC's) and
``scale`` (applied after the unit conversion; -1 flips a sign).

Units: a field of a typed message has its SI unit (BatteryState ``voltage_v`` V,
JointState ``velocity`` rad/s, ...); the DBC's unit of the signal must convert to it (rpm
-> rad/s, km/h -> m/s, mV -> V, ...), else a ConfigError names the field. Fields of a
labelled ``Float64MultiArray`` keep the DBC's unit (name it in the field, ``torque_nm``).

Decoding is cantools' bit layout (endianness, sign, non-aligned signals) on raw integers,
then ``raw / n + offset`` when the DBC scale is ``1/n`` for an integer ``n`` (``0.1``,
``0.0625``: the float nearest the decimal value, as a logger computes it) and ``raw *
scale + offset`` otherwise. Every signal's DBC ``[min|max]`` is its range gate.
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from motorace.config import load_yaml, resolve
from motorace.errors import ConfigError
from motorace.topics import by_path

__all__ = [
    'FIELD_UNITS',
    'CanMapping',
    'FieldMap',
    'MessageSpec',
    'SignalSpec',
    'TopicMap',
    'convert_unit',
    'expand',
    'load_mapping',
]

Reduce = Literal['one', 'list', 'max', 'min', 'mean']

_BATTERY = 'sensor_msgs/msg/BatteryState'
_LABELLED = 'std_msgs/msg/Float64MultiArray'
FIELD_UNITS: Mapping[str, Mapping[str, tuple[str, str]]] = {
    _BATTERY: {
        'voltage_v': ('V', 'one'),
        'current_a': ('A', 'one'),
        'temperature_c': ('degC', 'one'),
        'percentage': ('1', 'one'),
        'charge_ah': ('Ah', 'one'),
        'capacity_ah': ('Ah', 'one'),
        'cell_voltage_v': ('V', 'list'),
        'cell_temperature_c': ('degC', 'list'),
    },
    'sensor_msgs/msg/JointState': {
        'position': ('rad', 'one'),
        'velocity': ('rad/s', 'one'),
        'effort': ('Nm', 'one'),
    },
    'sensor_msgs/msg/Imu': {
        'angular_velocity_rad_s': ('rad/s', 'vec3'),
        'linear_acceleration_m_s2': ('m/s^2', 'vec3'),
    },
    'sensor_msgs/msg/Temperature': {'temperature_c': ('degC', 'one')},
    'sensor_msgs/msg/NavSatFix': {
        'latitude_deg': ('deg', 'one'),
        'longitude_deg': ('deg', 'one'),
        'altitude_m': ('m', 'one'),
    },
    'geometry_msgs/msg/TwistStamped': {'linear_m_s': ('m/s', 'vec3')},
}
"""Per message type: field -> (SI unit, shape ``one``/``list``/``vec3``)."""

_ALIASES = {'N.m': 'Nm', 'N·m': 'Nm', '°C': 'degC', 'C': 'degC', '°': 'deg', 'm/s2': 'm/s^2'}
# unit -> (SI unit, multiply, divide): value * multiply / divide
_CONVERSIONS: Mapping[str, tuple[str, float, float]] = {
    'mV': ('V', 1.0, 1000.0),
    'mA': ('A', 1.0, 1000.0),
    'mAh': ('Ah', 1.0, 1000.0),
    'rpm': ('rad/s', 2.0 * math.pi, 60.0),
    'deg/s': ('rad/s', math.pi, 180.0),
    'km/h': ('m/s', 1.0, 3.6),
    'g': ('m/s^2', 9.80665, 1.0),
    '%': ('1', 1.0, 100.0),
    '': ('1', 1.0, 1.0),
}
_RANGE = re.compile(r'\{(\d+)\.\.(\d+)\}')
_MAX_SCALE_DIVISOR = 1_000_000


def _unit(text: str | None) -> str:
    text = (text or '').strip()
    return _ALIASES.get(text, text)


def convert_unit(unit: str | None, target: str) -> tuple[float, float] | None:
    """``(multiply, divide)`` taking ``unit`` to ``target`` (None if they do not convert)."""
    unit, target = _unit(unit), _unit(target)
    if unit == target:
        return 1.0, 1.0
    si, mul, div = _CONVERSIONS.get(unit, (unit, 1.0, 1.0))
    return (mul, div) if si == target else None


def expand(pattern: str) -> list[str]:
    """``cell_{1..3}`` -> ``cell_1, cell_2, cell_3`` (several ranges: the first varies slowest)."""
    parts = _RANGE.split(pattern)
    texts, ranges = parts[0::3], list(zip(parts[1::3], parts[2::3], strict=True))
    values = [range(int(a), int(b) + 1) for a, b in ranges]
    out = []
    for combo in itertools.product(*values):
        pieces = [texts[0]]
        for n, text in zip(combo, texts[1:], strict=True):
            pieces += [str(n), text]
        out.append(''.join(pieces))
    return out


@dataclass(frozen=True, kw_only=True)
class SignalSpec:
    """One DBC signal: its scaling (raw -> physical) and range gate ``[lo, hi]``."""

    name: str
    unit: str
    scale: float
    offset: float
    divisor: int  # > 0: physical = raw / divisor + offset (scale = 1 / divisor)
    lo: float
    hi: float

    def physical(self, raw: float) -> float:
        """The physical value of a raw one (exact decimal scaling, see the module docstring)."""
        if self.divisor == 1 and self.offset == 0:
            return raw
        if self.divisor:
            return raw / self.divisor + self.offset
        return raw * self.scale + self.offset


@dataclass(frozen=True, kw_only=True)
class MessageSpec:
    """One DBC message ready to decode: cantools' raw decoder and its signals."""

    name: str
    frame_id: int
    extended: bool
    length: int
    decode_raw: Callable[[bytes], Mapping[str, Any]]
    signals: tuple[SignalSpec, ...]


@dataclass(frozen=True, kw_only=True)
class FieldMap:
    """One field of a topic: its source signals ``(message, signal)`` and how they combine."""

    name: str
    sources: tuple[tuple[str, str], ...]
    reduce: Reduce
    multiply: float
    divide: float
    scale: float
    nearest: bool


@dataclass(frozen=True, kw_only=True)
class TopicMap:
    """One output topic: root name, message type, trigger messages and fields."""

    path: str
    msgtype: str
    on: tuple[str, ...]
    fields: tuple[FieldMap, ...]


@dataclass(frozen=True, kw_only=True)
class CanMapping:
    """A loaded, checked mapping (see the module docstring)."""

    source: str
    dbc: str
    window_ns: int
    checks: str
    messages: Mapping[tuple[int, bool], MessageSpec]
    topics: tuple[TopicMap, ...]

    def by_name(self, name: str) -> MessageSpec:
        """The message called ``name`` (KeyError if the DBC has none)."""
        return next(m for m in self.messages.values() if m.name == name)


def _divisor(scale: float) -> int:
    """``n`` if ``scale`` is ``1/n`` for an integer ``n`` (to 1e-12), else 0."""
    if scale <= 0:
        return 0
    n = round(1.0 / scale)
    return int(n) if 0 < n <= _MAX_SCALE_DIVISOR and abs(n * scale - 1.0) < 1e-12 else 0


def _signal(sig: Any) -> SignalSpec:
    raw_lo = -(1 << (sig.length - 1)) if sig.is_signed else 0
    raw_hi = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
    ends = sorted((raw_lo * sig.scale + sig.offset, raw_hi * sig.scale + sig.offset))
    scale = float(sig.scale)
    return SignalSpec(
        name=sig.name,
        unit=_unit(sig.unit),
        scale=scale,
        offset=float(sig.offset),
        divisor=_divisor(scale),
        lo=ends[0] if sig.minimum is None else float(sig.minimum),
        hi=ends[1] if sig.maximum is None else float(sig.maximum),
    )


def _load_dbc(path: Path) -> dict[tuple[int, bool], MessageSpec]:
    import cantools

    try:
        db = cantools.database.load_file(str(path), database_format='dbc', strict=True)
    except OSError as exc:
        raise ConfigError(str(path), '', f'cannot read: {exc.strerror or exc}') from exc
    except Exception as exc:  # cantools raises its own parse errors (and ValueError)
        raise ConfigError(str(path), '', f'not a valid DBC file: {exc}') from exc
    if not isinstance(db, cantools.database.can.Database):
        raise ConfigError(str(path), '', 'not a CAN database')
    out = {}
    for m in db.messages:
        decode = m.decode

        def raw(data: bytes, decode: Any = decode) -> Mapping[str, Any]:
            return decode(data, decode_choices=False, scaling=False)

        out[(m.frame_id, bool(m.is_extended_frame))] = MessageSpec(
            name=m.name,
            frame_id=m.frame_id,
            extended=bool(m.is_extended_frame),
            length=m.length,
            decode_raw=raw,
            signals=tuple(_signal(s) for s in m.signals),
        )
    if not out:
        raise ConfigError(str(path), '', 'the DBC defines no message')
    return out


class _Fields:
    """Builds the :class:`FieldMap` of one topic, naming the mapping key of every problem."""

    def __init__(self, source: str, messages: Mapping[tuple[int, bool], MessageSpec]) -> None:
        self.source = source
        self.signals = {(m.name, s.name): s for m in messages.values() for s in m.signals}
        self.names = {m.name for m in messages.values()}

    def refs(self, key: str, texts: Sequence[Any]) -> tuple[tuple[str, str], ...]:
        out = []
        for text in texts:
            for ref in expand(str(text)):
                message, _, signal = ref.partition('.')
                if (message, signal) not in self.signals:
                    hint = '' if message in self.names else f' (no message {message!r})'
                    raise ConfigError(self.source, key, f'{ref}: no such DBC signal{hint}')
                out.append((message, signal))
        return tuple(out)

    def build(self, key: str, name: str, spec: Any, target: tuple[str, str] | None) -> FieldMap:
        if isinstance(spec, str):
            spec = {'signal': spec}
        if not isinstance(spec, dict) or ('signal' in spec) == ('signals' in spec):
            raise ConfigError(self.source, key, 'give a signal: MESSAGE.signal or signals: [...]')
        unknown = set(spec) - {'signal', 'signals', 'unit', 'scale', 'reduce', 'pair'}
        if unknown:
            raise ConfigError(self.source, key, f'unknown key(s) {sorted(unknown)}')
        many = 'signals' in spec
        texts = spec['signals'] if many else [spec['signal']]
        if many and not isinstance(texts, list):
            raise ConfigError(self.source, f'{key}.signals', 'must be a list')
        refs = self.refs(key, texts)
        reduce = spec.get('reduce', 'list' if many else 'one')
        if reduce not in ('one', 'list', 'max', 'min', 'mean') or (reduce == 'one') == many:
            raise ConfigError(self.source, f'{key}.reduce', f'{reduce!r}: use max, min or mean')
        mul, div = self._units(key, refs, spec.get('unit'), target)
        self._shape(key, reduce, len(refs), target)
        pair = spec.get('pair', 'hold')
        if pair not in ('hold', 'nearest'):
            raise ConfigError(self.source, f'{key}.pair', f'{pair!r}: use hold or nearest')
        scale = spec.get('scale', 1.0)
        if isinstance(scale, bool) or not isinstance(scale, int | float):
            raise ConfigError(self.source, f'{key}.scale', f'{scale!r} is not a number')
        return FieldMap(
            name=name,
            sources=refs,
            reduce=reduce,
            multiply=mul,
            divide=div,
            scale=float(scale),
            nearest=pair == 'nearest',
        )

    def _units(
        self, key: str, refs: Sequence[tuple[str, str]], unit: Any, target: tuple[str, str] | None
    ) -> tuple[float, float]:
        dbc_units = {self.signals[r].unit for r in refs}
        if len(dbc_units) > 1:
            raise ConfigError(self.source, key, f'signals of different units {sorted(dbc_units)}')
        (dbc_unit,) = dbc_units
        if unit is not None and _unit(str(unit)) != dbc_unit:
            raise ConfigError(
                self.source, f'{key}.unit', f'{unit!r} but the DBC says {dbc_unit or "no unit"!r}'
            )
        if target is None:
            return 1.0, 1.0
        factor = convert_unit(dbc_unit, target[0])
        if factor is None:
            raise ConfigError(
                self.source,
                key,
                f'the DBC unit {dbc_unit or "(none)"!r} does not convert to {target[0]!r}',
            )
        return factor

    def _shape(self, key: str, reduce: str, n: int, target: tuple[str, str] | None) -> None:
        shape = target[1] if target else 'one'
        ok = {'one': reduce != 'list', 'list': reduce == 'list', 'vec3': reduce == 'list'}
        if not ok[shape] or (shape == 'vec3' and n != 3):
            want = {'one': 'one value', 'list': 'a list', 'vec3': 'three signals (x, y, z)'}
            raise ConfigError(self.source, key, f'needs {want[shape]}')


def _topic(fields: _Fields, path: str, spec: Any) -> TopicMap:
    key = f'topics.{path}'
    topic = by_path(path)
    if topic is None or topic.qos != 'SENSOR' or topic.msgtype not in (*FIELD_UNITS, _LABELLED):
        raise ConfigError(fields.source, key, 'not an input topic of motorace.topics')
    if not isinstance(spec, dict) or not isinstance(spec.get('fields'), dict):
        raise ConfigError(fields.source, key, 'needs trigger: MESSAGE(s) and fields: {...}')
    unknown = set(spec) - {'trigger', 'fields'}
    if unknown:
        raise ConfigError(fields.source, key, f'unknown key(s) {sorted(map(str, unknown))}')
    on_spec = spec.get('trigger')
    on_texts = on_spec if isinstance(on_spec, list) else [on_spec]
    on = tuple(n for t in on_texts for n in expand(str(t)))
    missing = [n for n in on if n not in fields.names]
    if not on or missing:
        raise ConfigError(fields.source, f'{key}.trigger', f'no DBC message {missing or on_spec}')
    units = FIELD_UNITS.get(topic.msgtype)
    maps = []
    for name, field_spec in spec['fields'].items():
        if units is not None and name not in units:
            allowed = ', '.join(units)
            raise ConfigError(fields.source, f'{key}.fields.{name}', f'not a field ({allowed})')
        target = units[name] if units is not None else None
        maps.append(fields.build(f'{key}.fields.{name}', str(name), field_spec, target))
    if units is not None and topic.msgtype == _BATTERY:
        for need in ('voltage_v', 'current_a'):
            if need not in spec['fields']:
                raise ConfigError(fields.source, f'{key}.fields', f'{need} is required')
    return TopicMap(path=path, msgtype=topic.msgtype, on=on, fields=tuple(maps))


def load_mapping(mapping: str | Path, dbc: str | Path | None = None) -> CanMapping:
    """Load a mapping by shipped name (``emoto``) or YAML path, with its DBC (or ``dbc``).

    Raises
    ------
    ConfigError
        An unreadable file, an unknown message, signal, topic or field, units that do not
        convert, a bad window (each names the file and key).
    """
    from motorace.io.canchecks import CHECKS

    path = resolve('can', mapping)
    source = str(path)
    data = load_yaml(path)
    unknown = set(data) - {'dbc', 'window_s', 'checks', 'topics'}
    if unknown:
        raise ConfigError(source, '', f'unknown key(s) {sorted(unknown)}')
    if dbc is None:
        if not isinstance(data.get('dbc'), str):
            raise ConfigError(source, 'dbc', 'name the DBC file (or give --dbc)')
        dbc = path.parent / data['dbc']
    messages = _load_dbc(Path(dbc))
    window = data.get('window_s', 0.1)
    if isinstance(window, bool) or not isinstance(window, int | float) or not window >= 0:
        raise ConfigError(source, 'window_s', f'{window!r} is not a time >= 0 s')
    checks = data.get('checks', '') or ''
    if checks and checks not in CHECKS:
        raise ConfigError(source, 'checks', f'{checks!r}: known check sets {sorted(CHECKS)}')
    topics = data.get('topics')
    if not isinstance(topics, dict) or not topics:
        raise ConfigError(source, 'topics', 'map at least one topic')
    fields = _Fields(source, messages)
    return CanMapping(
        source=source,
        dbc=str(dbc),
        window_ns=round(float(window) * 1e9),
        checks=str(checks),
        messages=messages,
        topics=tuple(_topic(fields, str(p), s) for p, s in topics.items()),
    )
