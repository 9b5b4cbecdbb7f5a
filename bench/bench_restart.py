"""Planner restart in the default ``motorace run`` pipeline: plan to a late subscriber.

``motorace run`` as a user starts it (the four nodes on the TT course, a fresh state
directory): first the cold start-up plan, then five times ``kill -9`` of the
``deployment_planner`` process, which ``run`` restarts; a subscriber that joins once the
new process is up (a restarted dashboard or controller bridge) times the plan's arrival,
from the kill and from the new process's start (``run`` promotes its warm spare), and
checks that it is the plan from before the kill. For scale: a late subscriber's wait for
the plan of a planner that was not restarted (DDS discovery and the subscriber's own
start). Each kill comes 12 s after the previous restart (the planner has re-planned the lap
in between, as in a race). Last, one trial with ``--state-dir ''`` (no persisted plan: the
restarted planner must plan the lap before it publishes).
"""

from __future__ import annotations

import os
import re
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


def _planner_pid(err: Path) -> int | None:
    """The running planner's pid, as ``motorace run`` printed it (started / restarted)."""
    found = re.findall(rf'{PLANNER} (?:\(|restarted \(pid )(\d+)', err.read_text())
    return int(found[-1]) if found else None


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

    from motorace.nodes.qos import PLAN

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


def _restart(err: Path) -> tuple[float, float, list[float]]:
    """Kill -9 the planner; seconds from the kill and from the new process to the plan."""
    old = _planner_pid(err)
    if old is None:
        raise RuntimeError('no deployment_planner under motorace run')
    os.kill(old, signal.SIGKILL)
    killed = time.monotonic()
    new = _wait(lambda: (p := _planner_pid(err)) != old and p, 30.0)
    spawned = time.monotonic()
    if not new:
        raise RuntimeError('motorace run did not restart the planner')
    got = _late_plan(60.0)
    if got is None:
        raise RuntimeError('no plan reached the late subscriber after the restart')
    return got[0] - killed, got[0] - spawned, got[1]


def _baseline(trials: int) -> float:
    """Median wait of a late subscriber for the plan of a planner that keeps running."""
    waits = []
    for _ in range(trials):
        t0 = time.monotonic()
        got = _late_plan(60.0)
        if got is None:
            raise RuntimeError('no plan reached a late subscriber')
        waits.append(got[0] - t0)
    return float(np.median(waits))


def _pipeline(tmp: Path, state_dir: str, trials: int) -> tuple[float, float, list]:
    """Cold start-up plan, late-subscriber baseline, ``trials`` restarts (kill, spawn)."""
    err = tmp / f'run{trials}.err'
    cmd = [str(BIN / 'motorace'), 'run', '--state-dir', state_dir, '--status-every', '0']
    t0 = time.monotonic()
    with err.open('w') as fh:
        run = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=fh)
    try:
        first = _late_plan(300.0)
        if first is None:
            raise RuntimeError('motorace run published no plan')
        cold_s, plan = first[0] - t0, first[1]
        time.sleep(SETTLE_S)
        baseline_s = _baseline(trials)
        figures = []
        for _ in range(trials):
            time.sleep(SETTLE_S)  # the planner re-plans the lap; the file is rewritten
            from_kill, from_spawn, again = _restart(err)
            if not np.allclose(again, plan):
                raise RuntimeError('the restarted planner published another plan')
            figures.append((from_kill, from_spawn))
    finally:
        run.send_signal(signal.SIGTERM)
        run.wait(timeout=60)
    return cold_s, baseline_s, figures


def run() -> list[Figure]:
    os.environ['ROS_DOMAIN_ID'] = str(150 + os.getpid() % 60)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    with tempfile.TemporaryDirectory() as tmp:
        cold_s, baseline_s, trials = _pipeline(Path(tmp), str(Path(tmp) / 'state'), TRIALS)
        _, _, (without,) = _pipeline(Path(tmp), '', 1)
    rows = [
        Figure('motorace run (TT): first plan, cold', cold_s, 's', '-'),
        Figure('late subscriber, planner not restarted (DDS floor), median', baseline_s, 's',
               '-'),
    ]  # fmt: skip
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
