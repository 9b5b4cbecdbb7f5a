"""``motorace sweep``: a design study over a parameter grid, locally or on a Dask cluster."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from motorace.commands._args import CELL_TEMP_C, add_conditions, conditions_of, integer, number

NAME = 'sweep'
HELP = 'design study: plan + lap for every point of a parameter grid (local pool or Dask)'

__all__ = ['HELP', 'NAME', 'add_arguments', 'render', 'run', 'study_from_args']

#: Run options settable from the command line: flag attribute -> RunOptions field.
_OPTION_FLAGS = {
    'energy_kwh': 'energy_kwh',
    'max_cell_temp_c': 'max_cell_temp_c',
    'power_limit_kw': 'power_limit_kw',
    'soc': 'initial_soc',
    'cell_temp': 'initial_cell_temp_c',
    'samples': 'samples',
}
_MAX_ROWS = 40


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register ``motorace sweep``."""
    from motorace.sweep import SWEEP_STRATEGIES

    parser.add_argument('--study', metavar='YAML', help='study file (params/studies/*.yaml)')
    parser.add_argument('--vehicle', help='shipped name (tt2018) or YAML path')
    parser.add_argument('--track', help='shipped course name or a track file')
    parser.add_argument(
        '--step', type=number(ge=0.5, le=50.0), help='track point spacing in m (default 5)'
    )
    parser.add_argument(
        '--vary',
        action='append',
        default=[],
        metavar='NAME=VALUES',
        help='a varied parameter: mass_kg=300:400:11 (START:STOP:N) or cd_a_m2=0.30,0.335; '
        'short names (mass_kg, turns, duct.height_m, cells_parallel) or full keys',
    )
    parser.add_argument(
        '--set',
        action='append',
        default=[],
        metavar='NAME=VALUE',
        help='a parameter fixed for the whole study, e.g. duct.enabled=true',
    )
    parser.add_argument(
        '--strategy', choices=SWEEP_STRATEGIES, help='planner strategy, or none (default)'
    )
    parser.add_argument('--full', action='store_true', help='full powertrain solver (slower)')
    add_conditions(parser)
    parser.add_argument(
        '--energy-kwh', type=number(gt=0.0, le=1000.0), help='energy target of the lap'
    )
    parser.add_argument(
        '--max-cell-temp-c', type=number(ge=-40.0, le=150.0), help='cell temperature limit'
    )
    parser.add_argument(
        '--power-limit-kw', type=number(ge=0.0, le=1000.0), help='global power cap (0 = none)'
    )
    parser.add_argument('--soc', type=number(gt=0.0, le=1.0), help='initial SOC (0–1, default 1)')
    parser.add_argument('--cell-temp', type=CELL_TEMP_C, help='initial cell °C (default 25)')
    parser.add_argument(
        '--samples', type=integer(ge=3, le=100), help='planner settings per straight (default 8)'
    )
    parser.add_argument(
        '--workers',
        type=integer(ge=1, le=256),
        help='local processes (default: the CPU count; ignored with Dask)',
    )
    parser.add_argument('--scheduler', metavar='ADDRESS', help='Dask scheduler, tcp://HOST:8786')
    parser.add_argument('--out', metavar='FILE', help='result table (.csv, or .parquet)')
    parser.add_argument(
        '--plot',
        metavar='PNG',
        nargs='?',
        const='',
        help='lap time curves/map (default: next to --out, or sweep.png)',
    )
    parser.add_argument(
        '--cache-dir', metavar='DIR', help='per-point results (default ~/.cache/motorace/sweep)'
    )
    parser.add_argument('--no-cache', action='store_true', help='neither read nor write results')


def study_from_args(args: argparse.Namespace):
    """The :class:`~motorace.sweep.grid.Study` of ``--study`` with the command line applied.

    Command-line options override the file's; a ``--vary`` of a parameter the file varies
    replaces that axis, ``--set`` adds fixed settings.
    """
    import dataclasses

    from motorace.config import build
    from motorace.errors import UsageError
    from motorace.sweep.grid import Study, load_study, make_axis, parse_assignment
    from motorace.sweep.overrides import RunOptions

    source = 'command line'
    if args.study:
        study = load_study(args.study)
    elif args.vehicle and args.track:
        study = Study(vehicle=args.vehicle, track=args.track)
    else:
        raise UsageError('give --vehicle and --track, or a --study file')
    changes: dict[str, Any] = {
        k: v
        for k, v in (('vehicle', args.vehicle), ('track', args.track), ('step_m', args.step))
        if v is not None
    }
    options = dataclasses.asdict(study.options)
    options.update(
        {f: getattr(args, a) for a, f in _OPTION_FLAGS.items() if getattr(args, a) is not None}
    )
    if args.strategy:
        options['strategy'] = args.strategy
    if args.full:
        options['mode'] = 'full'
    options['conditions'] = dataclasses.asdict(conditions_of(args, study.options.conditions))
    axes = list(study.axes)
    for text in args.vary:
        axis = make_axis(*parse_assignment(text, '--vary'), source)
        axes = [a for a in axes if a.key != axis.key] + [axis]
    fixed = list(study.fixed)
    for text in args.set:
        axis = make_axis(*parse_assignment(text, '--set'), source)
        if len(axis.values) != 1:
            raise UsageError(f'--set {text}: one value only (use --vary for several)')
        fixed = [(k, v) for k, v in fixed if k != axis.key] + [(axis.key, axis.values[0])]
    return dataclasses.replace(
        study,
        **changes,
        options=build(RunOptions, options, source, 'run'),
        axes=tuple(axes),
        fixed=tuple(fixed),
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Run the study, write the table and the plot, return the summary with every row."""
    from motorace.sweep.cache import PointCache, default_cache_dir
    from motorace.sweep.executors import DaskExecutor, LocalExecutor
    from motorace.sweep.plots import plot_sweep
    from motorace.sweep.study import run_study, table_format, write_table

    study = study_from_args(args)
    if args.out:
        table_format(args.out)
    cache = None if args.no_cache else PointCache(args.cache_dir or default_cache_dir())
    if args.scheduler:
        executor: Any = DaskExecutor(args.scheduler)
    else:
        executor = LocalExecutor(args.workers if args.workers is not None else os.cpu_count() or 1)
    try:
        table = run_study(study, executor=executor, cache=cache, progress=not args.json)
    except KeyboardInterrupt:
        if cache is not None:
            print(f'sweep: results so far are in {cache.root}; rerun to resume', file=sys.stderr)
        raise
    finally:
        if isinstance(executor, DaskExecutor):
            executor.close()
    result = table.summary()
    if args.out:
        write_table(table, args.out)
        result['out'] = args.out
    if args.plot is not None:
        path = args.plot or (str(Path(args.out).with_suffix('.png')) if args.out else 'sweep.png')
        plot_sweep(table, path)
        result['plot'] = path
    if cache is not None:
        result['cache_dir'] = str(cache.root)
    return result


def _fmt(value: Any) -> str:
    if value is None:
        return '-'
    if isinstance(value, float):
        return f'{value:.4g}'
    return str(value)


def render(result: dict[str, Any]) -> str:
    """Summary, the rows (first 40) and the errors."""
    names = list(result['axes'])
    lines = [
        f'{result["vehicle"]} on {result["track"]}, strategy {result["strategy"]} '
        f'({result["mode"]}), {result["executor"]}',
        f'{result["points"]} points: {result["computed"]} computed, {result["cached"]} cached, '
        f'{result["errors"]} errors; {result["wall_s"]:.1f} s'
        + (f' ({result["points_per_s"]:.2f} points/s)' if result['computed'] else ''),
    ]
    header = [*names, 'lap s', 'energy kWh', 'peak °C', 'run s', '']
    widths = [max(10, len(h)) for h in header]
    lines.append('  '.join(f'{h:>{w}}' for h, w in zip(header, widths, strict=True)).rstrip())
    for row in result['rows'][:_MAX_ROWS]:
        cells = [_fmt(row[n]) for n in names]
        if row['status'] == 'ok':
            cells += [
                f'{row["lap_time_s"]:.3f}',
                f'{row["energy_kwh"]:.3f}',
                f'{row["max_cell_temp_c"]:.1f}',
            ]
        else:
            cells += ['error', '', '']
        cells += [f'{row["runtime_s"]:.2f}', 'cached' if row['cached'] else '']
        lines.append('  '.join(f'{c:>{w}}' for c, w in zip(cells, widths, strict=True)).rstrip())
    if len(result['rows']) > _MAX_ROWS:
        lines.append(f'... {len(result["rows"]) - _MAX_ROWS} more rows (see --out or --json)')
    errors = [r for r in result['rows'] if r['status'] != 'ok']
    for row in errors[:5]:
        lines.append(f'point {row["point"]}: {row["error"]}')
    if len(errors) > 5:
        lines.append(f'... {len(errors) - 5} more errors')
    best = result['best']
    if best is not None:
        where = ', '.join(f'{n}={_fmt(best[n])}' for n in names)
        lines.append(f'fastest: {where}: {best["lap_time_s"]:.3f} s')
    for key in ('out', 'plot', 'cache_dir'):
        if key in result:
            lines.append(f'{key}: {result[key]}')
    return '\n'.join(lines)
