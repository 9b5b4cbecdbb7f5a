"""``motorace plan``: per-straight torque and speed limits for a lap (thesis 6.3.4, 7.1)."""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

from motorace.commands._args import (
    CELL_TEMP_C,
    add_conditions,
    add_rider,
    conditions_of,
    integer,
    number,
)
from motorace.commands._figures import pyplot, save_figure
from motorace.commands.track import add_track_arguments, track_from_args
from motorace.errors import UsageError

NAME = 'plan'
HELP = 'deployment plan: per-straight torque/speed limits (global, energy, temperature, combined)'

__all__ = [
    'HELP',
    'NAME',
    'add_arguments',
    'add_plan_arguments',
    'plan_from_args',
    'render',
    'run',
    'vehicle_from_args',
]

_DUCT = re.compile(r'^\s*(\d+(?:\.\d+)?)\s*[xX×]\s*(\d+(?:\.\d+)?)\s*$')


def add_plan_arguments(parser: argparse.ArgumentParser) -> None:
    """Vehicle, course, strategy and constraint options (shared with ``sensitivities``)."""
    from motorace.strategy import STRATEGIES

    parser.add_argument('--vehicle', required=True, help='shipped name (tt2018) or YAML path')
    add_track_arguments(parser)
    parser.add_argument('--strategy', choices=STRATEGIES, default='energy', help='default energy')
    parser.add_argument(
        '--energy-kwh',
        type=number(gt=0.0, le=1000.0),
        help='energy target of the lap (default: none, only the pack must not run empty)',
    )
    parser.add_argument(
        '--max-cell-temp-c',
        type=number(ge=-40.0, le=150.0),
        help="cell temperature limit (default: the vehicle's)",
    )
    parser.add_argument(
        '--duct',
        metavar='HxW',
        help='cell-edge cooling duct, height x width in mm (thesis 7.1.3: 40x6); adds its drag',
    )
    parser.add_argument(
        '--power-limit-kw',
        type=number(ge=0.0, le=1000.0),
        help='global motor power cap (default '
        '120 for global/temperature, none for energy/combined; 0 = none)',
    )
    parser.add_argument(
        '--soc', type=number(gt=0.0, le=1.0), default=1.0, help='initial SOC (0–1)'
    )
    parser.add_argument('--cell-temp', type=CELL_TEMP_C, default=25.0, help='initial cell °C')
    parser.add_argument(
        '--samples', type=integer(ge=3, le=100), default=8, help='settings sampled per straight'
    )
    parser.add_argument(
        '--max-apex-speed',
        type=number(gt=0.0, le=150.0),
        default=60.0,
        help='m/s: faster apexes are kinks inside a straight (thesis: 60 TT, 50 Pikes Peak)',
    )
    parser.add_argument(
        '--workers', type=integer(ge=1, le=256), default=2, help='processes (default 2)'
    )
    parser.add_argument('--full', action='store_true', help='full powertrain solver (slower)')
    add_conditions(parser)
    add_rider(parser, 'the rider the plan is for')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register ``motorace plan``."""
    add_plan_arguments(parser)
    parser.add_argument('--out', metavar='YAML', help='write the limits file')
    parser.add_argument(
        '--plot',
        metavar='PNG',
        nargs='?',
        const='',
        help='speed/torque/temperature plot (default: next to --out, or plan.png)',
    )


def vehicle_from_args(args: argparse.Namespace):
    """The vehicle of ``--vehicle``, with the ``--duct`` fitted (and its drag) if given."""
    import dataclasses

    from motorace.io.params import load_vehicle
    from motorace.model.cooling import with_duct_drag

    vehicle = load_vehicle(args.vehicle, getattr(args, 'rider', None))
    if not args.duct:
        return vehicle
    m = _DUCT.match(args.duct)
    if not m or float(m.group(1)) <= 0.0 or float(m.group(2)) <= 0.0:
        raise UsageError(f'--duct {args.duct!r}: expected HEIGHTxWIDTH in mm, e.g. 40x6')
    duct = dataclasses.replace(
        vehicle.battery.duct, height_m=float(m.group(1)) / 1e3, width_m=float(m.group(2)) / 1e3
    )
    vehicle = dataclasses.replace(vehicle, battery=dataclasses.replace(vehicle.battery, duct=duct))
    return with_duct_drag(vehicle, enabled=True)


def plan_from_args(args: argparse.Namespace, vehicle: Any = None, track: Any = None):
    """Run the planner with the options of :func:`add_plan_arguments`."""
    from motorace.strategy.strategies import PlanSettings, make_plan

    power: float | str | None = 'default'
    if args.power_limit_kw is not None:
        power = args.power_limit_kw * 1e3 if args.power_limit_kw > 0.0 else None
    return make_plan(
        vehicle if vehicle is not None else vehicle_from_args(args),
        track if track is not None else track_from_args(args),
        args.strategy,
        PlanSettings(
            track_key=Path(args.track).stem,
            energy_kwh=args.energy_kwh,
            max_cell_temp_c=args.max_cell_temp_c,
            power_limit_w=power,
            initial_soc=args.soc,
            initial_cell_temp_c=args.cell_temp,
            conditions=conditions_of(args),
            workers=args.workers,
            mode='full' if args.full else 'fast',
            samples=args.samples,
            max_apex_speed_mps=args.max_apex_speed,
        ),
    )


def _plot(plan: Any, track: Any, path: str) -> None:
    import numpy as np

    r, ref = plan.result, plan.reference
    plt = pyplot()
    fig, axes = plt.subplots(4, 1, figsize=(12, 10), sharex=True)
    ax = axes[0]
    ax.plot(ref.s_m / 1e3, ref.v_mps * 3.6, lw=0.6, color='grey', label='full deployment')
    ax.plot(r.s_m / 1e3, r.v_mps * 3.6, lw=0.8, label=f'{plan.strategy} plan')
    for g in plan.limits.segments:
        if g.speed_limit_mps < plan.runner.top_speed_mps - 0.01:
            ax.hlines(g.speed_limit_mps * 3.6, g.start_m / 1e3, g.end_m / 1e3, color='C3', lw=1.0)
    for g in plan.straights:
        ax.axvline(g.start_m / 1e3, color='k', lw=0.2)
    ax.set_ylabel('speed [km/h]')
    ax.legend(loc='lower right')
    torque, _ = plan.limits.arrays(track.s_m)
    axes[1].plot(r.s_m / 1e3, r.motor_torque_nm, lw=0.6)
    axes[1].step(
        track.s_m / 1e3,
        np.minimum(torque, 300.0),
        where='post',
        color='C3',
        lw=0.8,
        label='torque limit',
    )
    axes[1].set_ylabel('motor torque [N·m]')
    axes[1].legend(loc='lower right')
    axes[2].plot(ref.s_m / 1e3, ref.t_cell_c, lw=0.6, color='grey')
    axes[2].plot(r.s_m / 1e3, r.t_cell_c, lw=0.8)
    if plan.constraints.max_cell_temp_c is not None:
        axes[2].axhline(plan.constraints.max_cell_temp_c, color='C3', lw=0.6)
    axes[2].set_ylabel('cell temperature [°C]')
    e_ref = np.concatenate([[0.0], np.cumsum(ref.battery_power_w[:-1] * np.diff(ref.t_s))])
    e_plan = np.concatenate([[0.0], np.cumsum(r.battery_power_w[:-1] * np.diff(r.t_s))])
    axes[3].plot(ref.s_m / 1e3, e_ref / 3.6e6, lw=0.6, color='grey')
    axes[3].plot(r.s_m / 1e3, e_plan / 3.6e6, lw=0.8)
    axes[3].set_ylabel('energy [kWh]')
    axes[3].set_xlabel('distance [km]')
    for a in axes:
        a.grid(alpha=0.3)
    fig.suptitle(
        f'{r.vehicle} on {r.track}, {plan.strategy}: {r.lap_time_s:.1f} s '
        f'(full deployment {ref.lap_time_s:.1f} s), {r.energy_kwh:.2f} kWh, '
        f'peak {r.max_cell_temp_c:.1f} °C'
    )
    save_figure(fig, path)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Plan, write the limits file and the plot, return the summary."""
    from motorace.strategy.limits import write_limits

    if args.out and Path(args.out).suffix.lower() not in ('.yaml', '.yml'):
        raise UsageError(f'--out {args.out}: the limits file is YAML (.yaml)')
    track = track_from_args(args)
    plan = plan_from_args(args, track=track)
    result = plan.summary()
    if args.out:
        write_limits(plan.limits, args.out)
        result['out'] = args.out
    if args.plot is not None:
        path = args.plot or (str(Path(args.out).with_suffix('.png')) if args.out else 'plan.png')
        _plot(plan, track, path)
        result['plot'] = path
    return result


def render(result: dict[str, Any]) -> str:
    """Summary lines and the table of limits."""
    met = ', '.join(
        f'{k} {"ok" if v else "VIOLATED"}' for k, v in result['constraints_met'].items()
    )
    lines = [
        f'{result["strategy"]}: lap {result["lap_time_s"]:.2f} s, {result["energy_kwh"]:.3f} kWh, '
        f'peak cell {result["max_cell_temp_c"]:.1f} °C, final SOC {result["final_soc"]:.3f}',
        f'constraints: {met}; {result["n_straights"]} straights, '
        f'{result["evaluations"]} laps simulated',
        f'{"start m":>10} {"end m":>10} {"speed m/s":>10} {"torque N·m":>11}',
    ]
    if not result['feasible']:
        lines[2:2] = [f'INFEASIBLE PLAN: {v}' for v in result['violations']]
    for g in result['straights']:
        lines.append(
            f'{g["start_m"]:10.1f} {g["end_m"]:10.1f} {g["speed_limit_mps"]:10.2f} '
            f'{g["torque_limit_nm"]:11.1f}'
        )
    lines += result['notes']
    if result['penalty'] is not None:
        p = result['penalty']
        lines.append(
            f'with the penalty (power off from {p["from_m"]:.0f} m, coast): '
            f'{p["lap_time_s"]:.2f} s'
        )
    for key in ('out', 'plot'):
        if key in result:
            lines.append(f'{key}: {result[key]}')
    return '\n'.join(lines)
