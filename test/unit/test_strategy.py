"""Deployment plans on Assen (and one slow TT check): constraints, thesis ordering, re-plan, CLI.

Assen is short, so the temperature tests use the TT bike with half its cells in parallel
(4× the cell heat) starting at 35 °C: the limit then binds within one lap.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from motorace.errors import ModelError
from motorace.strategy.deploy import Deployment
from motorace.strategy.laps import LapRunner, MidLapState, sub_track
from motorace.strategy.limits import read_limits, write_limits
from motorace.strategy.replan import replan
from motorace.strategy.strategies import Family, PlanSettings, make_plan

T_MAX = 43.0
T0 = 35.0


@pytest.fixture(scope='module')
def vehicle():
    from motorace.io.params import load_vehicle

    return load_vehicle('tt2018')


@pytest.fixture(scope='module')
def hot(vehicle):
    """Half the parallel cells: four times the heat per cell."""
    return dataclasses.replace(
        vehicle, battery=dataclasses.replace(vehicle.battery, cells_parallel=2)
    )


@pytest.fixture(scope='module')
def hot_duct(hot):
    import argparse

    from motorace.commands.plan import vehicle_from_args

    ducted = vehicle_from_args(argparse.Namespace(vehicle='tt2018', duct='40x6'))
    return dataclasses.replace(
        ducted, battery=dataclasses.replace(ducted.battery, cells_parallel=2)
    )


@pytest.fixture(scope='module')
def assen():
    from motorace.io.tracks import load_track

    return load_track('assen')


@pytest.fixture(scope='module')
def energy_plan(vehicle, assen):
    return make_plan(vehicle, assen, 'energy', PlanSettings(energy_kwh=1.3, track_key='assen'))


@pytest.fixture(scope='module')
def hot_plans(hot, hot_duct, assen):
    kw = {'max_cell_temp_c': T_MAX, 'initial_cell_temp_c': T0}
    return {
        'global': make_plan(hot, assen, 'global', PlanSettings(**kw)),
        'temperature': make_plan(hot, assen, 'temperature', PlanSettings(**kw)),
        'energy': make_plan(hot, assen, 'energy', PlanSettings(**kw)),
        'combined': make_plan(hot, assen, 'combined', PlanSettings(**kw)),
        'duct': make_plan(hot_duct, assen, 'combined', PlanSettings(**kw)),
    }


def _resimulate(plan, vehicle, track, tmp_path, **kw):
    """Write the limits file, read it back and simulate it on a fresh runner."""
    path = tmp_path / f'{plan.strategy}.yaml'
    write_limits(plan.limits, path)
    limits = read_limits(path)
    runner = LapRunner(vehicle, track, power_limit_w=limits.power_limit_w, **kw)
    return runner.simulate(limits)


def test_energy_plan_spends_the_target_when_resimulated(energy_plan, vehicle, assen, tmp_path):
    lap = _resimulate(energy_plan, vehicle, assen, tmp_path)
    assert lap.energy_kwh <= 1.3 * 1.005
    assert lap.energy_kwh >= 1.3 * 0.99  # the budget is used, not wasted
    assert lap.lap_time_s == pytest.approx(energy_plan.limits.predicted['lap_time_s'], abs=2e-3)
    ref = energy_plan.reference
    assert ref.energy_kwh > 1.3  # the target binds
    assert lap.lap_time_s > ref.lap_time_s
    # power cuts: some segments have zero torque, and the motor really is off there
    cut = [g for g in energy_plan.limits.segments if g.torque_limit_nm == 0.0]
    assert len(cut) >= 3
    torque, _ = energy_plan.limits.arrays(lap.s_m[:-1])
    assert np.all(lap.motor_torque_nm[:-1][torque == 0.0] <= 1e-6)


def test_clipping_beats_global_limits_at_the_same_energy(energy_plan, vehicle, assen):
    glob = make_plan(vehicle, assen, 'global', PlanSettings(energy_kwh=1.3))
    assert glob.result.energy_kwh <= 1.3 * 1.005
    assert energy_plan.result.lap_time_s < glob.result.lap_time_s - 0.5


def test_every_plan_meets_its_constraints_from_the_file(hot_plans, hot, hot_duct, assen, tmp_path):
    kw = {'max_cell_temp_c': T_MAX, 'initial_cell_temp_c': T0}
    for name, plan in hot_plans.items():
        lap = _resimulate(plan, hot_duct if name == 'duct' else hot, assen, tmp_path, **kw)
        assert lap.lap_time_s == pytest.approx(plan.result.lap_time_s, abs=2e-3), name
        assert min(lap.soc.min(), lap.final_soc) >= 0.0
        if name != 'energy':
            assert lap.max_cell_temp_c <= T_MAX + 0.5, name
            assert lap.max_cell_temp_c >= T_MAX - 0.5, name  # and the limit is used


def test_thesis_ordering(hot_plans):
    t = {k: p.result.lap_time_s for k, p in hot_plans.items()}
    # per-straight speed limits beat one global speed limit at the same T_max (thesis −7 s)
    assert t['temperature'] < t['global'] - 0.1
    # energy-limited alone overheats when energy does not bind
    assert hot_plans['energy'].result.max_cell_temp_c > T_MAX + 1.0
    assert hot_plans['energy'].summary()['constraints_met'] == {'soc': True}
    # ... and the thesis penalty (power off, coast) would cost it dearly
    penalty = hot_plans['energy'].penalty
    assert penalty.penalty_at_m is not None
    assert penalty.lap_time_s > t['global'] + 1.0
    assert hot_plans['temperature'].penalty is None
    # the cooling duct lets the power cuts run longer: faster still (thesis −29 s)
    assert t['duct'] < t['temperature'] - 0.5
    # combined thresholds are at least as good as temperature limits alone
    assert t['combined'] <= t['temperature'] + 0.05


def test_temperature_limits_sit_between_apex_and_peak_speeds(hot_plans):
    plan = hot_plans['temperature']
    top = plan.runner.top_speed_mps
    limited = 0
    for g, v in zip(plan.straights, plan.deployment.speed_limit_mps, strict=True):
        if np.isfinite(v):
            assert max(g.entry_speed_mps, g.exit_speed_mps) - 1e-9 <= v <= g.peak_speed_mps
            limited += v < g.peak_speed_mps - 0.5
    assert limited >= 1
    speeds = [g.speed_limit_mps for g in plan.limits.segments]
    assert max(speeds) <= top
    assert min(speeds) > 0.0
    assert plan.limits.power_limit_w == 120e3


def test_threshold_falls_as_energy_budget_grows(vehicle, assen):
    a = make_plan(vehicle, assen, 'energy', PlanSettings(energy_kwh=1.2))
    b = make_plan(vehicle, assen, 'energy', PlanSettings(energy_kwh=1.4))
    assert b.summary()['threshold'] < a.summary()['threshold']
    assert b.result.lap_time_s < a.result.lap_time_s


def _state(plan, distance_m, d_soc=0.0, d_temp=0.0):
    r = plan.result
    i = int(np.searchsorted(r.s_m, distance_m))
    return i, MidLapState(
        distance_m=float(r.s_m[i]),
        speed_mps=float(r.v_mps[i]),
        soc=float(r.soc[i]) + d_soc,
        cell_temp_c=float(r.t_cell_c[i]) + d_temp,
    )


def test_replan_on_prediction_keeps_the_plan(energy_plan):
    i, state = _state(energy_plan, 2200.0)
    new = replan(energy_plan, state)
    r = energy_plan.result
    assert new.evaluations <= 3
    assert new.start_m == pytest.approx(state.distance_m)
    total = r.t_s[i] + new.result.lap_time_s
    assert total == pytest.approx(r.lap_time_s, abs=0.3)
    used = float(np.sum(r.battery_power_w[:i] * np.diff(r.t_s)[:i])) / 3.6e6
    assert used + new.result.energy_kwh <= 1.3 * 1.005
    # straights behind are unchanged
    before = [g for g in energy_plan.limits.segments if g.end_m <= state.distance_m]
    assert before == [g for g in new.limits.segments if g.end_m <= state.distance_m]


def test_replan_that_misses_the_limit_searches_down_not_to_the_floor(hot_plans):
    """3-4 °C hotter than planned: the secant steps miss; the answer is not the floor.

    The lower bound (no deployment on the straights ahead) would coast the rest of the lap
    in 1500 s; the bracketed search deploys as much as the limit allows.
    """
    plan = hot_plans['combined']
    i, on_plan = _state(plan, 2000.0)
    rest = plan.result.lap_time_s - plan.result.t_s[i]
    for d_temp in (3.0, 4.0):
        _, hot_state = _state(plan, 2000.0, d_temp=d_temp)
        new = replan(plan, hot_state, max_laps=1)
        assert new.feasible
        assert new.result.max_cell_temp_c <= T_MAX + 0.05
        assert new.x > plan.family.lo
        assert new.result.lap_time_s < 1.3 * rest
        assert new.evaluations <= 1 + 1 + 5  # warm start, lower bound, bracketing laps
    assert replan(plan, on_plan, max_laps=1).evaluations == 1  # on the prediction: no search


def test_replan_when_hotter_deploys_less(hot_plans):
    plan = hot_plans['temperature']
    _, state = _state(plan, 2000.0)
    same = replan(plan, state)
    _, warm = _state(plan, 2000.0, d_temp=1.0)
    hotter = replan(plan, warm)
    assert hotter.result.max_cell_temp_c <= T_MAX + 0.5
    assert hotter.result.lap_time_s > same.result.lap_time_s
    assert hotter.x < same.x
    # and a replan of the replan works from its own prediction
    _, later = _state(plan, 3000.0)
    again = replan(hotter, later)
    assert again.start_m == pytest.approx(later.distance_m)
    with pytest.raises(ModelError):
        replan(plan, dataclasses.replace(state, distance_m=1e9))
    for bad in ({'soc': 1.2}, {'speed_mps': -1.0}, {'cell_temp_c': float('nan')}):
        with pytest.raises(ModelError):
            dataclasses.replace(state, **bad)


def test_pool_matches_serial(vehicle, assen, energy_plan):
    serial = LapRunner(vehicle, assen)
    pooled = LapRunner(vehicle, assen, workers=2)
    plans = [None, energy_plan.limits]
    for a, b in zip(serial.simulate_many(plans), pooled.simulate_many(plans), strict=True):
        np.testing.assert_array_equal(a.v_mps, b.v_mps)
        assert a.energy_kwh == b.energy_kwh


def test_sub_track_is_the_rest_of_the_lap(assen):
    rest = sub_track(assen, 100)
    assert not rest.closed
    assert rest.n_points == assen.n_points - 100 + 1
    assert rest.length_m == pytest.approx(assen.length_m - assen.s_m[100])
    assert rest.curvature_1pm[-1] == assen.curvature_1pm[0]  # the finish is the start line
    with pytest.raises(ModelError):
        sub_track(assen, assen.n_points)


def test_bad_inputs(vehicle, assen):
    with pytest.raises(ModelError):
        make_plan(vehicle, assen, 'fastest')
    with pytest.raises(ModelError):
        make_plan(vehicle, assen, 'energy', PlanSettings(energy_kwh=-1.0))
    with pytest.raises(ModelError):
        PlanSettings(tol=0.5)
    with pytest.raises(ModelError, match='power limit'):
        make_plan(vehicle, assen, 'energy', PlanSettings(power_limit_w='120 kW'))
    with pytest.raises(ModelError, match='lap mode'):
        LapRunner(vehicle, assen, mode='slow')


def test_family_without_frontier_or_speed_range_is_a_model_error():
    base = Deployment.full(3)
    with pytest.raises(ModelError, match='no sensitivity frontier'):
        Family(kind='clip', base=base, lo=0.0, hi=1.0).deployment(0.5)
    with pytest.raises(ModelError, match='no per-straight speed range'):
        Family(kind='speed', base=base, lo=0.0, hi=1.0).settings(base)
    # a global family needs neither
    dep = Family(kind='global', base=base, lo=0.0, hi=1.0).deployment(42.0)
    np.testing.assert_array_equal(dep.speed_limit_mps, [42.0, 42.0, 42.0])


def test_cli_plan_json_file_and_plot(tmp_path, capsys):
    from motorace.cli import main

    out = tmp_path / 'limits.yaml'
    argv = [
        '--json',
        'plan',
        '--vehicle',
        'tt2018',
        '--track',
        'assen',
        '--strategy',
        'energy',
        '--energy-kwh',
        '1.3',
        '--workers',
        '1',
        '--out',
        str(out),
        '--plot',
    ]
    assert main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    assert {'lap_time_s', 'energy_kwh', 'max_cell_temp_c', 'straights'} <= set(result)
    assert result['energy_kwh'] <= 1.3 * 1.005
    for g in result['straights']:
        assert set(g) == {'start_m', 'end_m', 'speed_limit_mps', 'torque_limit_nm'}
    limits = read_limits(out)
    assert [g.as_dict() for g in limits.segments] == result['straights']
    assert limits.track == 'assen'
    assert (tmp_path / 'limits.png').stat().st_size > 10_000


@pytest.mark.parametrize(
    'extra', [['--duct', '40by6'], ['--out', 'limits.csv'], ['--energy-kwh', '-2'], ['--soc', '0']]
)
def test_cli_plan_user_errors(extra, capsys):
    from motorace.cli import main

    argv = ['plan', '--vehicle', 'tt2018', '--track', 'assen', '--workers', '1', *extra]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1
    assert 'error' in err


@pytest.mark.slow
def test_tt_energy_and_temperature_plans(vehicle, tmp_path):
    from motorace.io.tracks import load_track

    tt = load_track('isle_of_man_tt')
    energy = make_plan(vehicle, tt, 'energy', PlanSettings(energy_kwh=22.5, workers=2))
    temp = make_plan(vehicle, tt, 'temperature', PlanSettings(workers=2))
    lap_e = _resimulate(energy, vehicle, tt, tmp_path)
    lap_t = _resimulate(temp, vehicle, tt, tmp_path)
    assert lap_e.energy_kwh <= 22.5 * 1.005
    assert lap_t.max_cell_temp_c <= 73.5
    assert lap_e.max_cell_temp_c > 73.0  # energy-limited at 22.5 kWh overheats (thesis 19.45)
    assert len(energy.straights) >= 50  # thesis: 68 straights on the TT


def test_open_course_pikes_peak(tmp_path):
    from motorace.io.params import load_vehicle
    from motorace.io.tracks import load_track

    vehicle = load_vehicle('pphic2019')
    pp = load_track('pikes_peak')
    assert not pp.closed
    plan = make_plan(
        vehicle, pp, 'energy', PlanSettings(energy_kwh=5.5, samples=5, max_apex_speed_mps=50.0)
    )
    assert plan.result.t_s[0] == 0.0
    assert plan.result.v_mps[0] == 0.0  # standing start up the mountain
    lap = _resimulate(plan, vehicle, pp, tmp_path)
    assert lap.energy_kwh <= 5.5 * 1.005
    assert lap.energy_kwh < plan.reference.energy_kwh
    rest = sub_track(pp, 10)
    assert rest.n_points == pp.n_points - 10
    assert rest.length_m == pytest.approx(pp.length_m - pp.s_m[10])
