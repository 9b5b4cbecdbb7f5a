"""The ``deployment_planner`` node's decisions, in process and on sim time.

:class:`LoopPlanner` holds the start-up plan and the re-plan policy
(:class:`~motorace.strategy.live.ReplanPolicy`: back to the start-up plan on a new lap, a
re-plan from the live state on a new lap or a drift of SOC or cell temperature, at most once
per ``min_interval_s``) and, on every ``/lap/progress`` and ``/battery/state``, does what
the node's ``on_state`` does: the torque limit where the bike is now (the node's
:class:`~motorace.strategy.live.LiveLimit`), then the re-plan check. A re-plan is
synchronous (the node's runs in a worker thread while the bike rides on); a failed one keeps
the last plan, as the node does.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

from motorace.errors import MotoraceError
from motorace.model.powertrain import peak_torque_nm
from motorace.strategy.laps import MidLapState
from motorace.strategy.learned import Race, learned_from, pack_state_of
from motorace.strategy.live import LiveLimit, ReplanPolicy

if TYPE_CHECKING:
    from motorace.model.vehicle import Vehicle
    from motorace.strategy.limits import Limits
    from motorace.strategy.strategies import Plan

__all__ = ['LoopPlanner', 'PlannerOutput']


@dataclass(frozen=True)
class PlannerOutput:
    """What one input made the planner publish: a new plan and/or a new torque limit."""

    limits: Limits | None = None
    limit_nm: float | None = None


class LoopPlanner:
    """The planner node's state machine (module docstring), driven by plain values.

    Parameters
    ----------
    vehicle
        The planner's (nominal) vehicle.
    base
        The start-up plan of a whole lap.
    soc_tolerance, temperature_tolerance_c, min_interval_s
        The re-plan policy.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        base: Plan,
        *,
        soc_tolerance: float = 0.01,
        temperature_tolerance_c: float = 2.0,
        min_interval_s: float = 2.0,
        race: Race | None = None,
    ) -> None:
        self.vehicle = vehicle
        self.policy = ReplanPolicy(
            base=base,
            soc_tolerance=soc_tolerance,
            temperature_tolerance_c=temperature_tolerance_c,
            min_interval_s=min_interval_s,
            race=race,
        )
        self.pack = (0.0, 0.0)  # the EKF's RC current and hysteresis
        self.limits: Limits = base.limits
        self.live = LiveLimit(vehicle, peak_torque_nm(vehicle))
        self.live.plan(base.limits)
        self.progress: dict[str, float] = {}
        self.soc = math.nan
        self.cell_temp_c = math.nan
        self.limits_sent = 0
        self.plans_sent = 1
        self.errors: dict[str, int] = {}

    @property
    def replans(self) -> int:
        """Re-plans made so far."""
        return self.policy.replans

    def on_progress(self, t_s: float, fields: dict[str, float]) -> PlannerOutput:
        """A ``/lap/progress`` message (at sim time ``t_s``)."""
        self.progress = fields
        return self._on_state(t_s)

    def on_battery(
        self, t_s: float, soc: float, cell_temp_c: float, estimate: Mapping[str, float] = {}
    ) -> PlannerOutput:
        """A ``/battery/state`` message (and the estimate of ``/battery/estimate``)."""
        self.soc, self.cell_temp_c = soc, cell_temp_c
        learned = learned_from(estimate)
        if learned is not None:
            self.policy.learn(learned)
            self.pack = pack_state_of(estimate)
        return self._on_state(t_s)

    def _state(self) -> MidLapState | None:
        if not self.progress or not math.isfinite(self.soc):
            return None
        return MidLapState(
            distance_m=self.progress['distance_m'],
            speed_mps=max(self.progress['speed_mps'], 0.0),
            soc=self.soc,
            cell_temp_c=self.cell_temp_c,
            rc_current_a=self.pack[0],
            hysteresis=self.pack[1],
        )

    def _on_state(self, t_s: float) -> PlannerOutput:
        limit = self._current_limit()
        state = self._state()
        if state is None or not self.policy.due(t_s, self.progress['lap'], state):
            return PlannerOutput(limit_nm=limit)
        try:
            plan = self.policy.replan(t_s, state)
        except MotoraceError as exc:  # the node keeps the last plan and reports the error
            self.errors[type(exc).__name__] = self.errors.get(type(exc).__name__, 0) + 1
            return PlannerOutput(limit_nm=limit)
        self.limits = plan.limits
        self.live.plan(plan.limits)
        self.plans_sent += 1
        return PlannerOutput(limits=plan.limits, limit_nm=self._current_limit())

    def _current_limit(self) -> float | None:
        """The torque limit where the bike is, if it moved by the republish step."""
        if not self.progress:
            return None
        limit = self.live.at(self.progress['distance_m'], self.progress['speed_mps'])
        if limit is not None:
            self.limits_sent += 1
        return limit
