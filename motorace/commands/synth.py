"""``motorace synth``: a synthetic race log of the virtual bike, optionally with hidden effects.

The bike rides the lap simulation (battery and thermal state in full, rider variation) and
its sensors are synthesised with noise, bias, drift, latency and dropouts into a rosbag2.
``--effect NAME=VALUE`` makes the real bike differ from the vehicle file (``--list-effects``
shows the catalogue); ``--truth`` writes the true states to a separate JSON file.
"""

from __future__ import annotations

import argparse
from typing import Any

from motorace.commands._args import add_conditions, add_rider, conditions_of, integer, number

NAME = 'synth'
HELP = 'synthesise a sensor log (rosbag2) of the virtual bike, with hidden effects and truth'

__all__ = ['HELP', 'NAME', 'add_arguments', 'render', 'run']


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``motorace synth``."""
    parser.add_argument('--vehicle', default='tt2018', help='shipped name or YAML path')
    parser.add_argument('--track', help='shipped name (isle_of_man_tt, assen, ...) or file')
    parser.add_argument(
        '--step', type=number(ge=0.5, le=50.0), default=5.0, help='track point spacing in m'
    )
    parser.add_argument(
        '--laps', type=integer(ge=1, le=1000), default=1, help='laps of a closed course'
    )
    parser.add_argument(
        '--seed', type=integer(ge=0), default=0, help='seed of rider and sensor noise'
    )
    parser.add_argument('--out', help='output bag (.mcap, .db3 or a directory)')
    parser.add_argument('--truth', metavar='JSON', help='write the true states here')
    parser.add_argument(
        '--effect',
        action='append',
        default=[],
        metavar='NAME=VALUE',
        help='hidden effect of the real bike (repeatable; see --list-effects)',
    )
    parser.add_argument('--list-effects', action='store_true', help='print the effect catalogue')
    parser.add_argument(
        '--sensors', metavar='YAML', help='sensor parameters (imu/gps mounting, noise, rates)'
    )
    parser.add_argument('--full', action='store_true', help='voltage-dependent full solver')
    parser.add_argument('--force', action='store_true', help='overwrite an existing --out')
    add_conditions(parser)
    add_rider(parser, 'the rider of the virtual bike (the rider_* effects apply on top)')
    parser.set_defaults(topic=None, lap=0)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """List the effects, or ride and write the log (and the truth)."""
    from motorace.errors import UsageError
    from motorace.model.effects import describe_effects, parse_effects

    if args.list_effects:
        return {'effects': describe_effects()}
    if not args.track or not args.out:
        raise UsageError('synth: --track and --out are required (or --list-effects)')
    from motorace.commands.track import track_from_args
    from motorace.io.params import load_vehicle
    from motorace.model.effects import apply_effects
    from motorace.model.sensors import load_sensors
    from motorace.synth.session import RideSpec, synth_session

    effects = parse_effects(args.effect)
    vehicle = load_vehicle(args.vehicle, args.rider)
    track = track_from_args(args)
    bike = apply_effects(vehicle, effects, sensors=load_sensors(args.sensors))
    return synth_session(
        bike,
        track,
        args.out,
        RideSpec(
            laps=args.laps,
            seed=args.seed,
            mode='full' if args.full else 'fast',
            conditions=conditions_of(args),
        ),
        truth=args.truth,
        overwrite=args.force,
    )


def render(result: dict[str, Any]) -> str:
    """The effect table, or a per-lap summary of the log written."""
    if 'effects' in result and isinstance(result['effects'], list):
        lines = [f'{"name":<22} {"unit":<4} {"range":<14} {"nominal":<8} description']
        for e in result['effects']:
            span = f'{e["low"]:g} … {e["high"]:g}'
            lines.append(
                f'{e["name"]:<22} {e["unit"]:<4} {span:<14} {e["nominal"]:<8g} {e["doc"]}'
            )
        return '\n'.join(lines)
    lines = [
        f'{result["vehicle"]} on {result["track"]}: {result["laps"]} lap(s), '
        f'{result["duration_s"]:.1f} s, seed {result["seed"]}',
        f'effects: {result["effects"] or "none"}',
    ]
    for row in result['lap_summary']:
        lines.append(
            f'  lap {row["lap"]}: {row["lap_time_s"]:.2f} s, {row["energy_kwh"]:.3f} kWh, '
            f'peak cell {row["peak_cell_temp_c"]:.1f} °C, SOC {row["end_soc"]:.3f}'
        )
    total = sum(result['messages'].values())
    lines.append(f'bag: {result["out"]} ({total} messages)')
    if 'truth' in result:
        lines.append(f'truth: {result["truth"]}')
    return '\n'.join(lines)
