"""``motorace ggv``: the quasi-steady performance envelope of a vehicle at one speed."""

from __future__ import annotations

import argparse
from typing import Any

from motorace.commands._args import integer, number
from motorace.commands._figures import pyplot, save_figure

NAME = 'envelope'
HELP = 'tyre/wheelie/stoppie performance envelope (g-g diagram) at a speed'

__all__ = ['HELP', 'NAME', 'add_arguments', 'render', 'run']

_PLOT_SPEEDS_MPS = (10.0, 30.0, 50.0, 70.0, 90.0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--vehicle``, ``--speed-mps``, ``--points``, ``--plot``."""
    parser.add_argument('--vehicle', required=True, help='shipped name (tt2018) or YAML path')
    parser.add_argument(
        '--speed-mps',
        type=number(ge=0.0, le=150.0),
        default=40.0,
        help='road speed, m/s (default 40)',
    )
    parser.add_argument(
        '--points',
        type=integer(ge=2, le=1000),
        default=11,
        help='boundary points per side (default 11)',
    )
    parser.add_argument('--plot', metavar='PNG', help='write g-g slices at several speeds')


def _boundary(vehicle: Any, speed: float, points: int) -> tuple[float, list[dict[str, Any]]]:
    """Exact limit points from pure traction round the lateral limit to pure braking."""
    import numpy as np

    from motorace.model.ggv import ay_limit, solve_limit

    ay_max = float(ay_limit(vehicle, speed)[0])
    ay = ay_max * np.sin(np.linspace(0.0, np.pi / 2, points))
    drive = solve_limit(vehicle, speed, ay)
    brake = solve_limit(vehicle, speed, ay[::-1], braking=True)
    rows = []
    for p in (drive, brake):
        net = p.net_ax_mps2(vehicle.chassis.mass_kg)
        for i in range(points):
            rows.append(
                {
                    'ax_mps2': float(p.ax_mps2[i]),
                    'ax_net_mps2': float(net[i]),
                    'ay_mps2': float(p.ay_mps2[i]),
                    'roll_rad': float(p.roll_rad[i]),
                    'limit': str(p.labels[i]),
                    'fx_front_n': float(p.fx_front_n[i]),
                    'fx_rear_n': float(p.fx_rear_n[i]),
                    'fz_front_n': float(p.fz_front_n[i]),
                    'fz_rear_n': float(p.fz_rear_n[i]),
                    'kappa_rear': float(p.kappa_rear[i]),
                }
            )
    return ay_max, rows


def _plot(vehicle: Any, path: str) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 6.0))
    g = vehicle.chassis.gravity_mps2
    for speed in _PLOT_SPEEDS_MPS:
        _, rows = _boundary(vehicle, speed, 41)
        ay = [r['ay_mps2'] / g for r in rows]
        ax_ = [r['ax_net_mps2'] / g for r in rows]
        (line,) = ax.plot(ay, ax_, lw=1.2, label=f'{speed:.0f} m/s')
        ax.plot([-a for a in ay], ax_, lw=1.2, color=line.get_color())
    ax.set_xlabel('lateral acceleration a_y / g')
    ax.set_ylabel('longitudinal acceleration a_x / g (net of drag)')
    ax.set_title(f'{vehicle.name}: tyre/wheelie/stoppie envelope, no motor limit')
    ax.axhline(0.0, color='k', lw=0.5)
    ax.axvline(0.0, color='k', lw=0.5)
    ax.set_aspect('equal')
    ax.grid(True, lw=0.3)
    ax.legend()
    save_figure(fig, path, dpi=120)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Solve the envelope at ``--speed-mps`` (and write the plot)."""
    from motorace.io.params import load_vehicle
    from motorace.model.chassis import aero_forces

    vehicle = load_vehicle(args.vehicle)
    ay_max, rows = _boundary(vehicle, args.speed_mps, args.points)
    result = {
        'vehicle': vehicle.name,
        'speed_mps': args.speed_mps,
        'ax_max_mps2': rows[0]['ax_mps2'],
        'ax_min_mps2': rows[-1]['ax_mps2'],
        'ay_max_mps2': ay_max,
        'drag_n': float(aero_forces(vehicle.aero, args.speed_mps).drag_n),
        'note': 'ax = tyre longitudinal forces / mass (drag not subtracted); ax_net = ax - drag/m',
        'boundary': rows,
    }
    if args.plot:
        _plot(vehicle, args.plot)
        result['plot'] = args.plot
    return result


def render(result: dict[str, Any]) -> str:
    """A short table of the boundary."""
    lines = [
        f'{result["vehicle"]} at {result["speed_mps"]:g} m/s: '
        f'ax_max {result["ax_max_mps2"]:.3f}  ax_min {result["ax_min_mps2"]:.3f}  '
        f'ay_max {result["ay_max_mps2"]:.3f} m/s² (drag {result["drag_n"]:.0f} N, '
        'not subtracted)',
        f'{"ay m/s²":>9} {"ax m/s²":>9} {"roll °":>7}  limit',
    ]
    for r in result['boundary']:
        roll_deg = r['roll_rad'] * 57.29577951308232
        lines.append(f'{r["ay_mps2"]:9.3f} {r["ax_mps2"]:9.3f} {roll_deg:7.1f}  {r["limit"]}')
    if 'plot' in result:
        lines.append(f'plot: {result["plot"]}')
    return '\n'.join(lines)
