"""Fast DDS's zombie shared memory is cleaned before a pipeline starts (motorace.nodes.dds)."""

from __future__ import annotations

import fcntl
import os
import sys
import time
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


@pytest.mark.skipif(not SHM.is_dir(), reason='no /dev/shm')
def test_a_segment_its_creator_never_finished_goes():
    unfinished = SHM / f'fastrtps_{os.getpid():016x}'  # the name form of a participant's
    finished = SHM / f'fastrtps_{os.getpid() + 1:016x}'
    fresh = SHM / f'fastrtps_{os.getpid() + 2:016x}'  # a creator at work: not yet
    old = time.time() - 10.0
    try:
        for path, state in ((unfinished, 1), (finished, 2), (fresh, 0)):
            path.write_bytes(state.to_bytes(4, sys.byteorder) + bytes(60))
        for path in (unfinished, finished):
            os.utime(path, (old, old))
        clean_shared_memory()
        assert not unfinished.exists()
        assert finished.exists()
        assert fresh.exists()
    finally:
        for path in (unfinished, finished, fresh):
            path.unlink(missing_ok=True)
