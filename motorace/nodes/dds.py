"""DDS housekeeping before a pipeline starts: Fast DDS's zombie shared memory.

A Fast DDS participant killed outright (``kill -9``, a crash, the OOM killer) leaves its
shared-memory ports and segments behind, half-initialised if it died while creating them;
the next participant that opens such a port spins for ever inside ``Node.__init__``
(eProsima/Fast-DDS#1144, #6117; seen here: a ``rehearse`` started after killed ones hung in
``SharedMemGlobal::open_port_internal``). ``rmw_fastrtps`` adds the shared-memory transport
itself whenever discovery is localhost-only, whatever the transport settings, so the
commands that start a pipeline first run Fast DDS's own cleaner (``fastdds shm clean``:
it removes the ports and segments whose owner's lock is gone, and leaves live ones).
"""

from __future__ import annotations

import contextlib
import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

__all__ = ['clean_shared_memory', 'starting']


def clean_shared_memory(timeout_s: float = 10.0) -> str | None:
    """Run ``fastdds shm clean`` (next to this interpreter, else on PATH); its summary.

    ``None`` when the tool is not installed or did not answer within ``timeout_s``.
    """
    search = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get('PATH', '')])
    tool = shutil.which('fastdds', path=search)
    if tool is None:
        return None
    try:
        done = subprocess.run(
            [tool, 'shm', 'clean'], capture_output=True, text=True, timeout=timeout_s
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


@contextlib.contextmanager
def starting(what: str, timeout_s: float = 60.0) -> Iterator[None]:
    """Around a participant's creation in the main thread: never stuck there for ever.

    The main thread may block inside Fast DDS (a zombie port, above), where no Python signal
    handler runs. A watcher thread reads the interpreter's signal wake-up socket: a Ctrl-C
    ends the process at once with 130 and ``motorace: interrupted`` (nothing has been written
    yet: start DDS before creating outputs), and a creation that takes ``timeout_s`` ends it
    with 1 and one line naming ``what`` and the cure.
    """
    receive, send = socket.socketpair()
    send.setblocking(False)
    previous = signal.set_wakeup_fd(send.fileno(), warn_on_full_buffer=False)
    done = threading.Event()

    def watch() -> None:
        deadline = time.monotonic() + timeout_s
        while not done.is_set():
            if select.select([receive], [], [], 0.1)[0] and signal.SIGINT in receive.recv(64):
                _leave(130, 'motorace: interrupted')
            if time.monotonic() > deadline and not done.is_set():
                hint = "a killed process's shared memory? run 'fastdds shm clean'"
                _leave(1, f'motorace: error: {what}: no DDS after {timeout_s:.0f} s ({hint})')

    watcher = threading.Thread(target=watch, name='dds-start-watch', daemon=True)
    watcher.start()
    try:
        yield
    finally:
        done.set()
        watcher.join()
        signal.set_wakeup_fd(previous)
        receive.close()
        send.close()


def _leave(code: int, line: str) -> None:
    print(line, file=sys.stderr, flush=True)
    os._exit(code)
