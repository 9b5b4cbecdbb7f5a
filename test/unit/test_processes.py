"""The supervisor of ``motorace run``: respawn, stop by process group, no orphans."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from motorace import processes
from motorace.processes import STABLE_S, Child, StopRequest, Supervisor, spawn, stop_requests

PY = sys.executable
SLEEP = [PY, '-c', 'import time; time.sleep(60)']


def _until(done, timeout=20.0):
    end = time.monotonic() + timeout
    while not done() and time.monotonic() < end:
        time.sleep(0.01)
    return done()


def _alive(pid: int) -> bool:
    try:
        with open(f'/proc/{pid}/stat') as fh:
            return fh.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except FileNotFoundError:
        return False


def test_a_killed_node_is_restarted_and_a_clean_or_bad_config_exit_is_not():
    sup = Supervisor(
        [
            Child('sleeper', SLEEP),
            Child('clean', [PY, '-c', 'pass']),
            Child('config', [PY, '-c', 'raise SystemExit(2)']),
        ],
        max_restarts=3,
    )
    sup.start()
    try:
        first = sup.get('sleeper').proc.pid
        os.kill(first, signal.SIGKILL)
        events = []
        assert _until(lambda: events.extend(sup.poll()) or sup.get('sleeper').restarts == 1)
        assert sup.get('sleeper').proc.pid != first
        assert sup.get('sleeper').last_code == -signal.SIGKILL
        assert _until(lambda: events.extend(sup.poll()) or not sup.running('config'))
        assert _until(lambda: events.extend(sup.poll()) or not sup.running('clean'))
        assert 'sleeper killed by SIGKILL: restarting' in events
        assert 'config exit 2' in events
        assert 'clean exit 0' in events
        assert sup.get('clean').restarts == sup.get('config').restarts == 0
        lines = sup.status_lines(lambda name, since: f'<{name}>' * (since > 0))
        assert len(lines) == 3
        assert 'restarts 1' in lines[0]
        assert '<sleeper>' in lines[0]
        assert 'exit 2' in lines[2]
    finally:
        sup.stop(5.0)
    assert not _alive(sup.get('sleeper').proc.pid)
    assert sup.codes()['config'] == 2


def test_a_crash_loop_backs_off_and_gives_up():
    sup = Supervisor([Child('crash', [PY, '-c', 'raise SystemExit(1)'])], max_restarts=2)
    sup.start()
    events: list[str] = []
    assert _until(lambda: events.extend(sup.poll()) or not sup.running(), 30.0)
    sup.stop(1.0)
    assert sup.get('crash').restarts == 2  # 0 s then 0.5 s later, then left stopped
    assert events[-1] == 'crash exit 1, left stopped'
    assert sup.get('crash').crashes == 3
    assert STABLE_S > 1.0  # each run above was far shorter: a loop, not a stable node


def test_stop_reaches_the_whole_group_and_kills_what_ignores_sigterm(tmp_path):
    pidfile = tmp_path / 'grandchild'
    # the node ignores SIGTERM and leaves a grandchild in its group
    code = (
        'import signal, subprocess, sys, time\n'
        'signal.signal(signal.SIGTERM, signal.SIG_IGN)\n'
        f'g = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])\n'
        f'open({str(pidfile)!r}, "w").write(str(g.pid))\n'
        'time.sleep(60)\n'
    )
    sup = Supervisor([Child('stubborn', [PY, '-c', code]), Child('plain', SLEEP)])
    sup.start()
    assert _until(lambda: pidfile.exists() and pidfile.read_text())
    grandchild = int(pidfile.read_text())
    sup.stop(0.5)
    assert sup.codes() == {'stubborn': -signal.SIGKILL, 'plain': -signal.SIGTERM}
    assert _until(lambda: not _alive(grandchild), 5.0)


def test_children_die_with_a_killed_parent(tmp_path):
    pidfile = tmp_path / 'child'
    parent_code = (
        'import sys, time\n'
        'from motorace.processes import spawn\n'
        f'c = spawn([sys.executable, "-c", "import time; time.sleep(60)"])\n'
        f'open({str(pidfile)!r}, "w").write(str(c.pid))\n'
        'time.sleep(60)\n'
    )
    parent = subprocess.Popen([PY, '-c', parent_code])
    try:
        assert _until(lambda: pidfile.exists() and pidfile.read_text())
        child = int(pidfile.read_text())
        assert os.getpgid(child) == child  # its own group: a terminal's Ctrl-C is the parent's
        parent.kill()
        parent.wait()
        assert _until(lambda: not _alive(child), 10.0)
    finally:
        parent.kill()
        parent.wait()


def test_stop_requests_records_the_first_signal_and_a_second_hurries():
    before = signal.getsignal(signal.SIGINT)
    with stop_requests() as stop:
        assert stop() == StopRequest()
        os.kill(os.getpid(), signal.SIGTERM)
        assert _until(lambda: stop().signal, 5.0) == 'SIGTERM'
        assert not stop().hurry
        os.kill(os.getpid(), signal.SIGINT)
        assert _until(lambda: stop().hurry, 5.0)
        assert stop().signal == 'SIGTERM'
    assert signal.getsignal(signal.SIGINT) is before


def test_spawned_child_leads_its_own_group():
    proc = spawn(SLEEP)
    try:
        assert os.getpgid(proc.pid) == proc.pid != os.getpgid(0)
    finally:
        proc.kill()
        proc.wait()


def test_no_respawn_when_turned_off():
    sup = Supervisor([Child('sleeper', SLEEP)], max_restarts=0)
    sup.start()
    os.kill(sup.get('sleeper').proc.pid, signal.SIGKILL)
    events: list[str] = []
    assert _until(lambda: events.extend(sup.poll()) or not sup.running())
    assert events == ['sleeper killed by SIGKILL, left stopped']
    sup.stop(1.0)


def test_a_dead_node_is_replaced_by_its_warm_spare(tmp_path, monkeypatch):
    monkeypatch.setattr(processes, 'SPARE_DELAY_S', 0.0)
    marker = tmp_path / 'went'
    spare = [PY, '-c', 'import sys, time\nif sys.stdin.readline().strip() == "go":\n'
             f'    open({str(marker)!r}, "w").close()\n    time.sleep(60)\n']  # fmt: skip
    sup = Supervisor([Child('node', SLEEP, spare=spare)])
    node = sup.get('node')
    sup.start()
    try:
        assert _until(lambda: sup.poll() is not None and node.spare_proc is not None)
        spare_pid = node.spare_proc.pid
        os.kill(node.proc.pid, signal.SIGKILL)
        assert _until(lambda: sup.poll() is not None and node.restarts == 1)
        assert node.proc.pid == spare_pid  # the spare took over, told to go
        assert _until(marker.exists)
        assert _until(lambda: sup.poll() is not None and node.spare_proc is not None)
        next_spare = node.spare_proc.pid
        assert next_spare != spare_pid
    finally:
        sup.stop(5.0)
    assert not _alive(spare_pid)
    assert not _alive(next_spare)


def test_forked_workers_die_with_a_killed_parent(tmp_path):
    pidfile = tmp_path / 'workers'
    parent_code = (
        'import multiprocessing, os, time\n'
        'from motorace import interrupts\n'
        'with interrupts.forking():\n'
        '    pool = multiprocessing.get_context("fork").Pool(2, interrupts.worker_start)\n'
        'busy = [pool.apply_async(time.sleep, (60,)) for _ in range(2)]\n'
        f'open({str(pidfile)!r}, "w").write(" ".join(str(p.pid) for p in pool._pool))\n'
        'time.sleep(60)\n'
    )
    parent = subprocess.Popen([PY, '-c', parent_code])
    try:
        assert _until(lambda: pidfile.exists() and pidfile.read_text())
        workers = [int(p) for p in pidfile.read_text().split()]
        assert all(_alive(w) for w in workers)
        parent.kill()  # kill -9 while the workers are busy: no pool shutdown runs
        parent.wait()
        assert _until(lambda: not any(_alive(w) for w in workers), 10.0)
    finally:
        parent.kill()
        parent.wait()
