"""``motorace powertrain``: full-load torque/power curve, knee and efficiency map."""

from __future__ import annotations

import argparse
from typing import Any

from motorace import atomic

NAME = 'powertrain'
HELP = 'full-load torque and wheel power vs motor speed, field-weakening knee, efficiency map'

_CURVE_POINTS = 43
_MAP_SPEEDS = 60
_MAP_TORQUES = 50


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``motorace powertrain``."""
    parser.add_argument('--vehicle', required=True, help='shipped name (tt2018) or YAML path')
    parser.add_argument(
        '--vdc-v', type=float, default=None, help='DC-link voltage (default 3.85 V per cell)'
    )
    parser.add_argument(
        '--winding-c', type=float, default=40.0, help='winding temperature (default 40 °C)'
    )
    parser.add_argument(
        '--demand-map',
        action='store_true',
        help='apply the vehicle torque demand map (default: hardware limits only)',
    )
    parser.add_argument('--torque-limit-nm', type=float, default=None, help='motor torque cap')
    parser.add_argument('--plot', metavar='PNG', help='draw torque/power and efficiency map')


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Evaluate the drive map of a vehicle at one bus voltage."""
    import numpy as np

    from motorace.errors import UsageError
    from motorace.io.params import load_vehicle
    from motorace.model.powertrain import build_drive_map

    if args.torque_limit_nm is not None and args.torque_limit_nm <= 0.0:
        raise UsageError(f'--torque-limit-nm must be > 0, got {args.torque_limit_nm}')
    drive = build_drive_map(load_vehicle(args.vehicle))
    v_dc = drive.v_dc_nominal_v if args.vdc_v is None else args.vdc_v
    max_rpm = drive.vehicle.motor.max_speed_rpm
    rpm = np.linspace(0.0, max_rpm, _CURVE_POINTS)
    v = rpm / drive.motor_speed_rpm(1.0)
    torque = drive.max_torque_nm(
        v, v_dc, args.winding_c, args.torque_limit_nm, demand_map=args.demand_map
    )
    point = drive.operating_point(rpm, torque, v_dc, args.winding_c)
    wheel_kw = drive.wheel_force_from_torque(v, torque) * v / 1e3
    result = {
        'vehicle': drive.vehicle.name,
        'v_dc_v': v_dc,
        'peak_torque_nm': round(float(np.max(torque)), 2),
        'max_speed_rpm': max_rpm,
        'peak_wheel_power_kw': round(float(np.max(wheel_kw)), 2),
        'fw_knee_rpm': round(drive.knee_rpm(v_dc, args.winding_c), 1),
        'curve': {
            'rpm': rpm.round(1).tolist(),
            'torque_nm': torque.round(2).tolist(),
            'wheel_power_kw': wheel_kw.round(2).tolist(),
            'dc_power_kw': (point.dc_power_w / 1e3).round(2).tolist(),
            'efficiency': point.efficiency.round(4).tolist(),
            'region': point.region_names.tolist(),
        },
    }
    if args.plot:
        result['plot'] = _plot(drive, v_dc, args.winding_c, result['curve'], args.plot)
    return result


def _plot(drive: Any, v_dc: float, t_c: float, curve: dict[str, Any], path: str) -> str:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np

    rpm = np.linspace(1.0, drive.vehicle.motor.max_speed_rpm, _MAP_SPEEDS)
    env = drive.operating_point(rpm, 1e4, v_dc, t_c).torque_nm
    frac = np.linspace(0.02, 1.0, _MAP_TORQUES)[:, None]
    rr = np.broadcast_to(rpm, (frac.size, rpm.size))
    tt = frac * env
    eff = drive.operating_point(rr.ravel(), tt.ravel(), v_dc, t_c).efficiency.reshape(rr.shape)
    fig, (ax1, ax3) = plt.subplots(1, 2, figsize=(12, 4.5))
    ax1.plot(curve['rpm'], curve['torque_nm'], 'C0', label='torque')
    ax1.set_xlabel('motor speed [rpm]')
    ax1.set_ylabel('torque [N·m]', color='C0')
    ax2 = ax1.twinx()
    ax2.plot(curve['rpm'], curve['wheel_power_kw'], 'C1', label='wheel power')
    ax2.set_ylabel('rear-wheel power [kW]', color='C1')
    ax1.set_title(f'{drive.vehicle.name} at {v_dc:.0f} V')
    levels = [0.80, 0.85, 0.88, 0.90, 0.92, 0.93, 0.94, 0.95, 0.96, 0.97]
    cs = ax3.contourf(rr, tt, eff, levels=levels, cmap='viridis', extend='both')
    ax3.plot(rpm, env, 'k', lw=1)
    fig.colorbar(cs, ax=ax3, label='motor + inverter efficiency')
    ax3.set_xlabel('motor speed [rpm]')
    ax3.set_ylabel('torque [N·m]')
    fig.tight_layout()
    try:
        atomic.savefig(fig, path, dpi=110)
    finally:
        plt.close(fig)
    return path


def render(result: dict[str, Any]) -> str:
    """Human-readable summary and curve table."""
    lines = [
        f'{result["vehicle"]} at {result["v_dc_v"]:.1f} V',
        f'peak torque        {result["peak_torque_nm"]:8.1f} N·m',
        f'max speed          {result["max_speed_rpm"]:8.0f} rpm',
        f'peak wheel power   {result["peak_wheel_power_kw"]:8.1f} kW',
        f'field-weakening knee {result["fw_knee_rpm"]:6.0f} rpm',
        '',
        '   rpm  torque[N·m]  wheel[kW]  DC[kW]  eff   region',
    ]
    c = result['curve']
    for row in zip(
        c['rpm'],
        c['torque_nm'],
        c['wheel_power_kw'],
        c['dc_power_kw'],
        c['efficiency'],
        c['region'],
        strict=True,
    ):
        lines.append('{:6.0f} {:11.1f} {:10.1f} {:7.1f} {:5.3f}  {}'.format(*row))
    if 'plot' in result:
        lines.append(f'plot: {result["plot"]}')
    return '\n'.join(lines)
