"""The lap table of a replay: per lap its time, completeness, energy and temperatures."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from motorace.replay.stages.battery import BatteryStateStage
from motorace.replay.stages.lap import GAP_MIN_S, GAP_PERIODS, record_columns
from motorace.replay.stages.telemetry import TelemetryStage
from motorace.topics import BATTERY_MEASURED, GPS_FIX
from motorace.units import NS_PER_S

__all__ = ['lap_table']

FIX, BAT = GPS_FIX.path, BATTERY_MEASURED.path


def _gaps(topic: str, t_s: np.ndarray, t0: float, t1: float) -> list[dict[str, Any]]:
    """Gaps of ``topic`` (sample times ``t_s``) within ``[t0, t1]`` (see :data:`GAP_PERIODS`)."""
    t = np.sort(t_s)
    nominal = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    edges = np.r_[t0, t[(t > t0) & (t < t1)], t1]
    dt = np.diff(edges)
    at = np.flatnonzero(dt > max(GAP_PERIODS * nominal, GAP_MIN_S)) if nominal > 0 else [0]
    return [
        {
            'topic': topic,
            'start_s': round(float(edges[i]), 3),
            'duration_s': round(float(dt[i]), 3),
        }
        for i in at
    ]


def lap_table(stages: Sequence[Any]) -> list[dict[str, Any]]:
    """Per lap: time, completeness, measured energy, peak measured and estimated temperature.

    ``gaps`` lists the gaps (intervals over 5 nominal periods and 2 s) of the
    inputs the lap's figures come from: the GPS progress (time, distance) and, with the
    battery stage, ``/battery/measured`` (energy, temperatures). A lap with a gap is not
    ``complete``, however much of the course it covers (``distance_m``).
    """
    tel = next((s for s in stages if isinstance(s, TelemetryStage)), None)
    bat = next((s for s in stages if isinstance(s, BatteryStateStage)), None)
    if tel is None:
        return []
    est = bat.bus.all('battery') if bat is not None else []
    t_est, temp = record_columns(est, 'cell_temp_c') if est else (np.empty(0), np.empty(0))
    t_fix = np.array([r[0] for r in tel.bus.all('progress')]) / NS_PER_S
    t_bat = bat.measured_times_s() if bat is not None else np.empty(0)
    out = []
    for row in tel.lap_rows():
        t0, t1 = row['start_s'], row['end_s']
        gaps = _gaps(FIX, t_fix, t0, t1)
        if bat is not None:
            sel = temp[(t_est >= t0) & (t_est <= t1)]
            gaps += _gaps(BAT, t_bat, t0, t1)
            row |= {
                'energy_kwh': bat.energy_between(t0, t1),
                'peak_measured_temp_c': bat.peak_measured_c(t0, t1),
                'peak_cell_temp_c': float(np.nanmax(sel)) if len(sel) else None,
            }
        row |= {'complete': row['complete'] and not gaps, 'gaps': gaps}
        out.append(row)
    return out
