"""Planner restart in the default ``motorace run`` pipeline: plan to a late subscriber.

``motorace run`` as a user starts it (the four nodes on the TT course, a fresh state
directory): first the cold start-up plan, then five times ``kill -9`` of the
``deployment_planner`` process, which ``run`` restarts; a subscriber that joins once the new
process is up (a restarted dashboard or controller bridge) times the plan's arrival, from
the kill and from the new process's start, and checks that it is the plan from before the
kill. Each kill comes 12 s after the previous restart (the planner has re-planned the lap in
between, as in a race). Last, one trial with ``--state-dir ''`` (no persisted plan: the
restarted planner must plan the lap before it publishes).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from bench import Figure

BIN = Path(sys.executable).parent
TRIALS = 5
SETTLE_S = 12.0
PLANNER = 'deployment_planner'


def _child_pid(parent: int, name: str) -> int | None:
    """Pid of ``parent``'s child process running the executable ``name``."""
    for d in Path('/proc').iterdir():
        if not d.name.isdigit():
            continue
        try:
            ppid = int((d / 'stat').read_text().rsplit(')', 1)[1].split()[1])
            argv = (d / 'cmdline').read_bytes().split(b'\0')
        except (OSError, IndexError, ValueError):
            continue
        if ppid == parent and len(argv) > 1 and Path(argv[1].decode()).name == name:
            return int(d.name)
    return None


def _wait(done: Callable[[], object], timeout_s: float, step_s: float = 0.005) -> object:
    end = time.monotonic() + timeout_s
    while not (value := done()) and time.monotonic() < end:
        time.sleep(step_s)
    return value


def _late_plan(timeout_s: float) -> tuple[float, list[float]] | None:
    """A new subscriber's wait for ``/strategy/torque_limits``: (arrival time, data)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray

    from motorace.nodes._qos import PLAN

    context = Context()
    rclpy.init(context=context)
    node = Node('late_subscriber', context=context)
    got: list[tuple[float, list[float]]] = []
    node.create_subscription(
        Float64MultiArray,
        '/strategy/torque_limits',
        lambda m: got.append((time.monotonic(), list(m.data))),
        PLAN,
    )
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    end = time.monotonic() + timeout_s
    while not got and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.01)
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=context)
    return got[0] if got else None


def _restart(run_pid: int) -> tuple[float, float, list[float]]:
    """Kill -9 the planner; seconds from the kill and from the new process to the plan."""
    old = _child_pid(run_pid, PLANNER)
    if old is None:
        raise RuntimeError('no deployment_planner under motorace run')
    os.kill(old, signal.SIGKILL)
    killed = time.monotonic()
    new = _wait(lambda: (p := _child_pid(run_pid, PLANNER)) and p != old and p, 30.0)
    spawned = time.monotonic()
    if not new:
        raise RuntimeError('motorace run did not restart the planner')
    got = _late_plan(60.0)
    if got is None:
        raise RuntimeError('no plan reached the late subscriber after the restart')
    return got[0] - killed, got[0] - spawned, got[1]


def _pipeline(tmp: Path, state_dir: str, trials: int) -> tuple[float, list[tuple[float, float]]]:
    """Cold start-up plan time, then ``trials`` restarts (from kill, from spawn)."""
    err = (tmp / f'run{trials}.err').open('w')
    cmd = [str(BIN / 'motorace'), 'run', '--state-dir', state_dir, '--status-every', '0']
    t0 = time.monotonic()
    run = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
    try:
        first = _late_plan(300.0)
        if first is None:
            raise RuntimeError('motorace run published no plan')
        cold_s, plan = first[0] - t0, first[1]
        figures = []
        for _ in range(trials):
            time.sleep(SETTLE_S)  # the planner re-plans the lap; the file is rewritten
            from_kill, from_spawn, again = _restart(run.pid)
            if not np.allclose(again, plan):
                raise RuntimeError('the restarted planner published another plan')
            figures.append((from_kill, from_spawn))
    finally:
        run.send_signal(signal.SIGTERM)
        run.wait(timeout=60)
        err.close()
    return cold_s, figures


def run() -> list[Figure]:
    os.environ['ROS_DOMAIN_ID'] = str(150 + os.getpid() % 60)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    with tempfile.TemporaryDirectory() as tmp:
        cold_s, trials = _pipeline(Path(tmp), str(Path(tmp) / 'state'), TRIALS)
        _, (without,) = _pipeline(Path(tmp), '', 1)
    rows = [Figure('motorace run (TT): first plan, cold', cold_s, 's', '-')]
    for k, (from_kill, from_spawn) in enumerate(trials, start=1):
        rows.append(
            Figure(f'planner kill -9 #{k}: plan to a late subscriber, from the kill', from_kill,
                   's', '<= 1 s')
        )  # fmt: skip
        rows.append(Figure(f'planner kill -9 #{k}: ... from the restart', from_spawn, 's', '-'))
    rows.append(
        Figure("planner kill -9, --state-dir '': plan from the kill", without[0], 's', '-')
    )
    return rows
