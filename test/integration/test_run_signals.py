"""``motorace run`` stopped by SIGINT (Ctrl-C: the terminal signals the whole foreground
process group) or SIGTERM: one line, no traceback, every node gone when it returns.

Signals come right after the nodes start (they are still importing) and once they run.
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

import pytest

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
