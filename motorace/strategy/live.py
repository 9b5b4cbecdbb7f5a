"""Live use of a plan, as the planner and lap-predictor nodes apply it, without ROS.

- :func:`plan_drift`: measured minus predicted SOC and cell temperature at a distance;
- :class:`LiveLimit`: the torque limit where the bike is now, as the planner publishes it;
- :func:`torque_caps`: per-point torque caps of the plan's segments (the predictor's input);
- :class:`ReplanPolicy`: when to re-plan — a new lap (back to the start-up plan, re-planned
  from the live state) or a drift beyond the tolerances — at most once per
  ``min_interval_s``; :meth:`ReplanPolicy.step` calls :func:`~motorace.strategy.replan.replan`.
- :func:`lap_start`: SOC at the start of the lap in progress and its hottest cell since;
- :func:`plan_mismatch`: why a persisted plan is not one to republish (another vehicle,
  course or strategy, segments outside the lap, limits above the motor).
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from motorace.errors import ModelError

if TYPE_CHECKING:  # the lap simulator loads only when a re-plan runs
    from motorace.model.vehicle import Vehicle
    from motorace.strategy.laps import LapRunner, MidLapState
    from motorace.strategy.learned import Learned, Margins, Outlook, Race, Span
    from motorace.strategy.limits import Limits
    from motorace.strategy.strategies import Constraints, Plan

__all__ = [
    'REPUBLISH_NM',
    'LiveLimit',
    'ReplanPolicy',
    'lap_start',
    'plan_drift',
    'plan_mismatch',
    'torque_caps',
]

#: The live torque limit is republished when it moves by this much [N·m].
REPUBLISH_NM = 0.5


@dataclass
class LiveLimit:
    """The torque limit where the bike is now, as the planner node and closed loop publish it.

    The segment's torque limit and, once the bike is at the segment's speed
    limit, the torque that holds that speed
    (:meth:`~motorace.strategy.limits.Limits.controller_torque_nm`), at most the motor's peak
    ``no_limit_nm`` (outside every segment: no limit). :meth:`at` gives it when it moved by
    :data:`REPUBLISH_NM` from the last one given (None otherwise). It depends only on the
    segment the bike is in and whether it is at that speed limit, so it is computed once
    per such key. Mutable live state.
    """

    vehicle: Vehicle
    no_limit_nm: float
    limits: Limits | None = None
    current: float | None = None  # the limit last given
    _key: tuple[Any, float] | None = field(default=None, repr=False)
    _starts: list[float] = field(default_factory=list, repr=False)

    def plan(self, limits: Limits) -> None:
        """A new plan: the next :meth:`at` gives its limit whatever the last one was."""
        self.limits, self.current, self._key = limits, None, None
        self._starts = [g.start_m for g in limits.segments]

    def at(self, distance_m: float, speed_mps: float) -> float | None:
        """The limit at ``distance_m`` and ``speed_mps`` if it is one to publish."""
        if self.limits is None:
            return None
        v = max(speed_mps, 0.0)
        segments = self.limits.segments
        k = bisect.bisect_right(self._starts, distance_m) - 1
        key = (
            (k, v >= segments[k].speed_limit_mps)
            if k >= 0 and distance_m < segments[k].end_m
            else None
        )
        if self._key is None or key != self._key[0]:
            limit = self.limits.controller_torque_nm(self.vehicle, distance_m, v)
            self._key = (key, min(limit, self.no_limit_nm))
        limit = self._key[1]
        if self.current is not None and abs(limit - self.current) < REPUBLISH_NM:
            return None
        self.current = limit
        return limit


def plan_drift(
    plan: Plan, distance_m: float, soc: float, cell_temp_c: float
) -> tuple[float, float]:
    """Measured minus predicted ``(SOC, cell temperature)`` at ``distance_m`` (0 outside)."""
    r = plan.result
    s = _learned().curves(plan).s_m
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
    """Re-planning on drift, a new lap or the outlook (module docstring); mutable live state.

    With ``margins`` (the default) the re-plans use what the ride has taught
    (:mod:`motorace.strategy.learned`): the pack as measured (:meth:`learn`: the battery
    EKF's ρ; the heat factor κ fitted to the measured temperature rise), the SOC-use factor
    ε, the limits minus ``k σ``, best effort when nothing meets them and, with ``race``, a
    lap SOC floor re-shared over the laps left. They also re-plan when the outlook (peak
    cell temperature, end SOC of the active plan, corrected by what was measured) crosses
    the limit or leaves a binding one unused, or ρ moves. ``margins=None``: the nominal
    re-plan (vehicle file, the plan's own constraints, drift and new-lap triggers only).

    Parameters
    ----------
    base
        The start-up plan of a whole lap.
    soc_tolerance, temperature_tolerance_c
        Drift from the active plan's prediction that re-plans.
    min_interval_s
        Shortest time between re-plans (the caller's clock).
    margins
        Margins and outlook tolerances (None: no learning).
    race
        Race laps and reserve (None: the plan's energy target per lap).
    """

    base: Plan
    soc_tolerance: float = 0.01
    temperature_tolerance_c: float = 2.0
    min_interval_s: float = 2.0
    margins: Margins | None = field(default_factory=lambda: _learned().Margins())
    race: Race | None = None
    plan: Plan | None = None
    lap: float | None = None
    last_s: float = -math.inf
    replans: int = 0
    drift: tuple[float, float] = (math.nan, math.nan)
    reason: str = ''
    learned: Learned | None = None
    laps_started: int = 0
    spans: tuple[Span, ...] = ()
    start: MidLapState | None = None
    factors: tuple[float, float] = (1.0, 1.0)
    base_factors: tuple[float, float] = (1.0, 1.0)
    rebases: int = 0
    _nominal: Vehicle | None = field(default=None, repr=False)
    _runners: dict[tuple[float, float], LapRunner] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if self.plan is None:
            self.plan = self.base
        self._nominal = self.base.runner.vehicle

    def learn(self, learned: Learned) -> None:
        """The estimators' latest view of the pack (the battery EKF's ρ and 1σs)."""
        self.learned = learned

    def due(self, now_s: float, lap: float, state: MidLapState) -> bool:
        """Update the lap, drift and outlook; True if a re-plan is due now (the plan may reset).

        :attr:`reason` says why ('' when none is).
        """
        new_lap = self.lap is not None and lap != self.lap
        self.lap = lap
        if new_lap:
            self._close(state, at_end=True)
            self.laps_started += 1
            self.plan = self.base
        self.drift = plan_drift(self._active(), state.distance_m, state.soc, state.cell_temp_c)
        drifted = (
            abs(self.drift[0]) > self.soc_tolerance
            or abs(self.drift[1]) > self.temperature_tolerance_c
        )
        since = now_s - self.last_s
        self.reason = 'new lap' if new_lap else 'drift' if drifted else self._outlook(state, since)
        if self.reason.endswith(('outlook', 'headroom')) and self.margins is not None:
            return since >= max(self.margins.outlook_interval_s, self.min_interval_s)
        return bool(self.reason) and since >= self.min_interval_s

    def replan(self, now_s: float, state: MidLapState) -> Plan:
        """Re-plan the rest of the lap from ``state`` (warm-started); the new active plan."""
        from motorace.strategy.replan import replan

        self.last_s = now_s
        self.replans += 1
        active = self._active()
        if self.margins is None:
            self.plan = replan(active, state)
            return self.plan
        self._close(state)
        rho, (heat, heat_std), (use, _) = self._factors(state)
        if self._rebase_due(rho, heat, heat_std):
            active = _learned().rebased(self.base, self._measured(rho, heat))
            self.base = self.plan = active
            self.base_factors, self.rebases = (rho, heat), self.rebases + 1
        rise = self._outlook_of(active, state, heat, use).rise_ahead_c
        cons = self._targets(state, rise, heat_std, use)
        self.plan = replan(active, state, constraints=cons, runner=self._runner(rho, heat))
        self.start, self.factors = state, (rho, heat)
        return self.plan

    def step(self, now_s: float, lap: float, state: MidLapState) -> Plan | None:
        """:meth:`due` then :meth:`replan`: the new plan, or None if none was due."""
        return self.replan(now_s, state) if self.due(now_s, lap, state) else None

    # ---- what the ride has taught -------------------------------------------------------
    def _active(self) -> Plan:
        if self.plan is None:  # set after construction: there is no plan to follow
            raise ModelError('re-planning policy: no active plan (plan was set to None)')
        return self.plan

    def _close(self, state: MidLapState, *, at_end: bool = False) -> None:
        """The stretch ridden under the active plan (one begun at a measured state) ends."""
        if self.start is None or self.margins is None:
            return
        L = _learned()
        at = self.base.runner.track.length_m if at_end else None
        rho, heat = self.factors
        piece = L.span(self._active(), self.start, state, at_m=at, rho=rho, heat=heat)
        self.spans = (*self.spans, piece)
        self.start = None

    def _factors(
        self, state: MidLapState
    ) -> tuple[float, tuple[float, float], tuple[float, float]]:
        """ρ now, and κ and ε with their 1σ over the stretches ridden (the open one too)."""
        L = _learned()
        learned = self.learned or L.Learned()
        spans = self.spans
        if self.start is not None:
            rho, heat = self.factors
            spans = (*spans, L.span(self._active(), self.start, state, rho=rho, heat=heat))
        rho = learned.resistance_factor
        noise_c = max(math.sqrt(2.0) * learned.cell_temp_std_c, 0.3)
        return rho, L.heat_factor(spans, rho, noise_c=noise_c), L.energy_factor(spans)

    def _outlook_of(self, plan: Plan, state: MidLapState, heat: float, use: float) -> Outlook:
        rho_p, heat_p = self.factors if self.start is not None else (1.0, 1.0)
        rho = (self.learned or _learned().Learned()).resistance_factor
        return _learned().outlook(plan, state, rho * heat / (rho_p * heat_p), use)

    def _targets(
        self, state: MidLapState, rise: float, heat_std: float, use: float
    ) -> Constraints:
        """Constraints of the rest of the lap (``use`` = 1: the true targets, for the outlook)."""
        L = _learned()
        assert self.margins is not None
        learned = self.learned or L.Learned()
        # the SOC margin (k σ and the trigger's band) is in the floor; over a race it is
        # kept back with the reserve (it matters at the end)
        floor = self._floor(state, L.soc_margin(self.margins, learned.soc_std)[0])
        sigma = (L.temperature_sigma(learned, heat_std, rise), 0.0)
        limit = self.base.constraints.max_cell_temp_c
        cons = L.rest_constraints(limit, floor, state, sigma, self.margins, use)
        target = self._active().constraints.energy_kwh
        if self.race is None and target is not None:  # the plan's energy target per lap
            used = _learned().predicted(self._active(), state.distance_m)[0]
            cons = dataclasses.replace(cons, energy_kwh=max(target - used, 1e-6))
        return cons

    def _floor(self, state: MidLapState, margin_soc: float) -> float:
        """SOC floor at the end of this lap: the plan's, or the race budget's share."""
        if self.race is None:
            return self.base.constraints.min_soc + margin_soc
        r = self.base.result
        _, soc_b, _ = _learned().predicted(self.base, state.distance_m)
        lap_use = max(float(r.soc[0]) - r.final_soc, 1e-9)
        share = min(max((soc_b - r.final_soc) / lap_use, 0.0), 1.0)
        laps_after = self.race.laps - self.laps_started - 1
        return _learned().lap_soc_floor(self.race, laps_after, state.soc, share, margin_soc)

    def _measured(self, rho: float, heat: float) -> Vehicle:
        assert self._nominal is not None
        return _learned().measured_vehicle(self._nominal, round(rho, 3), round(heat, 3))

    def _runner(self, rho: float, heat: float) -> LapRunner:
        key = (round(rho, 3), round(heat, 3))
        if key not in self._runners:
            self._runners = {key: self.base.runner.with_battery(self._measured(*key))}
        return self._runners[key]

    def _rebase_due(self, rho: float, heat: float, heat_std: float) -> bool:
        """The pack as measured is far (and surely so) from the start-up plan's."""
        m, learned = self.margins, self.learned
        if m is None or learned is None or self.rebases >= m.max_rebases:
            return False
        d_rho, d_heat = abs(rho - self.base_factors[0]), abs(heat - self.base_factors[1])
        sure_rho = d_rho > m.rebase and d_rho > 3.0 * learned.resistance_factor_std
        sure_heat = d_heat > m.rebase and d_heat > 3.0 * heat_std
        return sure_rho or sure_heat

    def _outlook(self, state: MidLapState, since_s: float) -> str:
        """Why the outlook re-plans ('' if it does not): ρ moved, a limit crossed or unused.

        The limits' outlook is not computed ``since_s`` after the last re-plan when it could
        not re-plan yet (:meth:`due`).
        """
        m, plan = self.margins, self._active()
        if m is None or self.start is None:
            return ''
        learned = self.learned or _learned().Learned()
        rho = learned.resistance_factor
        moved = max(m.resistance_change, 3.0 * learned.resistance_factor_std)
        if abs(rho - self.factors[0]) > moved:
            return 'resistance'
        if since_s < max(m.outlook_interval_s, self.min_interval_s):
            return ''
        _, (heat, heat_std), (use, _) = self._factors(state)
        out = self._outlook_of(plan, state, heat, use)
        want = self._targets(state, out.rise_ahead_c, heat_std, 1.0)
        more = plan.x < plan.family.hi - 1e-9  # the plan could deploy more
        temp_room = more
        if want.max_cell_temp_c is not None:
            over = out.peak_c - want.max_cell_temp_c
            if over > m.temperature_tolerance_c:
                return 'temperature outlook'
            temp_room = more and -over > m.under_use * m.temperature_tolerance_c
        short = want.min_soc - out.end_soc
        if short > _learned().soc_margin(m, learned.soc_std)[1]:
            return 'energy outlook'
        if temp_room and -short > m.under_use * m.soc_tolerance:
            return 'headroom'
        return ''


def _learned() -> Any:
    """:mod:`motorace.strategy.learned`, loaded with the simulator (when a plan exists)."""
    from motorace.strategy import learned

    return learned
