"""A replayed series against its limit: the first sample beyond it, the worst one, where.

The battery state stage checks the cell temperature estimate against the vehicle's cell
temperature limit (``battery.max_cell_temperature_c``, a maximum) and the SOC estimate
against the reserve (a minimum); the report draws the limit as a line and marks the first
crossing and the worst sample, and ``summary.json`` states them (log time, value, lap and
distance from the lap line when the telemetry's progress records place them).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from motorace.units import NS_PER_S

__all__ = ['LimitCheck', 'LimitLine', 'Point', 'check_limit', 'draw_limit', 'place']


@dataclass(frozen=True, kw_only=True)
class Point:
    """One sample of a series: log time, value, and where the bike was (lap 1-based)."""

    t_s: float
    value: float
    lap: int | None = None
    distance_m: float | None = None

    def summary(self) -> dict[str, Any]:
        """Section of summary.json."""
        return {
            't_s': self.t_s,
            'value': self.value,
            'lap': self.lap,
            'distance_m': self.distance_m,
        }


@dataclass(frozen=True, kw_only=True)
class LimitCheck:
    """A series against a limit: its first sample beyond it and its worst sample.

    ``maximum``: the limit is a maximum (beyond = above it, worst = highest), else a minimum.
    ``crossing`` is ``None`` when no sample is beyond; ``time_beyond_s`` sums the intervals
    that start at a sample beyond the limit.
    """

    limit: float
    maximum: bool
    crossing: Point | None
    worst: Point | None
    time_beyond_s: float

    def summary(self) -> dict[str, Any]:
        """Section of summary.json."""
        return {
            'limit': self.limit,
            'kind': 'maximum' if self.maximum else 'minimum',
            'crossed': self.crossing is not None,
            'crossing': None if self.crossing is None else self.crossing.summary(),
            'worst': None if self.worst is None else self.worst.summary(),
            'time_beyond_s': self.time_beyond_s,
        }


@dataclass(frozen=True, kw_only=True)
class LimitLine:
    """How a panel shows a :class:`LimitCheck`: its name, unit and plot scale (SOC in %)."""

    check: LimitCheck
    name: str
    unit: str
    scale: float = 1.0


def draw_limit(ax: Any, line: LimitLine) -> None:
    """The limit as a dashed line; the first crossing (time, lap, distance) and the worst.

    Call it after the panel's series. A limit further from the series' range than the range
    is wide is named in the legend (off scale) instead of squashing the series into a band.
    """
    c, k = line.check, line.scale
    lo, hi = ax.get_ylim()
    value, label = c.limit * k, f'{line.name} {c.limit * k:g} {line.unit}'
    if lo - (hi - lo) <= value <= hi + (hi - lo):
        ax.axhline(value, color='C3', lw=0.8, ls='--', label=label)
    else:
        ax.plot([], [], color='C3', lw=0.8, ls='--', label=f'{label} (off scale)')
    if c.crossing is None or c.worst is None:
        return
    p, w = c.crossing, c.worst
    where = '' if p.distance_m is None else f', lap {p.lap} at {p.distance_m / 1e3:.2f} km'
    ax.axvline(p.t_s, color='C3', lw=0.8, alpha=0.6)
    ax.plot(
        [p.t_s], [p.value * k], 'o', color='C3', ms=5, label=f'crossed at {p.t_s:.1f} s{where}'
    )
    word, marker = ('peak', 'v') if c.maximum else ('lowest', '^')
    text = f'{word} {w.value * k:.1f} {line.unit} at {w.t_s:.1f} s'
    ax.plot([w.t_s], [w.value * k], marker, color='C3', ms=6, label=text)


def place(progress: list[tuple[int, dict]], t_s: float) -> tuple[int | None, float | None]:
    """``(lap, distance_m)`` at log time ``t_s`` from the telemetry's progress records.

    The distance is interpolated between the two records around ``t_s`` when both are in
    the same lap (else the one before); ``(None, None)`` before the first record.
    """
    if not progress:
        return None, None
    t = np.array([r[0] for r in progress], dtype=float) / NS_PER_S
    k = int(np.searchsorted(t, t_s, side='right')) - 1
    if k < 0:
        return None, None
    f = progress[k][1]
    d = float(f['distance_m'])
    if k + 1 < len(progress) and progress[k + 1][1]['lap'] == f['lap'] and t[k + 1] > t[k]:
        share = (t_s - t[k]) / (t[k + 1] - t[k])
        d += share * (float(progress[k + 1][1]['distance_m']) - d)
    return int(f['lap']) + 1, d


def check_limit(
    t_s: np.ndarray,
    values: np.ndarray,
    limit: float,
    *,
    maximum: bool,
    progress: list[tuple[int, dict]] | None = None,
) -> LimitCheck:
    """The first sample of ``values`` beyond ``limit``, the worst sample, the time beyond.

    Samples that are not finite are left out. ``progress``: the telemetry's records, to place
    the points on the course (:func:`place`).
    """
    ok = np.isfinite(values) & np.isfinite(t_s)
    t, y = np.asarray(t_s, dtype=float)[ok], np.asarray(values, dtype=float)[ok]
    if not len(t):
        return LimitCheck(
            limit=limit, maximum=maximum, crossing=None, worst=None, time_beyond_s=0.0
        )
    beyond = y > limit if maximum else y < limit
    records = progress or []

    def point(i: int) -> Point:
        lap, distance_m = place(records, float(t[i]))
        return Point(t_s=float(t[i]), value=float(y[i]), lap=lap, distance_m=distance_m)

    first = int(np.argmax(beyond)) if beyond.any() else None
    return LimitCheck(
        limit=limit,
        maximum=maximum,
        crossing=None if first is None else point(first),
        worst=point(int(np.argmax(y) if maximum else np.argmin(y))),
        time_beyond_s=float(np.diff(t)[beyond[:-1]].sum()),
    )
