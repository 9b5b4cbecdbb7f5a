"""``motorace powertrain``: full-load torque/power curve, knee and efficiency map."""

from __future__ import annotations

import argparse
from typing import Any

from motorace.commands._args import number
from motorace.commands._figures import pyplot, save_figure

NAME = 'powertrain'
HELP = 'full-load torque and wheel power vs motor speed, field-weakening knee, efficiency map'

_CURVE_POINTS = 43
_MAP_SPEEDS = 60
_MAP_TORQUES = 50


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``motorace powertrain``."""
    parser.add_argument('--vehicle', required=True, help='shipped name (tt2018) or YAML path')
    parser.add_argument(
        '--vdc-v',
        type=number(gt=0.0, le=2000.0),
        default=None,
        help="DC-link voltage (default: the pack's rated nominal voltage, 3.70 V per cell in "
        "series: 633 V for tt2018, as the thesis; the lap simulator's fast map uses 3.85 V)",
    )
    parser.add_argument(
        '--winding-c',
        type=number(ge=-40.0, le=250.0),
        default=40.0,
        help='winding temperature (default 40 °C)',
    )
    parser.add_argument(
        '--demand-map',
        action='store_true',
        help='apply the vehicle torque demand map (default: hardware limits only)',
    )
    parser.add_argument(
        '--torque-limit-nm', type=number(gt=0.0, le=10000.0), default=None, help='motor torque cap'
    )
    parser.add_argument('--plot', metavar='PNG', help='draw torque/power and efficiency map')


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Evaluate the drive map of a vehicle at one bus voltage."""
    import numpy as np

    from motorace.io.params import load_vehicle
    from motorace.model.powertrain import RATED_CELL_VOLTAGE_V, build_drive_map

    drive = build_drive_map(load_vehicle(args.vehicle))
    series = drive.vehicle.battery.cells_series
    v_dc = round(RATED_CELL_VOLTAGE_V * series, 1) if args.vdc_v is None else args.vdc_v
    source = (
        f'rated pack nominal: {series} S × {RATED_CELL_VOLTAGE_V:.3f} V'
        if args.vdc_v is None
        else '--vdc-v'
    )
    max_rpm = drive.vehicle.motor.max_speed_rpm
    rpm = np.linspace(0.0, max_rpm, _CURVE_POINTS)
    v = rpm / drive.motor_speed_rpm(1.0)
    torque = drive.max_torque_nm(
        v, v_dc, args.winding_c, args.torque_limit_nm, demand_map=args.demand_map
    )
    point = drive.operating_point(rpm, torque, v_dc, args.winding_c)
    wheel_kw = drive.wheel_force_from_torque(v, torque) * v / 1e3
    curve = {
        'rpm': rpm.round(1).tolist(),
        'torque_nm': torque.round(2).tolist(),
        'wheel_power_kw': wheel_kw.round(2).tolist(),
        'dc_power_kw': (point.dc_power_w / 1e3).round(2).tolist(),
        'efficiency': point.efficiency.round(4).tolist(),
        'region': point.region_names.tolist(),
    }
    result: dict[str, Any] = {
        'vehicle': drive.vehicle.name,
        'v_dc_v': v_dc,
        'v_dc_source': source,
        'peak_torque_nm': round(float(np.max(torque)), 2),
        'max_speed_rpm': max_rpm,
        'peak_wheel_power_kw': round(float(np.max(wheel_kw)), 2),
        'fw_knee_rpm': round(drive.knee_rpm(v_dc, args.winding_c), 1),
        'curve': curve,
    }
    if args.plot:
        result['plot'] = _plot(drive, v_dc, args.winding_c, curve, args.plot)
    return result


def _plot(drive: Any, v_dc: float, t_c: float, curve: dict[str, Any], path: str) -> str:
    import numpy as np

    rpm = np.linspace(1.0, drive.vehicle.motor.max_speed_rpm, _MAP_SPEEDS)
    env = drive.operating_point(rpm, 1e4, v_dc, t_c).torque_nm
    frac = np.linspace(0.02, 1.0, _MAP_TORQUES)[:, None]
    rr = np.broadcast_to(rpm, (frac.size, rpm.size))
    tt = frac * env
    eff = drive.operating_point(rr.ravel(), tt.ravel(), v_dc, t_c).efficiency.reshape(rr.shape)
    plt = pyplot()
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
    save_figure(fig, path)
    return path


def render(result: dict[str, Any]) -> str:
    """Human-readable summary and curve table."""
    lines = [
        f'{result["vehicle"]} at {result["v_dc_v"]:.1f} V ({result["v_dc_source"]})',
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
