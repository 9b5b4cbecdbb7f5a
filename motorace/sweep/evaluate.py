"""One point of a study: the vehicle with its overrides, then a plan or a plain lap."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from motorace.model.lapsim import LapOptions, LapResult, LapSimulator
from motorace.model.track import Track
from motorace.model.vehicle import Vehicle
from motorace.sweep.grid import Point
from motorace.sweep.overrides import RunOptions, apply_overrides, build_point

__all__ = ['METRICS', 'SweepContext', 'evaluate_point', 'run_strategy']

#: What a point reports (its value), in table order.
METRICS = ('lap_time_s', 'energy_kwh', 'max_cell_temp_c', 'final_soc', 'feasible', 'laps')


@dataclass(frozen=True, kw_only=True, eq=False)
class SweepContext:
    """What every point of a study shares: the base vehicle (plain form), course, options.

    ``code_version`` is the caller's :func:`~motorace.sweep.cache.code_version`, part of
    every cache key of the study.
    """

    vehicle_data: dict[str, Any]
    vehicle_source: str
    track: Track
    track_key: str
    options: RunOptions
    code_version: str

    def inputs(self, point: Point) -> tuple[dict[str, Any], dict[str, Any]]:
        """The point's vehicle mapping and run-option overrides (not yet validated)."""
        return apply_overrides(self.vehicle_data, point.as_dict())


def _power_limit_w(options: RunOptions, default: Any) -> Any:
    """``power_limit_kw`` in W: ``None`` -> ``default``, 0 -> no cap."""
    kw = options.power_limit_kw
    if kw is None:
        return default
    return kw * 1e3 if kw > 0.0 else None


def run_strategy(
    vehicle: Vehicle, track: Track, options: RunOptions, *, track_key: str | None = None
) -> tuple[LapResult, dict[str, Any]]:
    """The lap of one point and what the planner adds (``feasible``, ``laps`` simulated).

    ``none`` is one lap at full deployment (under ``power_limit_kw`` if given); the other
    strategies are :func:`motorace.strategy.strategies.make_plan` in this process.
    """
    if options.strategy == 'none':
        from motorace.strategy.limits import power_capped

        bike = power_capped(vehicle, _power_limit_w(options, None))
        lap = LapSimulator(bike).simulate(
            track,
            LapOptions(
                mode=options.mode,
                initial_soc=options.initial_soc,
                initial_cell_temp_c=options.initial_cell_temp_c,
                conditions=options.conditions,
            ),
        )
        return lap, {'feasible': None, 'laps': 1}
    from motorace.strategy.strategies import PlanSettings, make_plan

    plan = make_plan(
        vehicle,
        track,
        options.strategy,
        PlanSettings(
            track_key=track_key,
            energy_kwh=options.energy_kwh,
            max_cell_temp_c=options.max_cell_temp_c,
            power_limit_w=_power_limit_w(options, 'default'),
            initial_soc=options.initial_soc,
            initial_cell_temp_c=options.initial_cell_temp_c,
            conditions=options.conditions,
            workers=1,
            mode=options.mode,
            samples=options.samples,
        ),
    )
    return plan.result, {'feasible': plan.feasible, 'laps': plan.evaluations}


def evaluate_point(context: SweepContext, point: Point) -> dict[str, Any]:
    """The :data:`METRICS` of one point (full precision; JSON-able).

    Raises
    ------
    ConfigError
        The point's vehicle or options are invalid (``tt2018.yaml [mass_kg=-100]:
        chassis.mass_kg: -100.0 is out of range (must be > 0.0)``).
    """
    vehicle_data, run_data = context.inputs(point)
    source = f'{Path(context.vehicle_source).name} [{point.label}]'
    vehicle, options = build_point(vehicle_data, run_data, context.options, source)
    lap, extra = run_strategy(vehicle, context.track, options, track_key=context.track_key)
    return {
        'lap_time_s': lap.lap_time_s,
        'energy_kwh': float(lap.energy_kwh),
        'max_cell_temp_c': lap.max_cell_temp_c,
        'final_soc': lap.final_soc,
        **extra,
    }
