"""Offline replay of a rosbag2 through pluggable analysis stages, faster than real time.

:func:`replay` reads a bag in receive-time order, cuts it into windows (default 1 s of
log time), decodes the input topics a stage asks for into typed series
(:mod:`motorace.io.bags`), and calls every stage on every window in time order. Stages
emit derived messages; the output bag gets the input messages copied unchanged plus the
derived ones. At the end each stage adds its section to ``summary.json`` and its PNGs to
the report (``index.html``).

A stage is any object with ``name``, ``topics`` (input topics it needs decoded),
``process(window, emit)``, ``summary() -> dict`` and ``figures(directory) -> list[str]``
(file names written); optional ``start(topics, bus)`` before the first window and
``finish(emit)`` after the last. The built-in stages: input statistics, speed from GPS,
battery power and energy, motor, and the lap stages of :mod:`motorace.replay_stages`
(telemetry, battery state, planner, lap prediction; :func:`make_stages` builds them on one
vehicle/track setup and one record bus). Damage (truncated/corrupt bag) and bad messages
(undecodable, NaN, header stamps going backwards, gaps) are counted, never fatal.

Speed (``--rate 0``): the input messages are copied into the output bag in bulk and
decoded straight from their CDR bytes (:mod:`motorace.io.bags`); on two or more cores the
telemetry stage (the lean and track-position filters, the costliest stage) runs in a
forked worker that reads the bag itself, in step with the main loop, and the report's
figures are drawn in parallel (``parallel=False``: everything in one process).
"""

from __future__ import annotations

import contextlib
import html
import itertools
import json
import math
import os
import pickle
import sys
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from motorace import atomic, interrupts
from motorace.errors import BagError, ModelError, UsageError
from motorace.io import bags
from motorace.replay_stages import (
    LAP_STAGES,
    Bus,
    ReplaySetup,
    TelemetryStage,
    lap_table,
)
from motorace.topics import (
    BATTERY_MEASURED,
    GPS_FIX,
    GPS_VEL,
    IMU_RAW,
    LIVE,
    MOTOR_STATE,
    REPLAY_BATTERY_POWER,
    REPLAY_SPEED,
    type_map,
)

__all__ = [
    'STAGES',
    'BatteryStage',
    'Emit',
    'GpsSpeedStage',
    'InputStatsStage',
    'MotorStage',
    'Stage',
    'Window',
    'make_stages',
    'replay',
    'write_report',
]

_NS = 1_000_000_000
_RATE_POINTS = 3000  # points per topic in input_rates.png
Emit = Callable[[str, Any, int], None]
"""``emit(topic, msg, log_time_ns)``: publish a derived message (rosbags message or
:class:`~motorace.io.bags.Cdr`)."""


@dataclass(frozen=True, kw_only=True)
class Window:
    """Messages of ``[start_ns, end_ns)``: raw per topic and decoded series per input topic."""

    start_ns: int
    end_ns: int
    raw: dict[str, list[bags.RawMessage]]
    series: dict[str, Any] = field(default_factory=dict)


class Stage(Protocol):
    """What :func:`replay` needs of an analysis stage."""

    name: str
    topics: tuple[str, ...]

    def process(self, window: Window, emit: Emit) -> None:
        """Consume one window (time order), emitting derived messages."""

    def summary(self) -> dict[str, Any]:
        """Section of ``summary.json``."""

    def figures(self, directory: Path) -> list[str]:
        """Write PNGs into ``directory``; return their file names."""


class _Columns:
    """Accumulates per-window arrays and concatenates them once at the end."""

    def __init__(self, *names: str) -> None:
        self._parts: dict[str, list[np.ndarray]] = {n: [] for n in names}

    def add(self, **arrays: np.ndarray) -> None:
        for name, values in arrays.items():
            self._parts[name].append(np.asarray(values))

    def __getitem__(self, name: str) -> np.ndarray:
        parts = self._parts[name]
        return np.concatenate(parts) if parts else np.empty(0)


def _plot(path: Path, title: str, panels: Sequence[tuple[str, Sequence[tuple]]]) -> None:
    """One PNG with stacked panels: (ylabel, [(x_s, y, label), ...])."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(panels), 1, sharex=True, figsize=(10, 2.6 * len(panels)))
    for ax, (ylabel, lines) in zip(np.atleast_1d(axes), panels, strict=True):
        for x, y, label in lines:
            ax.plot(*_break_gaps(np.asarray(x), np.asarray(y, dtype=float)), lw=0.8, label=label)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        if any(label for _, _, label in lines):
            ax.legend(loc='upper right', fontsize=8)
    np.atleast_1d(axes)[-1].set_xlabel('log time [s]')
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _break_gaps(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Insert NaN after intervals over 5x the median so plots do not bridge gaps."""
    if len(x) < 3:
        return x, y
    dt = np.diff(x)
    at = np.flatnonzero(dt > 5 * np.median(dt)) + 1
    return np.insert(x.astype(float), at, np.nan), np.insert(y, at, np.nan)


def _integrate(t_ns: np.ndarray, y: np.ndarray, max_gap_s: float) -> float:
    """Trapezoidal time integral of ``y`` [unit·s], not bridging gaps over ``max_gap_s``."""
    if len(t_ns) < 2:
        return 0.0
    dt = np.diff(t_ns) / _NS
    mean = 0.5 * (y[1:] + y[:-1])
    keep = (dt <= max_gap_s) & np.isfinite(mean)
    return float(np.sum(mean[keep] * dt[keep]))


class InputStatsStage:
    """Counts, rates, gaps, NaN and out-of-order header stamps of the input topics.

    Parameters
    ----------
    dropout_s
        A GPS gap longer than this, or than 5 median intervals if longer, is a dropout.
    """

    name = 'inputs'
    topics = tuple(bags.INPUT_TOPICS)

    def __init__(self, dropout_s: float = 2.0) -> None:
        self.dropout_s = dropout_s
        self._times = {t: _Columns('log', 'stamp') for t in self.topics}
        self._invalid = dict.fromkeys(self.topics, 0)
        self._last_stamp = dict.fromkeys(self.topics, -1)
        self._backwards = dict.fromkeys(self.topics, 0)

    def process(self, window: Window, emit: Emit) -> None:
        """Accumulate times, invalid rows and backward stamps."""
        for topic in self.topics:
            s = window.series.get(topic)
            if s is None or not len(s):
                continue
            self._times[topic].add(log=s.log_time_ns, stamp=s.stamp_ns)
            self._invalid[topic] += int((~s.valid).sum())
            stamps = np.concatenate(([self._last_stamp[topic]], s.stamp_ns))
            self._backwards[topic] += int((np.diff(stamps) < 0).sum())
            self._last_stamp[topic] = int(s.stamp_ns[-1])

    def summary(self) -> dict[str, Any]:
        """Section of summary.json."""
        out: dict[str, Any] = {}
        for topic in self.topics:
            log = self._times[topic]['log']
            stats = bags.timing_stats(log) if len(log) else {'count': 0}
            stats |= {
                'nan_or_invalid': self._invalid[topic],
                'stamp_backwards': self._backwards[topic],
            }
            if topic == GPS_FIX.path and len(log) > 1:
                dt = np.diff(np.sort(log)) / _NS
                drops = dt[dt > max(self.dropout_s, 5 * float(np.median(dt)))]
                stats |= {
                    'dropouts': len(drops),
                    'dropout_total_s': float(drops.sum()),
                    'longest_dropout_s': float(drops.max()) if len(drops) else 0.0,
                }
            out[topic] = stats
        out['missing'] = [t for t in self.topics if not len(self._times[t]['log'])]
        return out

    def figures(self, directory: Path) -> list[str]:
        """Write the PNGs."""
        present = [(t, self._times[t]['log']) for t in self.topics if len(self._times[t]['log'])]
        if not present:
            return []
        panels = []
        for topic, log in present:
            t = np.sort(log)
            dt = np.maximum(np.diff(t) / _NS, 1e-9)
            m = max(len(dt) // _RATE_POINTS, 1)  # longest interval of each run of m
            n = len(dt) // m * m
            if m > 1 and n:
                t, dt = t[1 : n + 1 : m], dt[:n].reshape(-1, m).max(axis=1)
            else:
                t = t[1:]
            panels.append((f'{topic}\n[Hz]', [(t / _NS, 1 / dt, '')]))
        _plot(
            directory / 'input_rates.png',
            'Input message rates (1/interval; the longest of each plotted run)',
            panels,
        )
        return ['input_rates.png']


class GpsSpeedStage:
    """Speed over ground from ``/gps/vel``: emits ``/replay/speed`` (Float64, m/s)."""

    name = 'gps_speed'
    topics = (GPS_VEL.path,)

    def __init__(self) -> None:
        self._cols = _Columns('t', 'v')

    def process(self, window: Window, emit: Emit) -> None:
        """Consume one window."""
        s = window.series.get(GPS_VEL.path)
        if s is None or not len(s):
            return
        t, v = s.log_time_ns[s.valid], s.speed_m_s[s.valid]
        self._cols.add(t=t, v=v)
        for ti, vi in zip(t.tolist(), v.tolist(), strict=True):
            emit(REPLAY_SPEED.path, bags.float64_cdr(vi), ti)

    def summary(self) -> dict[str, Any]:
        """Section of summary.json."""
        t, v = self._cols['t'], self._cols['v']
        if not len(t):
            return {'samples': 0}
        return {
            'samples': len(t),
            'max_speed_m_s': float(v.max()),
            'mean_speed_m_s': float(v.mean()),
            'distance_m': _integrate(t, v, 5.0),
        }

    def figures(self, directory: Path) -> list[str]:
        """Write the PNGs."""
        t, v = self._cols['t'], self._cols['v']
        if not len(t):
            return []
        _plot(
            directory / 'speed.png',
            'Speed over ground (GPS)',
            [('speed [m/s]', [(t / _NS, v, '')])],
        )
        return ['speed.png']


class BatteryStage:
    """Pack power and energy from ``/battery/measured``: emits ``/replay/battery_power``.

    Power is V·(−I) (BatteryState current is negative while discharging), so positive
    while discharging; energy integrates it without bridging gaps over ``max_gap_s``.
    """

    name = 'battery'
    topics = (BATTERY_MEASURED.path,)

    def __init__(self, max_gap_s: float = 2.0) -> None:
        self.max_gap_s = max_gap_s
        self._cols = _Columns('t', 'v', 'i', 'p', 'temp', 'cmin', 'cmax')

    def process(self, window: Window, emit: Emit) -> None:
        """Consume one window."""
        s = window.series.get(BATTERY_MEASURED.path)
        if s is None or not len(s):
            return
        ok = s.valid
        cells = s.cell_voltage_v[ok]
        has = np.isfinite(cells).any(axis=1) if cells.size else np.zeros(len(cells), bool)
        cmin = np.full(len(cells), np.nan)
        cmax = np.full(len(cells), np.nan)
        if has.any():
            cmin[has], cmax[has] = np.nanmin(cells[has], axis=1), np.nanmax(cells[has], axis=1)
        power = s.discharge_power_w[ok]
        self._cols.add(
            t=s.log_time_ns[ok], v=s.voltage_v[ok], i=s.current_a[ok], p=power,
            temp=s.temperature_c[ok], cmin=cmin, cmax=cmax,
        )  # fmt: skip
        for ti, pi in zip(s.log_time_ns[ok].tolist(), power.tolist(), strict=True):
            emit(REPLAY_BATTERY_POWER.path, bags.float64_cdr(pi), ti)

    def summary(self) -> dict[str, Any]:
        """Section of summary.json."""
        c = self._cols
        t = c['t']
        if not len(t):
            return {'samples': 0}

        def finite_max(x: np.ndarray) -> float | None:
            x = x[np.isfinite(x)]
            return float(x.max()) if len(x) else None

        def finite_min(x: np.ndarray) -> float | None:
            x = x[np.isfinite(x)]
            return float(x.min()) if len(x) else None

        return {
            'samples': len(t),
            'energy_wh': _integrate(t, c['p'], self.max_gap_s) / 3600,
            'peak_power_w': finite_max(c['p']),
            'min_voltage_v': finite_min(c['v']),
            'peak_temperature_c': finite_max(c['temp']),
            'min_cell_voltage_v': finite_min(c['cmin']),
        }

    def figures(self, directory: Path) -> list[str]:
        """Write the PNGs."""
        c = self._cols
        t = c['t'] / _NS
        if not len(t):
            return []
        _plot(
            directory / 'battery.png',
            'Battery (measured)',
            [
                ('power out [kW]', [(t, c['p'] / 1e3, '')]),
                ('voltage [V]', [(t, c['v'], 'pack')]),
                ('cell [V]', [(t, c['cmin'], 'min cell'), (t, c['cmax'], 'max cell')]),
                ('temperature [°C]', [(t, c['temp'], 'pack')]),
            ],
        )
        return ['battery.png']


class MotorStage:
    """Motor speed and torque from ``/motor/state`` (first joint)."""

    name = 'motor'
    topics = (MOTOR_STATE.path,)

    def __init__(self) -> None:
        self._cols = _Columns('t', 'w', 'tau')

    def process(self, window: Window, emit: Emit) -> None:
        """Consume one window."""
        s = window.series.get(MOTOR_STATE.path)
        if s is None or not len(s) or not s.velocity.size:
            return
        self._cols.add(t=s.log_time_ns, w=s.velocity[:, 0], tau=s.effort[:, 0])

    def summary(self) -> dict[str, Any]:
        """Section of summary.json."""
        w, tau = self._cols['w'], self._cols['tau']
        if not len(w):
            return {'samples': 0}
        return {
            'samples': len(w),
            'max_speed_rad_s': float(np.nanmax(w)) if np.isfinite(w).any() else None,
            'max_torque_nm': float(np.nanmax(tau)) if np.isfinite(tau).any() else None,
        }

    def figures(self, directory: Path) -> list[str]:
        """Write the PNGs."""
        t = self._cols['t'] / _NS
        if not len(t):
            return []
        _plot(
            directory / 'motor.png',
            'Motor',
            [
                ('speed [rad/s]', [(t, self._cols['w'], '')]),
                ('torque [N·m]', [(t, self._cols['tau'], '')]),
            ],
        )
        return ['motor.png']


STAGES: dict[str, Callable[..., Stage]] = {
    'inputs': InputStatsStage,
    'gps_speed': GpsSpeedStage,
    'battery': BatteryStage,
    'motor': MotorStage,
    **LAP_STAGES,
}
"""Built-in stages by name, in run order; the lap stages take ``(setup, bus)``."""


def make_stages(names: Iterable[str] | None = None, setup: ReplaySetup | None = None) -> list:
    """The named built-in stages (default all) in run order, lap stages on one setup and bus.

    Without a ``setup`` the lap stages only report derived topics the log already holds.
    """
    wanted = list(STAGES) if names is None else list(names)
    unknown = [n for n in wanted if n not in STAGES]
    if unknown:
        raise UsageError(f'unknown stage {unknown[0]!r} (available: {", ".join(STAGES)})')
    bus = Bus()
    return [
        STAGES[n](setup, bus) if n in LAP_STAGES else STAGES[n]() for n in STAGES if n in wanted
    ]


def _progress(total: int, enabled: bool) -> Any:
    from tqdm import tqdm

    class Bar(tqdm):
        monitor_interval = 0  # no monitor thread: a thread would stop the forks of the replay

    return Bar(
        total=total,
        unit='msg',
        unit_scale=True,
        desc='replay',
        disable=not enabled or not sys.stderr.isatty(),
        leave=False,
    )


class _Decoder:
    """Typed series of the wanted input topics of each window; counts what it cannot use."""

    def __init__(self, wanted: set[str], window_ns: int) -> None:
        self.wanted, self.window_ns = wanted, window_ns
        self.undecodable: dict[str, int] = {}
        self.unknown: set[str] = set()
        self.wrong_type: dict[str, str] = {}

    def window(self, start: int, raw: dict[str, list[bags.RawMessage]]) -> Window:
        """The window at ``start`` with the series of its wanted input topics."""
        series = {}
        for topic, msgs in raw.items():
            msgtype = msgs[0].msgtype
            expected = bags.INPUT_TOPICS.get(topic)
            if topic in self.wanted and expected == msgtype:
                series[topic], bad = bags.decode_series(msgtype, msgs)
                if bad:
                    self.undecodable[topic] = self.undecodable.get(topic, 0) + bad
            elif expected is not None and expected != msgtype:
                self.wrong_type[topic] = msgtype
            elif expected is None:
                self.unknown.add(topic)
        return Window(start_ns=start, end_ns=start + self.window_ns, raw=raw, series=series)


def _windows(
    reader: bags.BagReader, window_ns: int
) -> Iterator[tuple[int, dict[str, list[bags.RawMessage]], list[bags.RawMessage]]]:
    """``(start_ns, messages per topic, messages in order)`` of each non-empty window."""
    start, raw, batch = None, {}, []
    for m in reader.raw_messages():
        if start is None:
            start = m.log_time_ns
        elif m.log_time_ns >= start + window_ns:
            yield start, raw, batch
            start += (m.log_time_ns - start) // window_ns * window_ns
            raw, batch = {}, []
        raw.setdefault(m.topic, []).append(m)
        batch.append(m)
    if batch:
        yield start, raw, batch


_Emitted = list[tuple[str, Any, int]]
_REMOTE = (TelemetryStage,)  # the estimators of the lean angle and track position


def _can_fork() -> bool:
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


def _collect(out: _Emitted) -> Emit:
    def emit(topic: str, msg: Any, log_time_ns: int) -> None:
        out.append((topic, msg, log_time_ns))

    return emit


def _finish(stage: Stage, emit: Emit) -> None:
    if hasattr(stage, 'finish'):
        stage.finish(emit)


def _processor(window: Window) -> Callable[[Stage, Emit], None]:
    return lambda stage, emit: stage.process(window, emit)


class _Remote:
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
        self.buses = list({id(stages[i].bus): stages[i].bus for i in remote}.values())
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
    def split(cls, stages: list[Stage], log: Path, window_ns: int, report: Any) -> _Remote | None:
        """Start the worker for the active telemetry stage, or None (none, or no fork)."""
        remote = [i for i, s in enumerate(stages) if isinstance(s, _REMOTE) and s.active]
        return cls(stages, remote, log, window_ns, report) if remote and _can_fork() else None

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

    def step(self, start: int | None) -> dict[int, _Emitted]:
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


class _RemoteStage:
    """What the report needs of a stage run by the worker: its summary and figures."""

    def __init__(self, stage: Stage, i: int, remote: _Remote) -> None:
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
    """The worker of :class:`_Remote`: windows, finish, summaries, then figures."""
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
            emitted: dict[int, _Emitted] = {}
            for i, stage in stages.items():
                call(stage, _collect(out := []))
                raws = (bags.serialized(*e) for e in out)
                emitted[i] = [(r.topic, bags.Cdr(r.msgtype, r.data), r.log_time_ns) for r in raws]
            queue.put(('step', start, emitted, new_records()))

        with bags.BagReader(log) as reader:
            decoder = _Decoder({t for s in stages.values() for t in s.topics}, window_ns)
            for start, raw, _ in _windows(reader, window_ns):
                send(start, _processor(decoder.window(start, raw)))
        send(None, _finish)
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


def replay(
    log: str | Path,
    *,
    out: str | Path | None = None,
    report: str | Path | None = None,
    stages: Iterable[Stage] | None = None,
    window_s: float = 1.0,
    overwrite: bool = False,
    progress: bool = True,
    context: dict[str, Any] | None = None,
    parallel: bool = True,
) -> dict[str, Any]:
    """Run ``stages`` over a bag; write the output bag and report; return the summary.

    Parameters
    ----------
    log
        Input rosbag2 (directory, ``.mcap`` or ``.db3``); may be damaged.
    out
        Output bag with the input messages and the derived topics (``None``: none).
    report
        Report directory (``index.html``, PNGs, ``summary.json``; ``None``: none).
    stages
        Stage instances; default :func:`make_stages` without a setup.
    window_s
        Log-time window handed to the stages at once.
    context
        Extra entries for the summary (vehicle, track, ...).
    parallel
        On a machine with two or more cores, run the telemetry stage in a second process
        (:class:`_Remote`) and draw the report with one process per core; the bag, summary
        and report are the same either way.
    """
    if window_s <= 0:
        raise UsageError(f'window must be > 0 s, got {window_s}')
    stage_list = list(stages) if stages is not None else make_stages()
    window_ns = round(window_s * _NS)
    derived: dict[str, int] = {}
    decoder = _Decoder({t for s in stage_list for t in s.topics}, window_ns)
    with bags.BagReader(log) as reader, contextlib.ExitStack() as outputs:
        _require_messages(reader, decoder.wanted)
        building = None
        if report is not None:  # built in a hidden sibling, renamed when complete
            replacing = atomic.replacing(report, directory=True, marker='index.html')
            building = outputs.enter_context(replacing)
        bus = Bus()
        for stage in stage_list:
            if hasattr(stage, 'start'):
                stage.start(dict(reader.topics), bus)
        remote = _Remote.split(stage_list, Path(log), window_ns, building) if parallel else None
        writer = bags.BagWriter(out, overwrite=overwrite) if out is not None else None

        def run(start: int | None, call: Callable[[Stage, Emit], None]) -> None:
            """One window (or the finish) through every stage; write its derived messages."""
            emitted: list[_Emitted] = [[] for _ in stage_list]
            got = None
            for i, stage in enumerate(stage_list):
                if remote is not None and i in remote.remote:
                    got = remote.step(start) if got is None else got
                    emitted[i] = got[i]
                else:
                    call(stage, _collect(emitted[i]))
            for topic, _, _ in itertools.chain(*emitted):
                derived[topic] = derived.get(topic, 0) + 1
            pending = sorted(itertools.chain(*emitted), key=lambda e: e[2])
            if writer is not None:
                writer.write_many(bags.serialized(*e) for e in pending)

        n = 0
        try:
            bar = _progress(reader.message_count, progress)
            for start, raw, batch in _windows(reader, window_ns):
                if writer is not None:  # the inputs first, then the window's derived topics
                    writer.write_many(batch)
                run(start, _processor(decoder.window(start, raw)))
                n += len(batch)
                bar.update(len(batch))
            run(None, _finish)
            bar.close()
            if remote is not None:
                remote.results()
            if writer is not None:
                writer.close()
        except BaseException:
            if writer is not None:
                writer.abort()
            if remote is not None:
                remote.close()
            raise
        summary: dict[str, Any] = {
            'log': str(log),
            'context': context or {},
            'messages_read': n,
            'duration_s': (reader.end_ns - reader.start_ns) / _NS if n else 0.0,
            'damage': reader.damage,
            'bad_messages': {
                'undecodable': decoder.undecodable,
                'wrong_type': decoder.wrong_type,
            },
            'unknown_topics': sorted(decoder.unknown),
            'derived_topics': derived,
            'out': str(out) if out is not None else None,
        }
        shown = list(stage_list)
        if remote is not None:
            for i in remote.remote:
                shown[i] = _RemoteStage(stage_list[i], i, remote)
        try:
            for stage in shown:
                summary[stage.name] = stage.summary()
            summary['laps'] = lap_table(stage_list)  # from the bus records: the same in both
            inputs = summary.get('inputs', {})
            summary['bad_messages'] |= {
                'nan_or_invalid': {
                    t: s['nan_or_invalid'] for t, s in inputs.items() if isinstance(s, dict)
                },
                'gps_dropouts': inputs.get(GPS_FIX.path, {}).get('dropouts', 0),
            }
            summary |= _verdict(summary)
            summary = _plain(summary)
            if building is not None:
                write_report(building, summary, shown, parallel=parallel, shown_as=report)
        finally:
            if remote is not None:
                remote.close()
    return summary


def _verdict(summary: dict[str, Any]) -> dict[str, Any]:
    """``track_matched``, ``valid``/``violations`` and ``warnings`` of a replay summary.

    Not valid (CLI exit 3): GPS fixes were read but the course matched none of them (every fix
    rejected: a wrong ``--track``). Warnings: laps with input gaps (not ``complete``), and a
    course that rejected more than half of the fixes.
    """
    warnings = [
        f'lap {row["lap"]}: {g["topic"]} gap of {g["duration_s"]:.1f} s from {g["start_s"]:.1f} s '
        'of log time: its figures miss that stretch (complete: false)'
        for row in summary.get('laps', [])
        for g in row.get('gaps', [])
    ]
    tel = summary.get('telemetry') or {}
    fixes = (summary.get('inputs') or {}).get(GPS_FIX.path, {}).get('count', 0)
    rejected = (tel.get('errors') or {}).get('TrackError', 0)
    track = (summary.get('context') or {}).get('track')
    course = f'--track {track}' if track else 'the course'
    violations = []
    if tel.get('source') == 'computed' and fixes and rejected and not tel['progress_messages']:
        violations.append(
            f'{course} matched none of the {fixes} GPS fixes ({rejected} rejected): is it '
            'the course of this log? No lap, energy or plan figures'
        )
    elif fixes and rejected > 0.5 * fixes:
        warnings.append(f'{course}: {rejected} of {fixes} GPS fixes rejected')
    return {
        'track_matched': not violations,
        'valid': not violations,
        'violations': violations,
        'warnings': warnings,
    }


def _require_messages(reader: bags.BagReader, topics: Iterable[str]) -> None:
    """Refuse a bag with nothing to replay: no message, or none of the stages' topics."""
    if not reader.message_count:
        raise BagError(f'{reader.path}: empty bag (no messages): nothing to replay')
    wanted = sorted(set(topics))
    if wanted and not any(reader.counts.get(t) for t in wanted):
        have = ', '.join(sorted(t for t, n in reader.counts.items() if n)) or 'none'
        raise BagError(
            f'{reader.path}: none of the replayed topics ({", ".join(wanted)}) has a message '
            f'(the bag has: {have})'
        )


_DRAWING: list = []  # the stages and directory a drawing process draws from (forked copy)


def _draw(i: int) -> list[str]:
    stages, directory = _DRAWING[0]
    return stages[i].figures(directory)


def _figures(stages: Sequence[Stage], directory: Path, parallel: bool) -> list[list[str]]:
    """Each stage's PNGs, drawn by forked processes (one per core) when ``parallel``."""
    import multiprocessing

    mine = [i for i, s in enumerate(stages) if not isinstance(s, _RemoteStage)]
    names: dict[int, list[str]] = {}
    if parallel and len(mine) > 1 and _can_fork():
        import matplotlib

        matplotlib.use('Agg')
        import matplotlib.pyplot  # loaded once, before the fork

        _DRAWING[:] = [(stages, directory)]
        try:
            cores = len(os.sched_getaffinity(0))
            fork = multiprocessing.get_context('fork')
            with interrupts.forking():
                pool = fork.Pool(min(cores, len(mine)), initializer=interrupts.worker_start)
            with pool:
                names = dict(zip(mine, pool.map(_draw, mine, chunksize=1), strict=True))
        finally:
            _DRAWING.clear()
    return [names[i] if i in names else s.figures(directory) for i, s in enumerate(stages)]


def write_report(
    directory: str | Path,
    summary: dict[str, Any],
    stages: Sequence[Stage],
    *,
    parallel: bool = True,
    shown_as: str | Path | None = None,
) -> Path:
    """Write ``summary.json``, the stages' PNGs and ``index.html`` into ``directory``.

    With ``parallel`` the figures are drawn by one forked process per core. ``shown_as`` is
    the report's final directory when ``directory`` is the temporary it is built in (what
    the summary names); :func:`replay` builds it so, atomically.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    images = [name for names in _figures(stages, directory, parallel) for name in names]
    summary['report'] = {'directory': str(shown_as or directory), 'images': images}
    (directory / 'summary.json').write_text(json.dumps(_plain(summary), indent=2))
    esc = html.escape
    damage = summary.get('damage')
    body = [
        '<!DOCTYPE html>',
        '<html lang="en"><head><meta charset="utf-8">',
        f'<title>motorace replay: {esc(Path(summary["log"]).name)}</title>',
        '<style>body{font-family:sans-serif;margin:2em}img{max-width:100%}'
        'td,th{padding:2px 8px;text-align:right}pre{background:#f4f4f4;padding:1em}'
        '.damage{background:#fdd;padding:1em}</style></head><body>',
        f'<h1>Replay of {esc(summary["log"])}</h1>',
        f'<p>{summary["messages_read"]} messages, {summary["duration_s"]:.1f} s of log.</p>',
    ]
    if damage:
        body.append(f'<p class="damage">Damaged bag, intact part replayed: {esc(damage)}</p>')
    body.append(
        '<h2>Input topics</h2><table><tr><th>topic</th><th>count</th><th>rate Hz</th>'
        '<th>gaps</th><th>NaN/invalid</th><th>stamp backwards</th></tr>'
    )
    for topic, s in summary.get('inputs', {}).items():
        if isinstance(s, dict):
            body.append(
                f'<tr><td>{esc(topic)}</td><td>{s["count"]}</td><td>{s.get("rate_hz")}</td>'
                f'<td>{s.get("gaps", 0)}</td><td>{s["nan_or_invalid"]}</td>'
                f'<td>{s["stamp_backwards"]}</td></tr>'
            )
    body.append('</table>')
    for name in images:
        body.append(
            f'<h2>{esc(name[:-4].replace("_", " "))}</h2><img src="{esc(name)}" alt="{esc(name)}">'
        )
    body.append('<h2>summary.json</h2><pre>')
    body.append(esc(json.dumps(_plain(summary), indent=2)))
    body.append('</pre></body></html>')
    index = directory / 'index.html'
    index.write_text('\n'.join(body), encoding='utf-8')
    return index


def _plain(value: Any) -> Any:
    """JSON-safe copy: numpy scalars to Python, NaN/inf to null."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


LIVE_TOPICS = type_map(LIVE)
"""What the node suite publishes, recorded by :func:`replay_live`."""


def _merge_bags(sources: Sequence[Path], target: Path, overwrite: bool) -> None:
    """Write the messages of ``sources`` into ``target`` in receive-time order."""
    import heapq

    readers = [bags.BagReader(p) for p in sources]
    try:
        with bags.BagWriter(target, overwrite=overwrite) as writer:
            streams = [r.raw_messages() for r in readers]
            for m in heapq.merge(*streams, key=lambda m: m.log_time_ns):
                writer.write_raw(m)
    finally:
        for r in readers:
            r.close()


def replay_live(
    log: str | Path,
    setup: ReplaySetup,
    *,
    rate: float,
    out: str | Path | None = None,
    report: str | Path | None = None,
    stages: Iterable[Stage] | None = None,
    overwrite: bool = False,
    timeout_s: float | None = None,
    **options: Any,
) -> dict[str, Any]:
    """Play ``log`` at ``rate`` × real time through the node suite on sim time; report.

    Starts the pipeline executables (``motorace run``'s set, separate processes, sim time,
    the log's IMU rate) and a ``bag_player`` (``/clock`` = log time), records
    :data:`LIVE_TOPICS` with the recorder of ``motorace rehearse`` (receive time = sim
    time), merges the recording with the input log into ``out`` and replays that with the
    stages reporting the recorded derived topics.
    """
    import shutil
    import subprocess
    import tempfile
    import time

    from motorace.errors import DataError
    from motorace.nodes import PIPELINE
    from motorace.nodes.recorder import recording
    from motorace.processes import spawn, stop_processes

    if not rate > 0:
        raise UsageError(f'rate must be > 0 for a live replay, got {rate}')
    log = Path(log)
    with bags.BagReader(log) as reader:
        duration_s = (reader.end_ns - reader.start_ns) / _NS
        imu = [m.log_time_ns for m in reader.raw_messages([IMU_RAW.path])][:2000]
    imu_hz = bags.timing_stats(np.array(imu)).get('rate_hz') or 400.0
    if out is not None and Path(out).exists() and not overwrite:
        raise UsageError(f'{out}: exists already (use --force)')
    work = Path(tempfile.mkdtemp(prefix='replay-live-'))
    recorded = work / 'derived.mcap'
    merged = Path(out) if out is not None else work / 'merged.mcap'
    s = setup
    params = [
        '--ros-args',
        '-p', f'vehicle:={s.vehicle_key}',
        '-p', f'track:={s.track_key}',
        '-p', 'use_sim_time:=true',
        '-p', f'imu_rate_hz:={float(imu_hz)}',
        '-p', f'strategy:={s.strategy}',
        '-p', f'energy_kwh:={float(s.energy_kwh or 0.0)}',
        '-p', f'initial_soc:={float(s.initial_soc)}',
        '-p', f'initial_cell_temp_c:={float(s.initial_cell_temp_c)}',
    ]  # fmt: skip
    player = [
        '-p', f'bag_path:={log}', '-p', f'rate:={float(rate)}',
        '-p', 'wait_for_subscribers_s:=10.0',
    ]  # fmt: skip
    bindir = Path(sys.executable).parent
    timeout = timeout_s or 3.0 * duration_s / rate + 120.0
    procs: dict[str, subprocess.Popen] = {}
    with recording(recorded, LIVE_TOPICS, name='replay') as recorder:
        try:
            for name in PIPELINE:
                procs[name] = spawn([str(bindir / name), *params])
            player_cmd = [str(bindir / 'bag_player'), *params, *player]
            procs['bag_player'] = spawn(player_cmd)
            end = time.monotonic() + timeout
            while procs['bag_player'].poll() is None and time.monotonic() < end:
                time.sleep(0.2)
            time.sleep(1.0)  # the last derived messages
        finally:
            stop_processes(procs)
    codes = {name: p.returncode for name, p in procs.items()}
    try:
        if not recorder.count:
            raise DataError(f'live replay of {log}: the nodes published nothing (exit {codes})')
        _merge_bags([log, recorded], merged, overwrite=overwrite)
        live = {'log': str(log), 'rate': rate, 'recorded': recorder.count, 'exit_codes': codes}
        context = dict(options.pop('context', None) or {}) | {'live': live}
        stage_list = list(stages) if stages is not None else make_stages(setup=setup)
        return replay(merged, report=report, stages=stage_list, context=context, **options)
    finally:
        shutil.rmtree(work, ignore_errors=True)
