"""Re-planning the rest of a lap from a mid-lap state (what the live planner node calls).

Warm start: the previous plan's strategy family (its sensitivity frontier, sampled once for the
whole lap) is kept; only the straights still ahead are re-allocated, and the budget they get is
the previous plan's budget on them corrected by how far the bike is off the prediction (energy
or temperature). The rest of the lap is then simulated from the measured state — speed, SOC,
cell temperature — and the budget corrected by secant steps, at most ``max_laps`` partial laps.
If the steps end short of the constraint (all infeasible, or only the lower bound feasible), a
bracketed search (at most five more partial laps) finds the largest deployment that meets it,
rather than returning the lower bound, which on the TT parks the bike. When nothing meets the
constraints, the least-violating deployment that is not a parked bike is kept (best effort:
the lower bound, no power on the straights ahead, would coast the bike to walking pace).

The live re-plan passes the bike as measured (``runner``) and the rest-of-lap constraints with
their margins (``constraints``): :mod:`motorace.strategy.learned`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from motorace.errors import ModelError
from motorace.model.lapsim import LapResult
from motorace.strategy.deploy import to_limits
from motorace.strategy.laps import LapRunner, MidLapState
from motorace.strategy.learned import predicted
from motorace.strategy.limits import Limits
from motorace.strategy.strategies import Constraints, Plan

__all__ = ['replan']

_TEMP_SCALE_C = 100.0
_GLOBAL_STEP_MPS = 2.0
_BRACKET_LAPS = 5  # partial laps of the bracketed search when the secant steps miss
_PARKED = 1.25  # best effort: a rest of the lap slower than this × the fastest trial is parked


def _bracket(run, seen: dict, lo: float, tol: float, budget: int) -> None:
    """Close in on the constraint between the best feasible and the nearest infeasible trial.

    The secant steps can stay on the infeasible side or overshoot to the lower bound (a
    hotter pack than predicted, a plan at its limit); taking the lower bound would park the
    bike. When the best feasible trial is the lower bound (or none is feasible) or more than
    ten tolerances inside the constraint, regula falsi (Illinois) between it (or the lower
    bound) and the smallest infeasible trial above it, at most ``budget`` more partial laps,
    finds the largest deployment that meets the constraint.
    """
    feasible = [x for x, (m, _) in seen.items() if m <= 0.0]
    a = max(feasible) if feasible else run(lo)
    ma = seen[a][0]
    above = [x for x, (m, _) in seen.items() if m > 0.0 and x > a]
    far = a == lo or ma < -10.0 * tol  # parked, or wasting ten tolerances of the budget
    if ma > 0.0 or ma >= -tol or not above or not far:
        return  # nothing is feasible, or the best is close enough
    b = min(above)
    mb = seen[b][0]
    side = 0
    for _ in range(budget):
        nxt = a + (b - a) * (-0.5 * tol - ma) / (mb - ma)
        x = run(float(np.clip(nxt, a + 0.02 * (b - a), b - 0.02 * (b - a))))
        m = seen[x][0]
        if -tol <= m <= 0.0:
            return
        if m <= 0.0:
            a, ma = x, m
            mb, side = (0.5 * mb if side == -1 else mb), -1
        else:
            b, mb = x, m
            ma, side = (0.5 * ma if side == 1 else ma), 1


def _best_effort(run, seen: dict, lo: float, laps: int = 4) -> float:
    """The least-violating deployment that is not a parked bike.

    Nothing meets the constraints: the lower bound (no power on the straights ahead) would
    coast the bike to walking pace. A trial is *moving* if its rest of the lap takes at most
    ``_PARKED`` times the fastest trial's; bisection (``laps`` partial laps) finds the least
    deployment that still moves, and of the moving trials the least-violating one is kept.
    """
    run(lo)
    a, b = lo, min((x for x in seen if _moving(seen, x)), default=lo)
    for _ in range(laps if not _moving(seen, lo) else 0):
        mid = run(0.5 * (a + b))
        a, b = (a, mid) if _moving(seen, mid) else (mid, b)
    return min((x for x in seen if _moving(seen, x)), key=lambda t: (seen[t][0], t))


def _moving(seen: dict, x: float) -> bool:
    """The trial at ``x`` rides the rest within ``_PARKED`` × the fastest trial's time."""
    fastest = min(lap.lap_time_s for _, lap in seen.values())
    return bool(seen[x][1].lap_time_s <= _PARKED * fastest)


def replan(
    plan: Plan,
    state: MidLapState,
    *,
    energy_left_kwh: float | None = None,
    max_laps: int = 3,
    constraints: Constraints | None = None,
    runner: LapRunner | None = None,
) -> Plan:
    """Plan the rest of the lap from ``state``, warm-started from ``plan``.

    Parameters
    ----------
    plan
        The current plan (from :func:`~motorace.strategy.strategies.make_plan` or ``replan``).
    state
        Distance from the start line (m), speed (m/s), SOC (0–1) and cell temperature (°C).
    energy_left_kwh
        Energy budget for the rest of the lap; default: the plan's target less what the plan
        predicted to be used so far (no energy target: only the pack must not run empty).
    max_laps
        Partial laps simulated at most (the first is the warm start).
    constraints
        The rest of the lap's constraints (default: the plan's, with ``energy_left_kwh``);
        e.g. :func:`~motorace.strategy.learned.rest_constraints`.
    runner
        The laps of the bike as measured (default the plan's: the vehicle file); e.g.
        :meth:`~motorace.strategy.laps.LapRunner.with_vehicle` of
        :func:`~motorace.strategy.learned.measured_vehicle`.

    Returns
    -------
    Plan
        Limits for the whole lap (straights behind unchanged), its ``result`` covering
        ``start_m`` to the finish line.
    """
    runner = runner or plan.runner
    if not 0.0 <= state.distance_m < runner.track.length_m:
        raise ModelError(f'distance {state.distance_m!r} m outside the lap')
    if max_laps < 1:
        raise ModelError(f'max_laps must be >= 1, got {max_laps}')
    fam = plan.family
    ahead = np.array([g.end_m > state.distance_m for g in plan.straights])
    used_pred, soc_pred, temp_pred = predicted(plan, state.distance_m)
    target = plan.constraints.energy_kwh
    if energy_left_kwh is None and target is not None:
        energy_left_kwh = target - used_pred
    rest_pred = plan.result.energy_kwh - used_pred
    cons = constraints or Constraints(
        energy_kwh=None if energy_left_kwh is None else max(energy_left_kwh, 1e-6),
        max_cell_temp_c=plan.constraints.max_cell_temp_c,
        min_soc=plan.constraints.min_soc,
    )
    if cons.energy_kwh is not None:
        energy_left_kwh = cons.energy_kwh
    if fam.kind == 'global':
        x0, scale = plan.x, _GLOBAL_STEP_MPS / plan.settings.tol
    elif fam.kind == 'clip':
        # SOC the floor leaves over the plan's end (drift included), the energy left over
        end_soc = plan.result.final_soc + state.soc - soc_pred
        spare = (
            energy_left_kwh - rest_pred
            if energy_left_kwh is not None
            else min(state.soc - soc_pred, end_soc - cons.min_soc) * runner.capacity_kwh
        )
        x0 = fam.spent(plan.deployment, ahead) + spare
        scale = cons.energy_kwh if cons.energy_kwh is not None else runner.capacity_kwh
    else:
        x0 = fam.spent(plan.deployment, ahead) + temp_pred - state.cell_temp_c
        if cons.max_cell_temp_c is not None:  # a lower limit than the plan reached
            x0 += min(cons.max_cell_temp_c - plan.result.max_cell_temp_c, 0.0)
        scale = _TEMP_SCALE_C
    base = dataclasses.replace(fam, base=plan.deployment)

    def limits_of(x: float) -> Limits:
        return to_limits(
            base.deployment(x, ahead),
            plan.straights,
            runner,
            vehicle=plan.limits.vehicle,
            track=plan.limits.track,
            strategy=plan.strategy,
        )

    seen: dict[float, tuple[float, LapResult]] = {}

    def run(x: float) -> float:
        x = float(np.clip(x, fam.lo, fam.hi))
        if x not in seen:
            lap = runner.simulate(limits_of(x), state=state)
            seen[x] = (cons.margin(lap), lap)
        return x

    x = run(x0)
    tol = plan.settings.tol
    for _ in range(max_laps - 1):
        m = seen[x][0]
        if -tol <= m <= 0.0:
            break
        pts = sorted(seen.items())
        if len(pts) >= 2 and pts[0][1][0] != pts[-1][1][0]:
            (xa, (ma, _)), (xb, (mb, _)) = pts[0], pts[-1]
            nxt = xa + (xb - xa) * (-0.5 * tol - ma) / (mb - ma)
        else:
            nxt = x - (m + 0.5 * tol) * scale
        x_new = run(nxt)
        if x_new == x:
            break
        x = x_new
    _bracket(run, seen, fam.lo, tol, _BRACKET_LAPS)
    # a parked bike is never a plan, even one that meets the constraints
    feasible = [x for x, (m, _) in seen.items() if m <= 0.0 and _moving(seen, x)]
    ok = bool(feasible)
    x = max(feasible) if ok else _best_effort(run, seen, fam.lo)
    lap = seen[x][1]
    limits = cons.stamp(limits_of(x), lap)
    notes = () if ok else (f'nothing meets the constraints: best effort x={x:.4g}',)
    return dataclasses.replace(
        plan,
        limits=limits,
        result=lap,
        deployment=base.deployment(x, ahead),
        family=base,
        x=x,
        constraints=cons,
        evaluations=len(seen),
        feasible=ok,
        notes=notes,
        start_m=float(runner.track.s_m[runner.start_index(state.distance_m)]),
        free=ahead,
        penalty=None,
    )
