"""The stages of the measured inputs: input statistics, speed from GPS, battery power, motor."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from motorace.io import bags
from motorace.replay.windows import Emit, Window
from motorace.topics import (
    BATTERY_MEASURED,
    GPS_FIX,
    GPS_VEL,
    MOTOR_STATE,
    REPLAY_BATTERY_POWER,
    REPLAY_SPEED,
)
from motorace.units import NS_PER_S

__all__ = ['BatteryStage', 'GpsSpeedStage', 'InputStatsStage', 'MotorStage']

_RATE_POINTS = 3000  # points per topic in input_rates.png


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
    dt = np.diff(t_ns) / NS_PER_S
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
                dt = np.diff(np.sort(log)) / NS_PER_S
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
            dt = np.maximum(np.diff(t) / NS_PER_S, 1e-9)
            m = max(len(dt) // _RATE_POINTS, 1)  # longest interval of each run of m
            n = len(dt) // m * m
            if m > 1 and n:
                t, dt = t[1 : n + 1 : m], dt[:n].reshape(-1, m).max(axis=1)
            else:
                t = t[1:]
            panels.append((f'{topic}\n[Hz]', [(t / NS_PER_S, 1 / dt, '')]))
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
            [('speed [m/s]', [(t / NS_PER_S, v, '')])],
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
        t = c['t'] / NS_PER_S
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
        t = self._cols['t'] / NS_PER_S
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
