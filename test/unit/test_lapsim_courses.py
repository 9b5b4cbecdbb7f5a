"""Lap simulator on the shipped courses (acceptance figures) and the simulate CLI."""

import json

import numpy as np
import pytest

from motorace.cli import main
from motorace.commands.simulate import load_limits
from motorace.errors import DataError
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.lapsim import LapOptions, LapSimulator


@pytest.fixture(scope='module')
def tt_lap():
    sim = LapSimulator(load_vehicle('tt2018'))
    track = load_track('isle_of_man_tt')
    return sim, track, sim.simulate(track, LapOptions(mode='fast'))


def test_tt_lap_time_energy_and_battery(tt_lap):
    _, track, res = tt_lap
    assert 950.0 < res.lap_time_s < 1150.0  # thesis 1081.1 s simulated, 1138.6 s raced
    assert 18.0 < res.energy_kwh < 26.0  # thesis 22.5 kWh with global limits
    assert res.distance_m == pytest.approx(track.length_m)
    assert res.v_mps.max() < 76.0  # demand map knee at 9370-9530 rpm = 73.8-75.1 m/s
    assert res.max_cell_temp_c > 73.0  # unlimited deployment overheats the 2018 pack
    assert res.over_temperature_at_m is not None
    assert res.penalty_at_m is None  # default: report, do not enforce
    assert res.soc[-1] < 0.1


@pytest.mark.slow
def test_tt_nominal_map_within_one_percent_of_full_mode(tt_lap):
    sim, track, fast = tt_lap
    full = sim.simulate(track, LapOptions(mode='full'))
    assert full.lap_time_s == pytest.approx(fast.lap_time_s, rel=0.01)
    assert full.energy_kwh == pytest.approx(fast.energy_kwh, rel=0.02)
    assert full.iterations >= 2
    # the loaded-voltage map errs slow, not fast (thesis: the nominal map +9.1 s); the TT
    # lap runs the pack down to empty, so fast mode takes its second, sagged-bus round
    assert fast.lap_time_s >= full.lap_time_s
    assert fast.iterations == 2


def test_tt_enforced_limits_slow_the_lap(tt_lap):
    sim, track, free = tt_lap
    pen = sim.simulate(track, LapOptions(mode='fast', enforce_limits=True))
    assert pen.penalty_at_m == pytest.approx(free.over_temperature_at_m)
    assert pen.lap_time_s > free.lap_time_s + 30.0
    assert pen.energy_kwh < free.energy_kwh


def test_pikes_peak_hill_climb():
    res = LapSimulator(load_vehicle('pphic2019')).simulate(load_track('pikes_peak'))
    assert 500.0 < res.lap_time_s < 650.0  # thesis: 566 s ideal, 619 s raced
    assert res.v_mps[0] == 0.0  # standing start on an open course
    assert res.over_temperature_at_m is None
    assert 0.0 < res.final_soc < 0.6


def test_limits_file_is_a_step_function(tmp_path):
    path = tmp_path / 'limits.csv'
    path.write_text('s_m,torque_nm,speed_mps\n0,200,\n1000,120,60\n2500,,\n')
    lim = load_limits(path, np.array([0.0, 999.0, 1000.0, 2000.0, 3000.0]))
    np.testing.assert_array_equal(lim['torque_limit_nm'], [200, 200, 120, 120, np.inf])
    np.testing.assert_array_equal(lim['speed_limit_mps'], [np.inf, np.inf, 60, 60, np.inf])
    path.write_text('s_m,torque_nm\n0,200\n0,100\n')
    with pytest.raises(DataError, match='strictly increasing'):
        load_limits(path, np.zeros(3))
    path.write_text('s_m,torque_nm\n0,-5\n')
    with pytest.raises(DataError, match='line 2: torque_nm must be >= 0'):
        load_limits(path, np.zeros(3))


def test_cli_simulate_json_csv_and_plot(tmp_path, capsys):
    limits = tmp_path / 'limits.csv'
    limits.write_text('s_m,torque_nm\n0,150\n')
    out, png = tmp_path / 'trace.csv', tmp_path / 'lap.png'
    argv = ['--json', 'simulate', '--vehicle', 'tt2018', '--track', 'assen', '--fast']
    assert main([*argv, '--out', str(out), '--plot', str(png)]) == 0
    free = json.loads(capsys.readouterr().out)
    for key in ('lap_time_s', 'energy_kwh', 'final_soc', 'max_cell_temp_c', 'distance_m'):
        assert free[key] is not None
    assert 90.0 < free['lap_time_s'] < 130.0  # 4.5 km circuit
    assert len(out.read_text().splitlines()) == free['points'] + 1
    assert png.stat().st_size > 20_000
    assert main([*argv, '--torque-limits', str(limits), '--laps', '2']) == 0
    capped = json.loads(capsys.readouterr().out)
    assert len(capped['lap_times_s']) == 2
    assert capped['lap_times_s'][0] > free['lap_time_s']
    assert main(['simulate', '--vehicle', 'tt2018', '--track', 'pikes_peak', '--laps', '2']) == 2
    assert 'open course' in capsys.readouterr().err
