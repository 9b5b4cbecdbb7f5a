"""The live replay: a bag played through the node suite on sim time, recorded, reported.

The one module of the replay that touches ROS: it starts the node executables and the bag
player and records with the recorder of :mod:`motorace.nodes` (imported when called).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from motorace.errors import UsageError
from motorace.io import bags
from motorace.replay.engine import ReplayOptions, replay
from motorace.replay.stages import ReplaySetup, make_stages
from motorace.topics import IMU_RAW, LIVE, type_map
from motorace.units import NS_PER_S

__all__ = ['LIVE_TOPICS', 'replay_live']

LIVE_TOPICS = type_map(LIVE)
"""What the node suite publishes, recorded by :func:`replay_live`."""


def _merge_bags(sources: Sequence[Path], target: Path, overwrite: bool) -> None:
    """Write the messages of ``sources`` into ``target`` in receive-time order."""
    import heapq

    readers = [bags.BagReader(p) for p in sources]
    try:
        with bags.BagWriter(target, overwrite=overwrite) as writer:
            streams = [r.raw_messages() for r in readers]
            for m in heapq.merge(*streams, key=lambda m: m.log_time_ns):
                writer.write_raw(m)
    finally:
        for r in readers:
            r.close()


def replay_live(
    log: str | Path,
    setup: ReplaySetup,
    rate: float,
    options: ReplayOptions = ReplayOptions(),
    timeout_s: float | None = None,
) -> dict[str, Any]:
    """Play ``log`` at ``rate`` × real time through the node suite on sim time; report.

    Starts the pipeline executables (``motorace run``'s set, separate processes, sim time,
    the log's IMU rate) and a ``bag_player`` (``/clock`` = log time), records
    :data:`LIVE_TOPICS` with the recorder of ``motorace rehearse`` (receive time = sim
    time), merges the recording with the input log into ``options.out`` and replays that
    with the stages (default :func:`make_stages` on ``setup``) reporting the recorded
    derived topics.
    """
    import shutil
    import tempfile

    from motorace.errors import DataError
    from motorace.nodes.recorder import recording

    if not rate > 0:
        raise UsageError(f'rate must be > 0 for a live replay, got {rate}')
    log = Path(log)
    out = options.out
    if out is not None and Path(out).exists() and not options.overwrite:
        raise UsageError(f'{out}: exists already (use --force)')
    with bags.BagReader(log) as reader:
        duration_s = (reader.end_ns - reader.start_ns) / NS_PER_S
        imu = [m.log_time_ns for m in reader.raw_messages([IMU_RAW.path])][:2000]
    imu_hz = bags.timing_stats(np.array(imu)).get('rate_hz') or 400.0
    work = Path(tempfile.mkdtemp(prefix='replay-live-'))
    recorded = work / 'derived.mcap'
    merged = Path(out) if out is not None else work / 'merged.mcap'
    timeout = timeout_s or 3.0 * duration_s / rate + 120.0
    with recording(recorded, LIVE_TOPICS, name='replay') as recorder:
        codes = _play(log, _node_parameters(setup, float(imu_hz)), rate, timeout)
    try:
        if not recorder.count:
            raise DataError(f'live replay of {log}: the nodes published nothing (exit {codes})')
        _merge_bags([log, recorded], merged, overwrite=options.overwrite)
        live = {'log': str(log), 'rate': rate, 'recorded': recorder.count, 'exit_codes': codes}
        stages = options.stages if options.stages is not None else make_stages(setup=setup)
        again = replace(
            options, out=None, stages=stages, context={**options.context, 'live': live}
        )
        return replay(merged, again)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _node_parameters(setup: ReplaySetup, imu_hz: float) -> list[str]:
    """The ROS arguments of every pipeline node for a live replay on ``setup``."""
    s = setup
    return [
        '--ros-args',
        '-p', f'vehicle:={s.vehicle_key}',
        '-p', f'track:={s.track_key}',
        '-p', 'use_sim_time:=true',
        '-p', f'imu_rate_hz:={imu_hz}',
        '-p', f'strategy:={s.strategy}',
        '-p', f'energy_kwh:={float(s.energy_kwh or 0.0)}',
        '-p', f'initial_soc:={float(s.initial_soc)}',
        '-p', f'initial_cell_temp_c:={float(s.initial_cell_temp_c)}',
    ]  # fmt: skip


def _play(log: Path, params: list[str], rate: float, timeout_s: float) -> dict[str, Any]:
    """Run the pipeline and a ``bag_player`` of ``log`` until it ends; their exit codes."""
    import subprocess
    import time

    from motorace.nodes import PIPELINE
    from motorace.processes import spawn, stop_processes

    player = [
        '-p', f'bag_path:={log}', '-p', f'rate:={float(rate)}',
        '-p', 'wait_for_subscribers_s:=10.0',
    ]  # fmt: skip
    bindir = Path(sys.executable).parent
    procs: dict[str, subprocess.Popen] = {}
    try:
        for name in PIPELINE:
            procs[name] = spawn([str(bindir / name), *params])
        procs['bag_player'] = spawn([str(bindir / 'bag_player'), *params, *player])
        end = time.monotonic() + timeout_s
        while procs['bag_player'].poll() is None and time.monotonic() < end:
            time.sleep(0.2)
        time.sleep(1.0)  # the last derived messages
    finally:
        stop_processes(procs)
    return {name: p.returncode for name, p in procs.items()}
