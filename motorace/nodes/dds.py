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

import os
import shutil
import subprocess
import sys
from pathlib import Path

__all__ = ['clean_shared_memory']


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
