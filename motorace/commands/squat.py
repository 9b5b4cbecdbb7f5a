"""``motorace squat``: chain-drive squat ratio vs suspension travel and sprocket choice."""

from __future__ import annotations

import argparse
from typing import Any

from motorace.commands._args import integer, number

NAME = 'squat'
HELP = 'squat ratio of the chain drive (Cossalter, thesis 3.3) vs travel and sprockets'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``motorace squat``."""
    parser.add_argument('--vehicle', required=True, help='vehicle name (tt2018) or YAML path')
    parser.add_argument(
        '--geometry', help='stability set holding the drive geometry (default: vehicle name)'
    )
    parser.add_argument(
        '--travel', type=number(gt=0.0, le=0.5), default=0.06, help='± pivot travel range, m'
    )
    parser.add_argument('--points', type=integer(ge=2, le=1000), default=13, help='travel points')
    parser.add_argument(
        '--motor-teeth',
        type=integer(ge=3, le=100),
        nargs=2,
        default=(14, 22),
        metavar=('MIN', 'MAX'),
        help='motor sprocket range for the sprocket sweep',
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Static squat ratio, curves vs travel for the bike and reference gearing, sprocket sweep."""
    import numpy as np

    from motorace.commands.stability import load_set
    from motorace.errors import UsageError
    from motorace.io.params import load_vehicle
    from motorace.model.squat import squat_state, squat_sweep

    if args.motor_teeth[0] > args.motor_teeth[1]:
        raise UsageError(f'--motor-teeth {args.motor_teeth[0]} {args.motor_teeth[1]}: MIN > MAX')
    vehicle = load_vehicle(args.vehicle)
    path, chassis = load_set(args.geometry or vehicle.name, '--geometry')
    geom = chassis.squat
    if geom is None:
        raise UsageError(f'{path}: has no squat section (pass --geometry with one that does)')
    kw = {
        'rear_radius_m': vehicle.tyres.rear_rolling_radius_m,
        'wheelbase_m': vehicle.chassis.wheelbase_m,
        'cog_height_m': vehicle.chassis.h_cg_m,
        'cog_behind_front_m': vehicle.chassis.l_cg_m,
    }
    teeth = (vehicle.driveline.motor_sprocket_teeth, vehicle.driveline.wheel_sprocket_teeth)
    travels = np.linspace(-args.travel, args.travel, args.points)
    static = squat_state(geom, motor_teeth=teeth[0], wheel_teeth=teeth[1], **kw)
    curves = {
        f'{n1}:{n2}': [
            round(float(r), 5)
            for r in squat_sweep(geom, travels, motor_teeth=n1, wheel_teeth=n2, **kw)
        ]
        for n1, n2 in (teeth, geom.reference_teeth)
    }
    sweep = {
        str(n1): round(
            squat_state(geom, motor_teeth=n1, wheel_teeth=teeth[1], **kw).squat_ratio, 5
        )
        for n1 in range(args.motor_teeth[0], args.motor_teeth[1] + 1)
    }
    return {
        'vehicle': vehicle.name,
        'geometry_file': path,
        'gearing': f'{teeth[0]}:{teeth[1]}',
        'reference_gearing': f'{geom.reference_teeth[0]}:{geom.reference_teeth[1]}',
        'squat_ratio': round(static.squat_ratio, 5),
        'squat_angle_deg': round(float(np.degrees(static.squat_angle_rad)), 3),
        'load_transfer_angle_deg': round(float(np.degrees(static.load_transfer_angle_rad)), 3),
        'point_a_m': [round(v, 4) for v in static.point_a_m],
        'travel_m': [round(float(t), 4) for t in travels],
        'squat_ratio_vs_travel': curves,
        'squat_ratio_vs_motor_teeth': sweep,
    }
