"""rosbag2 I/O and replay: a 20-minute session (400 Hz IMU, 10 Hz GPS, 50 Hz battery and
motor) through the framework stages; a synthetic TT lap (``motorace synth``) through every
stage, lap stages included (plan cached, then cold); eMoto import.

The replay runs the telemetry stage in a second process and draws its figures with one
process per core: CPU time is that of every process (main + workers), and the warm TT lap
is replayed three times (best wall time; its CPU time) since the machine is shared.
"""

from __future__ import annotations

import resource
import shutil
import tempfile
import time
from pathlib import Path

from bench import Figure
from motorace.resources import data_dir

DURATION_S = 1200.0
EMOTO = data_dir() / 'emoto' / 'kiro_4.txt'


def _cpu() -> float:
    """CPU time of this process and its finished children [s]."""
    usage = [resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
    return sum(u.ru_utime + u.ru_stime for u in usage)


def _timed(func):
    start, cpu = time.perf_counter(), _cpu()
    out = func()
    return out, time.perf_counter() - start, _cpu() - cpu


def _tt_figures(tmp: Path) -> list[Figure]:
    from motorace import replay
    from motorace.io.params import load_vehicle
    from motorace.io.tracks import load_track
    from motorace.model.effects import apply_effects
    from motorace.synth.session import RideSpec, synth_session

    log = tmp / 'tt_lap.mcap'
    ride = synth_session(
        apply_effects(load_vehicle('tt2018'), {}),
        load_track('isle_of_man_tt'),
        log,
        RideSpec(seed=1),
    )
    duration = ride['duration_s']
    setup = replay.ReplaySetup.load('tt2018', 'isle_of_man_tt', plan_cache=tmp / 'plans')

    def run(name: str, parallel: bool = True):
        return replay.replay(
            log,
            replay.ReplayOptions(
                out=tmp / f'{name}.mcap',
                report=tmp / name,
                stages=replay.make_stages(setup=setup),
                progress=False,
                overwrite=True,
                parallel=parallel,
            ),
        )

    _, cold_s, cold_cpu = _timed(lambda: run('cold'))
    warm, warm_s, warm_cpu = min(
        (_timed(lambda: run('warm')) for _ in range(3)), key=lambda r: r[1]
    )
    _, serial_s, serial_cpu = _timed(lambda: run('serial', parallel=False))
    pred = warm['prediction']['laps'][0]
    return [
        Figure(
            f'replay TT lap ({duration / 60:.1f} min), all stages, plan cached',
            duration / warm_s,
            'x real time',
            '>= 100x',
        ),
        Figure('  same, on CPU time (all processes)', duration / warm_cpu, 'x real time', 'info'),
        Figure('  one process (parallel=False)', duration / serial_s, 'x real time', 'info'),
        Figure('  one process, on CPU time', duration / serial_cpu, 'x real time', 'info'),
        Figure('  re-plans on drift (flat-out ride)', warm['planner']['replans'], '', 'info'),
        Figure('  lap predictions', warm['prediction']['predictions'], '', 'info'),
        Figure(
            '  last prediction − actual (ride empties the pack)',
            pred.get('last_error_s', float('nan')),
            's',
            'info',
        ),
        Figure('replay TT lap, cold (start-up plan)', cold_s, 's', 'info'),
        Figure('  CPU time', cold_cpu, 's', 'info'),
    ]


def run() -> list[Figure]:
    from session_synth import synthetic_session

    from motorace import replay
    from motorace.io import bags, emoto

    tmp = Path(tempfile.mkdtemp(prefix='bench_bags_'))
    try:
        log = tmp / 'tt.mcap'
        start = time.perf_counter()
        with bags.BagWriter(log) as writer:
            for m in synthetic_session(DURATION_S):
                writer.write_raw(m)
        written = writer.count
        write_s = time.perf_counter() - start
        start = time.perf_counter()
        with bags.BagReader(log) as reader:
            imu = bags.read_series(reader, '/imu/data_raw')
        read_s = time.perf_counter() - start
        basic = replay.make_stages(['inputs', 'gps_speed', 'battery', 'motor'])
        _, replay_s, replay_cpu = _timed(
            lambda: replay.replay(
                log,
                replay.ReplayOptions(
                    out=tmp / 'derived.mcap', report=tmp / 'report', stages=basic, progress=False
                ),
            )
        )
        figures = [
            Figure('synthetic 20 min bag write', written / write_s / 1e3, 'kmsg/s', 'info'),
            Figure('typed IMU read (480k msgs)', len(imu) / read_s / 1e3, 'kmsg/s', 'info'),
            Figure(
                'replay 20 min log, framework stages, --rate 0',
                DURATION_S / replay_s,
                'x real time',
                '>= 100x',
            ),
            Figure('  same, on CPU time', DURATION_S / replay_cpu, 'x real time', 'info'),
            *_tt_figures(tmp),
        ]
        if EMOTO.is_file():
            start = time.perf_counter()
            emoto.import_emoto(EMOTO, tmp / 'kiro_4.mcap')
            figures.append(
                Figure(
                    'eMoto kiro_4 import (24 min log)', time.perf_counter() - start, 's', '< 5 s'
                )
            )
        return figures
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
