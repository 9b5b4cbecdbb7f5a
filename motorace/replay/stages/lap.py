"""What the lap stages share: their setup, the record bus, the base class, block means, plots."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from motorace.errors import UsageError
from motorace.io import bags
from motorace.model.track import Track
from motorace.model.vehicle import Vehicle
from motorace.replay.stages.limits import draw_limit
from motorace.replay.windows import Emit, Window
from motorace.units import NS_PER_S

__all__ = [
    'GAP_MIN_S',
    'GAP_PERIODS',
    'Bus',
    'Decimator',
    'LapStage',
    'ReplaySetup',
    'labelled',
    'lap_of',
    'plot',
    'record_columns',
]

GAP_PERIODS, GAP_MIN_S = 5.0, 2.0
"""An interval of an input longer than 5 nominal periods (its median interval) and 2 s is a gap
(the GPS dropout of the input statistics; the measured energy does not bridge it)."""


@dataclass(frozen=True, kw_only=True)
class ReplaySetup:
    """What the lap stages need: bike, course, start state, planner settings, offline rates.

    Parameters
    ----------
    vehicle, track
        Loaded vehicle and course; ``vehicle_key``/``track_key`` name them in files.
    derived
        ``'auto'``: report a derived topic the log already holds, else compute it;
        ``'compute'`` or ``'recorded'`` force one.
    roll_rate_hz, battery_rate_hz, prediction_every_m
        Offline rates (:mod:`motorace.replay.stages`).
    strategy, energy_kwh, power_limit_w, initial_soc, initial_cell_temp_c
        Start-up plan (:func:`~motorace.strategy.strategies.make_plan`), as the planner node.
    soc_tolerance, temperature_tolerance_c, min_replan_interval_s
        Re-plan policy (:class:`~motorace.strategy.live.ReplanPolicy`, log time).
    battery_initial_soc, air_temp_c, motor_joint
        Battery EKF start (< 0: from the first voltage at its current), ambient air, JointState
        motor name.
    plan_cache
        Directory of pickled start-up plans (``None``: plan every run).
    reserve_soc
        SOC the race keeps back (the report's reserve line; the cell temperature line is the
        vehicle's ``battery.max_cell_temperature_c``).
    """

    vehicle: Vehicle
    track: Track
    vehicle_key: str = 'tt2018'
    track_key: str = 'isle_of_man_tt'
    derived: str = 'auto'
    roll_rate_hz: float = 10.0
    battery_rate_hz: float = 5.0
    prediction_every_m: float = 5000.0
    strategy: str = 'energy'
    energy_kwh: float | None = None
    power_limit_w: float | str | None = 'default'
    initial_soc: float = 1.0
    initial_cell_temp_c: float = 25.0
    soc_tolerance: float = 0.01
    temperature_tolerance_c: float = 2.0
    min_replan_interval_s: float = 2.0
    battery_initial_soc: float = -1.0
    air_temp_c: float = 25.0
    motor_joint: str = 'motor'
    plan_cache: Path | None = None
    reserve_soc: float = 0.0

    def __post_init__(self) -> None:
        if self.derived not in ('auto', 'compute', 'recorded'):
            raise UsageError(f'derived must be auto, compute or recorded, got {self.derived!r}')
        for name in ('roll_rate_hz', 'battery_rate_hz', 'prediction_every_m'):
            if not getattr(self, name) > 0:
                raise UsageError(f'{name} must be > 0, got {getattr(self, name)}')
        if not 0.0 <= self.reserve_soc < 1.0:
            raise UsageError(f'reserve_soc must be in [0, 1), got {self.reserve_soc}')

    @classmethod
    def load(
        cls, vehicle: str = 'tt2018', track: str = 'isle_of_man_tt', **options: Any
    ) -> ReplaySetup:
        """Load the vehicle (name or YAML) and the course (name or file)."""
        from motorace.io.params import load_vehicle
        from motorace.io.tracks import load_track

        return cls(
            vehicle=load_vehicle(vehicle),
            track=load_track(track),
            vehicle_key=vehicle,
            track_key=track,
            **options,
        )


class Bus:
    """Plain records ``(t_ns, fields)`` per topic, read by later stages in time order."""

    def __init__(self) -> None:
        self.records: dict[str, list[tuple[int, Any]]] = {}
        self._read: dict[tuple[str, int], int] = {}
        self.lap_rows: Callable[[], list[dict[str, Any]]] = list
        """The laps so far (set by the telemetry stage)."""

    def publish(self, topic: str, t_ns: int, fields: Any) -> None:
        """Add one record."""
        self.records.setdefault(topic, []).append((int(t_ns), fields))

    def new(self, topic: str, reader: object) -> list[tuple[int, Any]]:
        """Records of ``topic`` that ``reader`` has not seen yet."""
        rows = self.records.get(topic, [])
        key = (topic, id(reader))
        start = self._read.get(key, 0)
        self._read[key] = len(rows)
        return rows[start:]

    def all(self, topic: str) -> list[tuple[int, Any]]:
        """Every record of ``topic``."""
        return self.records.get(topic, [])


class Decimator:
    """Means of samples over fixed time bins; the last (open) bin waits for more samples."""

    def __init__(self, rate_hz: float) -> None:
        self.bin_ns = round(NS_PER_S / rate_hz)
        self._held: tuple[np.ndarray, ...] | None = None

    def push(self, t_ns: np.ndarray, *columns: np.ndarray, final: bool = False) -> tuple:
        """Bin means ``(t_ns, *columns)`` of the bins closed by these samples."""
        arrays = (np.asarray(t_ns, dtype=np.int64), *(np.asarray(c, float) for c in columns))
        if self._held is not None:
            arrays = tuple(np.concatenate([h, a]) for h, a in zip(self._held, arrays, strict=True))
        t = arrays[0]
        if not len(t):
            return arrays
        b = t // self.bin_ns
        cut = len(t) if final else int(np.searchsorted(b, b[-1]))
        self._held = tuple(a[cut:] for a in arrays)
        if cut == 0:
            return tuple(a[:0] for a in arrays)
        starts = np.flatnonzero(np.r_[True, np.diff(b[:cut]) != 0])
        counts = np.diff(np.r_[starts, cut])
        out = [np.add.reduceat(t[:cut].astype(float), starts) / counts]
        for a in arrays[1:]:
            c = counts.reshape((-1,) + (1,) * (a.ndim - 1))
            out.append(np.add.reduceat(a[:cut], starts, axis=0) / c)
        out[0] = np.round(out[0]).astype(np.int64)
        return tuple(out)


def _recorded(setup: ReplaySetup, topics: dict[str, str], topic: str) -> bool:
    return setup.derived == 'recorded' or (setup.derived == 'auto' and topic in topics)


def labelled(raw: bags.RawMessage) -> dict[str, float] | None:
    """``{label: value}`` of a labelled Float64MultiArray; None if it does not parse."""
    try:
        msg = raw.decode()
    except Exception:  # a corrupt derived message is skipped (counted by the caller)
        return None
    labels = [s.strip() for s in msg.layout.dim[0].label.split(',')] if msg.layout.dim else []
    if len(labels) != len(msg.data):
        return None
    return dict(zip(labels, (float(v) for v in msg.data), strict=True))


def plot(path: Path, title: str, xlabel: str, panels: Sequence[tuple]) -> None:
    """Stacked panels ``(ylabel, [(x, y, label, band or None), ...][, [LimitLine, ...]])``.

    band = (lo, hi); a :class:`~motorace.replay.stages.limits.LimitLine` draws its limit and
    marks its first crossing and worst sample.
    """
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(panels), 1, sharex=True, figsize=(10, 2.6 * len(panels)))
    for ax, (ylabel, lines, *limits) in zip(np.atleast_1d(axes), panels, strict=True):
        for x, y, label, band in lines:
            (line,) = ax.plot(x, y, lw=0.8, label=label)
            if band is not None:
                ax.fill_between(x, band[0], band[1], color=line.get_color(), alpha=0.25, lw=0)
        for limit in limits[0] if limits else ():
            draw_limit(ax, limit)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        if limits and limits[0]:  # the side the series starts away from its limit
            ax.legend(loc='upper left' if limits[0][0].check.maximum else 'lower left', fontsize=8)
        elif any(label for _, _, label, _ in lines):
            ax.legend(loc='upper right', fontsize=8)
    np.atleast_1d(axes)[-1].set_xlabel(xlabel)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def record_columns(records: list[tuple[int, dict]], *keys: str) -> tuple[np.ndarray, ...]:
    """Columns ``(t_s, key1, ...)`` of bus records."""
    t = np.array([r[0] for r in records], dtype=float) / NS_PER_S
    return (t, *(np.array([r[1].get(k, math.nan) for r in records], dtype=float) for k in keys))


def lap_of(records: list[tuple[int, dict]]) -> np.ndarray:
    """The ``lap`` field of bus records."""
    return np.array([r[1]['lap'] for r in records], dtype=float)


class LapStage:
    """Common parts: setup, bus, the derived topic that decides computed vs recorded."""

    name = ''
    topics: tuple[str, ...] = ()
    output = ''

    def __init__(self, setup: ReplaySetup | None = None, bus: Bus | None = None) -> None:
        self.explicit = setup is not None
        self.setup = setup or _default_setup()
        self.bus: Bus = bus if bus is not None else Bus()
        self._own_bus = bus is None  # replaced by the replay's shared bus at the start
        self.recorded = False
        self.active = True
        self.emitted = 0
        self.errors: dict[str, int] = {}

    def start(self, topics: dict[str, str], bus: Bus) -> None:
        """Before the first window: the log's topics and the shared bus (if none was given).

        A derived topic the log holds is reported; a stage made without a setup computes
        nothing (it only reports what was recorded).
        """
        if self._own_bus:
            self.bus, self._own_bus = bus, False
        self.recorded = _recorded(self.setup, topics, self.output)
        self.active = self.recorded or self.explicit

    @property
    def source(self) -> str:
        """``'recorded'``, ``'computed'`` or ``'off'`` (no setup and nothing recorded)."""
        return 'recorded' if self.recorded else 'computed' if self.active else 'off'

    @property
    def computing(self) -> bool:
        """Whether this stage computes its topic (active, and the log does not hold it)."""
        return self.active and not self.recorded

    def process(self, window: Window, emit: Emit) -> None:
        """One window: decode the recorded derived topic, or compute it."""
        if self.recorded:
            self._process_recorded(window)
        elif self.active:
            self._compute(window, emit)

    def _process_recorded(self, window: Any) -> None:
        raise NotImplementedError

    def _compute(self, window: Any, emit: Callable) -> None:
        raise NotImplementedError

    def _error(self, what: str) -> None:
        self.errors[what] = self.errors.get(what, 0) + 1


_DEFAULT: list[ReplaySetup] = []


def _default_setup() -> ReplaySetup:
    """tt2018 on the TT course (a stage made without a setup)."""
    if not _DEFAULT:
        _DEFAULT.append(ReplaySetup.load())
    return _DEFAULT[0]
