"""Child processes of the pipeline commands (``run``, ``rehearse``, ``replay --rate``).

- :func:`spawn`: a child in its own process group (a terminal's Ctrl-C reaches only the
  parent, which stops the children once and in order) that is sent SIGTERM if the parent
  dies (Linux ``PR_SET_PDEATHSIG``), so no node outlives a killed ``motorace run``.
- :func:`stop_processes`: signal every live child (its whole group when it leads one),
  wait up to a common deadline, then SIGKILL what is left.
- :class:`Supervisor`: the nodes of ``motorace run``: start, respawn a node that died
  (killed, or an unexpected exit code): at once, or after 0.5, 1.5, 3.5 ... s when it keeps
  dying within :data:`STABLE_S` of its start; one status line per node. A child with a
  ``spare`` command keeps a warm spare (:mod:`motorace.nodes._spare`: imported, waiting)
  that takes over when it dies, without the cold start of a new interpreter.
- :func:`stop_requests`: SIGINT, SIGTERM and SIGHUP as a stop request (the first) and an
  escalation (a second one: kill at once) instead of a ``KeyboardInterrupt``.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass

__all__ = [
    'Child',
    'StopRequest',
    'Supervisor',
    'exit_text',
    'spawn',
    'stop_processes',
    'stop_requests',
]

#: Exit codes after which a node is not started again: a clean exit, bad parameters.
NO_RESPAWN_CODES = (0, 2)
#: A node that ran this long before it died is restarted at once, its crash count reset [s].
STABLE_S = 10.0
#: A node's next warm spare starts this long after the node (its imports would slow it) [s].
SPARE_DELAY_S = 3.0


#: Run by the child's interpreter (``python -S -c``, no site, no motorace import): ask the
#: kernel for SIGTERM when the parent dies, check the parent is still the one that spawned
#: it (it may have died before the ``prctl``), then exec the real command in this process.
#: An exec wrapper instead of ``preexec_fn``: code between ``fork`` and ``exec`` in a
#: process with threads (rclpy's executors, the recorder) may deadlock on a lock another
#: thread held at the fork.
_DIE_WITH_PARENT = (
    'import ctypes, os, signal, sys\n'
    'if sys.platform.startswith("linux"):\n'
    '    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)\n'
    'if os.getppid() != int(sys.argv[1]):\n'
    '    sys.exit(128 + signal.SIGTERM)\n'
    'os.execvp(sys.argv[2], sys.argv[2:])\n'
)


def spawn(argv: Sequence[str], **kwargs: object) -> subprocess.Popen:
    """Start ``argv`` in its own process group, SIGTERMed if this process dies."""
    wrapper = [sys.executable, '-S', '-c', _DIE_WITH_PARENT, str(os.getpid())]
    return subprocess.Popen([*wrapper, *argv], process_group=0, **kwargs)  # type: ignore[call-overload]


def _signal(proc: subprocess.Popen, sig: int) -> None:
    """``sig`` to the process, or to its whole group when it leads one (its descendants)."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        if os.getpgid(proc.pid) == proc.pid:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)


def stop_processes(
    procs: Mapping[str, subprocess.Popen],
    timeout_s: float = 10.0,
    *,
    sig: int = signal.SIGINT,
) -> None:
    """``sig`` to every live process (a node's clean shutdown), SIGKILL after ``timeout_s``."""
    for proc in procs.values():
        if proc.poll() is None:
            _signal(proc, sig)
    deadline = time.monotonic() + timeout_s
    for proc in procs.values():
        try:
            proc.wait(timeout=max(deadline - time.monotonic(), 0.0))
        except subprocess.TimeoutExpired:
            _signal(proc, signal.SIGKILL)
            proc.wait()


@dataclass(frozen=True)
class StopRequest:
    """The signal that asked to stop (name) and whether a second one asked to hurry."""

    signal: str = ''
    hurry: bool = False


@contextlib.contextmanager
def stop_requests() -> Iterator[Callable[[], StopRequest]]:
    """While inside: SIGINT/SIGTERM/SIGHUP are recorded, not raised; yields a getter."""
    state = [StopRequest()]

    def handler(signum: int, _frame: object) -> None:
        name = signal.Signals(signum).name
        state[0] = StopRequest(state[0].signal or name, hurry=bool(state[0].signal))

    sigs = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    previous = {s: signal.signal(s, handler) for s in sigs}
    try:
        yield lambda: state[0]
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def exit_text(code: int | None) -> str:
    """``exit 0``, ``killed by SIGKILL``, ``running`` (None) for a process's return code."""
    if code is None:
        return 'running'
    if code < 0:
        with contextlib.suppress(ValueError):
            return f'killed by {signal.Signals(-code).name}'
    return f'exit {code}'


@dataclass
class Child:
    """One supervised node: its command, its process now, its restarts."""

    name: str
    argv: list[str]
    respawn: bool = True
    proc: subprocess.Popen | None = None
    started_s: float = 0.0
    restarts: int = 0
    crashes: int = 0  # deaths in a row, each within STABLE_S of its start
    last_code: int | None = None  # exit code of the previous process (negative: signal)
    due_s: float | None = None  # when to start it again
    ended: bool = False  # its process's end was seen (reported once)
    spare: list[str] | None = None  # command of a warm spare (motorace.nodes._spare), if any
    spare_proc: subprocess.Popen | None = None
    spare_due_s: float | None = None  # when to start the next spare


class Supervisor:
    """Start children, respawn the ones that die, stop them all (module docstring).

    Parameters
    ----------
    children
        The nodes, in start order (stopped in reverse).
    max_restarts
        Respawns of a node in a crash loop (each dying within :data:`STABLE_S` of its start)
        before it is left stopped (0: never respawn).
    """

    def __init__(self, children: Sequence[Child], *, max_restarts: int = 5) -> None:
        self.children = list(children)
        self.max_restarts = max_restarts
        self.t0 = time.monotonic()

    def start(self) -> None:
        """Start every child."""
        for child in self.children:
            self._start(child)

    def _start(self, child: Child) -> subprocess.Popen:
        proc = self._take_spare(child) or spawn(child.argv, stdout=2)  # stdout: result's
        child.proc = proc
        child.started_s = time.monotonic()
        child.due_s = None
        child.ended = False
        if child.spare:  # the next spare once this start is done (not to slow it)
            child.spare_due_s = child.started_s + SPARE_DELAY_S
        return proc

    @staticmethod
    def _take_spare(child: Child) -> subprocess.Popen | None:
        """The child's warm spare, told to go (None: no live spare)."""
        spare, child.spare_proc = child.spare_proc, None
        if spare is None or spare.stdin is None or spare.poll() is not None:
            return None
        try:
            spare.stdin.write(b'go\n')
            spare.stdin.close()
        except OSError:  # it died just now
            _signal(spare, signal.SIGKILL)
            spare.wait()
            return None
        return spare

    def _spares(self, now: float) -> None:
        for c in self.children:
            if c.spare and c.spare_due_s is not None and now >= c.spare_due_s:
                c.spare_due_s = None
                c.spare_proc = spawn(c.spare, stdin=subprocess.PIPE, stdout=2)

    def get(self, name: str) -> Child:
        """The child called ``name``."""
        return next(c for c in self.children if c.name == name)

    def poll(self) -> list[str]:
        """Reap dead children, respawn those due; one line per event (died, restarted)."""
        events = []
        now = time.monotonic()
        for c in self.children:
            if c.proc is not None and not c.ended and (code := c.proc.poll()) is not None:
                c.ended = True
                c.last_code = code
                again = c.respawn and code not in NO_RESPAWN_CODES
                c.crashes = c.crashes + 1 if now - c.started_s < STABLE_S else 1
                if again and c.crashes <= self.max_restarts:
                    c.due_s = now + min(0.5 * (2 ** (c.crashes - 1) - 1), 8.0)  # 0, 0.5, 1.5 s
                    events.append(f'{c.name} {exit_text(code)}: restarting')
                else:
                    left = ', left stopped' if again else ''
                    events.append(f'{c.name} {exit_text(code)}{left}')
            if c.due_s is not None and now >= c.due_s:
                c.restarts += 1
                pid = self._start(c).pid
                events.append(f'{c.name} restarted (pid {pid}, restart {c.restarts})')
        self._spares(now)
        return events

    def running(self, name: str | None = None) -> bool:
        """Whether ``name`` (default: any child) is running or about to be restarted."""
        kids = [self.get(name)] if name else self.children
        return any(c.due_s is not None or (c.proc and c.proc.poll() is None) for c in kids)

    def status_lines(self, detail: Callable[[str, float], str] = lambda *_: '') -> list[str]:
        """One line per node: state, pid, uptime, restarts, ``detail(name, started_s)``."""
        now = time.monotonic()
        width = max(len(c.name) for c in self.children)
        lines = []
        for c in self.children:
            code = c.proc.poll() if c.proc else None
            if c.due_s is not None:
                state = f'restarting ({exit_text(c.last_code)})'
            elif code is None:
                state = f'up {now - c.started_s:6.1f} s  pid {c.proc.pid if c.proc else "-"}'
            else:
                state = exit_text(code)
            extra = detail(c.name, c.started_s)  # of this process, not the last one
            restarts = f'  restarts {c.restarts}' if c.restarts else ''
            lines.append(f'{c.name:<{width}}  {state}{restarts}' + (f'  {extra}' if extra else ''))
        return lines

    def stop(self, timeout_s: float, hurry: Callable[[], bool] = lambda: False) -> None:
        """SIGTERM every child's group (reverse start order), SIGKILL after ``timeout_s``.

        ``hurry()`` becoming true (a second Ctrl-C) kills what is left at once.
        """
        for c in self.children:
            c.due_s = c.spare_due_s = None
        procs = [p for c in reversed(self.children) for p in (c.proc, c.spare_proc) if p]
        live = [p for p in procs if p.poll() is None]
        for proc in live:
            _signal(proc, signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        while any(p.poll() is None for p in live) and time.monotonic() < deadline:
            if hurry():
                break
            time.sleep(0.05)
        for proc in live:
            if proc.poll() is None:
                _signal(proc, signal.SIGKILL)
            proc.wait()
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(proc.pid, signal.SIGKILL)  # what the node left in its group
            if proc.stdin is not None:  # a spare's
                proc.stdin.close()

    def codes(self) -> dict[str, int | None]:
        """The exit code of every child's last process."""
        return {c.name: (c.proc.returncode if c.proc else None) for c in self.children}
