"""The battery state stage: the battery EKF of the battery node, and the measured energy."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import numpy as np

from motorace.errors import MotoraceError
from motorace.estimation.live import BatteryCore
from motorace.io import bags
from motorace.replay.stages.lap import (
    GAP_MIN_S,
    Bus,
    Decimator,
    LapStage,
    ReplaySetup,
    plot,
    record_columns,
)
from motorace.replay.stages.limits import LimitCheck, LimitLine, check_limit
from motorace.replay.windows import Emit, Window
from motorace.topics import BATTERY_MEASURED, BATTERY_STATE
from motorace.units import NS_PER_S

__all__ = ['BatteryStateStage']

BAT, STATE = BATTERY_MEASURED.path, BATTERY_STATE.path


class BatteryStateStage(LapStage):
    """Battery EKF: SOC ± 2σ, cell temperature ± 2σ, energy remaining; energy per lap.

    Emits ``/battery/state`` per (block-mean) measurement; publishes ``battery`` records.
    """

    name = 'battery_state'
    topics = (BAT,)
    output = STATE

    def __init__(self, setup: ReplaySetup | None = None, bus: Bus | None = None) -> None:
        super().__init__(setup, bus)
        s = self.setup
        self.core = BatteryCore(
            s.vehicle, air_temp_c=s.air_temp_c, initial_soc=s.battery_initial_soc
        )
        self._dec = Decimator(s.battery_rate_hz)
        self._energy: list[np.ndarray] = []  # (t_s, cumulative discharge energy Wh) columns
        self._e_total = 0.0
        self._last_p: tuple[float, float] | None = None
        self._measured_temp: list[np.ndarray] = []
        self._valid_t: list[np.ndarray] = []  # log times [s] of the valid measurements
        self._last_ns = -1

    def _accumulate_energy(self, s: bags.BatterySeries) -> None:
        ok = s.valid
        t = s.log_time_ns[ok] / NS_PER_S
        p = s.discharge_power_w[ok]
        self._valid_t.append(t)
        if self._last_p is not None:
            t, p = np.r_[self._last_p[0], t], np.r_[self._last_p[1], p]
        if len(t) >= 2:
            dt = np.diff(t)
            inc = np.where(dt <= GAP_MIN_S, 0.5 * (p[1:] + p[:-1]) * dt, 0.0) / 3600.0
            e = self._e_total + np.cumsum(inc)
            self._energy.append(np.column_stack([t[1:], e]))
            self._e_total = float(e[-1])
        if len(t):
            self._last_p = (float(t[-1]), float(p[-1]))
        self._measured_temp.append(np.column_stack([s.log_time_ns / NS_PER_S, s.temperature_c]))

    def process(self, window: Window, emit: Emit) -> None:
        """The measured energy in both modes, then the recorded or computed pack state."""
        s = window.series.get(BAT)
        if self.active and s is not None and len(s):
            self._accumulate_energy(s)
        super().process(window, emit)

    def _process_recorded(self, window: Any) -> None:
        """Decode ``/battery/state`` onto the bus."""
        raws = window.raw.get(STATE, [])
        if raws:
            st = cast(bags.BatterySeries, bags.decode_series(bags.BATTERY, raws)[0])
            for t, soc, temp in zip(
                st.stamp_ns.tolist(),
                st.percentage.tolist(),
                st.temperature_c.tolist(),
                strict=True,
            ):
                self.bus.publish('battery', t, {'soc': soc, 'cell_temp_c': temp})

    def _compute(self, window: Any, emit: Callable) -> None:
        """Battery EKF over the window's pack measurements."""
        s = window.series.get(BAT)
        if s is None or not len(s):
            return
        self._run(
            self._dec.push(
                s.stamp_ns[s.valid],
                s.voltage_v[s.valid],
                -s.current_a[s.valid],
                s.temperature_c[s.valid],
            ),
            emit,
        )

    def _run(self, cols: tuple, emit: Callable) -> None:
        progress = self.bus.all('progress')
        for t_ns, v, i, temp in zip(*(c.tolist() for c in cols), strict=True):
            if t_ns <= self._last_ns or not v > 0:
                self._error('out_of_order' if t_ns <= self._last_ns else 'malformed')
                continue
            self._last_ns = t_ns
            if progress:
                self.core.speed_mps = max(progress[-1][1]['speed_mps'], 0.0)
            try:
                est = self.core.measured(t_ns, v, i, temp)
            except MotoraceError as exc:  # gated, as the node counts it
                self._error(getattr(exc, 'reason', type(exc).__name__))
                continue
            if est is None:  # the EKF re-initialises (core.faults)
                continue
            self.bus.publish('battery', t_ns, est)
            emit(STATE, bags.state_cdr(t_ns, (v, -i), est, self.core.capacity_ah), t_ns)
            self.emitted += 1

    def finish(self, emit: Callable) -> None:
        """Flush the open measurement bin."""
        if self.computing:
            e = np.empty(0)
            self._run(self._dec.push(np.empty(0, np.int64), e, e, e, final=True), emit)

    def energy_between(self, t0_s: float, t1_s: float) -> float:
        """Measured discharge energy [kWh] between two log times."""
        if not self._energy:
            return math.nan
        e = np.concatenate(self._energy)
        return float(np.interp(t1_s, e[:, 0], e[:, 1]) - np.interp(t0_s, e[:, 0], e[:, 1])) / 1e3

    def measured_times_s(self) -> np.ndarray:
        """Log times [s] of the valid ``/battery/measured`` samples (energy, temperature)."""
        return np.concatenate(self._valid_t) if self._valid_t else np.empty(0)

    def peak_measured_c(self, t0_s: float = -math.inf, t1_s: float = math.inf) -> float | None:
        """Hottest measured pack temperature between two log times."""
        if not self._measured_temp:
            return None
        m = np.concatenate(self._measured_temp)
        sel = m[(m[:, 0] >= t0_s) & (m[:, 0] <= t1_s), 1]
        sel = sel[np.isfinite(sel)]
        return float(sel.max()) if len(sel) else None

    def limit_checks(self) -> dict[str, LimitCheck]:
        """The cell temperature estimate against the vehicle's limit, the SOC against the reserve.

        ``{'cell_temp_c': ..., 'soc': ...}`` (empty before the first estimate); the points are
        placed on the course by the telemetry's progress records.
        """
        rows = self.bus.all('battery')
        if not rows:
            return {}
        t, soc, temp = record_columns(rows, 'soc', 'cell_temp_c')
        progress = self.bus.all('progress')
        t_max = self.setup.vehicle.battery.max_cell_temperature_c
        return {
            'cell_temp_c': check_limit(t, temp, t_max, maximum=True, progress=progress),
            'soc': check_limit(t, soc, self.setup.reserve_soc, maximum=False, progress=progress),
        }

    def summary(self) -> dict[str, Any]:
        """Section of summary.json."""
        rows = self.bus.all('battery')
        out: dict[str, Any] = {
            'source': self.source,
            'estimates': len(rows),
            'energy_used_kwh': self._e_total / 1e3,
            'peak_measured_temp_c': self.peak_measured_c(),
            'errors': self.errors,
            'filter_resets': dict(self.core.faults.counts),
        }
        if rows:
            temp = record_columns(rows, 'cell_temp_c')[1]
            last = rows[-1][1]
            out |= {
                'final_soc': last['soc'],
                'final_soc_std': last.get('soc_std'),
                'peak_cell_temp_c': float(np.nanmax(temp)),
                'energy_remaining_wh': last.get('energy_remaining_wh'),
                'voltage_updates': dict(self.core.voltage_status),
                'limits': {k: c.summary() for k, c in self.limit_checks().items()},
            }
        return out

    def figures(self, directory: Path) -> list[str]:
        """``soc_temperature.png``: SOC and cell temperature ± 2σ, measured temperature.

        The SOC panel draws the reserve, the temperature panel the cell temperature limit,
        each with its first crossing and worst sample marked (:meth:`limit_checks`).
        """
        rows = self.bus.all('battery')
        if not rows:
            return []
        t, soc, s_std, temp, t_std = record_columns(
            rows, 'soc', 'soc_std', 'cell_temp_c', 'cell_temp_std_c'
        )
        soc_band = (
            None if np.isnan(s_std).all() else (100 * (soc - 2 * s_std), 100 * (soc + 2 * s_std))
        )
        t_band = None if np.isnan(t_std).all() else (temp - 2 * t_std, temp + 2 * t_std)
        temp_lines = [(t, temp, 'cell (estimate ± 2σ)', t_band)]
        if self._measured_temp:  # under the estimate
            m = np.concatenate(self._measured_temp)
            temp_lines.insert(0, (m[:, 0], m[:, 1], 'pack sensor', None))
        checks = self.limit_checks()
        plot(
            directory / 'soc_temperature.png',
            'Battery state estimate',
            'log time [s]',
            [
                (
                    'SOC [%]',
                    [(t, 100 * soc, 'SOC (estimate ± 2σ)', soc_band)],
                    [LimitLine(check=checks['soc'], name='reserve', unit='%', scale=100.0)],
                ),
                (
                    'temperature [°C]',
                    temp_lines,
                    [LimitLine(check=checks['cell_temp_c'], name='cell limit', unit='°C')],
                ),
            ],
        )
        return ['soc_temperature.png']
