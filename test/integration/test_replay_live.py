"""``motorace replay --rate R``: the node suite on sim time, recorded, reported like --rate 0."""

import json

import pytest

from motorace.cli import main
from motorace.io import bags
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.effects import apply_effects
from motorace.synth.session import RideSpec, synth_session

pytestmark = pytest.mark.slow

DERIVED = {'/lap/progress', '/battery/state', '/strategy/torque_limits', '/lap/prediction'}


def test_live_replay_records_the_nodes_and_reports_the_lap(tmp_path, capsys):
    log, truth_path = tmp_path / 'assen.mcap', tmp_path / 'truth.json'
    synth_session(
        apply_effects(load_vehicle('tt2018'), {}),
        load_track('assen'),
        log,
        RideSpec(seed=5),
        truth=truth_path,
    )
    truth = json.loads(truth_path.read_text())
    out, report = tmp_path / 'live.mcap', tmp_path / 'report'
    args = ['replay', str(log), '--track', 'assen', '--rate', '4', '--energy', '1.5']
    args += ['--out', str(out), '--report', str(report), '--plan-cache', '', '--no-progress']
    assert main(['--json', *args]) == 0
    s = json.loads(capsys.readouterr().out)

    assert s['context']['live']['exit_codes'] == dict.fromkeys(
        ('telemetry', 'battery_estimator', 'lap_predictor', 'deployment_planner', 'bag_player'),
        0,
    )
    for name in ('telemetry', 'battery_state', 'planner', 'prediction'):
        assert s[name]['source'] == 'recorded'
    with bags.BagReader(out) as reader:
        assert set(reader.topics) >= DERIVED | set(bags.INPUT_TOPICS)
        with bags.BagReader(log) as original:
            assert reader.counts['/imu/data_raw'] == original.counts['/imu/data_raw']
    (lap,) = [row for row in s['laps'] if row['complete']]
    true = truth['lap_summary'][0]
    assert lap['lap_time_s'] == pytest.approx(true['lap_time_s'], abs=1.0)
    assert lap['energy_kwh'] == pytest.approx(true['energy_kwh'], rel=0.03)
    assert s['battery_state']['final_soc'] == pytest.approx(truth['final_soc'], abs=0.02)
    assert s['planner']['plans_published'] >= 1
    assert s['prediction']['predictions'] >= 5
    for name in (
        'roll.png',
        'soc_temperature.png',
        'speed_torque_limit.png',
        'lap_prediction.png',
    ):
        assert (report / name).read_bytes()[:4] == b'\x89PNG'
    assert (report / 'index.html').is_file()
