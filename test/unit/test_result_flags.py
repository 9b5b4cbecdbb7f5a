"""Results that violate their limits say so: simulate, plan, replay (issue 19), exit 3."""

import json

import pytest

from motorace import replay
from motorace.cli import EXIT_VIOLATED, main
from motorace.commands.simulate import _crossings
from motorace.io import bags
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.effects import apply_effects
from motorace.model.lapsim import LapOptions, LapSimulator
from motorace.model.powertrain import peak_torque_nm
from motorace.strategy import STRATEGIES
from motorace.strategy.limits import read_limits, write_limits
from motorace.strategy.strategies import PlanSettings, make_plan
from motorace.synth.session import RideSpec, synth_session

NS = 1_000_000_000


def _json(capsys, *argv):
    code = main(['--json', *argv])
    captured = capsys.readouterr()
    return code, json.loads(captured.out), captured.err


def test_tt_lap_that_runs_the_pack_empty_is_flagged_and_exits_3(capsys):
    """The TT flat out: over 73 °C at ~54.1 km, pack empty at ~59.6 km (fast mode; full: 54.0)."""
    argv = ['simulate', '--vehicle', 'tt2018', '--track', 'isle_of_man_tt', '--fast']
    code, out, err = _json(capsys, *argv)
    assert code == EXIT_VIOLATED == 3
    assert out['valid'] is False
    assert out['soc_empty_at_m'] == pytest.approx(59_600, abs=500)
    assert out['over_temperature_at_m'] == pytest.approx(54_070, abs=500)
    assert out['final_soc'] < 0.0  # not clamped: the charge the lap lacks
    assert out['cell_temp_limit_c'] == 73.0
    assert len(out['violations']) == 2
    assert 'pack empty (SOC 0) at 59.' in out['violations'][0]
    assert 'cell temperature limit 73 °C crossed at 54.' in out['violations'][1]
    lines = err.strip().splitlines()
    assert len(lines) == 2
    assert all(line.startswith('motorace: warning: ') for line in lines)
    # with the penalty the lap is what the rules allow: valid, exit 0
    code, out, _ = _json(capsys, *argv, '--enforce-limits')
    assert code == 0
    assert out['valid'] is True
    assert out['penalty_at_m'] == pytest.approx(54_070, abs=500)


def test_a_lap_within_its_limits_is_valid_and_its_plot_marks_nothing(tmp_path, capsys):
    png = tmp_path / 'lap.png'
    argv = ['simulate', '--vehicle', 'tt2018', '--track', 'assen', '--fast', '--plot', str(png)]
    code, out, err = _json(capsys, *argv)
    assert code == 0
    assert (out['valid'], out['violations'], err) == (True, [], '')
    assert png.read_bytes()[:4] == b'\x89PNG'


def test_the_plot_marks_both_crossings_where_they_happen():
    vehicle = load_vehicle('tt2018')
    lap = LapSimulator(vehicle).simulate(load_track('isle_of_man_tt'), LapOptions())
    assert not lap.valid  # hot cells, then an empty pack
    marks = _crossings(lap)
    assert [m[1] for m in marks] == ['pack empty', 'over temperature']
    assert marks[0][0] == lap.soc_empty_at_m
    assert marks[1][0] == lap.over_temperature_at_m
    assert marks[1][0] < marks[0][0]


def test_the_text_of_an_invalid_lap_says_so(capsys):
    argv = ['simulate', '--vehicle', 'tt2018', '--track', 'isle_of_man_tt', '--fast']
    assert main(argv) == 3
    text = capsys.readouterr().out
    assert 'NOT ACHIEVABLE' in text
    assert text.count('INVALID: ') == 2


def test_infeasible_plan_is_marked_in_its_file_and_exits_3(tmp_path, capsys):
    out_file = tmp_path / 'limits.yaml'
    argv = ['plan', '--vehicle', 'tt2018', '--track', 'assen', '--strategy', 'temperature']
    argv += ['--max-cell-temp-c', '10', '--workers', '1', '--samples', '3', '--out', str(out_file)]
    code, out, err = _json(capsys, *argv)
    assert code == 3
    assert out['feasible'] is False
    assert out['constraints_met']['temperature'] is False
    assert 'limit 10 °C' in err
    limits = read_limits(out_file)
    assert limits.feasible is False
    assert limits.violations == ('temperature: peak cell 25.7 °C > limit 10 °C',)
    assert 'feasible: false' in out_file.read_text(encoding='utf-8')
    # a reader of the file warns, and still simulates it as written
    sim = ['simulate', '--vehicle', 'tt2018', '--track', 'assen', '--fast']
    code, lap, err = _json(capsys, *sim, '--torque-limits', str(out_file))
    assert code == 0
    assert lap['warnings'] == [
        f'{out_file}: the plan is marked infeasible (temperature: peak cell 25.7 °C > limit '
        '10 °C): simulated as written'
    ]
    assert 'marked infeasible' in err


def test_limits_files_without_the_flag_read_as_feasible_and_a_bad_flag_is_an_error(tmp_path):
    plan = make_plan(
        load_vehicle('tt2018'), load_track('assen'), 'global', PlanSettings(workers=1, samples=3)
    )
    assert plan.limits.feasible is True
    path = tmp_path / 'l.yaml'
    write_limits(plan.limits, path)
    text = path.read_text(encoding='utf-8')
    old = path.with_name('old.yaml')
    old.write_text(text.replace('feasible: true\n', '').replace('violations: []\n', ''))
    assert read_limits(old).feasible is True
    old.write_text(text.replace('feasible: true', 'feasible: maybe'))
    with pytest.raises(Exception, match=r"feasible: 'maybe' is not true or false"):
        read_limits(old)


@pytest.mark.parametrize(
    'strategy',
    [
        pytest.param(s, marks=pytest.mark.slow) if s in ('energy', 'combined') else s
        for s in STRATEGIES
    ],
)
def test_every_strategy_plans_at_most_the_motor_peak_torque(strategy):
    vehicle = load_vehicle('tt2018')
    peak = peak_torque_nm(vehicle)
    assert peak == pytest.approx(257.5, abs=0.05)  # the demand map says 260
    assert max(vehicle.motor.demand_torque_nm) == 260.0
    plan = make_plan(
        vehicle,
        load_track('assen'),
        strategy,
        PlanSettings(
            workers=1, samples=3, energy_kwh=1.5 if strategy in ('energy', 'combined') else None
        ),
    )
    torques = [g.torque_limit_nm for g in plan.limits.segments]
    assert max(torques) == 257.5
    assert all(t <= peak for t in torques)


@pytest.fixture(scope='module')
def one_lap(tmp_path_factory):
    """One synthetic lap of Assen (seeded) and a copy with a 4.6 s battery gap at 50 s."""
    tmp = tmp_path_factory.mktemp('flags')
    log = tmp / 'assen.mcap'
    synth_session(
        apply_effects(load_vehicle('tt2018'), {}), load_track('assen'), log, RideSpec(seed=3)
    )
    damaged = tmp / 'gap.mcap'
    with bags.BagReader(log) as reader:
        lo, hi = reader.start_ns + 50 * NS, reader.start_ns + round(54.6 * NS)
        raws = [
            m
            for m in reader.raw_messages()
            if not (m.topic == '/battery/measured' and lo <= m.log_time_ns < hi)
        ]
    with bags.BagWriter(damaged) as writer:
        writer.write_many(raws)
    return log, damaged


def _replay(log, track='assen'):
    setup = replay.ReplaySetup.load('tt2018', track)
    stages = replay.make_stages(['inputs', 'telemetry', 'battery_state'], setup)
    return replay.replay(
        log, replay.ReplayOptions(stages=stages, progress=False, context={'track': track})
    )


def test_a_lap_with_a_battery_gap_is_not_complete(one_lap):
    intact, damaged = (_replay(log) for log in one_lap)
    (full,), (cut,) = intact['laps'], damaged['laps']
    assert (full['complete'], full['gaps'], intact['warnings']) == (True, [], [])
    assert cut['complete'] is False
    assert cut['lap_time_s'] == pytest.approx(full['lap_time_s'], abs=0.01)  # GPS intact
    assert cut['energy_kwh'] < 0.97 * full['energy_kwh']  # the gap's energy is missing
    (gap,) = cut['gaps']
    assert gap['topic'] == '/battery/measured'
    assert gap['duration_s'] == pytest.approx(4.6, abs=0.05)
    assert gap['start_s'] == pytest.approx(50.0, abs=0.05)
    assert damaged['valid'] is True  # the replay is right; that lap's figures are partial
    assert damaged['warnings'] == [
        'lap 1: /battery/measured gap of 4.6 s from 50.0 s of log time: its figures miss that '
        'stretch (complete: false)'
    ]


def test_a_track_that_matches_no_fix_makes_the_replay_invalid(one_lap):
    summary = _replay(one_lap[0], track='mugello')
    fixes = summary['inputs']['/gps/fix']['count']
    assert fixes > 1000
    assert summary['laps'] == []
    assert summary['track_matched'] is False
    assert summary['valid'] is False
    assert summary['violations'] == [
        f'--track mugello matched none of the {fixes} GPS fixes ({fixes} rejected): is it the '
        'course of this log? No lap, energy or plan figures'
    ]
    assert _replay(one_lap[0])['track_matched'] is True
