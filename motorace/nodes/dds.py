"""DDS housekeeping before a pipeline starts: Fast DDS's zombie shared memory.

A Fast DDS participant killed outright (``kill -9``, a crash, the OOM killer) leaves its
shared-memory ports and segments behind, half-initialised if it died while creating them;
the next participant that opens such a port spins for ever inside ``Node.__init__``
(eProsima/Fast-DDS#1144, #6117; seen here: a ``rehearse`` started after killed ones hung in
``SharedMemGlobal::open_port_internal``). ``rmw_fastrtps`` adds the shared-memory transport
itself whenever discovery is localhost-only, whatever the transport settings, so the
commands that start a pipeline first run Fast DDS's own cleaner (``fastdds shm clean``:
it removes the ports and segments whose owner's lock is gone, and leaves live ones), then
remove what it cannot see: segments their creator never finished (Boost.Interprocess
keeps a segment's initialisation state in its first word; 0 or 1, uninitialised or being
initialised, for longer than :data:`UNFINISHED_S`, is a creator that died).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

__all__ = ['clean_shared_memory']


#: A Fast DDS segment still uninitialised this long after it was made is a dead creator's [s].
UNFINISHED_S = 2.0
SHM = Path('/dev/shm')


def clean_shared_memory(timeout_s: float = 10.0) -> str | None:
    """Remove the segments left unfinished, then run ``fastdds shm clean``; its summary.

    The tool is taken next to this interpreter, else from PATH; ``None`` when it is not
    installed or did not answer within ``timeout_s``.
    """
    _remove_unfinished()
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


def _remove_unfinished() -> None:
    now = time.time()
    for path in SHM.glob('fastrtps_*'):
        if path.name.endswith(('_el', '_sl')):
            continue
        try:
            with path.open('rb') as fh:
                head = fh.read(4)
            old = now - path.stat().st_mtime > UNFINISHED_S
        except OSError:  # gone meanwhile, or not ours
            continue
        if old and (len(head) < 4 or int.from_bytes(head, sys.byteorder) in (0, 1)):
            path.unlink(missing_ok=True)
