"""Run independent points on a local process pool or a Dask cluster, with a result cache.

:func:`run_points` is the one entry point (sweeps, the planner's finite differences): it
takes the points, a picklable module-level ``evaluate(context, point)`` and a ``context``
shared by every point (sent once per worker, not once per point), skips the points whose
results are cached, runs the rest on the executor and returns one :class:`Outcome` per point
in input order. A point that raises an :class:`Exception` becomes an error outcome and never
stops the run; ``KeyboardInterrupt`` stops it, keeping every result already cached.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

from motorace import interrupts
from motorace.errors import MotoraceError, UsageError
from motorace.sweep.cache import PointCache, code_version

__all__ = ['DaskExecutor', 'Executor', 'LocalExecutor', 'Outcome', 'guarded', 'run_points']

T = TypeVar('T')
Evaluate = Callable[[Any, Any], Any]

_CONTEXT: Any = None  # the shared context inside a local pool worker


@dataclass(frozen=True, kw_only=True)
class Outcome:
    """What one point gave: its value or its error, its wall and CPU time in the worker.

    ``retry`` marks a failure outside the point itself (a crashed or lost worker, an
    unexpected exception): such outcomes are not cached, so a rerun tries them again.
    """

    value: Any = None
    error: str | None = None
    runtime_s: float = 0.0
    cpu_s: float = 0.0
    retry: bool = False
    cached: bool = False

    @property
    def ok(self) -> bool:
        """Whether the point has a value."""
        return self.error is None

    def record(self) -> dict[str, Any]:
        """The cache record (JSON-able when the value is)."""
        return {
            'value': self.value,
            'error': self.error,
            'runtime_s': self.runtime_s,
            'cpu_s': self.cpu_s,
        }

    @classmethod
    def from_record(cls, record: dict[str, Any]) -> Outcome:
        """An outcome read back from the cache."""
        return cls(
            value=record.get('value'),
            error=record.get('error'),
            runtime_s=float(record.get('runtime_s', 0.0)),
            cpu_s=float(record.get('cpu_s', 0.0)),
            cached=True,
        )


def _failure(exc: Exception, runtime_s: float = 0.0, cpu_s: float = 0.0) -> Outcome:
    text = f'{type(exc).__name__}: {exc}'
    retry = not isinstance(exc, MotoraceError)
    return Outcome(error=text, runtime_s=runtime_s, cpu_s=cpu_s, retry=retry)


def guarded(evaluate: Evaluate, context: Any, point: Any) -> Outcome:
    """``evaluate(context, point)`` as an :class:`Outcome` (exceptions become errors)."""
    start, cpu = time.perf_counter(), time.process_time()
    try:
        value = evaluate(context, point)
    except Exception as exc:
        return _failure(exc, time.perf_counter() - start, time.process_time() - cpu)
    return Outcome(
        value=value, runtime_s=time.perf_counter() - start, cpu_s=time.process_time() - cpu
    )


def _collect(future: Any) -> Outcome:
    """A finished future's outcome; a worker that died gives an error (retried later)."""
    try:
        return future.result()
    except Exception as exc:
        return _failure(exc)


class Executor(Protocol):
    """Runs ``guarded(evaluate, context, point)`` for each point, yielding as they finish."""

    workers: int

    def imap(
        self, evaluate: Evaluate, context: Any, points: Sequence[Any]
    ) -> Iterator[tuple[int, Outcome]]:
        """``(position in points, outcome)`` in completion order."""
        ...


def _init_worker(context: Any) -> None:
    """A pool worker: the context; Ctrl-C ends it at once, quietly (the parent reports it)."""
    global _CONTEXT
    _CONTEXT = context
    interrupts.worker_start(exit_code=130)


def _run_in_worker(evaluate: Evaluate, point: Any) -> Outcome:
    return guarded(evaluate, _CONTEXT, point)


class LocalExecutor:
    """Run on this machine: in-process for one worker, else on a pool of forked processes.

    Workers fork from the caller, so they inherit the context and every table already
    built (lap simulator tables, loaded courses) without pickling them.

    Parameters
    ----------
    workers
        Processes (1: run in this process, no pool).
    """

    def __init__(self, workers: int = 1) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise UsageError(f'workers must be an integer >= 1, got {workers!r}')
        self.workers = workers

    def __repr__(self) -> str:
        return f'LocalExecutor(workers={self.workers})'

    def imap(
        self, evaluate: Evaluate, context: Any, points: Sequence[Any]
    ) -> Iterator[tuple[int, Outcome]]:
        """Run the points (see :class:`Executor`)."""
        if self.workers == 1 or len(points) <= 1:
            for j, point in enumerate(points):
                yield j, guarded(evaluate, context, point)
            return
        pool = concurrent.futures.ProcessPoolExecutor(
            min(self.workers, len(points)),
            mp_context=multiprocessing.get_context('fork'),
            initializer=_init_worker,
            initargs=(context,),
        )
        try:
            with interrupts.forking():  # the workers start at the first submits
                futures = {
                    pool.submit(_run_in_worker, evaluate, p): j for j, p in enumerate(points)
                }
            for future in concurrent.futures.as_completed(futures):
                yield futures[future], _collect(future)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor:
    """A ``dask.distributed`` cluster: a scheduler address or an existing ``Client``.

    The context is scattered to every worker once; each point is one task. On connecting,
    the workers' :func:`~motorace.sweep.cache.code_version` must equal this process's, so
    results (and cache entries) are those the local code would give.

    Parameters
    ----------
    scheduler
        ``tcp://HOST:8786`` or a ``distributed.Client`` (not closed by :meth:`close`).
    timeout_s
        Time to connect and to wait for the first worker.
    """

    def __init__(self, scheduler: Any, *, timeout_s: float = 30.0) -> None:
        self._scheduler = scheduler
        self._own = isinstance(scheduler, str)
        self._client = None if self._own else scheduler
        self.timeout_s = timeout_s
        self._checked = False

    def __repr__(self) -> str:
        return f'DaskExecutor({self._scheduler!r})'

    @property
    def client(self) -> Any:
        """The connected ``distributed.Client`` (connects and checks on first use)."""
        if self._client is None:
            from distributed import Client

            try:
                self._client = Client(
                    self._scheduler, timeout=self.timeout_s, set_as_default=False
                )
            except (OSError, TimeoutError, ValueError) as exc:
                raise UsageError(f'--scheduler {self._scheduler}: cannot connect: {exc}') from exc
        if not self._checked:
            self._check(self._client)
            self._checked = True
        return self._client

    def _check(self, client: Any) -> None:
        try:
            client.wait_for_workers(1, timeout=self.timeout_s)
        except TimeoutError as exc:
            raise UsageError(
                f'{self._scheduler}: no Dask workers within {self.timeout_s} s'
            ) from exc
        ours = code_version()
        theirs = client.run(code_version)
        other = sorted(w for w, v in theirs.items() if v != ours)
        if other:
            raise UsageError(
                f'{self._scheduler}: workers {", ".join(other)} run other motorace code '
                f'({theirs[other[0]]}, here {ours}); install the same version on them'
            )

    @property
    def workers(self) -> int:
        """Worker threads of the cluster (tasks that run at once)."""
        return int(sum(self.client.nthreads().values()))

    def imap(
        self, evaluate: Evaluate, context: Any, points: Sequence[Any]
    ) -> Iterator[tuple[int, Outcome]]:
        """Run the points (see :class:`Executor`)."""
        from distributed import as_completed

        client = self.client
        shared = client.scatter([context], broadcast=True)[0]
        futures = [client.submit(guarded, evaluate, shared, p, pure=False) for p in points]
        where = {f.key: j for j, f in enumerate(futures)}
        try:
            for future in as_completed(futures, loop=client.loop):
                yield where[future.key], _collect(future)
        finally:
            client.cancel([*futures, shared])

    def close(self) -> None:
        """Close the client if this executor opened it."""
        if self._own and self._client is not None:
            self._client.close()
            self._client = None
            self._checked = False

    def __enter__(self) -> DaskExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def run_points(
    points: Sequence[T],
    evaluate: Evaluate,
    *,
    context: Any = None,
    executor: Executor | None = None,
    cache: PointCache | None = None,
    key: Callable[[T], str] | None = None,
    progress: bool = False,
    desc: str = 'points',
) -> list[Outcome]:
    """Evaluate every point, from the cache where possible; outcomes in input order.

    Parameters
    ----------
    points
        Picklable inputs, one per task.
    evaluate
        Module-level function ``evaluate(context, point) -> value`` (a JSON-able value when
        a cache is used). Its exceptions become error outcomes.
    context
        Picklable data shared by every point (vehicle, course, ...), sent once per worker.
    executor
        :class:`LocalExecutor` (default: one worker, this process) or :class:`DaskExecutor`.
    cache, key
        Result cache and the function giving each point's key. Cached outcomes are reused
        (``cached=True``); new ones are stored as they finish, except ``retry`` failures.
    progress
        Show a tqdm progress bar on a terminal (stderr).

    Raises
    ------
    KeyboardInterrupt
        Passed on after cancelling the pending points; finished ones stay cached.
    """
    from tqdm import tqdm

    if cache is not None and key is None:
        raise UsageError('a cache needs a key function')
    executor = executor or LocalExecutor(1)
    outcomes: list[Outcome | None] = [None] * len(points)
    keys = [key(p) for p in points] if cache is not None and key is not None else []
    todo = []
    for i in range(len(points)):
        record = cache.get(keys[i]) if cache is not None else None
        if record is None:
            todo.append(i)
        else:
            outcomes[i] = Outcome.from_record(record)
    bar = tqdm(
        total=len(points),
        initial=len(points) - len(todo),
        desc=desc,
        unit='pt',
        disable=None if progress else True,
    )
    try:
        for j, outcome in executor.imap(evaluate, context, [points[i] for i in todo]):
            i = todo[j]
            outcomes[i] = outcome
            if cache is not None and not outcome.retry:
                cache.put(keys[i], outcome.record())
            bar.update()
    finally:
        bar.close()
    return [o for o in outcomes if o is not None]
