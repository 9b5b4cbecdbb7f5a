"""Robustness campaign: closed-loop races on bikes that are not the model, scored.

:func:`draw_runs` draws ``n`` races (:class:`CampaignRun`): a course setting (track, laps,
start SOC and cell temperature: :class:`Setting`), one or two hidden effects from the
catalogue (:data:`CAMPAIGN_EFFECTS`, magnitudes uniform within each effect's documented
range, :data:`motorace.model.effects.EFFECTS`) and a rider/sensor seed, from one seeded
generator. :func:`evaluate_run` (module level, picklable: the sweep executors run it in
worker processes) rides one race through :func:`~motorace.closedloop.engine.run_closed_loop`
and scores it (:func:`score`):

- ``overshoot_c``: true peak cell temperature − the limit (> 0: over);
- ``soc_short``: the reserve − the true final SOC (> 0: short of energy);
- ``finished``;
- ``regret``: race time against the oracle, a fraction of its race time. The oracle is the
  start-up plan made with the true (effect-included) vehicle: flying laps ridden by the
  model rider. The race's own overhead (standing start, rider variation, sensor lag) is
  the setting's nominal race (no effect; one per setting and worker) less the nominal
  plan's race time:
  ``regret = (t − overhead − T_oracle) / T_oracle``. The lap simulator has no wind nor
  motor derate: for those effects the oracle is the nominal plan (regret is then the cost
  of the effect too).

:func:`summarize` gives per-effect rows (runs, overshoot ≤ 0.5 K share, worst overshoot,
median and worst regret, re-plans) and the acceptance verdict of issue 21.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from motorace.errors import UsageError

__all__ = [
    'CAMPAIGN_EFFECTS',
    'CampaignRun',
    'Setting',
    'draw_runs',
    'evaluate_run',
    'prepare',
    'run_key',
    'score',
    'summarize',
]

CAMPAIGN_EFFECTS = (
    'battery_resistance',
    'battery_entropic_heat',
    'battery_hysteresis',
    'aero_drag',
    'headwind_mps',
    'motor_derate_c',
    'tyre_grip',
    'rolling_radius',
)
"""The effects a campaign draws (issue 21), one or two per run."""

OVERSHOOT_OK_C = 0.5


@dataclass(frozen=True, kw_only=True)
class Setting:
    """A course and race: track, laps, start SOC and cell temperature."""

    track: str
    laps: int = 1
    initial_soc: float = 1.0
    initial_cell_temp_c: float = 25.0


@dataclass(frozen=True, kw_only=True)
class CampaignRun:
    """One race of a campaign: setting, hidden effects (``NAME=VALUE``), seed."""

    setting: Setting
    effects: tuple[str, ...]
    seed: int

    @property
    def label(self) -> str:
        """The effects' names (``+``-joined), or ``none``."""
        return '+'.join(e.split('=')[0] for e in self.effects) or 'none'


def draw_runs(
    n: int,
    settings: Sequence[Setting],
    *,
    seed: int = 0,
    effects: Sequence[str] = CAMPAIGN_EFFECTS,
    pair_share: float = 0.25,
) -> tuple[CampaignRun, ...]:
    """``n`` races cycling over ``settings`` and ``effects``; a ``pair_share`` have two.

    Magnitudes are uniform in each effect's documented range (rounded to 3 digits), seeds
    drawn from one ``numpy`` generator seeded with ``seed``.
    """
    from motorace.model.effects import EFFECTS

    unknown = [e for e in effects if e not in EFFECTS]
    if n < 1 or not settings or not effects or unknown:
        raise UsageError(f'campaign: {n} runs over {len(settings)} settings, effects {unknown}')
    rng = np.random.default_rng(seed)
    runs = []
    for k in range(n):
        names = [effects[k % len(effects)]]
        if rng.random() < pair_share:
            names.append(str(rng.choice([e for e in effects if e != names[0]])))
        drawn = []
        for name in names:
            e = EFFECTS[name]
            drawn.append(f'{name}={round(float(rng.uniform(e.low, e.high)), 3)}')
        setting = settings[k % len(settings)]
        runs.append(
            CampaignRun(setting=setting, effects=tuple(drawn), seed=int(rng.integers(1_000_000)))
        )
    return tuple(runs)


def _spec(run: CampaignRun, nominal: bool = False) -> Any:
    from motorace.closedloop.spec import LoopSpec

    s = run.setting
    return LoopSpec(
        track=s.track,
        laps=s.laps,
        seed=run.seed,
        effects=() if nominal else run.effects,
        initial_soc=s.initial_soc,
        initial_cell_temp_c=s.initial_cell_temp_c,
    )


def _oracle_time_s(run: CampaignRun) -> float:
    """Race time of the start-up plan made with the true vehicle."""
    from motorace.closedloop.engine import energy_target_kwh
    from motorace.io.params import load_vehicle
    from motorace.io.tracks import load_track
    from motorace.model.effects import apply_effects, parse_effects
    from motorace.strategy.strategies import PlanSettings, make_plan

    spec = _spec(run)
    vehicle, track = load_vehicle(spec.vehicle), load_track(spec.track)
    vehicle = apply_effects(vehicle, parse_effects(list(run.effects))).vehicle
    plan = make_plan(
        vehicle,
        track,
        spec.strategy,
        PlanSettings(
            track_key=spec.track,
            energy_kwh=energy_target_kwh(vehicle, track, spec),
            initial_soc=spec.initial_soc,
            initial_cell_temp_c=spec.initial_cell_temp_c,
        ),
    )
    return float(plan.result.lap_time_s) * spec.laps


def evaluate_run(context: Any, run: CampaignRun) -> dict[str, Any]:
    """Ride ``run`` and its setting's nominal race; the scored row (:func:`score`)."""
    from motorace.closedloop.engine import run_closed_loop

    del context
    result = run_closed_loop(_spec(run))
    nominal = _nominal(dataclasses.replace(run, effects=()))
    oracle = _oracle_time_s(run)
    row = {
        'effects': list(run.effects),
        'label': run.label,
        'track': run.setting.track,
        'laps': run.setting.laps,
        'seed': run.seed,
        'race_time_s': result.race_time_s,
        'finished': bool(result.finished and all(r['complete'] for r in result.laps)),
        'peak_cell_temp_c': result.peak_cell_temp_c,
        'final_soc': result.final_soc,
        'replans': result.planner_replans,
        'oracle_time_s': oracle,
        **nominal,
    }
    from motorace.io.params import load_vehicle

    spec = _spec(run)
    limit = load_vehicle(spec.vehicle).battery.max_cell_temperature_c
    return {**row, **score(row, limit_c=limit, reserve_soc=spec.reserve * spec.initial_soc)}


def _nominal(run: CampaignRun) -> dict[str, float]:
    """The setting's race with no effect and its nominal plan: the race's own overhead."""
    from motorace.closedloop.engine import run_closed_loop, start_plan

    key = run.setting  # one nominal race per setting (the first seed met) in a worker
    if key not in _NOMINAL:
        spec = _spec(run, nominal=True)
        race = run_closed_loop(spec)
        _NOMINAL[key] = {
            'nominal_race_time_s': race.race_time_s,
            # the nominal vehicle's plan is the race's start-up plan (cached)
            'nominal_plan_time_s': float(start_plan(spec).result.lap_time_s) * spec.laps,
        }
    return _NOMINAL[key]


def run_key(run: CampaignRun) -> str:
    """The result-cache key of ``run``: its setting, effects and seed."""
    import hashlib

    return hashlib.sha256(repr(run).encode()).hexdigest()


def prepare(runs: Sequence[CampaignRun]) -> None:
    """Make each setting's start-up plan and nominal race here, once (in this process).

    Workers forked after it inherit them, instead of each making its own (minutes a plan).
    """
    for run in {r.setting: r for r in runs}.values():
        _nominal(dataclasses.replace(run, effects=()))


_NOMINAL: dict[Setting, dict[str, float]] = {}


def score(row: dict[str, Any], *, limit_c: float, reserve_soc: float) -> dict[str, Any]:
    """Violations and regret of one race ``row`` (module docstring)."""
    overhead = row['nominal_race_time_s'] - row['nominal_plan_time_s']
    oracle = row['oracle_time_s']
    regret = (row['race_time_s'] - overhead - oracle) / oracle if oracle > 0 else math.nan
    return {
        'overshoot_c': round(row['peak_cell_temp_c'] - limit_c, 3),
        'soc_short': round(reserve_soc - row['final_soc'], 4),
        'regret': round(regret, 5),
    }


def summarize(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per-effect rows and the issue-21 acceptance verdict over all ``rows``."""

    def stats(group: Sequence[dict[str, Any]]) -> dict[str, Any]:
        over = np.array([r['overshoot_c'] for r in group])
        regret = np.array([r['regret'] for r in group])
        return {
            'runs': len(group),
            'unfinished': sum(not r['finished'] for r in group),
            'short_of_energy': sum(r['soc_short'] > 0.0 for r in group),
            'overshoot_ok_share': round(float(np.mean(over <= OVERSHOOT_OK_C)), 3),
            'worst_overshoot_c': round(float(over.max()), 2),
            'median_regret': round(float(np.median(regret)), 4),
            'worst_regret': round(float(regret.max()), 4),
            'replans_median': float(np.median([r['replans'] for r in group])),
        }

    by: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        for name in r['label'].split('+'):
            by.setdefault(name, []).append(r)
    total = stats(rows) if rows else {}
    verdict = bool(rows) and (
        total['unfinished'] == 0
        and total['short_of_energy'] == 0
        and total['overshoot_ok_share'] >= 0.95
        and total['median_regret'] <= 0.01
        and total['worst_regret'] <= 0.03
    )
    return {'all': total, 'by_effect': {k: stats(v) for k, v in sorted(by.items())},
            'accepted': verdict}  # fmt: skip
