"""What the lap simulator produces: its per-point trace, the pack along it, the result.

:class:`LapTrace` is one lap/battery round of :class:`~motorace.model.lapsim.LapSimulator`
(speeds and forces of the passes, the DC power and the pack simulated to deliver it);
:func:`battery_along_lap` is that pack step; :class:`LapResult` is the run as reported,
with its CSV/JSON writers.
"""

from __future__ import annotations

import csv
import functools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorace.atomic import open_atomic, write_text
from motorace.model.battery import Pack, PackState, SimResult

__all__ = ['LapResult', 'LapTrace', 'Mode', 'battery_along_lap']

Array = NDArray[np.float64]
Mode = Literal['fast', 'full']

_CURRENT_TOL_A = 1e-3  # battery_along_lap: stop when the current changes less than this
_CURRENT_ITER = 20  # ... or after this many rounds


@dataclass(frozen=True, eq=False)
class LapTrace:
    """One lap/battery round: per point (``n``, the last is the finish line) of the run.

    Forces and powers belong to the step leaving each point; ``dt_s`` is that step's
    duration (0 at the finish). ``label`` is the binding constraint of the step as the
    forward pass found it (an index into :data:`~motorace.model.lapsim.LIMIT_LABELS`).
    ``battery`` is the pack simulated delivering ``battery_power_w`` with
    ``pack_current_a``; ``penalty_from`` is the first point of the thesis' penalty (power off)
    or None.
    """

    v_mps: Array
    drive_force_n: Array
    label: NDArray[np.int8]
    battery_power_w: Array
    dt_s: Array
    pack_current_a: Array
    battery: SimResult
    penalty_from: int | None = None


def battery_along_lap(
    pack: Pack,
    state0: PackState,
    power_w: ArrayLike,
    dt_s: ArrayLike,
    *,
    t_air_c: ArrayLike = 25.0,
    speed_mps: ArrayLike = 0.0,
    current_a: ArrayLike | None = None,
    air_density_kgpm3: ArrayLike | None = None,
) -> tuple[SimResult, Array, NDArray[np.bool_]]:
    """Simulate the pack delivering a terminal power profile (each sample held for Δt).

    The current that gives ``P = V I`` at the pack's own terminal voltage is found by a
    fixed point: ``V = E − R I`` is linearised about the last simulation (R = R0 + R_DC,
    the instantaneous resistance) and ``P = E I − R I²`` solved for the smaller root.
    Returns ``(SimResult, current_a, clipped)``; ``clipped`` marks samples beyond the
    pack's ``E²/4R`` (current held at its maximum there). ``current_a`` is a first guess;
    the iteration stops when the current changes less than 1 mA (at most 20 rounds).
    ``t_air_c`` and ``air_density_kgpm3`` are the air the pack is cooled by (scalars or per
    sample; see :meth:`Pack.simulate`).
    """
    p = np.asarray(power_w, dtype=float)
    dt = np.asarray(dt_s, dtype=float)
    par = pack.params
    current = p / pack.nominal_voltage_v if current_a is None else np.asarray(current_a, float)
    run = functools.partial(
        pack.simulate,
        state0,
        dt_s=dt,
        t_air_c=t_air_c,
        speed_mps=speed_mps,
        air_density_kgpm3=air_density_kgpm3,
    )
    guess = None
    for _ in range(_CURRENT_ITER):
        sim = run(current, t_cell_guess_c=guess)
        guess = sim.t_cell_c
        r0 = pack.parameters(sim.t_cell_c, sim.ocv_v)[0]
        r = par.cells_series * r0 / par.cells_parallel + par.r_dc_ohm
        emf = sim.voltage_v + r * current
        disc = emf * emf - 4.0 * r * p
        clipped = disc < 0.0
        new = (emf - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * r)
        change = float(np.max(np.abs(new - current))) if new.size else 0.0
        current = new
        if change < _CURRENT_TOL_A:
            break
    sim = run(current, t_cell_guess_c=guess)
    return sim, current, clipped


def _rounded(value: float | None) -> float | None:
    return None if value is None else round(value, 1)


@dataclass(frozen=True, kw_only=True, eq=False)
class LapResult:
    """Trace of a simulated run: one entry per point, the last point is the finish line.

    Forces, torque and powers belong to the step leaving each point (the finish repeats
    the step before it). ``limit`` names the binding constraint
    (:data:`~motorace.model.lapsim.LIMIT_LABELS`).

    A lap that runs the pack empty (SOC ≤ 0) or the cells over ``cell_temp_limit_c`` without
    the penalty (``enforce_limits``) is **not valid**: its lap time spends energy the pack does
    not have or heat the cells must not take. The trace is not clamped (SOC below 0 is the
    charge the lap would have needed beyond an empty pack, i.e. how far short it falls);
    :attr:`violations` says what was crossed and where, and ``valid`` is False.
    """

    vehicle: str
    track: str
    mode: Mode
    s_m: Array
    t_s: Array
    lap: NDArray[np.int64]
    v_mps: Array
    ax_mps2: Array
    ay_mps2: Array
    roll_rad: Array
    curvature_1pm: Array
    gradient: Array
    drive_force_n: Array
    motor_torque_nm: Array
    motor_speed_rpm: Array
    rear_slip: Array
    battery_power_w: Array
    pack_voltage_v: Array
    pack_current_a: Array
    soc: Array
    t_cell_c: Array
    limit: NDArray[np.str_]
    lap_times_s: tuple[float, ...]
    energy_kwh: float
    final_state: PackState
    soc_empty_at_m: float | None
    over_temperature_at_m: float | None
    penalty_at_m: float | None
    iterations: int = 1
    notes: tuple[str, ...] = field(default=())
    cell_temp_limit_c: float | None = None

    @property
    def violations(self) -> tuple[str, ...]:
        """One line per limit the lap crossed and did not enforce (empty: a valid lap)."""
        if self.penalty_at_m is not None:
            return ()
        out = []
        if self.soc_empty_at_m is not None:
            out.append(
                f'pack empty (SOC 0) at {self.soc_empty_at_m / 1e3:.2f} km, final SOC '
                f'{self.final_soc:.3f}: the lap time spends energy the pack does not have'
            )
        if self.over_temperature_at_m is not None:
            limit = '' if self.cell_temp_limit_c is None else f' {self.cell_temp_limit_c:g} °C'
            out.append(
                f'cell temperature limit{limit} crossed at '
                f'{self.over_temperature_at_m / 1e3:.2f} km (peak {self.max_cell_temp_c:.1f} °C)'
            )
        return tuple(out)

    @property
    def valid(self) -> bool:
        """No limit crossed without the penalty (see :attr:`violations`)."""
        return not self.violations

    @property
    def lap_time_s(self) -> float:
        """Total time from the start to the finish line."""
        return float(self.t_s[-1])

    @property
    def distance_m(self) -> float:
        """Total distance."""
        return float(self.s_m[-1])

    @property
    def max_cell_temp_c(self) -> float:
        """Peak cell temperature."""
        return float(max(self.t_cell_c.max(), self.final_state.t_cell_c))

    @property
    def final_soc(self) -> float:
        """SOC at the finish line."""
        return float(self.final_state.soc)

    def summary(self) -> dict[str, Any]:
        """Scalar results (the ``simulate --json`` object)."""
        labels, counts = np.unique(self.limit, return_counts=True)
        return {
            'valid': self.valid,
            'violations': list(self.violations),
            'vehicle': self.vehicle,
            'track': self.track,
            'mode': self.mode,
            'lap_time_s': round(self.lap_time_s, 3),
            'lap_times_s': [round(t, 3) for t in self.lap_times_s],
            'energy_kwh': round(self.energy_kwh, 4),
            'final_soc': round(self.final_soc, 4),
            'max_cell_temp_c': round(self.max_cell_temp_c, 2),
            'cell_temp_limit_c': self.cell_temp_limit_c,
            'distance_m': round(self.distance_m, 1),
            'points': int(self.s_m.size),
            'max_speed_mps': round(float(self.v_mps.max()), 2),
            'max_battery_power_kw': round(float(self.battery_power_w.max()) / 1e3, 2),
            'min_pack_voltage_v': round(float(self.pack_voltage_v.min()), 1),
            'soc_empty_at_m': _rounded(self.soc_empty_at_m),
            'over_temperature_at_m': _rounded(self.over_temperature_at_m),
            'penalty_at_m': _rounded(self.penalty_at_m),
            'limit_share': {
                str(k): round(int(c) / self.limit.size, 4)
                for k, c in zip(labels, counts, strict=True)
            },
            'iterations': self.iterations,
            'notes': list(self.notes),
        }

    _COLUMNS = (
        's_m',
        't_s',
        'lap',
        'v_mps',
        'ax_mps2',
        'ay_mps2',
        'roll_rad',
        'curvature_1pm',
        'gradient',
        'drive_force_n',
        'motor_torque_nm',
        'motor_speed_rpm',
        'rear_slip',
        'battery_power_w',
        'pack_voltage_v',
        'pack_current_a',
        'soc',
        't_cell_c',
    )

    def arrays(self) -> dict[str, np.ndarray]:
        """The per-point columns by name (CSV order), plus ``limit``."""
        cols = {name: getattr(self, name) for name in self._COLUMNS}
        cols['limit'] = self.limit
        return cols

    def to_csv(self, path: str | Path) -> None:
        """Write the trace, one row per point, with a header."""
        cols = self.arrays()
        names = list(cols)
        numeric = np.column_stack([cols[n] for n in names[:-1]])
        with open_atomic(path, 'w', newline='', encoding='utf-8') as fh:
            writer = csv.writer(fh)
            writer.writerow(names)
            for row, label in zip(numeric, cols['limit'], strict=True):
                writer.writerow([f'{x:.6g}' for x in row] + [label])

    def to_json(self, path: str | Path) -> None:
        """Write the summary and every column as JSON lists."""
        data = self.summary()
        data['trace'] = {k: v.tolist() for k, v in self.arrays().items()}
        write_text(path, json.dumps(data))
