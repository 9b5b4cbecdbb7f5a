"""Multi-lap rides of the virtual bike with rider variation; synthetic logs and their truth.

:func:`ride` simulates the real bike (:class:`~motorace.model.effects.RealBike`) over the
course as ridden: the full lap simulator with battery and thermal state carried across laps,
the hidden gradient and wind, the motor winding temperature and its derate, and a rider who
does not repeat a lap exactly (:class:`Rider`). :func:`synth_session` turns the ride into a
rosbag2 of sensor messages (:mod:`motorace.synth.sensors`) and, separately, the truth.

Rider variation: on each lap the rider takes the corners at a fraction of the lateral limit,
``f_lap ~ N(pace, lap_sigma)``, varying along the lap by a smooth ``N(0, local_sigma)``
noise (Gaussian-filtered over ``local_length_m``); the lap simulator gets
``f · v_lat(κ)`` as per-point speed limits, ``v_lat`` the corner speed of the bike's rider
(:func:`~motorace.model.lapsim.rider_lateral_speed_limit`: the vehicle's ``rider:`` section,
or the hidden rider effects), who also brakes, lifts off, picks up the throttle, warms up
and tires as :mod:`motorace.model.rider` says. A straight is ridden flat out unless a torque
limit says otherwise.

The winding derate is applied by fixed-point iteration: simulate, integrate the winding
temperature, cap the torque where it is over the threshold, re-simulate (relaxed, until the
lap time changes less than 0.05 s).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import gaussian_filter1d

from motorace.atomic import write_text
from motorace.config import as_dict, param
from motorace.errors import DataError, ModelError
from motorace.io.bags import BagWriter
from motorace.model.atmosphere import Conditions
from motorace.model.battery import PackState
from motorace.model.effects import RealBike, motor_torque_cap_nm, winding_temperature_c
from motorace.model.lapsim import (
    LapOptions,
    LapResult,
    LapSimulator,
    Mode,
    lap_mode,
    rider_lateral_speed_limit,
)
from motorace.model.track import Track
from motorace.synth.sensors import SensorNoise, SensorSynth
from motorace.synth.trajectory import Trajectory, TruthSample

__all__ = [
    'Ride',
    'RideLeg',
    'RideSpec',
    'Rider',
    'corner_fractions',
    'lap_summary',
    'ride',
    'rotate_course',
    'split_seed',
    'synth_session',
    'trajectory_of',
    'truth_table',
]

Array = NDArray[np.float64]
_DERATE_ITER = 8
_DERATE_TOL_S = 0.05
_CHUNK_S = 30.0
_TRUTH_HZ = 10.0


@dataclass(frozen=True, kw_only=True)
class Rider:
    """How the virtual rider varies from lap to lap (fractions of the lateral speed limit)."""

    pace: float = param('mean corner speed / lateral limit', default=0.99, gt=0.5, le=1.0)
    lap_sigma: float = param('lap-to-lap σ of that fraction', default=0.02, ge=0.0, le=0.1)
    local_sigma: float = param('σ of its variation along a lap', default=0.01, ge=0.0, le=0.1)
    local_length_m: float = param('length scale of that variation', default=300.0, gt=0.0)


@dataclass(frozen=True, kw_only=True, eq=False)
class RideSpec:
    """What is ridden: the race, the rider and the conditions at the start.

    Parameters
    ----------
    laps
        Race distance in laps (battery and thermal state carried across them).
    seed
        Seeds the rider's variation (:func:`ride`); :func:`synth_session` and
        :class:`~motorace.synth.live.LiveRide` split it into a rider and a sensor seed.
    rider
        How the rider varies from lap to lap.
    mode
        Lap simulator mode (``'fast'`` or ``'full'``).
    initial_state
        Pack state at the start (default: rested, full, at 25 °C).
    conditions
        The day's air and wind (the real bike's hidden wind adds to it).
    """

    laps: int = 1
    seed: int = 0
    rider: Rider = Rider()
    mode: Mode = 'fast'
    initial_state: PackState | None = None
    conditions: Conditions = field(default_factory=Conditions)

    def __post_init__(self) -> None:
        if not isinstance(self.laps, int) or self.laps < 1:
            raise ModelError(f'laps must be >= 1, got {self.laps!r}')
        lap_mode(self.mode)


@dataclass(frozen=True, kw_only=True, eq=False)
class RideLeg:
    """Where a ride continues another (a live race re-planned mid-lap), the planner's limits.

    Arrays are per simulated point (scalars broadcast).

    Parameters
    ----------
    start_index
        Course point of the start (a closed course rotated to start there;
        ``Ride.course`` is then the rotated course).
    start_speed_mps
        Speed there (default: the lap simulator's flying or standing start).
    initial_winding_c
        Motor winding temperature there (default: the air temperature).
    corner_fraction
        Replaces the rider's drawn fractions of the lateral limit.
    session_distance_m
        Distance ridden before the start (the rider's warm-up and fatigue go on from there).
    torque_limit_nm, speed_limit_mps
        The planner's motor torque caps and speed limits (inf = none).
    """

    start_index: int = 0
    start_speed_mps: float | None = None
    initial_winding_c: float | None = None
    corner_fraction: ArrayLike | None = None
    torque_limit_nm: ArrayLike | None = None
    speed_limit_mps: ArrayLike | None = None
    session_distance_m: float = 0.0


@dataclass(frozen=True, kw_only=True, eq=False)
class Ride:
    """A simulated ride: the lap simulation, the course as ridden, winding temperatures."""

    bike: RealBike
    course: Track
    result: LapResult
    winding_c: Array
    corner_fraction: Array = field(repr=False)


def split_seed(seed: int) -> tuple[int, int]:
    """Independent seeds of the rider and of the sensors from one user seed."""
    rider, sensors = (int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(2))
    return rider, sensors


def rotate_course(track: Track, start_index: int) -> Track:
    """The closed course ``track`` with its start line moved to point ``start_index``."""
    if not track.closed:
        raise ModelError(f'{track.name}: only a closed course can start mid-lap')
    k = int(start_index) % track.n_points
    ds = np.roll(track.ds_m, -k)

    def roll(x: np.ndarray) -> np.ndarray:
        return np.roll(x, -k)

    return dataclasses.replace(
        track,
        s_m=np.concatenate([[0.0], np.cumsum(ds[:-1])]),
        ds_m=ds,
        east_m=roll(track.east_m),
        north_m=roll(track.north_m),
        elevation_m=roll(track.elevation_m),
        curvature_1pm=roll(track.curvature_1pm),
        gradient=roll(track.gradient),
    )


def corner_fractions(rider: Rider, n_lap: int, laps: int, step_m: float, seed: int) -> Array:
    """Per-point fraction of the lateral speed limit over ``laps`` laps (seeded)."""
    rng = np.random.default_rng(seed)
    per_lap = rng.normal(rider.pace, rider.lap_sigma, laps)
    local = rng.normal(0.0, 1.0, n_lap * laps)
    sigma_pts = rider.local_length_m / step_m
    if rider.local_sigma > 0.0 and local.size > 1:
        local = gaussian_filter1d(local, sigma_pts, mode='wrap')
        local *= rider.local_sigma / max(float(local.std()), 1e-12)
    else:
        local[:] = 0.0
    return np.minimum(np.repeat(per_lap, n_lap) + local, 1.0)


def ride(
    bike: RealBike, track: Track, spec: RideSpec | None = None, leg: RideLeg | None = None
) -> Ride:
    """Simulate ``spec.laps`` laps of the real bike on ``track`` (see the module docstring).

    From the start line (default :class:`RideSpec`), or with ``leg`` continuing a ride from
    a point of the course under the planner's limits.
    """
    spec = spec or RideSpec()
    leg = leg or RideLeg()
    course = bike.course(track)
    weather = spec.conditions.with_wind(**bike.lap_options(course))
    if leg.start_index:
        course = rotate_course(course, leg.start_index)
    sim = LapSimulator(bike.vehicle, pack=bike.pack())
    n = course.n_points
    laps = spec.laps
    if leg.corner_fraction is None:
        frac = corner_fractions(spec.rider, n, laps, float(np.median(course.ds_m)), spec.seed)
    else:
        frac = np.broadcast_to(np.asarray(leg.corner_fraction, dtype=float), (n * laps,))
    run_s = np.arange(laps)[:, None] * course.length_m + course.s_m[None, :]
    v_lat = rider_lateral_speed_limit(
        sim.ggv,
        np.tile(course.curvature_1pm, laps),
        sim.tables.v_top,
        bike.vehicle.rider,
        run_s.ravel() + leg.session_distance_m,
    )
    speed_limit = frac * v_lat
    if leg.speed_limit_mps is not None:
        speed_limit = np.minimum(speed_limit, np.asarray(leg.speed_limit_mps, dtype=float))
    base_cap = np.broadcast_to(
        np.inf if leg.torque_limit_nm is None else np.asarray(leg.torque_limit_nm, dtype=float),
        (n * laps,),
    ).astype(float)
    if np.any(np.isnan(base_cap)) or np.any(base_cap < 0.0):
        raise DataError('torque limit: values must be >= 0 (inf = no limit)')
    peak = max(bike.vehicle.motor.demand_torque_nm)
    derate = np.ones(n * laps)  # fraction of the peak torque the winding allows
    prev = math.inf
    for _ in range(_DERATE_ITER):
        cap = np.minimum(base_cap, np.where(derate < 1.0, derate * peak, np.inf))
        opts = LapOptions(
            mode=spec.mode,
            laps=laps,
            torque_limit_nm=cap,
            speed_limit_mps=speed_limit,
            initial_state=spec.initial_state,
            start_speed_mps=leg.start_speed_mps,
            conditions=weather,
            session_distance_m=leg.session_distance_m,
        )
        result = sim.simulate(course, opts)
        dt = np.append(np.diff(result.t_s), 0.0)
        winding = winding_temperature_c(
            bike.vehicle, bike.motor_thermal, result.motor_torque_nm, dt, leg.initial_winding_c
        )
        if not math.isfinite(bike.motor_derate_c):
            break
        allowed = np.minimum(motor_torque_cap_nm(bike.vehicle, bike, winding)[:-1] / peak, 1.0)
        if abs(result.lap_time_s - prev) < _DERATE_TOL_S and np.all(allowed >= derate - 0.02):
            break
        prev = result.lap_time_s
        derate = 0.5 * (derate + allowed)
    return Ride(bike=bike, course=course, result=result, winding_c=winding, corner_fraction=frac)


def trajectory_of(
    r: Ride, t0_s: float = 0.0, *, course: Track | None = None, distance_offset_m: float = 0.0
) -> Trajectory:
    """The continuous truth of a ride (on ``course``, default the ride's own, from an offset)."""
    return Trajectory(
        r.result,
        r.course if course is None else course,
        r.bike,
        winding_c=r.winding_c,
        t0_s=t0_s,
        distance_offset_m=distance_offset_m,
    )


def lap_summary(result: LapResult, winding_c: ArrayLike | None = None) -> list[dict[str, Any]]:
    """Per lap: time, battery energy, peak cell (and winding) temperature, SOC at the end."""
    dt = np.append(np.diff(result.t_s), 0.0)
    energy = result.battery_power_w * dt / 3.6e6
    rows = []
    for k, lap_time in enumerate(result.lap_times_s):
        on = result.lap == k
        row = {
            'lap': k + 1,
            'lap_time_s': round(float(lap_time), 3),
            'energy_kwh': round(float(energy[on].sum()), 4),
            'peak_cell_temp_c': round(float(result.t_cell_c[on].max()), 2),
            'end_soc': round(float(result.soc[np.flatnonzero(on)[-1]]), 4),
        }
        if winding_c is not None:
            row['peak_winding_c'] = round(float(np.asarray(winding_c)[on].max()), 2)
        rows.append(row)
    return rows


def truth_table(traj: Trajectory, rate_hz: float = _TRUTH_HZ) -> dict[str, list[float]]:
    """The true states at ``rate_hz`` as JSON-ready columns."""
    return truth_columns(traj.sample(np.arange(traj.t_start_s, traj.t_end_s, 1.0 / rate_hz)))


def truth_columns(s: TruthSample) -> dict[str, list[float]]:
    """JSON-ready columns of true states (what ``--truth`` files hold)."""
    cols = {
        't_s': s.t_s,
        'lap': s.lap,
        'distance_m': s.distance_m,
        'lap_distance_m': s.lap_distance_m,
        'east_m': s.east_m,
        'north_m': s.north_m,
        'up_m': s.up_m,
        'lat_deg': s.lat_deg,
        'lon_deg': s.lon_deg,
        'speed_mps': s.speed_mps,
        'roll_rad': s.roll_rad,
        'pitch_rad': s.pitch_rad,
        'yaw_rad': s.yaw_rad,
        'soc': s.soc,
        't_cell_c': s.t_cell_c,
        'pack_voltage_v': s.pack_voltage_v,
        'pack_current_a': s.pack_current_a,
        'motor_speed_radps': s.motor_speed_radps,
        'rear_slip': s.rear_slip,
        'motor_torque_nm': s.motor_torque_nm,
        'winding_c': s.winding_c,
    }
    return {k: np.round(v, 6).tolist() for k, v in cols.items()}


def synth_session(
    bike: RealBike,
    track: Track,
    out: str | Path,
    spec: RideSpec | None = None,
    *,
    noise: SensorNoise | None = None,
    truth: str | Path | None = None,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Ride ``spec``, synthesise the sensors into the bag ``out`` and (optionally) the truth.

    ``spec.seed`` seeds the rider and the sensors (:func:`split_seed`). The truth file holds
    the true states at 10 Hz, the effects, the per-lap summary and the initial sensor biases;
    none of it is written into the log.
    """
    spec = spec or RideSpec()
    ride_seed, sensor_seed = split_seed(spec.seed)
    r = ride(bike, track, dataclasses.replace(spec, seed=ride_seed))
    traj = trajectory_of(r)
    v = bike.vehicle
    synth = SensorSynth(
        bike.sensors,
        noise,
        cells_series=v.battery.cells_series,
        capacity_ah=v.battery.cells_parallel * v.battery.cell_capacity_ah,
        origin_deg=(track.centre_lat_deg, track.centre_lon_deg),
        seed=sensor_seed,
        calibration=bike.calibration,
    )
    counts: dict[str, int] = {}
    with BagWriter(out, overwrite=overwrite) as writer:
        t = traj.t_start_s
        while t < traj.t_end_s:
            t1 = min(t + _CHUNK_S, traj.t_end_s)
            for msg in synth.messages(traj, t, t1):
                writer.write_raw(msg)
                counts[msg.topic] = counts.get(msg.topic, 0) + 1
            t = t1
    laps_rows = lap_summary(r.result, r.winding_c)
    summary = {
        'vehicle': v.name,
        'track': track.name,
        'laps': spec.laps,
        'seed': spec.seed,
        'effects': dict(bike.effects),
        'out': str(out),
        'messages': counts,
        'duration_s': round(traj.t_end_s - traj.t_start_s, 3),
        'lap_summary': laps_rows,
        'energy_kwh': round(r.result.energy_kwh, 4),
        'final_soc': round(r.result.final_soc, 4),
        'max_cell_temp_c': round(r.result.max_cell_temp_c, 2),
    }
    if truth is not None:
        data = {
            **summary,
            'sensors_true': as_dict(bike.sensors),
            'sensors_params': as_dict(bike.params_sensors),
            'initial_gyro_bias_radps': synth.initial_gyro_bias.tolist(),
            'initial_accel_bias_mps2': synth.initial_accel_bias.tolist(),
            'truth': truth_table(traj),
        }
        write_text(truth, json.dumps(data))
        summary['truth'] = str(truth)
    return summary
