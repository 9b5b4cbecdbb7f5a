"""Sweeps of real laps: local pool = serial bit for bit, known answers, resume, error rows, CLI."""

import csv
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from motorace.cli import main
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.lapsim import LapOptions, LapSimulator
from motorace.strategy.strategies import PlanSettings, make_plan
from motorace.sweep.cache import PointCache
from motorace.sweep.evaluate import METRICS
from motorace.sweep.executors import LocalExecutor
from motorace.sweep.grid import Study, make_axis
from motorace.sweep.overrides import RunOptions
from motorace.sweep.study import run_study

HAVE_PYARROW = importlib.util.find_spec('pyarrow') is not None
MASSES = '300,380,400'
DRAGS = '0.30,0.335,0.36'
MASSES_2, DRAGS_2, SUBSET_2 = '300,380', '0.30,0.335', (0, 1, 3, 4)  # 2x2 corner of the 3x3


def study(masses=MASSES, drags=DRAGS, track='assen', **options):
    return Study(
        vehicle='tt2018',
        track=track,
        options=RunOptions(**options),
        axes=(make_axis('mass_kg', masses, 'test'), make_axis('cd_a_m2', drags, 'test')),
    )


def metrics(table):
    return [tuple(row[m] for m in METRICS) for row in table.rows]


@pytest.fixture(scope='module')
def pooled():
    """3x3 on Assen on two forked workers, run first so the workers build their own tables."""
    return run_study(study(), executor=LocalExecutor(2))


@pytest.fixture(scope='module')
def serial(pooled):
    return run_study(study(), executor=LocalExecutor(1))


@pytest.mark.slow
def test_two_workers_give_the_serial_numbers_bit_for_bit(pooled, serial):
    assert pooled.computed == serial.computed == 9
    assert metrics(pooled) == metrics(serial)
    assert all(isinstance(row['lap_time_s'], float) for row in serial.rows)


def test_base_point_is_the_plain_lap_of_the_shipped_vehicle(serial):
    base = serial.rows[4]  # 380 kg, 0.335 m²: exactly tt2018.yaml
    assert (base['mass_kg'], base['cd_a_m2']) == (380.0, 0.335)
    lap = LapSimulator(load_vehicle('tt2018')).simulate(
        load_track('assen'), LapOptions(mode='fast')
    )
    assert base['lap_time_s'] == lap.lap_time_s
    assert base['energy_kwh'] == lap.energy_kwh
    assert base['max_cell_temp_c'] == lap.max_cell_temp_c
    assert base['laps'] == 1
    assert base['feasible'] is None


def test_lap_time_and_energy_rise_with_mass_and_drag(serial):
    lap = [[serial.rows[3 * i + j]['lap_time_s'] for j in range(3)] for i in range(3)]
    energy = [[serial.rows[3 * i + j]['energy_kwh'] for j in range(3)] for i in range(3)]
    for i in range(3):
        assert lap[i][0] < lap[i][1] < lap[i][2]
        assert energy[i][0] < energy[i][1] < energy[i][2]
        assert lap[0][i] < lap[1][i] < lap[2][i]
        assert energy[0][i] < energy[1][i] < energy[2][i]
    # Assen is grip-limited: 100 kg costs well under a second, 20 % CdA a few tenths
    assert 0.3 < lap[2][1] - lap[0][1] < 1.5
    assert 0.1 < lap[1][2] - lap[1][0] < 1.0


def test_resume_computes_only_the_missing_points(tmp_path, serial):
    cache = PointCache(tmp_path)
    first = run_study(study(masses='300', drags=DRAGS_2), cache=cache)
    assert (first.computed, first.cached) == (2, 0)
    full = run_study(study(masses=MASSES_2, drags=DRAGS_2), cache=cache)
    assert (full.computed, full.cached) == (2, 2)
    assert [r['cached'] for r in full.rows] == [True, True, False, False]
    assert metrics(full) == [metrics(serial)[i] for i in SUBSET_2]
    again = run_study(study(masses=MASSES_2, drags=DRAGS_2), cache=cache)
    assert (again.computed, again.cached) == (0, 4)
    assert [r['key'] for r in again.rows] == [serial.rows[i]['key'] for i in SUBSET_2]


def test_changed_options_are_new_points(tmp_path):
    cache = PointCache(tmp_path)
    run_study(study(masses='380', drags='0.335'), cache=cache)
    other = run_study(study(masses='380', drags='0.335', initial_soc=0.9), cache=cache)
    assert other.computed == 1
    assert other.rows[0]['final_soc'] < 0.9


def test_impossible_vehicle_is_an_error_row_and_the_rest_completes():
    table = run_study(study(masses='-200:400:4', drags='0.335', track='mugello'))
    assert [r['mass_kg'] for r in table.rows] == [-200.0, 0.0, 200.0, 400.0]
    assert [r['status'] for r in table.rows] == ['error', 'error', 'ok', 'ok']
    assert table.errors == 2
    assert table.rows[0]['error'] == (
        'ConfigError: tt2018.yaml [mass_kg=-200.0, cd_a_m2=0.335]: '
        'chassis.mass_kg: -200.0 is out of range (must be > 0.0)'
    )
    assert 'chassis.mass_kg: 0.0 is out of range' in table.rows[1]['error']
    assert all(r[m] is None for r in table.rows[:2] for m in METRICS)
    assert all(isinstance(r['lap_time_s'], float) for r in table.rows[2:])


@pytest.mark.slow
def test_planner_points_are_the_plans_of_motorace_plan():
    """An energy-target axis: each point is make_plan's plan, more energy is faster."""
    table = run_study(
        Study(
            vehicle='tt2018',
            track='assen',
            options=RunOptions(strategy='energy'),
            axes=(make_axis('energy_kwh', '1.4,1.6', 'test'),),
        )
    )
    plan = make_plan(
        load_vehicle('tt2018'),
        load_track('assen'),
        'energy',
        PlanSettings(energy_kwh=1.6, track_key='assen'),
    )
    low, high = table.rows
    assert high['lap_time_s'] == plan.result.lap_time_s
    assert high['energy_kwh'] == plan.result.energy_kwh
    assert high['laps'] == plan.evaluations
    assert low['feasible'] is high['feasible'] is True
    assert low['energy_kwh'] <= 1.4 < high['energy_kwh'] <= 1.6  # full deployment: 1.71 kWh
    assert low['lap_time_s'] > high['lap_time_s']


def _cli(capsys, *argv):
    code = main(['--json', 'sweep', *argv])
    out, err = capsys.readouterr()
    return code, (json.loads(out) if code == 0 else None), err


def test_cli_writes_an_exact_csv_and_a_plot(tmp_path, capsys, serial):
    out = tmp_path / 'sweep.csv'
    code, result, _ = _cli(
        capsys,
        *('--vehicle', 'tt2018', '--track', 'assen', '--vary', f'mass_kg={MASSES_2}'),
        *('--vary', f'cd_a_m2={DRAGS_2}', '--workers', '1', '--out', str(out), '--plot'),
        *('--cache-dir', str(tmp_path / 'cache')),
    )
    assert code == 0
    assert (result['points'], result['errors']) == (4, 0)
    assert result['plot'] == str(out.with_suffix('.png'))
    assert out.with_suffix('.png').stat().st_size > 20_000
    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0])[:4] == ['point', 'mass_kg', 'cd_a_m2', 'status']
    for name in ('lap_time_s', 'energy_kwh', 'max_cell_temp_c'):
        assert [float(r[name]) for r in rows] == [serial.rows[i][name] for i in SUBSET_2]
    assert result['best']['mass_kg'] == 300.0


@pytest.mark.parametrize(
    ('argv', 'message'),
    [
        (
            ['--vary', 'masss_kg=1,2'],
            "masss_kg: unknown parameter (did you mean 'chassis.mass_kg'?)",
        ),
        (['--vary', 'mass_kg=1,2', '--out', 'x.txt'], 'use a .csv or .parquet'),
        (['--vary', 'mass_kg=1,2', '--energy-kwh', '-1'], '--energy-kwh: -1 is out of range'),
        (['--vary', 'mass_kg=1,2', '--set', 'turns=165,205'], 'one value only'),
        pytest.param(
            ['--vary', 'mass_kg=1,2', '--out', 'x.parquet'],
            'Parquet needs pyarrow',
            marks=pytest.mark.skipif(HAVE_PYARROW, reason='pyarrow installed'),
        ),
        ([], 'nothing to sweep'),
    ],
)
def test_cli_user_errors_are_one_line(tmp_path, capsys, argv, message):
    code, _, err = _cli(
        capsys,
        *('--vehicle', 'tt2018', '--track', 'mugello', '--workers', '1'),
        *('--cache-dir', str(tmp_path), *argv),
    )
    assert code == 2
    assert err.count('\n') == 1
    assert message in err


@pytest.mark.slow
def test_killed_study_resumes_where_it_stopped(tmp_path):
    """SIGKILL the CLI mid-study; the rerun computes exactly the points not yet cached."""
    cache = tmp_path / 'cache'
    argv = [
        *(sys.executable, '-m', 'motorace', '--json', 'sweep', '--vehicle', 'tt2018'),
        *('--track', 'mugello', '--vary', 'mass_kg=320:420:6', '--workers', '1'),
        *('--cache-dir', str(cache)),
    ]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60.0
        while len(PointCache(cache)) < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    done = len(PointCache(cache))
    assert 2 <= done < 6
    rerun = subprocess.run(argv, capture_output=True, text=True, check=True)
    result = json.loads(rerun.stdout)
    assert (result['computed'], result['cached'], result['errors']) == (6 - done, done, 0)
    lap = [r['lap_time_s'] for r in result['rows']]
    assert lap == sorted(lap)  # heavier is slower, cached and new points alike
