"""``motorace simulate``: a quasi-steady lap of a vehicle on a course, battery in full."""

from __future__ import annotations

import argparse
import csv
from pathlib import Path
from typing import TYPE_CHECKING, Any

from motorace.commands._args import (
    CELL_TEMP_C,
    SOC,
    add_conditions,
    add_rider,
    conditions_of,
    integer,
    number,
)
from motorace.commands._figures import pyplot, save_figure
from motorace.commands.track import add_track_arguments, track_from_args

if TYPE_CHECKING:
    import numpy as np

NAME = 'simulate'
HELP = 'simulate laps: time, energy, SOC and cell temperature (QSS, thesis ch. 6)'

__all__ = ['HELP', 'NAME', 'add_arguments', 'load_limits', 'render', 'run']

_LIMIT_COLUMNS = {'torque_nm': 'torque_limit_nm', 'speed_mps': 'speed_limit_mps'}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``motorace simulate``."""
    parser.add_argument('--vehicle', required=True, help='shipped name (tt2018) or YAML path')
    add_track_arguments(parser)
    parser.add_argument(
        '--laps', type=integer(ge=1, le=1000), default=1, help='laps of a closed course'
    )
    parser.add_argument(
        '--torque-limits',
        metavar='FILE',
        help='the limits YAML of `motorace plan --out` (per straight, applied every lap, with '
        'its power cap), or a CSV with s_m and torque_nm and/or speed_mps (each row holds '
        'from its s_m to the next; s_m runs over all laps)',
    )
    parser.add_argument('--fast', action='store_true', help='nominal-voltage drive map')
    parser.add_argument(
        '--enforce-limits',
        action='store_true',
        help='pack empty or over temperature: power off and coast (default: only report)',
    )
    parser.add_argument(
        '--start-speed', type=number(ge=0.0, lt=100.0), help='m/s (default: flying / standing)'
    )
    parser.add_argument('--soc', type=SOC, default=1.0, help='initial SOC (0–1)')
    parser.add_argument('--cell-temp', type=CELL_TEMP_C, default=25.0, help='initial cell °C')
    add_conditions(parser)
    add_rider(parser)
    parser.add_argument('--out', metavar='FILE', help='write the trace (.csv or .json)')
    parser.add_argument('--plot', metavar='PNG', help='speed/torque/SOC/temperature plot + map')


def load_limits(path: str | Path, s_m: np.ndarray) -> dict[str, np.ndarray]:
    """Per-point limits from a CSV of ``s_m`` and ``torque_nm``/``speed_mps`` columns.

    Each row's value holds from its ``s_m`` up to the next row's; points before the
    first row are unlimited. Empty cells mean no limit. Returns LapOptions keywords.
    """
    import numpy as np

    from motorace.errors import DataError

    path = Path(path)
    try:
        with path.open(newline='', encoding='utf-8') as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        raise DataError(f'{path}: cannot read: {exc.strerror or exc}') from exc
    if not rows or 's_m' not in rows[0]:
        raise DataError(f'{path}: needs a header with s_m and torque_nm and/or speed_mps')
    present = [c for c in _LIMIT_COLUMNS if c in rows[0]]
    if not present:
        raise DataError(f'{path}: no torque_nm or speed_mps column')

    def number(text: str | None, line: int, column: str) -> float:
        if text is None or not text.strip():
            return np.inf
        try:
            value = float(text)
        except ValueError as exc:
            raise DataError(f'{path}: line {line}: {column} {text!r} is not a number') from exc
        if not value >= 0.0:
            raise DataError(f'{path}: line {line}: {column} must be >= 0, got {value}')
        return value

    s_rows = np.array([number(r['s_m'], i + 2, 's_m') for i, r in enumerate(rows)])
    if np.any(np.diff(s_rows) <= 0.0) or not np.all(np.isfinite(s_rows)):
        raise DataError(f'{path}: s_m must be finite and strictly increasing')
    idx = np.searchsorted(s_rows, s_m, side='right') - 1
    out = {}
    for column in present:
        values = np.array([number(r[column], i + 2, column) for i, r in enumerate(rows)])
        out[_LIMIT_COLUMNS[column]] = np.where(idx >= 0, values[np.maximum(idx, 0)], np.inf)
    return out


def plan_limits(
    path: str | Path, vehicle: Any, track: Any, laps: int
) -> tuple[Any, dict[str, np.ndarray], Any]:
    """The planner's limits file applied as the planner simulates it.

    Returns the vehicle with the plan's global power cap folded into its demand map, the
    per-point torque/speed caps (LapOptions keywords), repeated for every lap, and the plan
    (:class:`~motorace.strategy.limits.Limits`: its ``feasible`` flag).
    """
    import numpy as np

    from motorace.strategy.limits import power_capped, read_limits

    plan = read_limits(path)
    torque, speed = plan.arrays(track.s_m)
    caps = {'torque_limit_nm': np.tile(torque, laps), 'speed_limit_mps': np.tile(speed, laps)}
    return power_capped(vehicle, plan.power_limit_w), caps, plan


def _crossings(result: Any) -> list[tuple[float, str, str]]:
    """``(s_m, label, colour)`` of each limit the lap crossed (pack empty, over temperature)."""
    marks = []
    if result.soc_empty_at_m is not None:
        marks.append((result.soc_empty_at_m, 'pack empty', 'C3'))
    if result.over_temperature_at_m is not None:
        marks.append((result.over_temperature_at_m, 'over temperature', 'C1'))
    return marks


def _plot(result: Any, track: Any, path: str) -> None:
    import numpy as np

    plt = pyplot()
    fig = plt.figure(figsize=(12, 9))
    grid = fig.add_gridspec(4, 2, width_ratios=[2, 1])
    s_km = result.s_m / 1e3
    panels = [
        (result.v_mps * 3.6, 'speed [km/h]', None),
        (result.motor_torque_nm, 'motor torque [N·m]', None),
        (result.soc * 100.0, 'SOC [%]', (0.0, 'empty (SOC floor) {:g} %')),
        (
            result.t_cell_c,
            'cell temperature [°C]',
            (result.cell_temp_limit_c, 'cell limit {:g} °C'),
        ),
    ]
    marks = _crossings(result)
    for row, (values, label, floor) in enumerate(panels):
        ax = fig.add_subplot(grid[row, 0])
        ax.plot(s_km, values, lw=0.7)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if floor is not None and floor[0] is not None:
            ax.axhline(floor[0], color='C3', lw=0.8, ls='--', label=floor[1].format(floor[0]))
            ax.legend(loc='lower left', fontsize=8)
        for s_m, text, colour in marks:
            ax.axvline(s_m / 1e3, color=colour, lw=1.0)
            if row == 0:
                ax.annotate(
                    f'{text} {s_m / 1e3:.2f} km',
                    (s_m / 1e3, ax.get_ylim()[1]),
                    color=colour,
                    fontsize=8,
                    ha='right',
                    va='top',
                    rotation=90,
                    bbox={'fc': 'white', 'ec': 'none', 'alpha': 0.8},
                )
        if row == 3:
            ax.set_xlabel('distance [km]')
    ax_map = fig.add_subplot(grid[:, 1])
    n = track.n_points
    points = ax_map.scatter(
        track.east_m / 1e3, track.north_m / 1e3, c=result.v_mps[:n] * 3.6, s=2, cmap='viridis'
    )
    for s_m, text, colour in marks:
        i = int(np.searchsorted(track.s_m, s_m % track.length_m)) % n
        ax_map.plot(
            track.east_m[i] / 1e3,
            track.north_m[i] / 1e3,
            'X',
            color=colour,
            ms=12,
            mec='k',
            label=f'{text} at {s_m / 1e3:.2f} km',
        )
    if marks:
        ax_map.legend(loc='best', fontsize=8)
    fig.colorbar(points, ax=ax_map, label='speed, lap 1 [km/h]', shrink=0.6)
    ax_map.set(aspect='equal', xlabel='east [km]', ylabel='north [km]')
    verdict = '' if result.valid else '\nINVALID LAP: ' + '; '.join(t for _, t, _ in marks)
    fig.suptitle(
        f'{result.vehicle} on {result.track}: {result.lap_time_s:.1f} s, '
        f'{result.energy_kwh:.2f} kWh ({result.mode} mode){verdict}',
        color='k' if result.valid else 'C3',
    )
    save_figure(fig, path)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Load vehicle and course, simulate, write the outputs, return the summary."""
    import numpy as np

    from motorace.errors import UsageError
    from motorace.io.params import load_vehicle
    from motorace.model.lapsim import LapOptions, LapSimulator

    vehicle = load_vehicle(args.vehicle, args.rider)
    track = track_from_args(args)
    if args.out and Path(args.out).suffix.lower() not in ('.csv', '.json'):
        raise UsageError(f'--out {args.out}: use a .csv or .json file name')
    limits: dict[str, np.ndarray] = {}
    warnings = []
    if args.torque_limits and Path(args.torque_limits).suffix.lower() in ('.yaml', '.yml'):
        vehicle, limits, plan = plan_limits(args.torque_limits, vehicle, track, args.laps)
        warnings = [
            f'{args.torque_limits}: the plan is marked infeasible ({v}): simulated as written'
            for v in (plan.violations or ('feasible: false',))
            if not plan.feasible
        ]
    elif args.torque_limits:
        s_run = np.arange(track.n_points * args.laps) * float(track.ds_m[0])
        limits = load_limits(args.torque_limits, s_run)
    options = LapOptions(
        mode='fast' if args.fast else 'full',
        laps=args.laps,
        start_speed_mps=args.start_speed,
        enforce_limits=args.enforce_limits,
        initial_soc=args.soc,
        initial_cell_temp_c=args.cell_temp,
        conditions=conditions_of(args),
        torque_limit_nm=limits.get('torque_limit_nm'),
        speed_limit_mps=limits.get('speed_limit_mps'),
    )
    result = LapSimulator(vehicle).simulate(track, options)
    summary = result.summary()
    if warnings:
        summary['warnings'] = warnings
    if args.out:
        if Path(args.out).suffix.lower() == '.json':
            result.to_json(args.out)
        else:
            result.to_csv(args.out)
        summary['out'] = args.out
    if args.plot:
        _plot(result, track, args.plot)
        summary['plot'] = args.plot
    return summary


def render(result: dict[str, Any]) -> str:
    """Human summary of a run."""
    laps = ', '.join(f'{t:.1f}' for t in result['lap_times_s'])
    verdict = '' if result['valid'] else '  NOT ACHIEVABLE: the lap violates its limits'
    lines = [
        f'{result["vehicle"]} on {result["track"]} ({result["mode"]} mode, '
        f'{result["points"]} points, {result["distance_m"] / 1e3:.2f} km)',
        f'lap time      {result["lap_time_s"]:.1f} s  (laps: {laps}){verdict}',
        f'energy        {result["energy_kwh"]:.2f} kWh, final SOC {result["final_soc"]:.3f}',
        f'cell temp     max {result["max_cell_temp_c"]:.1f} °C',
    ]
    for key, text in (
        ('soc_empty_at_m', 'pack empty at'),
        ('over_temperature_at_m', 'over temperature at'),
        ('penalty_at_m', 'penalty (power off) from'),
    ):
        if result[key] is not None and result['valid']:  # else the INVALID lines say it
            lines.append(f'{text} {result[key] / 1e3:.2f} km')
    lines.extend(f'INVALID: {line}' for line in result['violations'])
    lines.extend(f'note: {note}' for note in result['notes'])
    for key in ('out', 'plot'):
        if key in result:
            lines.append(f'{key}: {result[key]}')
    return '\n'.join(lines)
