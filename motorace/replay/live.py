"""The live replay: a bag played through the node suite on sim time, recorded, reported.

The one module of the replay that touches ROS: it starts the node executables and the bag
player and records with the recorder of :mod:`motorace.nodes` (imported when called).
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from motorace.errors import UsageError
from motorace.io import bags
from motorace.replay.engine import replay
from motorace.replay.stages import ReplaySetup, make_stages
from motorace.replay.windows import Stage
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
    *,
    rate: float,
    out: str | Path | None = None,
    report: str | Path | None = None,
    stages: Iterable[Stage] | None = None,
    overwrite: bool = False,
    timeout_s: float | None = None,
    **options: Any,
) -> dict[str, Any]:
    """Play ``log`` at ``rate`` × real time through the node suite on sim time; report.

    Starts the pipeline executables (``motorace run``'s set, separate processes, sim time,
    the log's IMU rate) and a ``bag_player`` (``/clock`` = log time), records
    :data:`LIVE_TOPICS` with the recorder of ``motorace rehearse`` (receive time = sim
    time), merges the recording with the input log into ``out`` and replays that with the
    stages reporting the recorded derived topics.
    """
    import shutil
    import subprocess
    import tempfile
    import time

    from motorace.errors import DataError
    from motorace.nodes import PIPELINE
    from motorace.nodes.recorder import recording
    from motorace.processes import spawn, stop_processes

    if not rate > 0:
        raise UsageError(f'rate must be > 0 for a live replay, got {rate}')
    log = Path(log)
    with bags.BagReader(log) as reader:
        duration_s = (reader.end_ns - reader.start_ns) / NS_PER_S
        imu = [m.log_time_ns for m in reader.raw_messages([IMU_RAW.path])][:2000]
    imu_hz = bags.timing_stats(np.array(imu)).get('rate_hz') or 400.0
    if out is not None and Path(out).exists() and not overwrite:
        raise UsageError(f'{out}: exists already (use --force)')
    work = Path(tempfile.mkdtemp(prefix='replay-live-'))
    recorded = work / 'derived.mcap'
    merged = Path(out) if out is not None else work / 'merged.mcap'
    s = setup
    params = [
        '--ros-args',
        '-p', f'vehicle:={s.vehicle_key}',
        '-p', f'track:={s.track_key}',
        '-p', 'use_sim_time:=true',
        '-p', f'imu_rate_hz:={float(imu_hz)}',
        '-p', f'strategy:={s.strategy}',
        '-p', f'energy_kwh:={float(s.energy_kwh or 0.0)}',
        '-p', f'initial_soc:={float(s.initial_soc)}',
        '-p', f'initial_cell_temp_c:={float(s.initial_cell_temp_c)}',
    ]  # fmt: skip
    player = [
        '-p', f'bag_path:={log}', '-p', f'rate:={float(rate)}',
        '-p', 'wait_for_subscribers_s:=10.0',
    ]  # fmt: skip
    bindir = Path(sys.executable).parent
    timeout = timeout_s or 3.0 * duration_s / rate + 120.0
    procs: dict[str, subprocess.Popen] = {}
    with recording(recorded, LIVE_TOPICS, name='replay') as recorder:
        try:
            for name in PIPELINE:
                procs[name] = spawn([str(bindir / name), *params])
            player_cmd = [str(bindir / 'bag_player'), *params, *player]
            procs['bag_player'] = spawn(player_cmd)
            end = time.monotonic() + timeout
            while procs['bag_player'].poll() is None and time.monotonic() < end:
                time.sleep(0.2)
            time.sleep(1.0)  # the last derived messages
        finally:
            stop_processes(procs)
    codes = {name: p.returncode for name, p in procs.items()}
    try:
        if not recorder.count:
            raise DataError(f'live replay of {log}: the nodes published nothing (exit {codes})')
        _merge_bags([log, recorded], merged, overwrite=overwrite)
        live = {'log': str(log), 'rate': rate, 'recorded': recorder.count, 'exit_codes': codes}
        context = dict(options.pop('context', None) or {}) | {'live': live}
        stage_list = list(stages) if stages is not None else make_stages(setup=setup)
        return replay(merged, report=report, stages=stage_list, context=context, **options)
    finally:
        shutil.rmtree(work, ignore_errors=True)
