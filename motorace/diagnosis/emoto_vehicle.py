"""A vehicle file for the eMoto kart-circuit bike, built from one of its own logs.

What the log shows is fitted on its first part (``fit_fraction``); what it cannot show is
an assumption, listed in the file's description and in :data:`ASSUMED`:

- ``G / r`` from motor speed against GPS speed (median ratio above 5 m/s); r assumed
  0.30 m, the sprocket pair chosen to match ``G`` best;
- pack: 29 cells in series (BMS), a constant R0 and an RC pair (R1, τ1) of the cell, and
  the cell capacity, fitted to the pack voltage from the measured current (Nelder–Mead on
  the RC-1 model, :class:`~motorace.model.battery.Pack`), the convection coefficient fitted
  to the hottest pack sensor;
- motor: Rs, ψ, Ld, Lq by linear least squares on the steady dq voltage equations
  ``u_d = Rs i_d − ω_e Lq i_q``, ``u_q = Rs i_q + ω_e (Ld i_d + ψ)`` (5.1–5.2) with
  ``ω_e = p ω_m``, p assumed 5; torque demand map = the log's torque envelope per speed.
"""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path
from typing import Any, TypedDict

import numpy as np

from motorace.atomic import open_atomic
from motorace.diagnosis.log import DiagLog, load_log
from motorace.errors import DataError

__all__ = ['ASSUMED', 'fit_emoto_vehicle', 'fit_motor_dq', 'fit_pack']


class _Assumed(TypedDict):
    rear_rolling_radius_m: float
    pole_pairs: int
    mass_kg: float
    cell_mass_kg: float
    cells_parallel: int


ASSUMED: _Assumed = {
    'rear_rolling_radius_m': 0.30,
    'pole_pairs': 5,
    'mass_kg': 220.0,
    'cell_mass_kg': 0.07,
    'cells_parallel': 1,
}
"""Values the log cannot show (chassis and geometry otherwise as tt2018, scaled)."""


def _fit_part(log: DiagLog, fit_fraction: float) -> DiagLog:
    return log.window(0, round(fit_fraction * log.t_s.size))


def gear_over_radius(log: DiagLog) -> float:
    """``G / r`` (1/m): median motor speed over GPS speed above 5 m/s."""
    v, w = log['gps_speed_mps'], np.abs(log['motor_speed_rad_s'])
    ok = np.isfinite(v) & np.isfinite(w) & (v > 5.0)
    if ok.sum() < 10:
        raise DataError(f'{log.source}: fewer than 10 samples above 5 m/s with GPS and rpm')
    return float(np.median(w[ok] / v[ok]))


def fit_motor_dq(log: DiagLog, pole_pairs: int) -> dict[str, float]:
    """Rs, ψ, Ld, Lq from the steady dq voltage equations (5.1–5.2), bounded least squares."""
    from scipy.optimize import lsq_linear

    need = ('id_a', 'iq_a', 'ud_v', 'uq_v', 'motor_speed_rad_s')
    if not log.has(*need):
        raise DataError(f'{log.source}: the dq fit needs {", ".join(need)}')
    i_d, i_q, u_d, u_q = (log[k] for k in need[:4])
    w_e = pole_pairs * log['motor_speed_rad_s']
    ok = np.isfinite(i_d + i_q + u_d + u_q + w_e) & (np.abs(w_e) > 50.0)
    if ok.sum() < 20:
        raise DataError(f'{log.source}: fewer than 20 spinning samples for the dq fit')
    i_d, i_q, u_d, u_q, w_e = (x[ok] for x in (i_d, i_q, u_d, u_q, w_e))
    zero = np.zeros_like(i_d)
    # unknowns [Rs, Ld, Lq, ψ]
    a = np.block(
        [
            [i_d[:, None], zero[:, None], -(w_e * i_q)[:, None], zero[:, None]],
            [i_q[:, None], (w_e * i_d)[:, None], zero[:, None], w_e[:, None]],
        ]
    )
    b = np.concatenate((u_d, u_q))
    x = lsq_linear(a, b, bounds=(0.0, np.inf)).x  # Rs, Ld, Lq and ψ are all >= 0
    rms = float(np.sqrt(np.mean((a @ x - b) ** 2)))
    return {
        'rs_ohm': float(x[0]),
        'ld_h': float(x[1]),
        'lq_h': float(x[2]),
        'psi_wb': float(x[3]),
        'rms_v': rms,
        'samples': int(ok.sum()),
    }


def _linear_pack(log: DiagLog, pack) -> tuple[float, float]:
    """Start values: cell resistance and capacity from ``V = E0 − R I + ċ t`` (no precharge)."""
    v, i = log['voltage_v'], log['current_a']
    ok = np.isfinite(v + i)
    ok &= v > 0.9 * np.median(v[ok])
    a = np.column_stack((np.ones(ok.sum()), i[ok], log.t_s[ok]))
    (e0, r_pack, drift), *_ = np.linalg.lstsq(a, v[ok], rcond=None)
    p = pack.params
    r_cell = max(-r_pack, 1e-5) * p.cells_parallel / p.cells_series
    soc = float(pack.soc_from_ocv(e0 / p.cells_series))
    slope = float(np.gradient(pack.ocv(np.array([soc - 0.01, soc, soc + 0.01])), 0.01)[1])
    mean_i = float(np.mean(i[ok])) / p.cells_parallel
    dz_dt = max(-drift / p.cells_series / max(slope, 1e-3), 1e-7)
    return r_cell, float(np.clip(mean_i / dz_dt / 3600.0, 0.5, 400.0))


def _pack_with(
    base, r0: float, r1: float, tau1: float, capacity_ah: float, h_conv: float, cp: float
):
    const = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0)
    params = dataclasses.replace(
        base.params,
        cell_capacity_ah=capacity_ah,
        r0_coeffs=(*const, r0, 0.0),
        r1_coeffs=(*const, r1, 0.0),
        tau1_coeffs=(*const, tau1, 0.0),
        r_fixed_ohm=r0 + r1,
        cell_cp_jpkgk=cp,
        thermal=dataclasses.replace(base.params.thermal, h_conv_wpm2k=h_conv),
    )
    return dataclasses.replace(base, params=params)


def fit_pack(log: DiagLog, vehicle) -> dict[str, float]:
    """Cell R0, R1, τ1, capacity (voltage), convection and heat capacity (temperature)."""
    from scipy.optimize import minimize

    from motorace.diagnosis.causes import nominal_effects
    from motorace.diagnosis.channels import Context, predict
    from motorace.model.battery import Pack

    if not log.has('current_a', 'voltage_v'):
        raise DataError(f'{log.source}: the pack fit needs current_a and voltage_v')

    base_pack = Pack.from_vehicle(vehicle)

    def error(pack, channel: str) -> float:
        ctx = Context(dataclasses.replace(vehicle, battery=pack.params), log)
        ctx.__dict__['pack'] = pack  # the cached property, set to the trial pack
        p = predict(ctx, nominal_effects(ctx.vehicle), ['battery'])[channel]
        r = p.residual[p.mask]
        return float(np.mean(r * r)) if r.size else np.inf

    def f(x) -> float:
        r0, r1, tau1, cap = np.exp(x)
        return error(_pack_with(base_pack, r0, r1, tau1, cap, 10.0, cp0), 'pack_voltage')

    r_cell, cap0 = _linear_pack(log, base_pack)
    cp0 = base_pack.params.cell_cp_jpkgk
    x0 = np.log([0.7 * r_cell, 0.3 * r_cell, 20.0, cap0])
    bounds = [(v - 2.5, v + 2.5) for v in x0[:3]] + [(np.log(0.5), np.log(450.0))]
    res = minimize(f, x0, method='Powell', bounds=bounds, options={'xtol': 1e-3, 'ftol': 1e-6})
    r0, r1, tau1, cap = (float(v) for v in np.exp(res.x))
    h, cp = 10.0, cp0
    if log.has('temperature_c'):

        def g(y) -> float:
            pack = _pack_with(base_pack, r0, r1, tau1, cap, *np.exp(y))
            return error(pack, 'cell_temperature')

        bounds_t = [(np.log(0.5), np.log(200.0)), (np.log(150.0), np.log(4500.0))]
        fit = minimize(g, np.log([h, cp0]), method='Powell', bounds=bounds_t)
        h, cp = (float(v) for v in np.exp(fit.x))
    return {
        'r0_ohm': r0,
        'r1_ohm': r1,
        'tau1_s': tau1,
        'capacity_ah': cap,
        'h_conv_wpm2k': h,
        'cell_cp_jpkgk': cp,
        'voltage_rmse_v': float(np.sqrt(res.fun)),
    }


def _demand_map(log: DiagLog) -> tuple[list[float], list[float]]:
    rpm = np.abs(log['motor_speed_rad_s']) * 30.0 / np.pi
    torque = log['torque_nm']
    ok = np.isfinite(rpm) & np.isfinite(torque)
    top = float(np.nanpercentile(rpm[ok], 99.5))
    edges = np.linspace(0.0, top, 9)
    peaks = []
    for lo, hi in itertools.pairwise(edges):
        sel = ok & (rpm >= lo) & (rpm < hi)
        peaks.append(float(np.percentile(torque[sel], 99)) if sel.sum() > 5 else np.nan)
    envelope = np.maximum.accumulate(np.nan_to_num(peaks[::-1], nan=0.0))[::-1]  # non-increasing
    speeds = [0.0, *[float(x) for x in edges[1:-1]], top * 1.1]
    return speeds, [round(float(t), 1) for t in (*envelope, 0.0)]


def fit_emoto_vehicle(
    log_path: str | Path, out_path: str | Path, *, fit_fraction: float = 0.6
) -> dict[str, Any]:
    """Fit the eMoto vehicle on the first ``fit_fraction`` of an imported log; write YAML."""
    import yaml

    from motorace.config import as_dict
    from motorace.io.params import load_vehicle
    from motorace.model.battery import Pack

    template = load_vehicle('tt2018')
    log = _fit_part(load_log(log_path, dt_s=0.2), fit_fraction)
    k = gear_over_radius(log)
    radius = ASSUMED['rear_rolling_radius_m']
    gear = k * radius
    n1 = min(range(10, 21), key=lambda n: abs(round(n * gear) / n - gear))
    n2 = round(n1 * gear)
    p = ASSUMED['pole_pairs']
    dq = fit_motor_dq(log, p)
    battery = dataclasses.replace(
        template.battery,
        cells_series=29,
        cells_parallel=ASSUMED['cells_parallel'],
        cell_mass_kg=ASSUMED['cell_mass_kg'] * 29,
        r_dc_ohm=0.0,
        hysteresis_m1_v=0.0,
        duct=dataclasses.replace(template.battery.duct, enabled=False),
    )
    stub = dataclasses.replace(template, battery=battery)
    cell = fit_pack(log, stub)
    speeds, torques = _demand_map(log)
    iq_max = float(np.nanmax(np.abs(log['iq_a'])))
    motor = dataclasses.replace(
        template.motor,
        pole_pairs=p,
        turns=1,
        reference_turns=1,
        stator_resistance_ohm=max(dq['rs_ohm'], 1e-4),
        psi_e_poly_wb=(0.0, 0.0, dq['psi_wb']),
        l_d_poly_h=(0.0, 0.0, 0.0, max(dq['ld_h'], 1e-6)),
        l_q_poly_h=(0.0, 0.0, 0.0, max(dq['lq_h'], dq['ld_h'], 1e-6)),
        max_speed_rpm=speeds[-1],
        current_limit_a=round(iq_max * 1.05, 1),
        demand_speed_rpm=tuple(speeds),
        demand_torque_nm=tuple(torques),
        iron_full_load_current_a=round(iq_max, 1),
    )
    fitted = _pack_with(
        Pack.from_vehicle(stub),
        cell['r0_ohm'],
        cell['r1_ohm'],
        cell['tau1_s'],
        cell['capacity_ah'],
        cell['h_conv_wpm2k'],
        cell['cell_cp_jpkgk'],
    ).params
    current = log['current_a']
    vehicle = dataclasses.replace(
        template,
        name='emoto',
        description=(
            f'eMoto kart-circuit bike (29S, ~118 V), fitted by motorace diagnose --fit-vehicle '
            f'on the first {fit_fraction:.0%} of {Path(log_path).name}; assumed: {ASSUMED}'
        ),
        chassis=dataclasses.replace(template.chassis, mass_kg=ASSUMED['mass_kg']),
        tyres=dataclasses.replace(
            template.tyres, rear_rolling_radius_m=radius, front_rolling_radius_m=radius
        ),
        driveline=dataclasses.replace(
            template.driveline, motor_sprocket_teeth=n1, wheel_sprocket_teeth=n2
        ),
        motor=motor,
        inverter=dataclasses.replace(
            template.inverter,
            max_dc_voltage_v=150.0,
            dc_current_limit_a=round(float(np.nanmax(current)) * 1.1, 1),
            dc_power_limit_w=round(float(np.nanmax(current * log['voltage_v'])) * 1.1, -2),
        ),
        battery=fitted,
    )
    out = Path(out_path)
    with open_atomic(out, 'w', encoding='utf-8') as fh:
        fh.write(f'# eMoto bike, fitted from {Path(log_path).name} by motorace diagnose\n')
        yaml.safe_dump(as_dict(vehicle), fh, sort_keys=False, allow_unicode=True)
    return {
        'vehicle_file': str(out),
        'summary': {
            'gear_over_radius_1pm': round(k, 3),
            'sprockets': f'{n1}/{n2}',
            'cell': {key: round(v, 6) for key, v in cell.items()},
            'motor_dq': {key: round(v, 6) for key, v in dq.items()},
            'demand_torque_nm': torques,
        },
    }
