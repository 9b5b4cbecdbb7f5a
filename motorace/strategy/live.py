"""Live use of a plan, as the planner and lap-predictor nodes apply it, without ROS.

- :func:`plan_drift`: measured minus predicted SOC and cell temperature at a distance;
- :func:`torque_caps`: per-point torque caps of the plan's segments (the predictor's input);
- :class:`ReplanPolicy`: when to re-plan — a new lap (back to the start-up plan, re-planned
  from the live state) or a drift beyond the tolerances — at most once per
  ``min_interval_s``; :meth:`ReplanPolicy.step` calls :func:`~motorace.strategy.replan.replan`.
- :func:`lap_start`: SOC at the start of the lap in progress and its hottest cell since;
- :func:`plan_mismatch`: why a persisted plan is not one to republish (another vehicle,
  course or strategy, segments outside the lap, limits above the motor).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from motorace.errors import ModelError

if TYPE_CHECKING:  # the lap simulator loads only when a re-plan runs
    from motorace.model.vehicle import Vehicle
    from motorace.strategy.laps import MidLapState
    from motorace.strategy.limits import Limits
    from motorace.strategy.strategies import Plan

__all__ = [
    'REPUBLISH_NM',
    'ReplanPolicy',
    'lap_start',
    'plan_drift',
    'plan_mismatch',
    'torque_caps',
]

#: The live torque limit is republished when it moves by this much [N·m].
REPUBLISH_NM = 0.5


def plan_drift(
    plan: Plan, distance_m: float, soc: float, cell_temp_c: float
) -> tuple[float, float]:
    """Measured minus predicted ``(SOC, cell temperature)`` at ``distance_m`` (0 outside)."""
    r = plan.result
    s = r.s_m + plan.start_m
    if not s[0] <= distance_m <= s[-1]:
        return 0.0, 0.0
    return (
        soc - float(np.interp(distance_m, s, r.soc)),
        cell_temp_c - float(np.interp(distance_m, s, r.t_cell_c)),
    )


def torque_caps(
    s_m: ArrayLike, segments: Iterable[tuple[float, float, float]], no_limit_nm: float
) -> np.ndarray:
    """Per-point motor torque caps at distances ``s_m``: segment limits, else ``no_limit_nm``."""
    s = np.asarray(s_m, dtype=float)
    torque = np.full(s.shape, float(no_limit_nm))
    for start, end, limit in segments:
        torque[(s >= start) & (s < end)] = min(limit, no_limit_nm)
    return torque


def lap_start(
    previous: tuple[float, float, float] | None, lap: float, soc: float, cell_temp_c: float
) -> tuple[float, float, float]:
    """``(lap, SOC at its start, peak cell temperature since)`` after one more battery state."""
    if previous is None or lap != previous[0]:
        return lap, soc, cell_temp_c
    return lap, previous[1], max(previous[2], cell_temp_c)


def plan_mismatch(limits: Limits, vehicle: Vehicle, track: str, strategy: str) -> str:
    """Why ``limits`` is not a plan of ``vehicle`` on ``track`` with ``strategy`` ('' if it is).

    For a persisted plan read back at start-up (:func:`~motorace.strategy.limits.read_limits`
    has checked its numbers are finite and its segments sorted): the vehicle name, course key
    and strategy it was made for, its segments inside the lap, its torque limits within the
    motor's peak torque.
    """
    made_for = (limits.vehicle, limits.track, limits.strategy)
    for what, got, want in zip(('vehicle', 'track', 'strategy'), made_for,
                               (vehicle.name, track, strategy), strict=True):  # fmt: skip
        if got != want:
            return f'made for {what} {got!r}, not {want!r}'
    if not limits.lap_length_m > 0.0:
        return f'lap_length_m {limits.lap_length_m} is not > 0'
    peak_nm = max(vehicle.motor.demand_torque_nm)
    for k, g in enumerate(limits.segments):
        if g.end_m > limits.lap_length_m + 1.0:
            return f'segment {k} ends at {g.end_m} m, past the lap ({limits.lap_length_m} m)'
        if g.torque_limit_nm > peak_nm + 1e-6:
            return f'segment {k}: {g.torque_limit_nm} N·m above the motor peak {peak_nm} N·m'
    return ''


@dataclass(kw_only=True)
class ReplanPolicy:
    """Re-planning on drift or a new lap (module docstring); mutable live state.

    Parameters
    ----------
    base
        The start-up plan of a whole lap.
    soc_tolerance, temperature_tolerance_c
        Drift from the active plan's prediction that re-plans.
    min_interval_s
        Shortest time between re-plans (the caller's clock).
    """

    base: Plan
    soc_tolerance: float = 0.01
    temperature_tolerance_c: float = 2.0
    min_interval_s: float = 2.0
    plan: Plan | None = None
    lap: float | None = None
    last_s: float = -math.inf
    replans: int = 0
    drift: tuple[float, float] = (math.nan, math.nan)

    def __post_init__(self) -> None:
        if self.plan is None:
            self.plan = self.base

    def due(self, now_s: float, lap: float, state: MidLapState) -> bool:
        """Update the lap and drift; True if a re-plan is due now (the plan may reset)."""
        new_lap = self.lap is not None and lap != self.lap
        self.lap = lap
        self.drift = plan_drift(self._active(), state.distance_m, state.soc, state.cell_temp_c)
        drifted = (
            abs(self.drift[0]) > self.soc_tolerance
            or abs(self.drift[1]) > self.temperature_tolerance_c
        )
        if new_lap:
            self.plan = self.base
        return (new_lap or drifted) and now_s - self.last_s >= self.min_interval_s

    def replan(self, now_s: float, state: MidLapState) -> Plan:
        """Re-plan the rest of the lap from ``state`` (warm-started); the new active plan."""
        from motorace.strategy.replan import replan

        self.last_s = now_s
        self.replans += 1
        self.plan = replan(self._active(), state)
        return self.plan

    def step(self, now_s: float, lap: float, state: MidLapState) -> Plan | None:
        """:meth:`due` then :meth:`replan`: the new plan, or None if none was due."""
        return self.replan(now_s, state) if self.due(now_s, lap, state) else None

    def _active(self) -> Plan:
        if self.plan is None:  # set after construction: there is no plan to follow
            raise ModelError('re-planning policy: no active plan (plan was set to None)')
        return self.plan
