"""``motorace run`` stopped by SIGINT (Ctrl-C: the terminal signals the whole foreground
process group) or SIGTERM: one line, no traceback, every node gone when it returns.
Signals come right after the nodes start (they are still importing) and once they run.

And a ``kill -9`` of its planner: ``run`` restarts it (from its warm spare) and a subscriber
that joins afterwards gets the plan persisted in the state directory.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from ros_helpers import ros_node, spin_until
from std_msgs.msg import Float64MultiArray

from motorace.nodes._msgs import straights_in
from motorace.nodes.qos import PLAN
from motorace.strategy.limits import read_limits

BIN = Path(sys.executable).parent
NODES = ('telemetry', 'battery_estimator', 'lap_predictor', 'deployment_planner')


def _alive(pid: int) -> bool:
    try:
        return Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0] != 'Z'
    except FileNotFoundError:
        return False


def _started(err: Path, proc: subprocess.Popen) -> dict[str, int]:
    """The node pids of the ``started`` line, once ``run`` has printed it."""
    end = time.monotonic() + 60
    while time.monotonic() < end and proc.poll() is None:
        line = next((x for x in err.read_text().splitlines() if ': started ' in x), None)
        if line:
            return {name: int(pid) for name, pid in re.findall(r'(\w+) \((\d+)\)', line)}
        time.sleep(0.02)
    raise AssertionError(err.read_text())


@pytest.mark.parametrize(
    ('sig', 'group', 'after_s'),
    [
        (signal.SIGINT, True, 0.0),
        pytest.param(signal.SIGINT, True, 4.0, marks=pytest.mark.slow),
        pytest.param(signal.SIGTERM, False, 0.0, marks=pytest.mark.slow),
        (signal.SIGTERM, False, 4.0),
    ],
)
def test_a_signal_stops_run_and_every_node_quietly(tmp_path, sig, group, after_s):
    err = tmp_path / 'err.txt'
    cmd = [str(BIN / 'motorace'), '--json', 'run', '--track', 'jerez', '--status-every', '1']
    cmd += ['--state-dir', str(tmp_path / 'state')]
    with err.open('w') as fh:
        proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=fh, text=True, start_new_session=True
        )
    try:
        pids = _started(err, proc)
        assert set(pids) == set(NODES)
        time.sleep(after_s)
        if group:
            os.killpg(proc.pid, sig)  # as Ctrl-C in a terminal: the nodes get it too
        else:
            proc.send_signal(sig)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    text = err.read_text()
    assert 'Traceback' not in text
    assert proc.returncode == 0, text
    name = signal.Signals(sig).name
    assert [x for x in text.splitlines() if 'stopping' in x] == [
        f'motorace run: {name}: stopping 4 node(s) (up to 10 s)'
    ]
    assert not [n for n, pid in pids.items() if _alive(pid)]
    result = json.loads(out)
    assert result['stopped_by'] == name
    # a clean shutdown, or SIGTERM's default before the node had installed its handler
    assert set(result['exit_codes'].values()) <= {0, -signal.SIGTERM}
    assert result['plan_file'] == str((tmp_path / 'state' / 'current_plan.yaml').resolve())


@pytest.mark.slow
def test_a_killed_planner_comes_back_with_the_persisted_plan(tmp_path):
    err = tmp_path / 'err.txt'
    state = tmp_path / 'state'
    cmd = [str(BIN / 'motorace'), 'run', '--track', 'jerez', '--state-dir', str(state)]
    with err.open('w') as fh:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=fh, start_new_session=True)
    try:
        planner = _started(err, proc)['deployment_planner']
        plan_file = state / 'current_plan.yaml'
        spare = re.compile(r'motorace\.nodes\._spare deployment_planner')

        def ready():  # planned the lap, and the spare is up
            spares = [
                p
                for p in Path('/proc').glob('[0-9]*')
                if _alive(int(p.name))
                and spare.search((p / 'cmdline').read_bytes().replace(b'\0', b' ').decode())
            ]
            return plan_file.exists() and spares

        end = time.monotonic() + 120
        while not ready() and time.monotonic() < end:
            time.sleep(0.1)
        assert ready(), err.read_text()
        os.kill(planner, signal.SIGKILL)
        persisted = read_limits(plan_file).segments
        late = []
        with ros_node('late_subscriber') as (node, ex):
            node.create_subscription(Float64MultiArray, '/strategy/torque_limits', late.append,
                                     PLAN)  # fmt: skip
            assert spin_until(ex, lambda: late, 60)
        want = [(g.start_m, g.end_m, g.torque_limit_nm) for g in persisted]
        np.testing.assert_allclose(straights_in(late[0]), want, atol=0.05)
        # the planner logs its republication after publishing it: the line may trail the plan
        end = time.monotonic() + 30
        while 'republished the persisted plan' not in err.read_text() and time.monotonic() < end:
            time.sleep(0.1)
        text = err.read_text()
        assert 'deployment_planner killed by SIGKILL: restarting' in text
        assert 'deployment_planner restarted (pid' in text
        assert 'republished the persisted plan' in text
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
    assert proc.returncode == 0
    assert 'Traceback' not in err.read_text()
