"""``motorace battery``: fit cell parameters from pulse tests, simulate and compare models.

CSV files have a header line; columns in SI units, current positive = discharge:

- pulse test (one cell): ``time_s,current_a,voltage_v,temperature_c``;
- cycle (pack): ``time_s,current_a`` and, for ``compare``, ``voltage_v`` (pack terminal)
  and ``temperature_c`` (cell); optional ``speed_mps`` (drives the duct), ``t_air_c``,
  ``soc`` (true SOC, for the SOC error).
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

from motorace.commands._args import CELL_TEMP_C, SOC, number
from motorace.commands._figures import pyplot, save_figure

if TYPE_CHECKING:
    from motorace.model.battery import ModelName

NAME = 'battery'
HELP = 'fit cell parameters from pulse tests, simulate a cycle, compare cell models'

_VARIANTS: tuple[tuple[str, ModelName, bool, bool], ...] = (
    ('0RC-fixed', '0RC-fixed', False, False),
    ('RC-0', 'RC-0', False, False),
    ('RC-1', 'RC-1', False, False),
    ('RC-1 +hyst', 'RC-1', True, False),
    ('RC-1 +entropy', 'RC-1', False, True),
    ('RC-1 +hyst +entropy', 'RC-1', True, True),
    ('RC-2 +hyst +entropy', 'RC-2', True, True),
)
_CELL_KEYS = ('r0_coeffs', 'r1_coeffs', 'tau1_coeffs', 'r_fixed_ohm')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register ``battery fit``, ``battery simulate`` and ``battery compare``."""
    sub = parser.add_subparsers(title='actions', metavar='<action>', required=True)
    fit = sub.add_parser('fit', help='R0, R1, τ1 per pulse and the (5.26) surfaces')
    fit.add_argument('--pulse', required=True, nargs='+', help='pulse-test CSV(s), one cell')
    fit.add_argument('--out', help='write the fitted coefficients to this YAML file')
    fit.set_defaults(_run=_fit, _render=_render_fit)
    ent = sub.add_parser('entropic', help='dOCV/dT(SOC) and cooling from a thermal cycle test')
    ent.add_argument('--test', required=True, help='cycle-test CSV (one cell), pulse columns')
    ent.add_argument('--vehicle', default='tt2018', help='cell OCV table and m·c_p from here')
    ent.add_argument('--soc0', type=SOC, default=1.0, help='energy SOC at the start')
    ent.add_argument(
        '--t-air', type=number(ge=-40.0, le=80.0), default=25.0, help='chamber air temperature, °C'
    )
    ent.set_defaults(_run=_entropic, _render=None)
    for name, helptext, run, render in (
        ('simulate', 'simulate the pack over a current cycle', _simulate, None),
        ('compare', 'voltage/temperature/SOC error of every model variant', _compare, _render_cmp),
    ):
        cmd = sub.add_parser(name, help=helptext)
        cmd.add_argument('--cycle', required=True, help='cycle CSV (pack current, ...)')
        cmd.add_argument('--vehicle', default='tt2018', help='shipped name or YAML path')
        cmd.add_argument('--cell', help='fitted coefficients YAML (from battery fit --out)')
        cmd.add_argument('--duct', action='store_true', help='fit the cell-edge cooling duct')
        cmd.add_argument(
            '--t-air', type=number(ge=-40.0, le=80.0), default=20.0, help='air temperature, °C'
        )
        cmd.add_argument(
            '--h0', type=number(ge=-1.0, le=1.0), default=-1.0, help='initial hysteresis state'
        )
        cmd.set_defaults(_run=run, _render=render)
        if name == 'simulate':
            cmd.add_argument('--model', default='RC-1', help='0RC-fixed, RC-0, RC-1, RC-2')
            cmd.add_argument('--soc0', type=SOC, default=1.0, help='initial energy SOC')
            cmd.add_argument(
                '--t0',
                type=CELL_TEMP_C,
                default=25.0,
                help='initial cell temperature',
            )
        else:
            cmd.add_argument('--plot', help='PNG overlaying measured and modelled voltage')


def _fit(args: argparse.Namespace) -> dict[str, Any]:
    import yaml

    from motorace.model.battery_fit import fit_pulse_test, read_pulse_csv

    result = fit_pulse_test([read_pulse_csv(path) for path in args.pulse])
    if args.out:
        from motorace.atomic import open_atomic

        with open_atomic(args.out, 'w', encoding='utf-8') as fh:
            fh.write(f'# fitted by motorace battery fit from {", ".join(args.pulse)}\n')
            yaml.safe_dump({k: result[k] for k in _CELL_KEYS}, fh, sort_keys=False)
    return {'files': args.pulse, 'pulses_found': len(result['pulses']), **result}


def _entropic(args: argparse.Namespace) -> dict[str, Any]:
    import dataclasses

    from motorace.io.params import load_vehicle
    from motorace.model.battery import Pack
    from motorace.model.battery_fit import fit_entropic, read_pulse_csv

    vehicle = load_vehicle(args.vehicle)
    cell = dataclasses.replace(vehicle.battery, cells_series=1, cells_parallel=1, r_dc_ohm=0.0)
    pack = Pack.from_vehicle(dataclasses.replace(vehicle, battery=cell))
    data = read_pulse_csv(args.test)
    return {'file': args.test, **fit_entropic(pack, data, soc0=args.soc0, t_air_c=args.t_air)}


def _render_fit(result: dict[str, Any]) -> str:
    lines = [f'{result["pulses_found"]} pulses in {", ".join(result["files"])}']
    lines.append(
        f'{"I [A]":>8} {"T [°C]":>7} {"V0 [V]":>7} {"R0 [mΩ]":>8} {"R1 [mΩ]":>8} {"τ1 [s]":>7}'
    )
    for p in result['pulses']:
        lines.append(
            f'{p["current_a"]:8.1f} {p["t_cell_c"]:7.1f} {p["ocv_v"]:7.3f} '
            f'{p["r0_ohm"] * 1e3:8.3f} {p["r1_ohm"] * 1e3:8.3f} {p["tau1_s"]:7.2f}'
        )
    for key in _CELL_KEYS:
        lines.append(f'{key}: {result[key]}')
    return '\n'.join(lines)


def _load(args: argparse.Namespace, *, compare: bool):
    import dataclasses

    from motorace.config import as_dict, build, load_yaml
    from motorace.errors import DataError
    from motorace.io.params import load_vehicle
    from motorace.model.battery import BatteryParams
    from motorace.model.battery_fit import PulseData, read_columns

    vehicle = load_vehicle(args.vehicle)
    if args.cell:
        merged = {**as_dict(vehicle.battery), **load_yaml(args.cell)}
        battery = build(BatteryParams, merged, args.cell)
        vehicle = dataclasses.replace(vehicle, battery=battery)
    cols = read_columns(args.cycle)
    needed = (
        ('time_s', 'current_a', 'voltage_v', 'temperature_c')
        if compare
        else ('time_s', 'current_a')
    )
    missing = [c for c in needed if c not in cols]
    if missing:
        raise DataError(f'{args.cycle}: missing column(s) {missing}')
    n = cols['time_s'].size
    filler = {c: cols.get(c, cols['current_a'] * 0.0) for c in ('voltage_v', 'temperature_c')}
    data = PulseData.from_arrays(args.cycle, **{**filler, **cols})
    extras = {
        'speed_mps': cols.get('speed_mps', 0.0),
        't_air_c': cols.get('t_air_c', args.t_air),
        'soc': cols.get('soc'),
    }
    if extras['soc'] is not None and extras['soc'].size != n:
        raise DataError(f'{args.cycle}: column soc has the wrong length')
    return vehicle, data, extras


def _simulate(args: argparse.Namespace) -> dict[str, Any]:
    import numpy as np

    from motorace.model.battery import Pack

    vehicle, data, extras = _load(args, compare=False)
    pack = Pack.from_vehicle(vehicle, args.model, duct=args.duct or None)
    state = pack.initial_state(soc=args.soc0, t_cell_c=args.t0, h=args.h0)
    sim = pack.simulate(
        state,
        data.current_a,
        t_s=data.time_s,
        t_air_c=extras['t_air_c'],
        speed_mps=extras['speed_mps'],
    )
    dt = np.append(np.diff(sim.t_s), 0.0)
    return {
        'model': args.model,
        'duration_s': float(sim.t_s[-1] - sim.t_s[0]),
        'energy_out_kwh': float(np.sum(sim.voltage_v * sim.current_a * dt) / 3.6e6),
        'cell_heat_kwh': float(np.sum((sim.heat_w + sim.entropic_heat_w) * dt) / 3.6e6),
        'final_soc': sim.final.soc,
        'energy_remaining_kwh': float(pack.energy_wh(sim.final.soc)) / 1e3,
        'min_voltage_v': float(np.min(sim.voltage_v)),
        'peak_cell_temperature_c': float(np.max(sim.t_cell_c)),
        'over_temperature': bool(np.max(sim.t_cell_c) > pack.params.max_cell_temperature_c),
    }


def _compare(args: argparse.Namespace) -> dict[str, Any]:
    from motorace.model.battery import Pack
    from motorace.model.battery_fit import compare_variants, simulate_variants

    vehicle, data, extras = _load(args, compare=True)
    variants = {
        label: Pack.from_vehicle(
            vehicle, model, hysteresis=hyst, entropic=ent, duct=args.duct or None
        )
        for label, model, hyst, ent in _VARIANTS
    }
    sims = simulate_variants(
        variants, data, t_air_c=extras['t_air_c'], speed_mps=extras['speed_mps'], h0=args.h0
    )
    if args.plot:
        _plot(args.plot, sims, data)
    return {'cycle': args.cycle, 'variants': compare_variants(sims, data, true_soc=extras['soc'])}


def _plot(path: str, sims: dict, data) -> None:
    plt = pyplot()
    fig, (ax_v, ax_t) = plt.subplots(2, 1, sharex=True, figsize=(10, 7))
    ax_v.plot(data.time_s, data.voltage_v, 'k', lw=1.5, label='measured')
    ax_t.plot(data.time_s, data.temperature_c, 'k', lw=1.5, label='measured')
    for label, sim in sims.items():
        ax_v.plot(sim.t_s, sim.voltage_v, lw=0.8, label=label)
        ax_t.plot(sim.t_s, sim.t_cell_c, lw=0.8, label=label)
    ax_v.set_ylabel('pack voltage [V]')
    ax_t.set_ylabel('cell temperature [°C]')
    ax_t.set_xlabel('time [s]')
    ax_v.legend(fontsize=7)
    save_figure(fig, path, dpi=120)


def _render_cmp(result: dict[str, Any]) -> str:
    lines = [
        f'# {result["cycle"]}',
        f'{"model":22} {"V RMSE [V]":>10} {"T RMSE [K]":>10} {"T peak err":>10} {"SOC err":>8}',
    ]
    for label, m in result['variants'].items():
        soc = '—' if m['soc_error'] is None else f'{m["soc_error"]:.4f}'
        lines.append(
            f'{label:22} {m["voltage_rmse_v"]:10.3f} {m["temperature_rmse_c"]:10.2f} '
            f'{m["peak_temperature_error_c"]:10.2f} {soc:>8}'
        )
    return '\n'.join(lines)
