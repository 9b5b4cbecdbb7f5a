"""Per-straight deployment limits: the planner's output and the limits-file format.

A limits file (YAML) is what the motor controller, ``motorace simulate --torque-limits`` and the
live planner node consume::

    vehicle: tt2018
    track: isle_of_man_tt
    strategy: energy
    lap_length_m: 60387.5
    power_limit_w: 120000.0        # global motor shaft power cap, or null
    predicted: {lap_time_s: 1062.3, energy_kwh: 22.49, max_cell_temp_c: 72.8}
    feasible: true                 # false: no deployment met the constraints (see violations)
    violations: []                 # one line per constraint the predicted lap breaks
    straights:
      - {start_m: 0.0, end_m: 812.4, speed_limit_mps: 74.9, torque_limit_nm: 257.5}
      - ...

An infeasible plan (``feasible: false``) is still the planner's best deployment (its lower
bound): readers use it but say so (``simulate --torque-limits`` warns, the planner node reports
WARN). A file without ``feasible`` (older files) reads as feasible.

Segments are sorted and do not overlap; a point outside every segment is unlimited. A power
cut ("clip", thesis 6.3.4) is a segment with ``torque_limit_nm: 0``. The global power cap is a
motor-speed-dependent torque map ``T ≤ P/ω`` folded into the vehicle's demand map
(:func:`power_capped`), exactly as the thesis implements its global limits.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from motorace.atomic import write_text
from motorace.config import load_yaml
from motorace.errors import ConfigError, DataError
from motorace.model.vehicle import Vehicle

__all__ = ['Limits', 'Segment', 'power_capped', 'read_limits', 'write_limits']

_SEGMENT_KEYS = ('start_m', 'end_m', 'speed_limit_mps', 'torque_limit_nm')
_TOP_KEYS = (
    'vehicle',
    'track',
    'strategy',
    'lap_length_m',
    'power_limit_w',
    'predicted',
    'feasible',
    'violations',
)
_PREDICTED_KEYS = ('lap_time_s', 'energy_kwh', 'max_cell_temp_c')
_CAP_RPM_POINTS = 64


@dataclass(frozen=True, kw_only=True)
class Segment:
    """One stretch of the lap with its speed and motor torque limit (SI units)."""

    start_m: float
    end_m: float
    speed_limit_mps: float
    torque_limit_nm: float

    def as_dict(self) -> dict[str, float]:
        """The four keys of the limits file."""
        return {k: float(getattr(self, k)) for k in _SEGMENT_KEYS}


@dataclass(frozen=True, kw_only=True)
class Limits:
    """A deployment plan as the controller applies it.

    Parameters
    ----------
    segments
        Sorted, non-overlapping stretches with their limits.
    power_limit_w
        Global motor shaft power cap (``None``: the vehicle's own demand map only).
    predicted
        Lap time, energy and peak cell temperature the planner predicted for it.
    feasible, violations
        Whether the predicted lap meets the plan's constraints; if not, one line per broken
        constraint (the plan is then the planner's best effort, not a promise).
    """

    vehicle: str
    track: str
    strategy: str
    lap_length_m: float
    segments: tuple[Segment, ...]
    power_limit_w: float | None = None
    predicted: dict[str, float] = field(default_factory=dict)
    feasible: bool = True
    violations: tuple[str, ...] = ()

    def arrays(self, s_m: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Per-point ``(torque_limit_nm, speed_limit_mps)`` at distances ``s_m`` (inf = none)."""
        s = np.asarray(s_m, dtype=float)
        torque = np.full(s.shape, np.inf)
        speed = np.full(s.shape, np.inf)
        if not self.segments:
            return torque, speed
        starts = np.array([g.start_m for g in self.segments])
        ends = np.array([g.end_m for g in self.segments])
        idx = np.searchsorted(starts, s, side='right') - 1
        inside = (idx >= 0) & (s < ends[np.maximum(idx, 0)])
        k = idx[inside]
        torque[inside] = np.array([g.torque_limit_nm for g in self.segments])[k]
        speed[inside] = np.array([g.speed_limit_mps for g in self.segments])[k]
        return torque, speed

    def controller_torque_nm(
        self, vehicle: Vehicle, s_m: float, v_mps: float, gradient: float = 0.0
    ) -> float:
        """The motor torque limit a controller applies at distance ``s_m`` and speed ``v_mps``.

        The segment's torque limit, and once the bike has reached the segment's speed limit
        no more than the torque that holds that speed (:func:`~motorace.model.lapsim.
        hold_torque_nm`): a per-straight speed limit becomes a live torque limit, which is
        all the controller takes. ``inf`` outside every segment (no limit).
        """
        from motorace.model.lapsim import hold_torque_nm

        torque, speed = (float(x[0]) for x in self.arrays([s_m]))
        if math.isfinite(speed) and v_mps >= speed:
            torque = min(torque, float(hold_torque_nm(vehicle, speed, gradient)))
        return torque

    def as_dict(self) -> dict[str, Any]:
        """The limits-file mapping."""
        return {
            'vehicle': self.vehicle,
            'track': self.track,
            'strategy': self.strategy,
            'lap_length_m': float(self.lap_length_m),
            'power_limit_w': self.power_limit_w,
            'predicted': {k: float(v) for k, v in self.predicted.items()},
            'feasible': bool(self.feasible),
            'violations': list(self.violations),
            'straights': [g.as_dict() for g in self.segments],
        }


def power_capped(vehicle: Vehicle, power_limit_w: float | None) -> Vehicle:
    """The vehicle with ``T ≤ P/ω`` folded into its motor demand map (thesis 6.3.4).

    The cap is sampled on a uniform rpm grid (64 points to the maximum speed) together with the
    original breakpoints, so the demand map stays piecewise linear and exact at its corners.
    """
    if power_limit_w is None:
        return vehicle
    if not power_limit_w > 0.0:
        raise DataError(f'power limit {power_limit_w!r} W must be > 0')
    m = vehicle.motor
    rpm = np.union1d(np.linspace(0.0, m.max_speed_rpm, _CAP_RPM_POINTS), m.demand_speed_rpm)
    demand = np.interp(rpm, m.demand_speed_rpm, m.demand_torque_nm)
    omega = rpm * (math.pi / 30.0)
    cap = np.where(omega > 0.0, power_limit_w / np.maximum(omega, 1e-9), np.inf)
    motor = dataclasses.replace(
        m,
        demand_speed_rpm=tuple(float(x) for x in rpm),
        demand_torque_nm=tuple(float(x) for x in np.minimum(demand, cap)),
    )
    return dataclasses.replace(vehicle, motor=motor)


def write_limits(limits: Limits, path: str | Path) -> None:
    """Write a limits file (YAML, one flow mapping per segment)."""
    data = limits.as_dict()
    segments = data.pop('straights')
    head = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, allow_unicode=True)
    rows = ''.join(
        '  - ' + yaml.safe_dump(g, default_flow_style=True, sort_keys=False).strip() + '\n'
        for g in segments
    )
    text = head + 'straights:' + (' []\n' if not segments else '\n' + rows)
    write_text(path, text)


def _number(src: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(src, key, f'{value!r} is not a finite number')
    if value < 0.0:
        raise ConfigError(src, key, f'{value!r} must be >= 0')
    return float(value)


def _check_keys(src: str, where: str, data: dict, allowed: tuple[str, ...], required) -> None:
    for key in data:
        if key not in allowed:
            raise ConfigError(src, f'{where}{key}', f'unknown key (expected one of {allowed})')
    for key in required:
        if key not in data:
            raise ConfigError(src, f'{where}{key}', 'missing')


def read_limits(path: str | Path) -> Limits:
    """Read and validate a limits file; errors name the file and the key."""
    src = str(path)
    data = load_yaml(path)
    _check_keys(src, '', data, (*_TOP_KEYS, 'straights'), ('lap_length_m', 'straights'))
    rows = data['straights']
    if not isinstance(rows, list):
        raise ConfigError(src, 'straights', 'expected a list of segments')
    segments: list[Segment] = []
    for i, row in enumerate(rows):
        where = f'straights[{i}].'
        if not isinstance(row, dict):
            raise ConfigError(src, f'straights[{i}]', 'expected a mapping')
        _check_keys(src, where, row, _SEGMENT_KEYS, _SEGMENT_KEYS)
        vals = {k: _number(src, where + k, row[k]) for k in _SEGMENT_KEYS}
        seg = Segment(**vals)
        if seg.end_m <= seg.start_m:
            raise ConfigError(src, where + 'end_m', f'{seg.end_m} must exceed start_m')
        if segments and seg.start_m < segments[-1].end_m - 1e-9:
            raise ConfigError(src, where + 'start_m', 'segments must be sorted, no overlap')
        segments.append(seg)
    predicted = data.get('predicted') or {}
    if not isinstance(predicted, dict):
        raise ConfigError(src, 'predicted', 'expected a mapping')
    _check_keys(src, 'predicted.', predicted, _PREDICTED_KEYS, ())
    power_w = data.get('power_limit_w')
    power = None if power_w is None else _number(src, 'power_limit_w', power_w)
    if power == 0.0:
        raise ConfigError(src, 'power_limit_w', 'must be > 0 or null')
    feasible = data.get('feasible', True)
    if not isinstance(feasible, bool):
        raise ConfigError(src, 'feasible', f'{feasible!r} is not true or false')
    violations = data.get('violations') or []
    if not isinstance(violations, list) or not all(isinstance(v, str) for v in violations):
        raise ConfigError(src, 'violations', 'expected a list of strings')
    return Limits(
        vehicle=str(data.get('vehicle', '')),
        track=str(data.get('track', '')),
        strategy=str(data.get('strategy', '')),
        lap_length_m=_number(src, 'lap_length_m', data['lap_length_m']),
        segments=tuple(segments),
        power_limit_w=power,
        predicted={k: _number(src, f'predicted.{k}', v) for k, v in predicted.items()},
        feasible=feasible,
        violations=tuple(violations),
    )
