"""Virtual bike: one TT lap synthesised to a log, sensor generation rate, a live re-plan."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from bench import Figure, best_time


def run() -> list[Figure]:
    from motorace.io.params import load_vehicle
    from motorace.io.tracks import load_track
    from motorace.model.effects import apply_effects
    from motorace.synth.live import LiveRide
    from motorace.synth.sensors import SensorSynth
    from motorace.synth.session import RideSpec, ride, synth_session, trajectory_of

    vehicle = load_vehicle('tt2018')
    tt = load_track('isle_of_man_tt')
    bike = apply_effects(vehicle, {})
    ride(bike, load_track('assen'))  # warm the lap-simulation tables
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        summary = synth_session(bike, tt, Path(tmp) / 'tt.mcap', RideSpec(seed=7))
        tt_lap = time.perf_counter() - start
    messages = sum(summary['messages'].values())
    assen = load_track('assen')
    traj = trajectory_of(ride(bike, assen))
    v = vehicle.battery
    synth = SensorSynth(
        bike.sensors,
        cells_series=v.cells_series,
        capacity_ah=v.cells_parallel * v.cell_capacity_ah,
        origin_deg=(assen.centre_lat_deg, assen.centre_lon_deg),
    )
    gen = best_time(lambda: synth.messages(traj, 0.0, 60.0), repeat=3)
    live = LiveRide(bike, tt, RideSpec(laps=1))
    live.advance(60.0)
    limits = iter(range(150, 250, 10))
    replan = best_time(lambda: live.set_torque_limit(float(next(limits))), repeat=3)
    return [
        Figure('synth: one TT lap (1040 s) to MCAP', tt_lap, 's', '< 10 s'),
        Figure('synth: messages per TT lap', messages / 1e3, 'k', 'IMU 400, GPS 10, BMS 50 Hz'),
        Figure('sensor synthesis, 60 s of sim time', gen * 1e3, 'ms', '< 1000 ms'),
        Figure('virtual bike: TT re-plan on a new limit', replan * 1e3, 'ms', '< 1000 ms'),
    ]
