"""Track map for the page: a decimated polyline, positions by distance, straight ranges.

Straights come, in order of preference, from the ``/strategy/torque_limits`` layout labels
(``NAME:START_M-END_M``, e.g. ``S3:1520.0-2210.5``) or from a plan file (the
``motorace plan --out`` YAML/JSON: ``straights: [{start_m, end_m, ...}, ...]``), matched
to the limits by index.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from motorace.errors import ConfigError

__all__ = [
    'Straight',
    'TrackMap',
    'load_plan_straights',
    'parse_straight_label',
    'position_at',
    'track_map',
]

_LABEL = re.compile(
    r'^(?P<name>[^:]+?)\s*(?::\s*(?P<start>\d+(?:\.\d*)?)\s*-\s*(?P<end>\d+(?:\.\d*)?))?$'
)


@dataclass(frozen=True, kw_only=True)
class Straight:
    """One straight: its label and, when known, its range of lap distance [m]."""

    name: str
    start_m: float | None = None
    end_m: float | None = None


@dataclass(frozen=True, kw_only=True)
class TrackMap:
    """A course as the page draws it: distance and local east/north of each point [m]."""

    name: str
    closed: bool
    length_m: float
    s_m: np.ndarray
    east_m: np.ndarray
    north_m: np.ndarray

    def as_json(self) -> dict[str, Any]:
        """The map as sent on ``/api/info`` (coordinates rounded to 0.1 m)."""
        return {
            'name': self.name,
            'closed': self.closed,
            'length_m': round(self.length_m, 1),
            's_m': np.round(self.s_m, 1).tolist(),
            'x_m': np.round(self.east_m, 1).tolist(),
            'y_m': np.round(self.north_m, 1).tolist(),
        }


def track_map(track: Any, max_points: int = 1500) -> TrackMap:
    """Decimate a :class:`motorace.model.track.Track` to at most ``max_points`` points."""
    step = max(1, int(np.ceil(track.n_points / max_points)))
    idx = np.arange(0, track.n_points, step)
    return TrackMap(
        name=track.name,
        closed=bool(track.closed),
        length_m=float(track.length_m),
        s_m=np.asarray(track.s_m, dtype=float)[idx],
        east_m=np.asarray(track.east_m, dtype=float)[idx],
        north_m=np.asarray(track.north_m, dtype=float)[idx],
    )


def position_at(tmap: TrackMap, s_m: float) -> tuple[float, float]:
    """East/north [m] at lap distance ``s_m`` (wrapped on a closed course, clipped if open)."""
    s = float(s_m) % tmap.length_m if tmap.closed else float(np.clip(s_m, 0.0, tmap.s_m[-1]))
    if tmap.closed:
        s_pts = np.append(tmap.s_m, tmap.length_m)
        east, north = (
            np.append(tmap.east_m, tmap.east_m[0]),
            np.append(tmap.north_m, tmap.north_m[0]),
        )
    else:
        s_pts, east, north = tmap.s_m, tmap.east_m, tmap.north_m
    return float(np.interp(s, s_pts, east)), float(np.interp(s, s_pts, north))


def parse_straight_label(label: str) -> Straight:
    """``'S3:1520-2210.5'`` -> Straight(S3, 1520, 2210.5); a bare ``'S3'`` has no range."""
    m = _LABEL.match(label.strip())
    if m is None or m['start'] is None:
        return Straight(name=label.strip())
    return Straight(name=m['name'], start_m=float(m['start']), end_m=float(m['end']))


def load_plan_straights(path: str | Path) -> list[Straight]:
    """Straight ranges from a plan file (YAML or JSON with ``straights: [{start_m, end_m}]``).

    Raises
    ------
    ConfigError
        If the file is unreadable or a straight lacks a numeric ``start_m``/``end_m``.
    """
    from motorace.config import read_yaml

    path = Path(path)
    if path.suffix == '.json':
        try:
            data = json.loads(path.read_text(encoding='utf-8'))
        except (OSError, ValueError) as exc:
            raise ConfigError(str(path), '', f'cannot read plan file: {exc}') from exc
    else:
        data = read_yaml(path)
    items = data.get('straights') if isinstance(data, dict) else None
    if not isinstance(items, list):
        raise ConfigError(str(path), 'straights', 'expected a list of {start_m, end_m}')
    out = []
    for i, item in enumerate(items):
        try:
            start, end = float(item['start_m']), float(item['end_m'])
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(
                str(path), f'straights[{i}]', 'needs numeric start_m and end_m'
            ) from exc
        out.append(Straight(name=str(item.get('name', f'S{i + 1}')), start_m=start, end_m=end))
    return out
