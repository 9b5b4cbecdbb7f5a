"""Diagnosis: a 20-minute virtual-bike bag (TT bike, 11 laps of Assen) read and diagnosed;
the share of each hidden effect's documented range its test ride resolves (``diagnose``'s
own ``unresolved`` band on a null ride, at the 50 % gain of the acceptance and the 65 % the
tests draw with)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from bench import Figure


def _resolvable_shares() -> list[Figure]:
    from motorace.model.effects import EFFECTS
    from motorace.synth.hidden import resolvable_share, ride_of, unresolved_bands

    out = []
    for name, e in EFFECTS.items():
        ride = ride_of([name])
        bands = unresolved_bands(ride, 50.0)
        if name not in bands:  # no cause of its own (invisible, or the rider check's)
            continue
        lo, hi = bands[name]
        out.append(
            Figure(
                f'{name}: resolvable share at 50 % gain ({ride.track} {ride.laps} laps; '
                f'unresolved {lo:.3g}..{hi:.3g} {e.unit}; '
                f'at 65 %: {resolvable_share(name, ride, 65.0):.0%})',
                100.0 * resolvable_share(name, ride, 50.0),
                '%',
                'info',
            )
        )
    return out


def run() -> list[Figure]:
    from motorace.diagnosis.log import load_log
    from motorace.diagnosis.select import diagnose
    from motorace.io.params import load_vehicle
    from motorace.io.tracks import load_track
    from motorace.model.effects import apply_effects
    from motorace.synth.session import RideSpec, synth_session

    vehicle, track = load_vehicle('tt2018'), load_track('assen')
    bike = apply_effects(vehicle, {'battery_resistance': 1.4})
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / 'log.mcap'
        synth_session(
            bike, track, bag, RideSpec(laps=11, seed=1)
        )  # IMU 400 Hz, GPS 10 Hz, BMS 50 Hz
        start, cpu0 = time.perf_counter(), time.process_time()
        log = load_log(bag)
        loaded, cpu1 = time.perf_counter(), time.process_time()
        result = diagnose(vehicle, log, track=track)
        done, cpu2 = time.perf_counter(), time.process_time()
    minutes = log.t_s[-1] / 60.0
    named = ', '.join(f'{c.cause} {c.parameters[c.cause]:.3g}' for c in result.selected)
    return [
        *_resolvable_shares(),
        Figure(f'read {minutes:.0f}-min bag onto the 10 Hz grid', loaded - start, 's', '< 20 s'),
        Figure(f'diagnose it (named: {named or "none"})', done - loaded, 's', '< 40 s'),
        Figure('read + diagnose, 20-minute log', done - start, 's', '< 60 s'),
        Figure('  the same, CPU time of this process', cpu2 - cpu0, 's', '< 60 s'),
        Figure('  of which reading (CPU)', cpu1 - cpu0, 's', '< 20 s'),
    ]
