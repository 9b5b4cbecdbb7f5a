"""Synthetic logs with hidden effects, straight from the virtual bike (no bag on disk).

The same ride and sensor synthesis as ``motorace synth`` (:func:`motorace.synth.session.
synth_session`: seeds split the same way), decoded by the diagnosis' own reader
(:func:`motorace.diagnosis.log.log_from_messages`), for tests and benchmarks.

:data:`RIDES` is the ride each effect is hidden in by the acceptance tests and the bench;
:func:`resolvable_band` is the band of an effect's range that such a ride cannot resolve,
as ``diagnose`` itself reports it on a log without the effect.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from motorace.diagnosis.log import DiagLog, log_from_messages
from motorace.errors import ModelError
from motorace.model.track import Track
from motorace.model.vehicle import Vehicle

__all__ = [
    'RIDES',
    'Ride',
    'resolvable',
    'resolvable_share',
    'ride_of',
    'synth_log',
    'unresolved_bands',
]


@dataclass(frozen=True)
class Ride:
    """A virtual-bike session: course, laps, IMU rate and the diagnosis' fit/held-out split."""

    track: str = 'assen'
    laps: int = 2
    imu_rate_hz: float = 20.0
    split: str = 'time'


RIDES: dict[str, Ride] = {
    'tyre_grip': Ride(laps=6),  # apexes: the rider's lap-to-lap pace is the floor
    'road_gradient': Ride(laps=4),
    'battery_entropic_heat': Ride(laps=4),  # the reversible heat accumulates
    'imu_lever_arm_m': Ride(imu_rate_hz=400.0),  # the synth's default rate
    'motor_derate_c': Ride(track='sachsenring', laps=12, split='blocks'),  # 19 min: ~110 °C
}
"""The ride each effect is hidden in (others: :class:`Ride` defaults, 2 laps of Assen)."""


def ride_of(names) -> Ride:
    """One ride for several effects hidden together: the longest, fastest-sampled."""
    rides = [RIDES.get(n, Ride()) for n in names]
    return max(rides, key=lambda r: (r.laps, r.imu_rate_hz))


@functools.cache
def unresolved_bands(
    ride: Ride, gain_pct: float = 50.0, seed: int = 1000
) -> dict[str, tuple[float, float]]:
    """Each cause's ``unresolved`` band reported by ``diagnose`` on a null log of ``ride``."""
    from motorace.diagnosis.select import DiagnoseOptions, diagnose
    from motorace.io.params import load_vehicle
    from motorace.io.tracks import load_track

    vehicle, track = load_vehicle('tt2018'), load_track(ride.track)
    log = synth_log(vehicle, track, laps=ride.laps, seed=seed, imu_rate_hz=ride.imu_rate_hz)
    options = DiagnoseOptions(split=ride.split, resolve_gain_pct=gain_pct, explain=False)
    null = diagnose(vehicle, log, track=track, options=options)
    bands = {}
    for c in null.candidates:
        if c.unresolved is None:  # its channel has no held-out residual on this ride
            raise ModelError(f'{c.cause}: no unresolved band on a null log of {ride.track}')
        bands[c.cause] = c.unresolved
    return bands


def resolvable(name: str, band: tuple[float, float]) -> list[tuple[float, float]]:
    """The pieces of ``name``'s documented range outside ``band``."""
    from motorace.model.effects import EFFECTS

    e = EFFECTS[name]
    pieces = [(e.low, min(band[0], e.high)), (max(band[1], e.low), e.high)]
    return [(a, b) for a, b in pieces if b > a]


def synth_log(
    vehicle: Vehicle,
    track: Track,
    effects: Mapping[str, float] | None = None,
    *,
    laps: int = 2,
    seed: int = 0,
    imu_rate_hz: float = 100.0,
    dt_s: float = 0.1,
) -> DiagLog:
    """A log of ``laps`` laps of the real bike with ``effects`` hidden (seeded)."""
    import dataclasses

    from motorace.model.effects import apply_effects
    from motorace.synth.sensors import SensorSynth
    from motorace.synth.session import RideSpec, ride, trajectory_of

    nominal = apply_effects(vehicle, {}).sensors
    sensors = dataclasses.replace(
        nominal, imu=dataclasses.replace(nominal.imu, rate_hz=imu_rate_hz)
    )
    bike = apply_effects(vehicle, dict(effects or {}), sensors=sensors)
    ride_seed, sensor_seed = (
        int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(2)
    )
    traj = trajectory_of(ride(bike, track, RideSpec(laps=laps, seed=ride_seed)))
    v = bike.vehicle
    synth = SensorSynth(
        bike.sensors,
        cells_series=v.battery.cells_series,
        capacity_ah=v.battery.cells_parallel * v.battery.cell_capacity_ah,
        origin_deg=(track.centre_lat_deg, track.centre_lon_deg),
        seed=sensor_seed,
        calibration=bike.calibration,
    )
    messages = synth.messages(traj, traj.t_start_s, traj.t_end_s)
    return log_from_messages(messages, f'synth(seed={seed}, effects={dict(effects or {})})', dt_s)


def resolvable_share(name: str, ride: Ride, gain_pct: float = 50.0) -> float:
    """Share of ``name``'s documented range that ``ride`` resolves at ``gain_pct``."""
    from motorace.model.effects import EFFECTS

    e = EFFECTS[name]
    pieces = resolvable(name, unresolved_bands(ride, gain_pct)[name])
    return sum(b - a for a, b in pieces) / (e.high - e.low)
