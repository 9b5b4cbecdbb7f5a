"""Pipeline lag of a rehearsal: how long after its input each derived message was recorded.

For every message the pipeline derives (``/lap/progress``, ``/battery/state``,
``/vehicle/odom``, ``/imu/cog``; ``/lap/prediction``), the lag is its recorded (receive) sim
time minus the stamp of the input it was computed from: the header stamp, or the
``stamp_s`` field of a labelled array (the GPS fix of the progress used). A pipeline that
keeps up records these within the sensors' own latency; one that falls behind records them
seconds late, and its re-plans act on a bike that is no longer there. :func:`lag_verdict`
turns the figures into the rehearsal's validity: invalid when the p99 lag of a topic the
planner acts on exceeds the bound. ``/lap/prediction`` is reported but not bounded (the node
predicts once per wall second by design).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from motorace.io import bags
from motorace.topics import BATTERY_STATE, IMU_COG, LAP_PREDICTION, LAP_PROGRESS, VEHICLE_ODOM

__all__ = ['BOUNDED', 'DEFAULT_MAX_LAG_S', 'LAGGED', 'LagMeter', 'lag_verdict', 'pipeline_lag']

DEFAULT_MAX_LAG_S = 0.5
"""Default bound on the p99 pipeline lag [sim s] of a valid rehearsal."""
BOUNDED = (LAP_PROGRESS.path, BATTERY_STATE.path, VEHICLE_ODOM.path, IMU_COG.path)
"""The topics whose lag decides validity (what the planner and the bike act on)."""
LAGGED = (*BOUNDED, LAP_PREDICTION.path)
"""Every topic whose lag is measured."""

_LABELLED = (LAP_PROGRESS.path, LAP_PREDICTION.path)
_HEADER = struct.Struct('<iI')  # builtin_interfaces/Time right after the CDR header
_NS = 1_000_000_000


class LagMeter:
    """Collects per-topic lags from recorded derived messages (:data:`LAGGED`)."""

    def __init__(self) -> None:
        self.lags_s: dict[str, list[float]] = {t: [] for t in LAGGED}
        self.undecodable = 0

    def add(self, raw: bags.RawMessage) -> None:
        """One recorded message (other topics are ignored)."""
        lags = self.lags_s.get(raw.topic)
        if lags is None:
            return
        stamp_s = self._stamp_s(raw)
        if stamp_s is None or not math.isfinite(stamp_s):
            self.undecodable += 1
            return
        lags.append(raw.log_time_ns / _NS - stamp_s)

    def add_all(self, raws: Iterable[bags.RawMessage]) -> None:
        """Several recorded messages."""
        for raw in raws:
            self.add(raw)

    @staticmethod
    def _stamp_s(raw: bags.RawMessage) -> float | None:
        if raw.topic in _LABELLED:
            try:
                msg = raw.decode()
                labels = [s.strip() for s in msg.layout.dim[0].label.split(',')]
                return float(msg.data[labels.index('stamp_s')])
            except Exception:  # a corrupt or unlabelled message: counted, not measured
                return None
        if len(raw.data) < 4 + _HEADER.size:
            return None
        sec, nanosec = _HEADER.unpack_from(raw.data, 4)
        return sec + nanosec / _NS

    def summary(self) -> dict[str, Any]:
        """Per topic ``{count, p50_s, p99_s, max_s}``, and the same over :data:`BOUNDED`."""
        out: dict[str, Any] = {t: _stats(v) for t, v in self.lags_s.items()}
        bounded = [x for t in BOUNDED for x in self.lags_s[t]]
        out['pipeline'] = _stats(bounded)
        out['undecodable'] = self.undecodable
        return out


def _stats(values: list[float]) -> dict[str, Any]:
    if not values:
        return {'count': 0, 'p50_s': None, 'p99_s': None, 'max_s': None}
    a = np.asarray(values)
    return {
        'count': int(a.size),
        'p50_s': round(float(np.percentile(a, 50)), 4),
        'p99_s': round(float(np.percentile(a, 99)), 4),
        'max_s': round(float(a.max()), 4),
    }


def pipeline_lag(bag: str | Path) -> dict[str, Any]:
    """:meth:`LagMeter.summary` of a recorded rehearsal bag."""
    meter = LagMeter()
    with bags.BagReader(bag) as reader:
        meter.add_all(reader.raw_messages([t for t in LAGGED if t in reader.topics]))
    return meter.summary()


def lag_verdict(lag: Mapping[str, Any], max_lag_s: float) -> list[str]:
    """Violations of the lag bound: one line per bounded topic whose p99 exceeds it.

    A rehearsal whose bounded topics recorded nothing at all is a violation too (the
    pipeline never answered).
    """
    out = []
    for topic in BOUNDED:
        p99 = (lag.get(topic) or {}).get('p99_s')
        if p99 is not None and p99 > max_lag_s:
            mx = lag[topic]['max_s']
            out.append(
                f'pipeline lag: {topic} recorded {p99:.2f} s (p99; max {mx:.2f} s) of sim time '
                f'after its input, over the {max_lag_s:g} s bound: the loop acted on a stale '
                'state (run invalid)'
            )
    if not (lag.get('pipeline') or {}).get('count'):
        out.append('pipeline lag: the pipeline recorded no derived message (run invalid)')
    return out
