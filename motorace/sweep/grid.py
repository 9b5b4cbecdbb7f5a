"""Study grids: ``--vary`` specs, YAML study files and the cartesian expansion.

A value spec is ``START:STOP:N`` (``N`` evenly spaced values, both ends included; integers
when every value is one), a comma list ``0.30,0.335,0.36`` (YAML scalars: ``true``,
``165``, ``0.3``) or one value. A study file (``params/studies/*.yaml``)::

    vehicle: tt2018
    track: assen
    step_m: 5.0
    options: {strategy: temperature, mode: fast}
    vary:
      mass_kg: 300:400:11            # or [300, 350, 400] or {from: 300, to: 400, points: 11}
      cd_a_m2: [0.30, 0.335, 0.36]
    fixed:
      duct.enabled: true
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from motorace.config import build, load_yaml
from motorace.errors import ConfigError
from motorace.sweep.overrides import RunOptions, canonical_value, resolve_key

__all__ = [
    'Axis',
    'Point',
    'Study',
    'expand',
    'load_study',
    'make_axis',
    'parse_assignment',
    'parse_values',
]

_STUDY_KEYS = ('vehicle', 'track', 'step_m', 'options', 'vary', 'fixed')
_RANGE_KEYS = ('from', 'to', 'points')


@dataclass(frozen=True, kw_only=True)
class Axis:
    """One varied parameter: the name as written (the table column), its key and values."""

    name: str
    key: str
    values: tuple[Any, ...]


@dataclass(frozen=True, kw_only=True)
class Point:
    """One grid point: its index and the values of every axis and fixed setting (full keys)."""

    index: int
    values: tuple[tuple[str, Any], ...]
    label: str

    def as_dict(self) -> dict[str, Any]:
        """Full key -> value."""
        return dict(self.values)


@dataclass(frozen=True, kw_only=True)
class Study:
    """A design study: base vehicle and course, run options, axes and fixed settings."""

    vehicle: str
    track: str
    step_m: float = 5.0
    options: RunOptions = field(default_factory=RunOptions)
    axes: tuple[Axis, ...] = ()
    fixed: tuple[tuple[str, Any], ...] = ()
    source: str = 'command line'

    @property
    def n_points(self) -> int:
        """Grid size (product of the axis lengths)."""
        return math.prod(len(a.values) for a in self.axes)


def _scalar(text: str, source: str, key: str) -> Any:
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(source, key, f'cannot read value {text!r}') from exc
    if isinstance(value, list | dict) or value is None:
        raise ConfigError(source, key, f'{text!r} is not a single value')
    return value


def _number(value: Any, source: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(source, key, f'range bound {value!r} is not a finite number')
    return float(value)


def _linspace(start: Any, stop: Any, count: Any, source: str, key: str) -> tuple[Any, ...]:
    """``count`` values from ``start`` to ``stop`` inclusive, rounded to 12 digits."""
    a, b = _number(start, source, key), _number(stop, source, key)
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ConfigError(source, key, f'number of points {count!r} must be an integer >= 1')
    values = [float(f'{x:.12g}') for x in np.linspace(a, b, count)]
    if all(isinstance(v, int) for v in (start, stop)) and all(v.is_integer() for v in values):
        return tuple(int(v) for v in values)
    return tuple(values)


def parse_values(spec: Any, source: str, key: str) -> tuple[Any, ...]:
    """The values of one axis from a spec string, a YAML list, a range mapping or a scalar."""
    if isinstance(spec, Mapping):
        if sorted(spec) != sorted(_RANGE_KEYS):
            raise ConfigError(source, key, f'a range needs exactly the keys {list(_RANGE_KEYS)}')
        return _linspace(spec['from'], spec['to'], spec['points'], source, key)
    if isinstance(spec, list | tuple):
        values = tuple(spec)
    elif isinstance(spec, str) and spec.count(':') == 2:
        start, stop, count = (_scalar(p, source, key) for p in spec.split(':'))
        return _linspace(start, stop, count, source, key)
    elif isinstance(spec, str):
        values = tuple(_scalar(p.strip(), source, key) for p in spec.split(',') if p.strip())
    else:
        values = (spec,)
    if not values:
        raise ConfigError(source, key, 'no values given')
    if any(isinstance(v, list | dict) or v is None for v in values):
        raise ConfigError(source, key, 'values must be numbers, true/false or names')
    return values


def parse_assignment(text: str, source: str) -> tuple[str, str]:
    """Split ``NAME=SPEC`` (a ``--vary`` or ``--set`` argument)."""
    name, sep, spec = text.partition('=')
    if not sep or not name.strip() or not spec.strip():
        raise ConfigError(source, text, 'expected NAME=VALUES, e.g. mass_kg=300:400:11')
    return name.strip(), spec.strip()


def make_axis(name: str, spec: Any, source: str) -> Axis:
    """An :class:`Axis` with its key resolved and its values in the key's type."""
    key = resolve_key(name, source)
    values = tuple(canonical_value(key, v) for v in parse_values(spec, source, name))
    if len(set(map(repr, values))) != len(values):
        raise ConfigError(source, name, f'repeated values in {list(values)}')
    return Axis(name=name, key=key, values=values)


def _fixed(data: Any, source: str) -> tuple[tuple[str, Any], ...]:
    if not isinstance(data, Mapping):
        raise ConfigError(source, 'fixed', 'expected a mapping of parameter: value')
    out = []
    for name, value in data.items():
        (value,) = parse_values(value, source, f'fixed.{name}')
        key = resolve_key(str(name), source)
        out.append((key, canonical_value(key, value)))
    return tuple(out)


def load_study(path: str | Path) -> Study:
    """Read and validate a study file (see the module docstring).

    Raises
    ------
    ConfigError
        Naming the file and key of a missing/unknown key, a bad value spec or an unknown
        or ambiguous parameter name.
    """
    source = str(path)
    data = load_yaml(path)
    for key in data:
        if key not in _STUDY_KEYS:
            raise ConfigError(source, str(key), f'unknown key (expected one of {_STUDY_KEYS})')
    for key in ('vehicle', 'track', 'vary'):
        if key not in data:
            raise ConfigError(source, key, 'missing required key')
    for key in ('vehicle', 'track'):
        if not isinstance(data[key], str):
            raise ConfigError(source, key, 'expected a shipped name or a file path')
    if not isinstance(data['vary'], Mapping) or not data['vary']:
        raise ConfigError(source, 'vary', 'expected a mapping of parameter: values')
    step = data.get('step_m', 5.0)
    if isinstance(step, bool) or not isinstance(step, int | float) or not 0.5 <= step <= 50.0:
        raise ConfigError(source, 'step_m', f'{step!r} must be a number from 0.5 to 50 m')
    return Study(
        vehicle=data['vehicle'],
        track=data['track'],
        step_m=float(step),
        options=build(RunOptions, data.get('options', {}), source, 'options'),
        axes=tuple(make_axis(str(k), v, source) for k, v in data['vary'].items()),
        fixed=_fixed(data.get('fixed', {}), source),
        source=source,
    )


def expand(axes: Sequence[Axis], fixed: Sequence[tuple[str, Any]] = ()) -> list[Point]:
    """Every combination of the axis values (the last axis varies fastest).

    Raises
    ------
    ConfigError
        When two axes, or an axis and a fixed setting, set the same key.
    """
    keys = [a.key for a in axes] + [k for k, _ in fixed]
    for key in keys:
        if keys.count(key) > 1:
            raise ConfigError('study', key, 'set more than once (by two axes or --set)')
    points = []
    for i, combo in enumerate(itertools.product(*(a.values for a in axes))):
        values = tuple(zip((a.key for a in axes), combo, strict=True)) + tuple(fixed)
        label = ', '.join(f'{a.name}={v}' for a, v in zip(axes, combo, strict=True))
        points.append(Point(index=i, values=values, label=label))
    return points
