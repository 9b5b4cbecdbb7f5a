"""Ctrl-C with forked workers and DDS threads: only the main process's main thread sees it.

A terminal's Ctrl-C reaches every process of the group, forked workers included; a worker
that gets it before it has set its handler prints a ``KeyboardInterrupt`` traceback.
:func:`forking` blocks SIGINT in the parent while it forks (an interrupt meanwhile is
delivered when the block ends), so every child starts with it blocked; the child's first
call, :func:`worker_start`, installs its handler and unblocks it, and asks the kernel to
end the worker when its parent dies (a ``kill -9`` of the CLI leaves no worker behind).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
from collections.abc import Iterator

__all__ = ['forking', 'held', 'worker_start']

_PR_SET_PDEATHSIG = 1
#: The process that last entered :func:`forking` (in a forked worker: its parent).
_FORKER_PID: int | None = None


@contextlib.contextmanager
def held() -> Iterator[None]:
    """SIGINT held back in this thread until the block ends (then delivered, if it came).

    Threads started inside keep it blocked for good, so it only ever reaches the main
    thread. Around the start of DDS (``rclpy.init``, the first node, its executor's thread):
    a Ctrl-C that interrupts Fast DDS while it creates a participant can leave the node's
    creation blocked for ever (seen under load: ``rehearse`` hung in ``Node.__init__``).
    """
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextlib.contextmanager
def forking() -> Iterator[None]:
    """Fork workers inside this block: SIGINT is held back until it ends."""
    global _FORKER_PID
    _FORKER_PID = os.getpid()  # a forked worker inherits it: its parent's pid
    with held():
        yield


def worker_start(exit_code: int | None = None) -> None:
    """In a forked worker: the SIGINT handler, then SIGINT let through again.

    ``exit_code`` ``None``: Ctrl-C is ignored (the parent stops the worker); else it ends the
    worker at once, quietly, with that code.
    """
    _die_with_parent()
    if exit_code is None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    else:
        signal.signal(signal.SIGINT, lambda *_: os._exit(exit_code))
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def _die_with_parent() -> None:
    """SIGKILL this forked worker when its parent (the thread that forked it) dies."""
    if sys.platform.startswith('linux'):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
        if _FORKER_PID is not None and os.getppid() != _FORKER_PID:  # died before the prctl
            os._exit(128 + signal.SIGKILL)
