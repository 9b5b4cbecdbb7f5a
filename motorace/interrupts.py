"""Ctrl-C with forked workers: the parent handles the interrupt, the workers stay quiet.

A terminal's Ctrl-C reaches every process of the group, forked workers included; a worker
that gets it before it has set its handler prints a ``KeyboardInterrupt`` traceback.
:func:`forking` blocks SIGINT in the parent while it forks (an interrupt meanwhile is
delivered when the block ends), so every child starts with it blocked; the child's first
call, :func:`worker_start`, installs its handler and unblocks it.
"""

from __future__ import annotations

import contextlib
import os
import signal
from collections.abc import Iterator

__all__ = ['forking', 'worker_start']


@contextlib.contextmanager
def forking() -> Iterator[None]:
    """Fork workers inside this block: SIGINT is held back until it ends."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def worker_start(exit_code: int | None = None) -> None:
    """In a forked worker: the SIGINT handler, then SIGINT let through again.

    ``exit_code`` ``None``: Ctrl-C is ignored (the parent stops the worker); else it ends the
    worker at once, quietly, with that code.
    """
    if exit_code is None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    else:
        signal.signal(signal.SIGINT, lambda *_: os._exit(exit_code))
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
