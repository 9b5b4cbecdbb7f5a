"""``motorace replay``: run the analysis stages over a bag, write derived bag and report.

``--rate 0`` (default) runs every stage in-process, as fast as possible; ``--rate R`` plays
the log at R × real time through the real node suite on sim time and records what the nodes
publish, then reports from that recording (:func:`motorace.replay.replay_live`).
"""

from __future__ import annotations

import argparse
from typing import Any

from motorace.commands._args import CELL_TEMP_C, number

NAME = 'replay'
HELP = 'replay a bag through the analysis stages; derived bag + HTML/PNG/JSON report'

__all__ = ['HELP', 'NAME', 'add_arguments', 'render', 'run']


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the replay options."""
    parser.add_argument('log', help='input rosbag2 (directory, .mcap or .db3)')
    parser.add_argument('--vehicle', default='tt2018', help='vehicle parameters (name or YAML)')
    parser.add_argument('--track', default='isle_of_man_tt', help='course (name or file)')
    parser.add_argument('--out', help='output bag: inputs + derived topics (.mcap, .db3, dir)')
    parser.add_argument('--report', help='report directory (index.html, PNGs, summary.json)')
    parser.add_argument(
        '--rate',
        type=number(ge=0.0, le=1000.0),
        default=0.0,
        help='0: in-process, as fast as possible (default); R > 0: the node suite on sim '
        'time at R × real time',
    )
    parser.add_argument('--stages', help='comma list of stages (default: all built-in)')
    parser.add_argument(
        '--window', type=number(gt=0.0, le=3600.0), default=1.0, help='stage window [s] (1.0)'
    )
    parser.add_argument('--strategy', default='energy', help='planner strategy (energy)')
    parser.add_argument(
        '--energy', type=number(gt=0.0, le=1000.0), help='planner energy target per lap [kWh]'
    )
    parser.add_argument(
        '--soc', type=number(gt=0.0, le=1.0), default=1.0, help='SOC at the line of the plan'
    )
    parser.add_argument('--cell-temp', type=CELL_TEMP_C, default=25.0, help='cell °C then')
    parser.add_argument(
        '--reserve',
        type=number(ge=0.0, lt=0.5),
        default=0.05,
        help="energy kept back, fraction of the start (--soc): the SOC plot's reserve line",
    )
    parser.add_argument(
        '--derived',
        choices=('auto', 'compute', 'recorded'),
        default='auto',
        help='derived topics already in the log: report them (auto), or recompute',
    )
    parser.add_argument(
        '--plan-cache',
        default='~/.cache/motorace/plans',
        help="start-up plans kept here ('' for none)",
    )
    parser.add_argument('--force', action='store_true', help='overwrite an existing --out')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Validate the options, replay, return the summary."""
    from pathlib import Path

    from motorace.config import resolve
    from motorace.errors import UsageError
    from motorace.replay import ReplayOptions, ReplaySetup, make_stages, replay, replay_live

    if not Path(args.log).exists():
        raise UsageError(f'{args.log}: no such file or directory')
    names = args.stages.split(',') if args.stages else None
    setup = ReplaySetup.load(
        args.vehicle,
        args.track,
        derived='recorded' if args.rate > 0 else args.derived,
        strategy=args.strategy,
        energy_kwh=args.energy,
        initial_soc=args.soc,
        initial_cell_temp_c=args.cell_temp,
        reserve_soc=args.soc * args.reserve,
        plan_cache=Path(args.plan_cache).expanduser() if args.plan_cache else None,
    )
    stages = make_stages(names, setup)
    context: dict[str, Any] = {
        'vehicle': str(resolve('vehicles', args.vehicle)),
        'track': args.track,
        'rate': args.rate,
        'stages': [s.name for s in stages],
    }
    options = ReplayOptions(
        out=args.out,
        report=args.report,
        stages=stages,
        window_s=args.window,
        overwrite=args.force,
        progress=not args.no_progress,
        context=context,
    )
    if args.rate > 0:
        return replay_live(args.log, setup, args.rate, options)
    return replay(args.log, options)


def render(result: dict[str, Any]) -> str:
    """Short human summary."""
    lines = [f'replayed {result["messages_read"]} messages ({result["duration_s"]:.1f} s of log)']
    if result['damage']:
        lines.append(f'DAMAGED: {result["damage"]}')
    bad = result['bad_messages']
    lines.append(f'undecodable: {bad["undecodable"] or 0}  NaN/invalid: {bad["nan_or_invalid"]}')
    if 'inputs' in result:
        lines.append(
            f'GPS dropouts: {bad["gps_dropouts"]}  missing topics: {result["inputs"]["missing"]}'
        )
    for row in result.get('laps', []):
        energy = row.get('energy_kwh')
        gaps = ', '.join(f'{g["topic"]} {g["duration_s"]:.1f} s' for g in row.get('gaps', []))
        part = f' (GAPS: {gaps})' if gaps else '' if row['complete'] else ' (part)'
        lines.append(
            f'  lap {row["lap"]}: {row["lap_time_s"]:8.2f} s{part}'
            + (f'  {energy:6.3f} kWh' if energy is not None else '')
            + (
                f'  peak cell {row["peak_cell_temp_c"]:5.1f} °C'
                if row.get('peak_cell_temp_c') is not None
                else ''
            )
        )
    lines.extend(f'INVALID: {v}' for v in result.get('violations', []))
    if 'planner' in result:
        p = result['planner']
        lines.append(f'planner: {p.get("replans", 0)} re-plans, {p["plans_published"]} plans')
    if result.get('out'):
        lines.append(f'bag: {result["out"]}')
    if 'report' in result:
        lines.append(f'report: {result["report"]["directory"]}/index.html')
    return '\n'.join(lines)
