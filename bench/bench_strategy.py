"""Deployment planner on the TT (tt2018, 2 workers): plan times, re-plan, thesis ordering."""

from __future__ import annotations

import argparse
import resource
import time

from bench import Figure


def _cpu() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _timed(func):
    """Result, wall time and CPU time (this process and its finished workers)."""
    start, cpu = time.perf_counter(), _cpu()
    out = func()
    return out, time.perf_counter() - start, _cpu() - cpu


def run() -> list[Figure]:
    from motorace.commands.plan import vehicle_from_args
    from motorace.io.params import load_vehicle
    from motorace.io.tracks import load_track
    from motorace.strategy.laps import MidLapState
    from motorace.strategy.replan import replan
    from motorace.strategy.strategies import PlanSettings, make_plan

    vehicle = load_vehicle('tt2018')
    duct = vehicle_from_args(argparse.Namespace(vehicle='tt2018', duct='40x6'))
    tt = load_track('isle_of_man_tt')
    make_plan(vehicle, load_track('assen'), 'energy')  # warm the GGV/drive-map caches

    energy, t_energy, c_energy = _timed(
        lambda: make_plan(vehicle, tt, 'energy', PlanSettings(energy_kwh=22.5, workers=2))
    )
    temp, t_temp, c_temp = _timed(
        lambda: make_plan(vehicle, tt, 'temperature', PlanSettings(workers=2))
    )
    glob = make_plan(vehicle, tt, 'global', PlanSettings(workers=2))
    ducted = make_plan(duct, tt, 'energy', PlanSettings(workers=2))
    combined = make_plan(vehicle, tt, 'combined', PlanSettings(workers=2))
    r = temp.result
    i = int(r.s_m.searchsorted(30000.0))
    state = MidLapState(
        distance_m=float(r.s_m[i]),
        speed_mps=float(r.v_mps[i]),
        soc=float(r.soc[i]) - 0.01,
        cell_temp_c=float(r.t_cell_c[i]) + 1.0,
    )
    again, t_replan, c_replan = _timed(lambda: replan(temp, state))
    return [
        Figure('plan energy TT, 22.5 kWh (2 workers)', t_energy, 's', '< 10 s'),
        Figure('  CPU time (all processes; wall ≈ CPU/2 idle)', c_energy, 's', '< 20 s'),
        Figure('  energy plan: energy used', energy.result.energy_kwh, 'kWh', '<= 22.61'),
        Figure(
            '  energy plan: peak cell temperature',
            energy.result.max_cell_temp_c,
            '°C',
            'overheats (> 73)',
        ),
        Figure('plan temperature TT, 73 °C, 120 kW (2 workers)', t_temp, 's', '< 60 s'),
        Figure('  CPU time (all processes)', c_temp, 's', '< 120 s'),
        Figure('  temperature plan: peak cell temperature', r.max_cell_temp_c, '°C', '<= 73.5'),
        Figure('re-plan from 30 km (+1 °C, −1 % SOC)', t_replan, 's', '< 1 s'),
        Figure('  CPU time', c_replan, 's', '< 1 s'),
        Figure('  re-plan laps simulated', again.evaluations, '', '<= 3'),
        Figure('lap global limits, 73 °C, 120 kW', glob.result.lap_time_s, 's', 'thesis 1081'),
        Figure(
            'lap temperature − global', r.lap_time_s - glob.result.lap_time_s, 's', 'thesis −7'
        ),
        Figure(
            'lap combined − global, no duct',
            combined.result.lap_time_s - glob.result.lap_time_s,
            's',
            'thesis 1065.1 − 1081 = −16',
        ),
        Figure(
            'lap energy + 40×6 duct − global',
            ducted.result.lap_time_s - glob.result.lap_time_s,
            's',
            'thesis 1051.2 − 1081 = −29',
        ),
        Figure(
            '  duct plan: peak cell temperature', ducted.result.max_cell_temp_c, '°C', '<= 73.5'
        ),
    ]
