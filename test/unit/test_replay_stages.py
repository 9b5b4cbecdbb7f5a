"""Lap stages of ``motorace replay`` on a synthetic Assen log against the synth truth."""

import json
import re

import numpy as np
import pytest
from report_html import PNG_MAGIC, image_sources

from motorace import replay
from motorace.cli import main
from motorace.estimation.live import PROGRESS_FIELDS, CogChunks
from motorace.io import bags
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.effects import apply_effects
from motorace.replay import ReplaySetup
from motorace.replay.stages.lap import Decimator
from motorace.synth.session import RideSpec, synth_session

NS = 1_000_000_000
ODOM = '/vehicle/odom'
LAP_TOPICS = {
    '/imu/cog',
    '/vehicle/odom',
    '/lap/progress',
    '/battery/state',
    '/lap/prediction',
    '/strategy/torque_limits',
    '/strategy/torque_limit',
}


@pytest.fixture(scope='module')
def assen(tmp_path_factory):
    """Two synthetic laps of Assen (seeded), replayed once with every stage."""
    tmp = tmp_path_factory.mktemp('assen')
    log, truth = tmp / 'assen.mcap', tmp / 'truth.json'
    track = load_track('assen')
    synth_session(
        apply_effects(load_vehicle('tt2018'), {}),
        track,
        log,
        RideSpec(laps=2, seed=3),
        truth=truth,
    )
    setup = ReplaySetup.load(
        'tt2018', 'assen', energy_kwh=1.5, prediction_every_m=1000.0, plan_cache=tmp / 'plans'
    )
    out, report = tmp / 'derived.mcap', tmp / 'report'
    summary = replay.replay(
        log,
        replay.ReplayOptions(
            out=out, report=report, stages=replay.make_stages(setup=setup), progress=False
        ),
    )
    return {
        'tmp': tmp,
        'log': log,
        'out': out,
        'report': report,
        'summary': summary,
        'truth': json.loads(truth.read_text()),
        'setup': setup,
    }


@pytest.mark.slow
def test_laps_lap_times_and_energy_match_the_ride(assen):
    s, truth = assen['summary'], assen['truth']
    laps = [row for row in s['laps'] if row['complete']]
    assert len(laps) == 2
    for row, true in zip(laps, truth['lap_summary'], strict=True):
        assert row['lap_time_s'] == pytest.approx(true['lap_time_s'], abs=0.5)
        assert row['energy_kwh'] == pytest.approx(true['energy_kwh'], rel=0.03)
        assert row['peak_cell_temp_c'] == pytest.approx(true['peak_cell_temp_c'], abs=1.5)
    assert s['telemetry']['fix_status'].get('ok', 0) > 0.95 * s['inputs']['/gps/fix']['count']


@pytest.mark.slow
def test_roll_and_battery_estimates_follow_the_truth(assen):
    truth = assen['truth']['truth']
    with bags.BagReader(assen['out']) as reader:
        cog = bags.read_series(reader, '/imu/cog')
        state = bags.read_series(reader, '/battery/state')
    q = cog.orientation_xyzw
    roll = np.arctan2(
        2 * (q[:, 3] * q[:, 0] + q[:, 1] * q[:, 2]), 1 - 2 * (q[:, 0] ** 2 + q[:, 1] ** 2)
    )
    std = np.sqrt(cog.orientation_covariance[:, 0])
    t = cog.stamp_ns / NS
    true_roll = np.interp(t, truth['t_s'], truth['roll_rad'])
    late = t > 10.0  # after the lean filter settles
    err = roll[late] - true_roll[late]
    assert np.degrees(np.sqrt(np.mean(err**2))) < 3.0
    assert np.mean(np.abs(err) <= 2 * std[late] + np.radians(1.0)) > 0.8
    assert np.degrees(np.abs(true_roll).max()) > 40  # a lap with real lean in it
    ts = state.stamp_ns / NS
    soc_err = state.percentage - np.interp(ts, truth['t_s'], truth['soc'])
    temp_err = state.temperature_c - np.interp(ts, truth['t_s'], truth['t_cell_c'])
    assert np.abs(soc_err[ts > 20]).max() < 0.02
    assert np.abs(temp_err).max() < 2.0
    b = assen['summary']['battery_state']
    assert b['final_soc'] == pytest.approx(
        assen['truth']['final_soc'], abs=2 * b['final_soc_std'] + 0.01
    )


@pytest.mark.slow
def test_prediction_converges_to_the_actual_lap_time(assen):
    laps = assen['summary']['prediction']['laps']
    done = [lap for lap in laps if 'actual_lap_time_s' in lap]
    assert len(done) == 2
    for lap in done:
        assert lap['predictions'] >= 1
        assert abs(lap['last_error_s']) < 2.0
        assert abs(lap['mean_abs_error_s']) < 5.0


@pytest.mark.slow
def test_planner_limits_and_derived_topic_layouts(assen):
    s = assen['summary']
    planner = s['planner']
    assert planner['plans_published'] >= 1
    assert planner['segments'] > 0
    assert planner['errors'] == {}
    with bags.BagReader(assen['out']) as reader:
        assert set(reader.topics) >= LAP_TOPICS
        progress = [m for _, m in reader.messages(['/lap/progress'])]
        limits = [m for _, m in reader.messages(['/strategy/torque_limits'])]
        current = [m.data for _, m in reader.messages(['/strategy/torque_limit'])]
        pred = [m for _, m in reader.messages(['/lap/prediction'])]
    assert progress[0].layout.dim[0].label == ','.join(PROGRESS_FIELDS)
    assert len(pred) == s['prediction']['predictions']
    labels = limits[-1].layout.dim[0].label.split(',')
    assert all(re.fullmatch(r'S\d+:[0-9.]+-[0-9.]+', label) for label in labels)
    no_limit = max(load_vehicle('tt2018').motor.demand_torque_nm)
    assert set(current) <= {*limits_values(limits), no_limit}
    assert min(current) < no_limit  # the plan limits somewhere


def limits_values(msgs):
    return {float(v) for m in msgs for v in m.data}


@pytest.mark.slow
def test_report_has_every_lap_figure(assen):
    images = image_sources(assen['report'])
    wanted = {'roll.png', 'soc_temperature.png', 'speed_torque_limit.png', 'lap_prediction.png'}
    assert wanted <= set(images)
    for name in images:
        assert (assen['report'] / name).read_bytes()[:8] == PNG_MAGIC
    saved = json.loads((assen['report'] / 'summary.json').read_text())
    assert [r['lap_time_s'] for r in saved['laps']] == pytest.approx(
        [r['lap_time_s'] for r in assen['summary']['laps']]
    )


@pytest.mark.slow
def test_recorded_derived_topics_give_the_same_report(assen, tmp_path):
    """The derived bag replayed again: the stages report what it holds (no recompute)."""
    setup = assen['setup']
    again = replay.replay(
        assen['out'], replay.ReplayOptions(stages=replay.make_stages(setup=setup), progress=False)
    )
    s = assen['summary']
    for name in ('telemetry', 'battery_state', 'planner', 'prediction'):
        assert again[name]['source'] == 'recorded'
    assert again['derived_topics'] == {
        '/replay/speed': s['derived_topics']['/replay/speed'],
        '/replay/battery_power': s['derived_topics']['/replay/battery_power'],
    }
    assert [r['lap_time_s'] for r in again['laps']] == pytest.approx(
        [r['lap_time_s'] for r in s['laps']], abs=1e-3
    )
    assert again['prediction']['predictions'] == s['prediction']['predictions']
    assert again['planner']['plans_published'] == s['planner']['plans_published']


@pytest.mark.slow
def test_one_process_gives_the_same_bag_and_report(assen, tmp_path):
    """The estimators in a worker process (the default) or in the replay's own: same output."""
    out, report = tmp_path / 'serial.mcap', tmp_path / 'serial'
    stages = replay.make_stages(setup=assen['setup'])
    serial = replay.replay(
        assen['log'],
        replay.ReplayOptions(
            out=out, report=report, stages=stages, progress=False, parallel=False
        ),
    )

    def plain(summary):
        out = {k: v for k, v in summary.items() if k not in ('out', 'report')}
        out['planner'] = {k: v for k, v in out['planner'].items() if k != 'plan_from_cache'}
        return out

    assert plain(serial) == plain(assen['summary'])
    with bags.BagReader(out) as a, bags.BagReader(assen['out']) as b:
        assert list(a.raw_messages()) == list(b.raw_messages())  # same messages, same order
    assert sorted(p.name for p in report.iterdir()) == sorted(
        p.name for p in assen['report'].iterdir()
    )


def test_a_failing_estimator_in_the_worker_is_raised(assen, tmp_path, monkeypatch):
    """An error in the worker process reaches the caller (not a hang or a silent gap)."""
    import os

    from motorace.errors import ModelError
    from motorace.replay import TelemetryStage
    from motorace.replay.worker import can_fork

    def broken(self, window, emit):
        raise ModelError(f'lean filter exploded in process {os.getpid()}')

    monkeypatch.setattr(TelemetryStage, 'process', broken)
    stages = replay.make_stages(['inputs', 'telemetry'], setup=assen['setup'])
    with pytest.raises(ModelError, match='lean filter exploded') as err:
        replay.replay(
            assen['log'],
            replay.ReplayOptions(out=tmp_path / 'o.mcap', stages=stages, progress=False),
        )
    # raised in the worker, unless this test process cannot fork (ROS loaded by other tests)
    assert (str(os.getpid()) in str(err.value)) != can_fork()


@pytest.mark.slow
def test_cli_replay_lap_stages(assen, tmp_path, capsys):
    """The CLI on the derived bag (its lap topics reported, not recomputed)."""
    args = ['replay', str(assen['out']), '--track', 'assen', '--report', str(tmp_path / 'r')]
    args += ['--plan-cache', '', '--no-progress']
    assert main(args) == 0
    text = capsys.readouterr().out
    for part in ('lap 1:', 'lap 2:', 'kWh'):
        assert part in text
    assert main([*args, '--rate', '-1']) == 2
    assert 'argument --rate: -1 is out of range: must be >= 0' in capsys.readouterr().err


def test_decimator_means_carry_over_between_pushes():
    rng = np.random.default_rng(0)
    t = np.arange(0, 2 * NS, NS // 400, dtype=np.int64)
    x = rng.normal(size=(len(t), 3))
    whole = Decimator(20.0).push(t, x, final=True)
    dec = Decimator(20.0)
    parts = [dec.push(t[a:b], x[a:b]) for a, b in ((0, 37), (37, 401), (401, 402))]
    parts.append(dec.push(t[402:], x[402:], final=True))
    t_parts = np.concatenate([p[0] for p in parts])
    x_parts = np.concatenate([p[1] for p in parts])
    assert len(whole[0]) == 40
    np.testing.assert_array_equal(t_parts, whole[0])
    np.testing.assert_allclose(x_parts, whole[1])
    np.testing.assert_allclose(whole[1][0], x[:20].mean(axis=0))  # 20 samples per 50 ms bin


def test_cog_chunks_equal_the_live_step():
    """Chunked whole-array transforms give what ImuToCog.step gives sample by sample."""
    from motorace.estimation.live import TelemetryCore

    setup = ReplaySetup.load('tt2018', 'assen')
    core = TelemetryCore(setup.vehicle.sensors, setup.vehicle, setup.track)
    rng = np.random.default_rng(1)
    dt = 1.0 / core.cog.imu.rate_hz
    t = np.arange(300) * dt
    gyro = np.column_stack([np.sin(3 * t), np.cos(2 * t), 0.3 * t]) + rng.normal(0, 0.01, (300, 3))
    accel = rng.normal(0, 1.0, (300, 3)) + np.array([0.0, 0.0, 9.81])
    chunks = CogChunks(core)
    got = [
        chunks.push(t[a:b], gyro[a:b], accel[a:b], b == 300)
        for a, b in ((0, 50), (50, 51), (51, 300))
    ]
    t_out = np.concatenate([g[0] for g in got])
    a_out = np.concatenate([g[2] for g in got])
    buf, live = core.cog.initial(), {}
    for k in range(300):
        buf, out = core.cog.step(buf, t[k], gyro[k], accel[k])
        if out is not None:
            live[round(float(out.t_s) / dt)] = out.accel_mps2
    assert len(np.unique(t_out)) == len(t_out) == 300
    for k, a in live.items():
        np.testing.assert_allclose(a_out[k], a, atol=1e-9)


def test_derived_serialisers_match_the_message_builders():
    """The template encoders of /imu/cog, /vehicle/odom, /battery/state: rosbags' bytes."""
    from motorace.frames import quaternion_rpy
    from motorace.io.bags import cog_cdr, odometry_cdr, state_cdr

    store = bags.typestore()
    rng = np.random.default_rng(5)
    for _ in range(10):
        t = int(rng.integers(0, 10**12))
        cov = rng.normal(size=(2, 2))
        c = {
            't_ns': t, 'roll_rad': rng.normal(), 'pitch_rad': rng.normal(0, 0.1),
            'roll_pitch_cov': cov @ cov.T, 'gyro_radps': rng.normal(size=3),
            'accel_mps2': rng.normal(size=3), 'gyro_std_radps': 0.01,
            'accel_std_mps2': rng.uniform(0.1, 1, 3),
        }  # fmt: skip
        full = np.zeros((3, 3))
        full[:2, :2], full[2, 2] = c['roll_pitch_cov'], 1e6
        imu = bags.imu_msg(
            t, frame_id='base_link', angular_velocity_rad_s=c['gyro_radps'],
            linear_acceleration_m_s2=c['accel_mps2'],
            orientation_xyzw=quaternion_rpy(c['roll_rad'], c['pitch_rad'], 0.0),
            orientation_covariance=full.ravel(),
            angular_velocity_covariance=(np.eye(3) * 0.01**2).ravel(),
            linear_acceleration_covariance=np.diag(c['accel_std_mps2'] ** 2).ravel(),
        )  # fmt: skip
        assert cog_cdr(c).data == bytes(store.serialize_cdr(imu, bags.IMU))
        est = {'soc': rng.uniform(-0.1, 1.1), 'cell_temp_c': rng.uniform(20, 60)}
        v, i = rng.uniform(90, 130), rng.normal(0, 200)
        soc = min(max(est['soc'], 0.0), 1.0)
        want = bags.battery_msg(
            t, voltage_v=v, current_a=i, temperature_c=est['cell_temp_c'], percentage=soc,
            charge_ah=soc * 10.0, capacity_ah=10.0,
        )  # fmt: skip
        want_cdr = bytes(store.serialize_cdr(want, bags.BATTERY))
        assert state_cdr(t, (v, i), est, 10.0).data == want_cdr
        o = {
            't_ns': t, 'east_m': rng.normal(), 'north_m': rng.normal(), 'roll_rad': 0.3,
            'pitch_rad': 0.01, 'yaw_rad': 2.0, 'speed_mps': 50.0, 'speed_std_mps': 0.2,
            'yaw_rate_radps': 0.1, 'position_std_m': 1.5,
        }  # fmt: skip
        odom = bags.RawMessage(ODOM, 'nav_msgs/msg/Odometry', t, odometry_cdr(o).data).decode()
        assert (odom.header.stamp.sec, odom.header.stamp.nanosec) == (t // NS, t % NS)
        assert (odom.header.frame_id, odom.child_frame_id) == ('map', 'base_link')
        pos = odom.pose.pose.position
        assert (pos.x, pos.y, pos.z) == (o['east_m'], o['north_m'], 0.0)
        q = odom.pose.pose.orientation
        assert (q.x, q.y, q.z, q.w) == quaternion_rpy(0.3, 0.01, 2.0)
        assert odom.pose.covariance[0] == 1.5**2
        assert odom.twist.covariance[35] == 1e6
        assert (odom.twist.twist.linear.x, odom.twist.twist.angular.z) == (50.0, 0.1)
