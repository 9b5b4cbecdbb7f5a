"""Aggregate the contract topics into the JSON snapshot the page renders (no ROS imports).

Time is explicit: every :meth:`DashboardState.update` and :meth:`DashboardState.snapshot`
takes ``t`` in seconds on one clock (monotonic wall time live, bag time for a finished
session), so staleness is testable and identical live and from a bag.

A panel is **fresh** while its newest input is younger than ``stale_after_s``; inputs are
its topics and the ``/diagnostics`` heartbeat of the node that feeds it (level below
STALE), so a planner that only publishes on re-plan is still fresh while alive. A stale
panel keeps its last values but is flagged ``stale`` with its age; the page shows STALE.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from motorace.dashboard.geometry import (
    Straight,
    TrackMap,
    parse_straight_label,
    position_at,
)
from motorace.dashboard.messages import DIAGNOSTIC_LEVELS, convert
from motorace.topics import (
    BATTERY_STATE,
    DIAGNOSTICS,
    LAP_PREDICTION,
    LAP_PROGRESS,
    TORQUE_LIMIT,
    TORQUE_LIMITS,
    VEHICLE_ODOM,
)

__all__ = ['PANELS', 'DashboardConfig', 'DashboardState', 'pick']

PANELS: dict[str, tuple[tuple[str, ...], str]] = {
    'planner': ((TORQUE_LIMITS.path, TORQUE_LIMIT.path), 'deployment_planner'),
    'battery': ((BATTERY_STATE.path,), 'battery_estimator'),
    'vehicle': ((VEHICLE_ODOM.path, LAP_PROGRESS.path), 'telemetry'),
    'prediction': ((LAP_PREDICTION.path,), 'lap_predictor'),
}
"""Panel -> (topics that feed it, node whose ``/diagnostics`` heartbeat keeps it fresh)."""

_STD = ('std', 'sigma')
_HISTORY_KEYS = ('t', 'soc', 'temperature_c', 'torque_limit_nm', 'x_m', 'y_m')


@dataclass(frozen=True, kw_only=True)
class DashboardConfig:
    """Staleness and history settings."""

    stale_after_s: float = 1.5
    history_s: float = 1200.0
    history_step_s: float = 0.5
    straights: tuple[Straight, ...] = field(default=())


def pick(
    fields: dict[str, float | None],
    *prefer: tuple[str, ...],
    exclude: Sequence[str] = (),
) -> tuple[str, float | None] | None:
    """First ``(label, value)`` whose lower-case label contains every word of a ``prefer`` tuple.

    ``prefer`` tuples are tried in order; labels containing any of ``exclude`` are skipped.
    """
    for words in prefer:
        for label, value in fields.items():
            low = label.lower()
            if all(w in low for w in words) and not any(x in low for x in exclude):
                return label, value
    return None


def _value(found: tuple[str, float | None] | None) -> float | None:
    return None if found is None else found[1]


def _labelled(found: tuple[str, float | None] | None) -> dict[str, Any] | None:
    return None if found is None else {'label': found[0], 'value': found[1]}


def _soc_fraction(found: tuple[str, float | None] | None) -> float | None:
    """A SOC field as a fraction; labels with ``pct``/``percent``/``%`` are in percent."""
    if found is None:
        return None
    label, value = found
    if value is None:
        return None
    percent = any(w in label.lower() for w in ('pct', 'percent', '%'))
    return value / 100.0 if percent else value


class DashboardState:
    """Thread-safe latest values, node health and a decimated history of the session.

    Parameters
    ----------
    config
        Staleness and history settings; ``config.straights`` (from a plan file) supplies
        straight ranges when the torque-limit labels carry none.
    track
        Map used to place the bike by lap distance; without it the odometry position is used.
    """

    def __init__(self, config: DashboardConfig | None = None, track: TrackMap | None = None):
        self.config = config or DashboardConfig()
        self.track = track
        self._lock = threading.Lock()
        self._last: dict[str, tuple[float, Any]] = {}
        self._diag: dict[str, tuple[float, dict[str, Any]]] = {}
        self._history: deque[tuple[float, *tuple[float | None, ...]]] = deque()  # t, values
        self.received: dict[str, int] = {}
        self.rejected: dict[str, int] = {}

    # ------------------------------------------------------------------ input
    def update(self, topic: str, msg: Any, t: float) -> bool:
        """Take one message received at ``t`` [s]; returns False if it was malformed."""
        try:
            value = convert(topic, msg)
        except (AttributeError, TypeError, ValueError, IndexError):
            # a malformed message is counted, never raised into the executor
            with self._lock:
                self.rejected[topic] = self.rejected.get(topic, 0) + 1
            return False
        with self._lock:
            self.received[topic] = self.received.get(topic, 0) + 1
            if topic == DIAGNOSTICS.path:
                for status in value:
                    self._diag[status['name']] = (t, status)
            else:
                self._last[topic] = (t, value)
            self._record(t)
        return True

    def _record(self, t: float) -> None:
        if self._history and t - self._history[-1][0] < self.config.history_step_s:
            return
        battery = self._latest(BATTERY_STATE.path) or {}
        limit = self._latest(TORQUE_LIMIT.path) or {}
        x, y = self._position()
        self._history.append(
            (t, battery.get('soc'), battery.get('temperature_c'), limit.get('value'), x, y)
        )
        while self._history and t - self._history[0][0] > self.config.history_s:
            self._history.popleft()

    def _latest(self, topic: str) -> Any:
        got = self._last.get(topic)
        return None if got is None else got[1]

    # ------------------------------------------------------------------ output
    def _position(self) -> tuple[float | None, float | None]:
        progress = self._latest(LAP_PROGRESS.path) or {}
        distance = _value(pick(progress, ('dist',), ('s_m',)))
        if self.track is not None and distance is not None:
            return position_at(self.track, distance)
        odom = self._latest(VEHICLE_ODOM.path) or {}
        return odom.get('x_m'), odom.get('y_m')

    def _age(self, topic: str, t: float) -> float | None:
        got = self._last.get(topic)
        return None if got is None else t - got[0]

    def _panel_age(self, panel: str, t: float) -> float | None:
        topics, node = PANELS[panel]
        ages = [a for a in (self._age(k, t) for k in topics) if a is not None]
        ages += [
            t - when
            for name, (when, status) in self._diag.items()
            if name.lstrip('/').startswith(node) and status['level'] < 3
        ]
        return min(ages) if ages else None

    def _limits(self) -> list[dict[str, Any]]:
        pairs = self._latest(TORQUE_LIMITS.path) or []
        straights = [parse_straight_label(label) for label, _ in pairs]
        plan = self.config.straights
        if len(plan) == len(straights) and all(s.start_m is None for s in straights):
            straights = [
                Straight(name=s.name, start_m=p.start_m, end_m=p.end_m)
                for s, p in zip(straights, plan, strict=True)
            ]
        return [
            {'name': s.name, 'start_m': s.start_m, 'end_m': s.end_m, 'torque_limit_nm': v}
            for s, (_, v) in zip(straights, pairs, strict=True)
        ]

    def _panels(self) -> dict[str, dict[str, Any]]:
        battery = self._latest(BATTERY_STATE.path) or {}
        odom = self._latest(VEHICLE_ODOM.path) or {}
        progress = self._latest(LAP_PROGRESS.path) or {}
        pred = self._latest(LAP_PREDICTION.path) or {}
        x, y = self._position()
        soc_std = pick(pred, ('soc', 'std'), ('soc', 'sigma'))
        temp_std = pick(pred, ('temp', 'std'), ('temp', 'sigma'))
        return {
            'planner': {
                'torque_limit_nm': (self._latest(TORQUE_LIMIT.path) or {}).get('value'),
                'limits': self._limits(),
            },
            'battery': {**battery},
            'vehicle': {
                'speed_mps': odom.get('speed_mps'),
                'lap': _value(pick(progress, ('lap',), exclude=('dist', 'time', 'frac'))),
                'distance_m': _value(pick(progress, ('dist',), ('s_m',))),
                'x_m': x,
                'y_m': y,
            },
            'prediction': {
                'fields': pred,
                'lap_time_s': _value(pick(pred, ('lap_time',), exclude=('delta', 'plan', *_STD))),
                'delta_s': _value(pick(pred, ('delta',), exclude=_STD)),
                'energy': _labelled(pick(pred, ('energy',), exclude=_STD)),
                'end_soc': _soc_fraction(pick(pred, ('end', 'soc'), ('soc',), exclude=_STD)),
                'end_soc_std': _soc_fraction(soc_std),
                'end_temperature_c': _value(pick(pred, ('end', 'temp'), ('temp',), exclude=_STD)),
                'end_temperature_std_c': _value(temp_std),
            },
        }

    def snapshot(self, t: float) -> dict[str, Any]:
        """Everything the page shows at time ``t`` [s], JSON-ready."""
        stale_after = self.config.stale_after_s
        with self._lock:
            panels = self._panels()
            for name, panel in panels.items():
                age = self._panel_age(name, t)
                panel['age_s'] = None if age is None else round(age, 3)
                panel['stale'] = age is None or age > stale_after
            health = [
                {
                    **status,
                    'level_name': DIAGNOSTIC_LEVELS.get(status['level'], '?'),
                    'age_s': round(t - when, 3),
                    'stale': t - when > stale_after,
                }
                for when, status in (self._diag[k] for k in sorted(self._diag))
            ]
            return {
                't': t,
                'stale_after_s': stale_after,
                'panels': panels,
                'health': health,
                'received': dict(self.received),
                'rejected': dict(self.rejected),
            }

    def history(self) -> dict[str, list[float | None]]:
        """The decimated session history as columns (``t``, ``soc``, ``temperature_c``, ...)."""
        with self._lock:
            rows = list(self._history)
        return {key: [row[i] for row in rows] for i, key in enumerate(_HISTORY_KEYS)}
