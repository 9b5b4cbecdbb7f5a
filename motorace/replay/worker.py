"""The fork worker: the telemetry stage in a second process, in step with the main loop."""

from __future__ import annotations

import os
import pickle
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from motorace import interrupts
from motorace.errors import ModelError
from motorace.io import bags
from motorace.replay.stages import Bus, TelemetryStage
from motorace.replay.windows import (
    Decoder,
    Emit,
    Emitted,
    Stage,
    collect,
    finish_stage,
    iter_windows,
    processor,
)

__all__ = ['Remote', 'RemoteStage', 'can_fork']


_REMOTE = (TelemetryStage,)  # the estimators of the lean angle and track position


def can_fork() -> bool:
    """Whether work can go to forked processes.

    Needs the fork start method, two or more cores and no other thread: a fork copies the
    locks other threads hold but not the threads. That covers Python threads; ROS loaded in
    this process (``replay_live``, the nodes) means DDS threads, which a fork must not copy
    either (a child waiting forever on a lock), so then everything stays in this process.
    """
    import multiprocessing

    return (
        'fork' in multiprocessing.get_all_start_methods()
        and len(os.sched_getaffinity(0)) > 1
        and threading.active_count() == 1
        and 'rclpy' not in sys.modules
    )


class Remote:
    """The telemetry stage in a forked process, in step with the main replay loop.

    The worker reads the bag itself, cuts the same windows and runs its stages on them; for
    every window it sends their derived messages (serialised) and the records they put on
    their buses, which the main process adds to its copies of those buses before the later
    stages (battery state, planner, lap prediction) read them. Messages, records, laps and
    summaries are those of a single process; the worker draws its stages' figures while the
    main one draws the others.
    """

    def __init__(
        self, stages: list[Stage], remote: list[int], log: Path, window_ns: int, report: Any
    ) -> None:
        import multiprocessing

        self.remote = remote
        lap_stages = [s for i in remote if isinstance(s := stages[i], TelemetryStage)]
        self.buses = list({id(s.bus): s.bus for s in lap_stages}.values())
        fork = multiprocessing.get_context('fork')
        self._queue = fork.Queue()  # unbounded: the worker runs ahead, never waits for us
        work = {i: stages[i] for i in remote}
        self._proc = fork.Process(
            target=_remote_main,
            args=(self._queue, work, self.buses, log, window_ns, report),
            daemon=True,
        )
        with interrupts.forking():
            self._proc.start()
        self.summaries: dict[int, dict[str, Any]] = {}
        self._names: dict[int, list[str]] | None = None

    @classmethod
    def split(cls, stages: list[Stage], log: Path, window_ns: int, report: Any) -> Remote | None:
        """Start the worker for the active telemetry stage, or None (none, or no fork)."""
        remote = [i for i, s in enumerate(stages) if isinstance(s, _REMOTE) and s.active]
        return cls(stages, remote, log, window_ns, report) if remote and can_fork() else None

    def _receive(self, kind: str) -> tuple:
        import queue

        while True:
            try:
                msg = self._queue.get(timeout=1.0)
                break
            except queue.Empty:
                if not self._proc.is_alive() and self._queue.empty():
                    code = self._proc.exitcode
                    raise ModelError(f'replay worker ended (exit code {code})') from None
        if msg[0] == 'error':
            raise msg[1]
        if msg[0] != kind:
            raise ModelError(f'replay worker out of step: sent {msg[0]!r}, expected {kind!r}')
        return msg[1:]

    def step(self, start: int | None) -> dict[int, Emitted]:
        """The remote stages' derived messages of the window at ``start`` (None: finish)."""
        got, emitted, records = self._receive('step')
        if got != start:
            raise ModelError(f'replay worker out of step: window {got} instead of {start}')
        for bus, new in zip(self.buses, records, strict=True):
            for topic, rows in new.items():
                bus.records.setdefault(topic, []).extend(rows)
        return emitted

    def results(self) -> None:
        """The summaries of the remote stages (the worker then draws their figures)."""
        (self.summaries,) = self._receive('summary')

    def figures(self, i: int) -> list[str]:
        """File names of the PNGs of remote stage ``i`` (drawn by the worker)."""
        if self._names is None:
            (self._names,) = self._receive('figures')
        return self._names.get(i, [])

    def close(self) -> None:
        """Wait for the worker (stop it after an error in the main process)."""
        if self._names is None:
            self._proc.terminate()
        self._proc.join(timeout=10)
        self._queue.close()


class RemoteStage:
    """What the report needs of a stage run by the worker: its summary and figures."""

    def __init__(self, stage: Stage, i: int, remote: Remote) -> None:
        self.name, self.topics = stage.name, stage.topics
        self._i, self._remote = i, remote

    def summary(self) -> dict[str, Any]:
        """The worker's summary of the stage."""
        return self._remote.summaries[self._i]

    def figures(self, directory: Path) -> list[str]:
        """The PNGs the worker drew into ``directory``."""
        return self._remote.figures(self._i)


def _remote_main(
    queue: Any,
    stages: dict[int, Stage],
    buses: list[Bus],
    log: Path,
    window_ns: int,
    report: Any,
) -> None:
    """The worker of :class:`Remote`: windows, finish, summaries, then figures."""
    interrupts.worker_start()  # Ctrl-C is the main process's: it stops this worker
    try:
        seen = [{t: len(r) for t, r in bus.records.items()} for bus in buses]

        def new_records() -> list[dict[str, list]]:
            out = []
            for bus, sizes in zip(buses, seen, strict=True):
                out.append({t: r[sizes.get(t, 0) :] for t, r in bus.records.items()})
                sizes.update((t, len(r)) for t, r in bus.records.items())
            return out

        def send(start: int | None, call: Callable[[Stage, Emit], None]) -> None:
            emitted: dict[int, Emitted] = {}
            for i, stage in stages.items():
                out: Emitted = []
                call(stage, collect(out))
                raws = (bags.serialized(*e) for e in out)
                emitted[i] = [(r.topic, bags.Cdr(r.msgtype, r.data), r.log_time_ns) for r in raws]
            queue.put(('step', start, emitted, new_records()))

        with bags.BagReader(log) as reader:
            decoder = Decoder({t for s in stages.values() for t in s.topics}, window_ns)
            for start, raw, _ in iter_windows(reader, window_ns):
                send(start, processor(decoder.window(start, raw)))
        send(None, finish_stage)
        summaries = {i: stage.summary() for i, stage in stages.items()}
        queue.put(('summary', summaries))
        names = {}
        if report is not None:
            Path(report).mkdir(parents=True, exist_ok=True)
            names = {i: stage.figures(Path(report)) for i, stage in stages.items()}
        queue.put(('figures', names))
    except BaseException as exc:  # the main process raises it
        try:
            pickle.dumps(exc)
        except Exception:  # not picklable: its text
            exc = ModelError(f'replay worker: {exc!r}')
        queue.put(('error', exc))
    finally:
        queue.close()
        queue.join_thread()
