"""The closed loop in one process: virtual bike → node cores → torque limits → bike.

:func:`run_closed_loop` rides :class:`motorace.synth.live.LiveRide` (the ``virtual_bike``
node's ride: lap simulation with the pack, thermal and winding state, rider variation,
hidden effects) in steps of ``spec.step_s`` of sim time, as fast as the CPU allows, and
hands each step's sensor messages to :class:`~motorace.closedloop.pipeline.Pipeline` (the
cores of ``telemetry``, ``battery_estimator``, ``lap_predictor`` and
``deployment_planner``). What the planner publishes reaches the bike at the next step,
as the bike node applies it: the whole limits file by its own position (``obey='plan'``)
or the live torque limit (``obey='limit'``). No DDS, no wall clock, no threads: one seed
gives one race, bit for bit.

The start-up plan is the node's (:func:`~motorace.strategy.strategies.make_plan` on the
nominal vehicle, with the per-lap energy target of :func:`energy_target_kwh`); it is
cached per process (:func:`start_plan`), and a caller that has one passes it as ``plan``.
With ``bag``, every message (the bike's and the pipeline's) is written to that rosbag2,
atomically, each derived message at the receive time of its input.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from motorace.closedloop.pipeline import Pipeline
from motorace.closedloop.planner import LoopPlanner
from motorace.closedloop.spec import LoopResult, LoopSpec

if TYPE_CHECKING:
    from motorace.model.atmosphere import Conditions
    from motorace.model.track import Track
    from motorace.model.vehicle import Vehicle
    from motorace.strategy.strategies import Plan
    from motorace.synth.live import LiveRide

__all__ = ['energy_target_kwh', 'run_closed_loop', 'start_plan']


def energy_target_kwh(vehicle: Vehicle, track: Track, spec: LoopSpec) -> float:
    """Terminal energy per lap that leaves ``spec.reserve`` of the start energy in the pack.

    ``initial SOC × pack energy × terminal share × (1 − reserve) / laps``: the pack loses
    part of its stored energy inside (R0, R1 heat), so the terminal share is taken from one
    flat-out lap at the start state (a lifted lap draws less current, so loses less:
    conservative).
    """
    from motorace.model.battery import Pack
    from motorace.model.lapsim import LapOptions, simulate_lap

    pack = Pack.from_vehicle(vehicle)
    start = LapOptions(
        initial_soc=spec.initial_soc,
        initial_cell_temp_c=spec.initial_cell_temp_c,
        conditions=spec.conditions,
    )
    lap = simulate_lap(vehicle, track, start)
    stored_kwh = (spec.initial_soc - lap.final_soc) * pack.capacity_wh / 1e3
    terminal_share = lap.energy_kwh / stored_kwh if stored_kwh > 0.0 else 1.0
    usable = pack.capacity_wh / 1e3 * spec.initial_soc * (1.0 - spec.reserve) * terminal_share
    return usable / spec.laps


@functools.lru_cache(maxsize=16)
def _loaded(vehicle: str, track: str) -> tuple[Vehicle, Track]:
    from motorace.io.params import load_vehicle
    from motorace.io.tracks import load_track

    return load_vehicle(vehicle), load_track(track)


@functools.lru_cache(maxsize=16)
def _plan(
    vehicle: str,
    track: str,
    strategy: str,
    energy_kwh: float,
    start: tuple[float, float],
    conditions: Conditions,
) -> Plan:
    from motorace.strategy.strategies import PlanSettings, make_plan

    v, tr = _loaded(vehicle, track)
    settings = PlanSettings(
        track_key=track,
        energy_kwh=energy_kwh,
        initial_soc=start[0],
        initial_cell_temp_c=start[1],
        conditions=conditions,
    )
    return make_plan(v, tr, strategy, settings)


def _energy(spec: LoopSpec) -> float:
    """The planner's per-lap energy target: ``spec.energy_kwh`` or from the reserve."""
    if spec.energy_kwh is not None:
        return float(spec.energy_kwh)
    race = LoopSpec(initial_soc=spec.initial_soc, initial_cell_temp_c=spec.initial_cell_temp_c,
                    reserve=spec.reserve, laps=spec.laps, conditions=spec.conditions)  # fmt: skip
    return _target(spec.vehicle, spec.track, race)


@functools.lru_cache(maxsize=64)
def _target(vehicle: str, track: str, race: LoopSpec) -> float:
    """``energy_target_kwh`` of the race fields of ``race`` (the rest at their defaults)."""
    v, tr = _loaded(vehicle, track)
    return energy_target_kwh(v, tr, race)


def start_plan(spec: LoopSpec) -> Plan:
    """The planner's start-up plan for ``spec`` (cached per process: seconds to minutes)."""
    if spec.strategy is None:
        raise ValueError('start_plan: the spec has no planner (strategy None)')
    start = (spec.initial_soc, spec.initial_cell_temp_c)
    return _plan(spec.vehicle, spec.track, spec.strategy, _energy(spec), start, spec.conditions)


def _ride(spec: LoopSpec, vehicle: Vehicle, track: Track) -> LiveRide:
    from motorace.model.effects import RealBike, apply_effects, parse_effects
    from motorace.synth.live import LiveRide
    from motorace.synth.sensors import SensorNoise
    from motorace.synth.session import RideSpec

    sensors = RealBike.nominal_sensors()
    imu = dataclasses.replace(sensors.imu, rate_hz=float(spec.imu_rate_hz))
    sensors = dataclasses.replace(sensors, imu=imu)
    bike = apply_effects(vehicle, parse_effects(list(spec.effects)), sensors=sensors)
    rate = float(spec.battery_rate_hz)
    start = bike.pack().initial_state(soc=spec.initial_soc, t_cell_c=spec.initial_cell_temp_c)
    ride = RideSpec(
        laps=spec.laps,
        seed=spec.seed,
        initial_state=start,
        conditions=spec.conditions,
    )
    return LiveRide(bike, track, ride, noise=SensorNoise(battery_rate_hz=rate, motor_rate_hz=rate))


def _pipeline(
    spec: LoopSpec, vehicle: Vehicle, track: Track, plan: Plan | None, record: bool
) -> Pipeline:
    from motorace.estimation.live import BatteryCore, PredictorCore, TelemetryCore
    from motorace.model.effects import RealBike
    from motorace.strategy.learned import Race

    sensors = RealBike.nominal_sensors()  # the telemetry node's defaults, at the IMU's rate
    imu = dataclasses.replace(sensors.imu, rate_hz=float(spec.imu_rate_hz))
    planner = None
    if plan is not None:
        planner = LoopPlanner(
            vehicle,
            plan,
            soc_tolerance=spec.soc_tolerance,
            temperature_tolerance_c=spec.temperature_tolerance_c,
            min_interval_s=spec.min_replan_interval_s,
            race=Race(laps=spec.laps, reserve_soc=spec.reserve * spec.initial_soc),
        )
    return Pipeline(
        TelemetryCore(dataclasses.replace(sensors, imu=imu), vehicle, track),
        BatteryCore(vehicle, air_temp_c=spec.conditions.ambient_c, initial_soc=spec.initial_soc),
        PredictorCore(
            vehicle,
            track,
            initial_soc=spec.initial_soc,
            initial_cell_temp_c=spec.initial_cell_temp_c,
            conditions=spec.conditions,
        ),
        planner,
        track,
        prediction_period_s=spec.prediction_period_s,
        record=record,
    )


def _obey(spec: LoopSpec, ride: LiveRide, pipe: Pipeline) -> None:
    """Hand what the planner published in the last step to the bike."""
    if spec.obey == 'plan' and pipe.limits is not None:
        ride.set_limits(pipe.limits)
    elif spec.obey == 'limit' and pipe.limit_nm is not None:
        ride.set_torque_limit(pipe.limit_nm)
    pipe.limits = pipe.limit_nm = None


def run_closed_loop(
    spec: LoopSpec, *, bag: str | Path | None = None, overwrite: bool = False, plan: Any = None
) -> LoopResult:
    """Ride ``spec``'s race through the in-process pipeline (module docstring).

    Parameters
    ----------
    spec
        The race.
    bag
        Write every message into this rosbag2 (``None``: none; faster).
    overwrite
        Replace an existing ``bag``.
    plan
        The start-up plan (default :func:`start_plan`); ignored without a strategy.
    """
    from motorace.io import bags

    t_wall = time.perf_counter()
    vehicle, track = _loaded(spec.vehicle, spec.track)
    base = None if spec.strategy is None else (plan or start_plan(spec))
    ride = _ride(spec, vehicle, track)
    pipe = _pipeline(spec, vehicle, track, base, bag is not None)
    writer = bags.BagWriter(bag, overwrite=overwrite) if bag is not None else None
    messages = 0
    try:
        if writer is not None:
            writer.write_many(pipe.out)
        _obey(spec, ride, pipe)  # the bike waits at the line for the first plan
        t = 0.0
        while not ride.finished:
            t += spec.step_s
            raws = ride.advance(t)
            derived = pipe.step(raws)
            messages += len(raws) + len(derived)
            if writer is not None:
                writer.write_many(sorted([*raws, *derived], key=_log_time))
            _obey(spec, ride, pipe)
        if writer is not None:
            writer.close()
    except BaseException:  # interrupted or failed: no bag under the name
        if writer is not None:
            writer.abort()
        raise
    planner = pipe.planner
    return LoopResult(
        spec=spec,
        laps=ride.lap_table(),
        race_time_s=round(ride.t_s, 3),
        finished=ride.finished,
        replans=ride.replans,
        planner_replans=0 if planner is None else planner.replans,
        limits_received=0 if planner is None else planner.limits_sent,
        plans=0 if planner is None else planner.plans_sent,
        effects=dict(ride.bike.effects),
        energy_target_kwh=None if base is None else _energy(spec),
        messages=messages,
        wall_s=time.perf_counter() - t_wall,
        errors={**pipe.errors, **({} if planner is None else planner.errors)},
        planned={} if base is None else _planned(base),
    )


def _log_time(raw: Any) -> int:
    return int(raw.log_time_ns)


def _planned(plan: Plan) -> dict[str, Any]:
    r = plan.result
    return {
        'lap_time_s': float(r.lap_time_s),
        'energy_kwh': float(r.energy_kwh),
        'max_cell_temp_c': float(r.max_cell_temp_c),
        'feasible': bool(plan.feasible),
    }
