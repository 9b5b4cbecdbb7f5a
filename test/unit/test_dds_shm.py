"""Fast DDS's zombie shared memory is cleaned before a pipeline starts (motorace.nodes.dds)."""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
from pathlib import Path

import pytest

from motorace.nodes.dds import clean_shared_memory

SHM = Path('/dev/shm')


def _port(number: int) -> list[Path]:
    """A port's three files (segment, owner lock, mutex) as a Fast DDS participant leaves them."""
    files = [SHM / f'fastrtps_port{number}', SHM / f'fastrtps_port{number}_el']
    files.append(SHM / f'sem.fastrtps_port{number}_mutex')
    for f in files:
        f.write_bytes(b'\0' * 64)
    return files


@pytest.mark.skipif(not SHM.is_dir(), reason='no /dev/shm')
def test_a_killed_participants_port_goes_a_live_ones_stays():
    base = 60000 + os.getpid() % 5000  # apart from the ports DDS domains use (7400 + 250 d)
    zombie, live = _port(base), _port(base + 1)
    try:
        with open(live[1], 'ab') as lock:  # the owner of a live port holds this lock
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            summary = clean_shared_memory()
            assert summary is not None
            assert 'zombie ports cleaned' in summary
            assert not any(f.exists() for f in zombie)
            assert all(f.exists() for f in live)
    finally:
        for f in zombie + live:
            f.unlink(missing_ok=True)


def _stuck(timeout_s: float, interrupt_after_s: float | None) -> subprocess.CompletedProcess:
    """A process whose main thread is stuck inside :func:`starting` (as in a zombie port)."""
    code = (
        'import os, signal, threading, time\n'
        'from motorace.nodes.dds import starting\n'
        f'if {interrupt_after_s!r} is not None:\n'
        f'    kill = (os.getpid(), signal.SIGINT)\n'
        f'    threading.Timer({interrupt_after_s!r}, os.kill, kill).start()\n'
        f'with starting("the probe", timeout_s={timeout_s!r}):\n'
        '    for _ in range(50):\n'
        '        try:\n'
        '            time.sleep(0.1)\n'
        '        except KeyboardInterrupt:  # stuck in C, a handler would not run: stay\n'
        '            pass\n'
        'print("left the block")\n'
    )
    return subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)


def test_ctrl_c_while_dds_starts_exits_130_at_once():
    done = _stuck(timeout_s=30.0, interrupt_after_s=0.5)
    assert done.returncode == 130
    assert done.stderr.strip().splitlines()[-1] == 'motorace: interrupted'
    assert 'left the block' not in done.stdout


def test_a_dds_start_that_never_ends_is_one_line_and_exit_1():
    done = _stuck(timeout_s=1.0, interrupt_after_s=None)
    assert done.returncode == 1
    assert 'the probe: no DDS after 1 s' in done.stderr
    assert 'fastdds shm clean' in done.stderr
