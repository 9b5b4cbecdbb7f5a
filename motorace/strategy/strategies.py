"""Deployment strategies (thesis 6.3.4, 7.1; model-reference §8).

Every strategy is a one-parameter family of deployments — larger ``x`` deploys more — and the
plan is the largest ``x`` whose full lap meets the constraints, found by a parallel bracketing
search on full laps (thesis 7.1.2: equally spaced points on the CPU cores, interpolate to the
target, re-bracket):

``global``
    One speed limit for the whole lap under a global power cap (Blissett's limits, 2018/19).
``energy``
    Power cuts ("clipping", 7.1.1): full power out of each apex, then coast and regen/brake;
    ``x`` is the energy budget over the lower-bound lap spent in order of lap-time gain per
    kWh. Temperature is not a constraint of this strategy (the thesis shows it overheats).
``temperature``
    Per-straight speed limits under a global power cap (7.1.2); ``x`` is the ohmic heat budget
    (°C) spent in order of lap-time gain per °C.
``combined``
    Speed limits from a grid of heat budgets, and at each the energy budget of power cuts
    (7.1.4); the fastest feasible pair wins.

The lower-bound lap (7.1.1 step 2) is the earliest power cut on each straight that still keeps
the bike at or above ``target_speed_mps`` (10 m/s) down it; braking then happens only where a
corner (or a downhill into it) forces it, as the simulator's braking envelope does.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from motorace.errors import ModelError
from motorace.model.atmosphere import Conditions
from motorace.model.lapsim import LapResult, Mode, lap_mode
from motorace.model.track import Track
from motorace.model.vehicle import Vehicle
from motorace.strategy import STRATEGIES
from motorace.strategy.deploy import (
    Deployment,
    Frontier,
    Responses,
    build_frontier,
    clip_grid,
    sample_responses,
    to_limits,
)
from motorace.strategy.laps import LapRunner
from motorace.strategy.limits import Limits
from motorace.strategy.straights import Straight, find_straights

__all__ = [
    'DEFAULT_POWER_LIMIT_W',
    'STRATEGIES',
    'Constraints',
    'Family',
    'Plan',
    'PlanSettings',
    'make_plan',
    'solve',
]

#: Global power cap of the thesis' temperature study (7.1.2), default of global/temperature.
DEFAULT_POWER_LIMIT_W = 120e3
_TEMP_SCALE_C = 100.0  # 1 % of energy target ≙ 1 °C in the constraint margin
_COMBINED_GRID = (0.0, 0.25, 0.5, 0.75, 1.0)


@dataclass(frozen=True, kw_only=True)
class Constraints:
    """What a plan must respect over the simulated lap (``None``: not a constraint).

    The pack must never be empty (SOC ≥ ``min_soc``) whatever the strategy.
    """

    energy_kwh: float | None = None
    max_cell_temp_c: float | None = None
    min_soc: float = 0.0

    def margin(self, lap: LapResult) -> float:
        """``max(E/E_target − 1, (T_peak − T_max)/100 °C, SOC_min − min SOC)``: ≤ 0 when met."""
        m = self.min_soc - min(float(lap.soc.min()), lap.final_soc)
        if self.energy_kwh is not None:
            m = max(m, lap.energy_kwh / self.energy_kwh - 1.0)
        if self.max_cell_temp_c is not None:
            m = max(m, (lap.max_cell_temp_c - self.max_cell_temp_c) / _TEMP_SCALE_C)
        return float(m)

    def satisfied(self, lap: LapResult, slack: float = 0.0) -> dict[str, bool]:
        """Per-constraint check (``slack`` as a margin, e.g. 0.005 = 0.5 % / 0.5 °C)."""
        out = {'soc': bool(min(lap.soc.min(), lap.final_soc) >= self.min_soc - slack)}
        if self.energy_kwh is not None:
            out['energy'] = lap.energy_kwh <= self.energy_kwh * (1.0 + slack)
        if self.max_cell_temp_c is not None:
            out['temperature'] = lap.max_cell_temp_c <= self.max_cell_temp_c + 100.0 * slack
        return out

    def violations(self, lap: LapResult) -> tuple[str, ...]:
        """One line per constraint ``lap`` breaks (empty: all met)."""
        met = self.satisfied(lap)
        lines = []
        if not met['soc']:
            low = min(float(lap.soc.min()), lap.final_soc)
            lines.append(f'soc: the pack runs empty (lowest SOC {low:.3f} < {self.min_soc:g})')
        if not met.get('energy', True):
            lines.append(f'energy: {lap.energy_kwh:.3f} kWh > target {self.energy_kwh:g} kWh')
        if not met.get('temperature', True):
            lines.append(
                f'temperature: peak cell {lap.max_cell_temp_c:.1f} °C > limit '
                f'{self.max_cell_temp_c:g} °C'
            )
        return tuple(lines)

    def stamp(self, limits: Limits, lap: LapResult) -> Limits:
        """``limits`` with the lap it predicts and whether that lap meets these constraints."""
        violations = self.violations(lap)
        return dataclasses.replace(
            limits,
            predicted={
                'lap_time_s': round(lap.lap_time_s, 3),
                'energy_kwh': round(lap.energy_kwh, 4),
                'max_cell_temp_c': round(lap.max_cell_temp_c, 2),
            },
            feasible=not violations,
            violations=violations,
        )


@dataclass(frozen=True, kw_only=True, eq=False)
class Family:
    """A one-parameter family of deployments over the straights; larger ``x`` deploys more.

    ``kind`` is ``'global'`` (x = one speed limit, m/s), ``'clip'`` (x = energy budget, kWh)
    or ``'speed'`` (x = heat budget, °C); ``base`` holds the settings ``x`` does not control.
    """

    kind: str
    base: Deployment
    lo: float
    hi: float
    frontier: Frontier | None = None
    speed_lo_mps: np.ndarray | None = None
    speed_hi_mps: np.ndarray | None = None

    def deployment(self, x: float, free: np.ndarray | None = None) -> Deployment:
        """The settings at ``x``; only straights in ``free`` change from ``base``."""
        on = np.ones(self.base.clip.size, bool) if free is None else free
        if self.kind == 'global':
            return self.base.with_speed(np.where(on, x, self.base.speed_limit_mps))
        u = self._frontier().allocate(x, on)
        if self.kind == 'clip':
            return self.base.with_clip(np.where(on, u, self.base.clip))
        speed = _speed_of(u, *self._speed_range())
        return self.base.with_speed(np.where(on, speed, self.base.speed_limit_mps))

    def settings(self, dep: Deployment) -> np.ndarray:
        """Per-straight setting ``u`` of a deployment (the inverse of :meth:`deployment`)."""
        if self.kind == 'clip':
            return dep.clip.copy()
        if self.kind == 'speed':
            lo, hi = self._speed_range()
            span = np.maximum(hi - lo, 1e-9)
            u = (dep.speed_limit_mps - lo) / span
            return np.where(np.isfinite(dep.speed_limit_mps), np.clip(u, 0.0, 1.0), 1.0)
        raise ModelError('a global family has no per-straight settings')

    def spent(self, dep: Deployment, free: np.ndarray | None = None) -> float:
        """Budget (kWh or °C) the frontier spends to reach ``dep`` on the ``free`` straights."""
        return self._frontier().spent(self.settings(dep), free)

    def _frontier(self) -> Frontier:
        if self.frontier is None:
            raise ModelError(f'a {self.kind} family has no sensitivity frontier')
        return self.frontier

    def _speed_range(self) -> tuple[np.ndarray, np.ndarray]:
        if self.speed_lo_mps is None or self.speed_hi_mps is None:
            raise ModelError(f'a {self.kind} family has no per-straight speed range')
        return self.speed_lo_mps, self.speed_hi_mps

    def threshold(self, x: float, free: np.ndarray | None = None) -> float | None:
        """The sensitivity threshold at ``x`` (s/kWh or s/°C; None for ``global``)."""
        return None if self.frontier is None else self.frontier.threshold(x, free)


def _speed_of(u: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.where(u >= 1.0, np.inf, lo + u * (hi - lo))


@dataclass(frozen=True, kw_only=True)
class PlanSettings:
    """What the planner aims at, where the lap starts, and how it searches (thesis defaults).

    Parameters
    ----------
    track_key
        Name written to the limits file (default ``track.name``).
    energy_kwh
        Energy target of the lap (default none: only the pack must not run empty).
    max_cell_temp_c
        Cell temperature limit (default the vehicle's ``battery.max_cell_temperature_c``).
    power_limit_w
        Global motor power cap; ``'default'`` is 120 kW for ``global`` and ``temperature``
        (thesis 7.1.2), none for ``energy``; ``combined`` plans both and keeps the faster.
    initial_soc, initial_cell_temp_c
        The pack at the start of the lap.
    conditions
        The day's air and wind (default: none given, the vehicle file's air).
    workers
        Processes for the sampling and the parallel bisection.
    mode
        Lap simulator mode (``'fast'`` or ``'full'``).
    samples, target_speed_mps, min_gap_m, max_apex_speed_mps, tol, max_rounds
        The search: responses sampled per straight, the lowest speed a cut may leave,
        the straights found (:func:`~motorace.strategy.straights.find_straights`), the
        bisection's relative tolerance and its rounds.
    """

    track_key: str | None = None
    energy_kwh: float | None = None
    max_cell_temp_c: float | None = None
    power_limit_w: float | str | None = 'default'
    initial_soc: float = 1.0
    initial_cell_temp_c: float = 25.0
    conditions: Conditions = field(default_factory=Conditions)
    workers: int = 1
    mode: Mode = 'fast'
    samples: int = 8
    target_speed_mps: float = 10.0
    min_gap_m: float = 50.0
    max_apex_speed_mps: float = 60.0
    tol: float = 0.003
    max_rounds: int = 10

    def __post_init__(self) -> None:
        if not 0.0 < self.tol < 0.05:
            raise ModelError(f'search tolerance {self.tol!r} out of (0, 0.05)')
        if self.energy_kwh is not None and not self.energy_kwh > 0.0:
            raise ModelError(f'energy target {self.energy_kwh!r} kWh must be > 0')
        if isinstance(self.power_limit_w, str) and self.power_limit_w != 'default':
            raise ModelError(
                f"power limit {self.power_limit_w!r} is neither a number nor 'default'"
            )
        lap_mode(self.mode)

    def power_limit_for(self, strategy: str) -> float | None:
        """The global motor power cap of ``strategy`` (``'default'`` resolved)."""
        if isinstance(self.power_limit_w, str):  # 'default' (__post_init__)
            return DEFAULT_POWER_LIMIT_W if strategy in ('global', 'temperature') else None
        return self.power_limit_w


@dataclass(frozen=True, kw_only=True, eq=False)
class Plan:
    """A deployment plan and its lap simulated from the limits file it writes.

    ``penalty`` is the same lap with the thesis' penalty (power off and coast at ≥ 5 m/s
    once the pack is empty or over its temperature limit), simulated only when that happens.
    """

    strategy: str
    limits: Limits
    result: LapResult
    reference: LapResult
    straights: tuple[Straight, ...]
    deployment: Deployment
    family: Family
    x: float
    constraints: Constraints
    runner: LapRunner
    settings: PlanSettings
    evaluations: int
    feasible: bool
    notes: tuple[str, ...] = ()
    start_m: float = 0.0
    free: np.ndarray | None = None
    penalty: LapResult | None = None

    def summary(self) -> dict[str, Any]:
        """The ``motorace plan --json`` object."""
        r = self.result
        thr = self.family.threshold(self.x, self.free)
        return {
            'strategy': self.strategy,
            'start_m': round(self.start_m, 1),
            'lap_time_s': round(r.lap_time_s, 3),
            'energy_kwh': round(r.energy_kwh, 4),
            'max_cell_temp_c': round(r.max_cell_temp_c, 2),
            'final_soc': round(r.final_soc, 4),
            'power_limit_kw': None
            if self.limits.power_limit_w is None
            else round(self.limits.power_limit_w / 1e3, 3),
            'target_energy_kwh': self.constraints.energy_kwh,
            'target_max_cell_temp_c': self.constraints.max_cell_temp_c,
            'constraints_met': self.constraints.satisfied(r),
            'feasible': self.limits.feasible,
            'valid': self.limits.feasible,
            'violations': [f'no deployment meets {v}' for v in self.limits.violations],
            'threshold': None if thr is None else round(thr, 6),
            'n_straights': len(self.straights),
            'evaluations': self.evaluations,
            'notes': list(self.notes),
            'penalty': None
            if self.penalty is None
            else {
                'from_m': self.penalty.penalty_at_m,
                'lap_time_s': round(self.penalty.lap_time_s, 3),
            },
            'straights': [g.as_dict() for g in self.limits.segments],
        }


def solve(
    runner: LapRunner,
    family: Family,
    constraints: Constraints,
    make_limits: Callable[[Deployment], Limits],
    *,
    tol: float = 0.003,
    max_rounds: int = 10,
) -> tuple[float, LapResult, int, bool]:
    """Largest ``x`` in ``[family.lo, family.hi]`` whose lap meets ``constraints``.

    Each round runs ``runner.workers`` full laps in parallel: the regula-falsi estimate of the
    point at margin ``−tol/2`` and equally spaced points of the bracket; it stops when a
    feasible lap is within ``tol`` of the limit. Returns ``(x, lap, laps run, feasible)``.
    """
    seen: dict[float, tuple[float, LapResult]] = {}

    def run(xs: list[float]) -> None:
        xs = [x for x in dict.fromkeys(xs) if x not in seen]
        laps = runner.simulate_many([make_limits(family.deployment(x)) for x in xs])
        for x, lap in zip(xs, laps, strict=True):
            seen[x] = (constraints.margin(lap), lap)

    lo, hi = family.lo, family.hi
    run([hi, lo] if runner.workers > 1 else [hi])
    if seen[hi][0] <= 0.0:
        return hi, seen[hi][1], len(seen), True
    run([lo])
    if seen[lo][0] > 0.0:
        return lo, seen[lo][1], len(seen), False
    for _ in range(max_rounds):
        a = max(x for x, (m, _) in seen.items() if m <= 0.0)
        b = min(x for x, (m, _) in seen.items() if m > 0.0 and x > a)
        ma, mb = seen[a][0], seen[b][0]
        if ma >= -tol or b - a < 1e-6 * (hi - lo):
            break
        aim = a + (b - a) * np.clip((-0.5 * tol - ma) / (mb - ma), 0.02, 0.98)
        grid = np.linspace(a, b, runner.workers + 1)[1:-1].tolist() if runner.workers > 1 else []
        run([float(aim), *grid[: runner.workers - 1]])
    a = max(x for x, (m, _) in seen.items() if m <= 0.0)
    return a, seen[a][1], len(seen), True


def _reference(
    runner: LapRunner, settings: PlanSettings
) -> tuple[LapResult, tuple[Straight, ...]]:
    lap = runner.simulate()
    straights = find_straights(
        lap, min_gap_m=settings.min_gap_m, max_apex_speed_mps=settings.max_apex_speed_mps
    )
    return lap, straights


def _clip_family(
    runner: LapRunner, straights: tuple[Straight, ...], base: Deployment, settings: PlanSettings
) -> tuple[Family, Responses]:
    """Energy family: sampled power-cut responses, lower bound, frontier in s/kWh."""

    def setting(dep: Deployment, mask: np.ndarray, u: float) -> Deployment:
        return dep.with_clip(np.where(mask, u, dep.clip))

    resp = sample_responses(runner, straights, base, setting, clip_grid(settings.samples))
    need = np.minimum(settings.target_speed_mps, resp.min_speed_mps[:, -1]) - 1e-6
    ok = resp.min_speed_mps >= need[:, None]
    ok[:, -1] = True
    floor = resp.u[np.argmax(ok, axis=1)]
    frontier = build_frontier(resp, 'energy', floor)
    fam = Family(kind='clip', base=base, lo=0.0, hi=frontier.total_cost, frontier=frontier)
    return fam, resp


def _speed_family(
    runner: LapRunner, straights: tuple[Straight, ...], base: Deployment, settings: PlanSettings
) -> tuple[Family, Responses]:
    """Temperature family: sampled per-straight speed-limit responses, frontier in s/°C."""
    lo = np.array([max(g.entry_speed_mps, g.exit_speed_mps) for g in straights])
    hi = np.maximum(np.array([g.peak_speed_mps for g in straights]), lo)

    def setting(dep: Deployment, mask: np.ndarray, u: float) -> Deployment:
        return dep.with_speed(
            np.where(mask, _speed_of(np.full(lo.size, u), lo, hi), dep.speed_limit_mps)
        )

    resp = sample_responses(
        runner, straights, base, setting, np.linspace(0.0, 1.0, settings.samples)
    )
    frontier = build_frontier(resp, 'heat', np.zeros(lo.size))
    fam = Family(
        kind='speed',
        base=base,
        lo=0.0,
        hi=frontier.total_cost,
        frontier=frontier,
        speed_lo_mps=lo,
        speed_hi_mps=hi,
    )
    return fam, resp


def make_plan(
    vehicle: Vehicle, track: Track, strategy: str, settings: PlanSettings | None = None
) -> Plan:
    """Plan one lap's deployment with ``strategy`` (one of :data:`STRATEGIES`).

    ``vehicle`` and ``track``: the bike and the course (closed: flying lap; open: standing
    start); ``settings``: the targets, the start and the search (:class:`PlanSettings`).
    """
    if strategy not in STRATEGIES:
        raise ModelError(f'unknown strategy {strategy!r} (choose from {", ".join(STRATEGIES)})')
    settings = settings or PlanSettings()
    if settings.power_limit_w == 'default' and strategy == 'combined':
        plans = [
            make_plan(vehicle, track, strategy, dataclasses.replace(settings, power_limit_w=p))
            for p in (None, DEFAULT_POWER_LIMIT_W)
        ]
        return min(plans, key=lambda p: (not p.feasible, p.result.lap_time_s))
    runner = LapRunner(
        vehicle,
        track,
        power_limit_w=settings.power_limit_for(strategy),
        max_cell_temp_c=settings.max_cell_temp_c,
        initial_soc=settings.initial_soc,
        initial_cell_temp_c=settings.initial_cell_temp_c,
        conditions=settings.conditions,
        workers=settings.workers,
        mode=settings.mode,
    )
    t_max = runner.max_cell_temp_c
    cons = Constraints(
        energy_kwh=settings.energy_kwh, max_cell_temp_c=None if strategy == 'energy' else t_max
    )
    ref, straights = _reference(runner, settings)
    base = Deployment.full(len(straights))

    def limits_of(dep: Deployment) -> Limits:
        return to_limits(
            dep,
            straights,
            runner,
            vehicle=vehicle.name,
            track=settings.track_key or track.name,
            strategy=strategy,
        )

    def run(fam: Family, c: Constraints) -> tuple[float, LapResult, int, bool]:
        return solve(runner, fam, c, limits_of, tol=settings.tol, max_rounds=settings.max_rounds)

    notes: list[str] = []
    if strategy == 'global':
        fam = Family(
            kind='global', base=base, lo=settings.target_speed_mps, hi=runner.top_speed_mps
        )
        x, lap, n_eval, ok = run(fam, cons)
        n_eval += 1
    elif strategy == 'energy':
        fam, resp = _clip_family(runner, straights, base, settings)
        x, lap, n_eval, ok = run(fam, cons)
        n_eval += resp.laps + 1
    elif strategy == 'temperature':
        fam, resp = _speed_family(runner, straights, base, settings)
        x, lap, n_eval, ok = run(fam, cons)
        n_eval += resp.laps + 1
    else:
        fam, x, lap, n_eval, ok = _combined(runner, straights, base, settings, cons, run, notes)
    limits = cons.stamp(limits_of(fam.deployment(x)), lap)
    if not ok:
        notes.append('no deployment meets the constraints: lower bound returned')
    if len(straights) < 2:
        notes.append('fewer than two straights found: check max_apex_speed_mps')
    penalty = None
    if lap.over_temperature_at_m is not None or lap.soc_empty_at_m is not None:
        penalty = runner.simulate(limits, enforce_limits=True)
        n_eval += 1
    return Plan(
        strategy=strategy,
        limits=limits,
        result=lap,
        reference=ref,
        straights=straights,
        deployment=fam.deployment(x),
        family=fam,
        x=x,
        constraints=cons,
        runner=runner,
        settings=settings,
        evaluations=n_eval,
        feasible=ok,
        notes=tuple(notes),
        penalty=penalty,
    )


def _combined(
    runner: LapRunner,
    straights: tuple[Straight, ...],
    base: Deployment,
    settings: PlanSettings,
    cons: Constraints,
    run: Callable[[Family, Constraints], tuple[float, LapResult, int, bool]],
    notes: list[str],
) -> tuple[Family, float, LapResult, int, bool]:
    """Grid of heat budgets (speed limits); at each, the energy budget of power cuts (7.1.4).

    The grid runs from the temperature plan's heat budget (q = 0) to no speed limits (q = 1);
    the fastest feasible point wins (the temperature plan's point if none is feasible).
    """
    speed_fam, resp_t = _speed_family(runner, straights, base, settings)
    clip_fam, resp_e = _clip_family(runner, straights, base, settings)
    n_eval = resp_t.laps + resp_e.laps + 1
    x_t, _, n, _ = run(speed_fam, cons)
    n_eval += n
    results = []
    for q in _COMBINED_GRID:
        fam = dataclasses.replace(
            clip_fam, base=speed_fam.deployment(x_t + q * (speed_fam.hi - x_t))
        )
        x, lap, n, ok = run(fam, cons)
        n_eval += n
        results.append((not ok, lap.lap_time_s, q, fam, x, lap, ok))
    _, _, q, fam, x, lap, ok = min(results, key=lambda r: r[:3])
    notes.append(f'combined: heat budget at {q:.2f} of the way from the temperature plan to none')
    return fam, x, lap, n_eval, ok
