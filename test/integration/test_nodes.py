"""The four pipeline nodes in this process: callbacks fed with a ride of known truth.

Messages go through CDR exactly as a subscriber receives them; publishers are tapped, so
these tests check values (against the truth and the offline estimators/planner), frames,
stamps and the bad-message counters without DDS timing. Real DDS: test_pipeline_dds.py.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter
from test_pipeline_bag import NS, T0_NS, race_session, simulated_lap, to_rclpy

from motorace.errors import ConfigError
from motorace.estimation.battery_ekf import SOC, BatteryEKF
from motorace.io.bags import battery_msg, imu_msg, joint_state_msg, navsatfix_msg
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.battery import Pack
from motorace.nodes._msgs import labelled_in, labelled_msg, stamp_ns, straights_in, straights_msg
from motorace.resources import params_dir
from motorace.strategy.laps import MidLapState
from motorace.strategy.limits import Segment, write_limits
from motorace.strategy.live import ReplanPolicy, plan_drift
from motorace.strategy.strategies import PlanSettings, make_plan

FIELDS = ('current', 'voltage', 'temperature')
PLAN_ARGS = {'energy_kwh': 1.3, 'initial_soc': 0.9, 'initial_cell_temp_c': 30.0}


@pytest.fixture(scope='module', autouse=True)
def ros():
    rclpy.init()
    yield
    rclpy.shutdown()


def _params(**values):
    return [Parameter(k, value=v) for k, v in values.items()]


def _tap(publisher):
    sent = []
    publisher.publish = sent.append
    return sent


def _feed(node, items, topics):
    callbacks = {t: node.health.guard(t, cb) for t, cb in topics.items()}
    for topic, msg, _ in items:
        if topic in callbacks:
            callbacks[topic](to_rclpy(msg))


def _levels(node):
    beats = _tap(node.health._pub)
    node.health.beat()
    return beats[-1].status[0]


def _telemetry(imu_hz):
    from motorace.nodes.telemetry import Telemetry

    node = Telemetry(parameter_overrides=_params(track='jerez', imu_rate_hz=imu_hz))
    topics = {
        '/imu/data_raw': node.on_imu,
        '/gps/fix': node.on_fix,
        '/gps/vel': node.on_vel,
        '/motor/state': node.on_motor,
    }
    return node, topics


@pytest.mark.slow
def test_telemetry_follows_the_ride_across_the_lap_line():
    items, truth = race_session(20.0, start_s=104.0, imu_hz=200.0, seed=3)
    node, topics = _telemetry(200.0)
    cog, odom, progress = _tap(node.pub_cog), _tap(node.pub_odom), _tap(node.pub_progress)
    _feed(node, items, topics)
    node.destroy_node()
    # /imu/cog: base_link, increasing IMU stamps, lean within 2.5 deg RMS after 4 s (a wrong
    # sign or frame would be off by tens of degrees in these 30-55 deg corners)
    assert {m.header.frame_id for m in cog} == {'base_link'}
    t = np.array([stamp_ns(m.header.stamp) - T0_NS for m in cog]) / NS
    assert np.all(np.diff(t) > 0)
    q = np.array(
        [[m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w] for m in cog]
    )
    roll = np.arctan2(
        2 * (q[:, 3] * q[:, 0] + q[:, 1] * q[:, 2]), 1 - 2 * (q[:, 0] ** 2 + q[:, 1] ** 2)
    )
    late = t > 108.0
    err = roll[late] - np.interp(t[late], truth.t_s, truth.roll_rad)
    assert np.degrees(np.sqrt(np.mean(err**2))) < 2.5
    assert np.degrees(np.abs(truth.roll_rad[truth.t_s > 108]).max()) > 30  # corners in it
    assert all(m.orientation_covariance[8] == 1e6 for m in cog)  # yaw not estimated
    # /lap/progress: distance from the line within 5 m RMS, one crossing at the true time
    fields = [labelled_in(m) for m in progress]
    ts = np.array([f['stamp_s'] for f in fields]) - T0_NS / NS
    dist = np.array([f['distance_m'] for f in fields])
    true_s = np.interp(ts, truth.t_s, truth.s_m)
    err = (dist - true_s % truth.lap_length_m + truth.lap_length_m / 2) % truth.lap_length_m
    assert np.sqrt(np.mean((err[20:] - truth.lap_length_m / 2) ** 2)) < 5.0
    laps = np.array([f['lap'] for f in fields])
    assert laps[0] == 0
    assert laps[-1] == 1
    first = int(np.argmax(laps == 1))
    crossed = ts[first] - fields[first]['lap_time_s']
    assert crossed == pytest.approx(truth.lap_time_s, abs=0.2)
    # /vehicle/odom: map -> base_link, speed within 0.5 m/s RMS
    assert {(m.header.frame_id, m.child_frame_id) for m in odom} == {('map', 'base_link')}
    speed = np.array([m.twist.twist.linear.x for m in odom])
    speed_err = speed[20:] - np.interp(ts[20:], truth.t_s, truth.v_mps)
    assert np.sqrt(np.mean(speed_err**2)) < 0.5


def test_telemetry_counts_bad_messages_and_keeps_going():
    items, _ = race_session(2.0, start_s=44.0, imu_hz=100.0)
    node, topics = _telemetry(100.0)
    _feed(node, items, topics)
    t_last = T0_NS + 46 * NS
    bad = [
        (
            '/imu/data_raw',
            imu_msg(
                t_last,
                angular_velocity_rad_s=(math.nan, 0, 0),
                linear_acceleration_m_s2=(0, 0, 9.8),
            ),
            0,
        ),
        (
            '/imu/data_raw',
            imu_msg(T0_NS, angular_velocity_rad_s=(0, 0, 0), linear_acceleration_m_s2=(0, 0, 9.8)),
            0,
        ),
        ('/gps/fix', navsatfix_msg(t_last, latitude_deg=0.0, longitude_deg=0.0, status=-1), 0),
        ('/gps/fix', navsatfix_msg(t_last, latitude_deg=math.nan, longitude_deg=0.0), 0),
        (
            '/motor/state',
            joint_state_msg(t_last, name=('wheel',), velocity=[1.0], effort=[1.0]),
            0,
        ),
    ]
    _feed(node, bad, topics)
    counts = node.health.counts
    assert counts['/imu/data_raw']['nan'] == 1
    assert counts['/imu/data_raw']['out_of_order'] == 1
    assert counts['/gps/fix']['no_fix'] == 1
    assert counts['/gps/fix']['nan'] == 1
    assert counts['/motor/state']['malformed'] == 1
    status = _levels(node)
    assert status.level == DiagnosticStatus.WARN  # rejected input since the last beat
    assert {kv.key: kv.value for kv in status.values}['/imu/data_raw.nan'] == '1'
    assert _levels(node).level == DiagnosticStatus.OK  # nothing new rejected
    # a bug in a callback: counted, ERROR on the next beat, and the node goes on
    node.health.guard('/gps/vel', lambda msg: 1 / 0)(None)
    assert node.health.counts['/gps/vel']['exception'] == 1
    status = _levels(node)
    assert status.level == DiagnosticStatus.ERROR
    assert 'ZeroDivisionError' in status.message
    _feed(node, race_session(0.5, start_s=46.0, imu_hz=100.0)[0], topics)
    assert _levels(node).level == DiagnosticStatus.OK
    node.destroy_node()


def test_battery_estimator_is_the_offline_ekf():
    from motorace.nodes.battery_estimator import BatteryEstimator

    items, _ = race_session(60.0, start_s=0.0, imu_hz=1.0, seed=5)
    node = BatteryEstimator(parameter_overrides=_params(initial_soc=0.7, initial_soc_std=0.2))
    out = _tap(node.pub)
    _feed(node, items, {'/battery/measured': node.on_measured})
    bat = [m for topic, m, _ in items if topic == '/battery/measured']
    ekf = BatteryEKF(Pack.from_vehicle(load_vehicle('tt2018')))
    t = np.array([stamp_ns(m.header.stamp) for m in bat]) * 1e-9
    f32 = [np.array([getattr(m, k) for m in bat], np.float32).astype(float) for k in FIELDS]
    current, voltage, temperature = f32  # as float32 on the wire
    offline = ekf.replay(
        t, -current, voltage, temperature, ekf.initial(0.7, temperature[0], soc_std=0.2)
    )
    soc = np.array([m.percentage for m in out])
    assert len(soc) == len(bat)
    np.testing.assert_allclose(soc, np.clip(offline.x[:, SOC], 0, 1), atol=1e-6)  # float32 field
    _, lap = simulated_lap()
    true_soc = np.interp(t - T0_NS * 1e-9, lap.t_s, lap.soc)
    assert abs(soc[0] - true_soc[0]) > 0.03  # starts off (0.7 ± 0.2 vs 0.9)
    assert abs(soc[-1] - true_soc[-1]) < 0.02  # converged in 60 s (measured 1.4 %)
    assert out[-1].current == pytest.approx(bat[-1].current)  # BatteryState sign kept
    assert out[-1].temperature == pytest.approx(bat[-1].temperature, abs=1.0)
    values = {kv.key: kv.value for kv in _levels(node).values}
    assert float(values['available_discharge_w']) > 50e3
    assert float(values['energy_remaining_std_wh']) > 0.0
    node.destroy_node()


def _progress(distance_m, speed_mps, lap_time_s, stamp_s, lap=0.0):
    return labelled_msg(
        {
            'lap': lap,
            'distance_m': distance_m,
            'speed_mps': speed_mps,
            'lap_time_s': lap_time_s,
            'stamp_s': stamp_s,
        }
    )


def _battery(t_s, soc, temp_c):
    msg = battery_msg(
        T0_NS + round(t_s * NS),
        voltage_v=600.0,
        current_a=-100.0,
        percentage=soc,
        temperature_c=temp_c,
    )
    return to_rclpy(msg)


def test_lap_predictor_at_half_lap_matches_the_simulated_lap():
    from motorace.nodes.lap_predictor import LapPredictor

    _, lap = simulated_lap()
    node = LapPredictor(parameter_overrides=_params(track='jerez'))
    out = _tap(node.pub)
    half = int(np.searchsorted(lap.s_m, lap.s_m[-1] / 4))  # s of lap 1 of 2: a half lap
    t_half = float(lap.t_s[half])
    node.inputs._progress(_progress(float(lap.s_m[half]), float(lap.v_mps[half]), t_half, t_half))
    node.inputs._battery(_battery(t_half, float(lap.soc[half]), float(lap.t_cell_c[half])))
    node.predict()
    pred = labelled_in(out[-1])
    assert pred['lap_time_s'] == pytest.approx(lap.lap_times_s[0], rel=0.01)
    assert abs(pred['delta_to_plan_s']) < 0.01 * lap.lap_times_s[0]
    assert pred['plan_lap_time_s'] == pytest.approx(lap.lap_times_s[0], rel=0.01)
    assert pred['end_soc'] < lap.soc[half]
    assert list(pred)[:3] == ['lap_time_s', 'delta_to_plan_s', 'energy_kwh']
    # a plan that cuts the power for the rest of the lap: slower, less energy
    cut = Segment(start_m=float(lap.s_m[half]), end_m=4e3, speed_limit_mps=99, torque_limit_nm=0)
    node.on_plan(straights_msg([cut]))
    node.predict()
    slow = labelled_in(out[-1])
    assert slow['lap_time_s'] > pred['lap_time_s'] + 5.0
    assert slow['energy_kwh'] < pred['energy_kwh'] - 0.1
    assert slow['plan_lap_time_s'] > pred['plan_lap_time_s'] + 5.0
    node.destroy_node()


def _wait(predicate, timeout=20.0):
    end = time.monotonic() + timeout
    while not predicate() and time.monotonic() < end:
        time.sleep(0.02)
    return predicate()


@pytest.mark.slow
def test_planner_publishes_the_offline_plan_and_replans_on_drift(tmp_path):
    from motorace.nodes.deployment_planner import DeploymentPlanner

    plan_file = tmp_path / 'current.yaml'
    params = _params(
        track='jerez', plan_file=str(plan_file), min_replan_interval_s=0.0, **PLAN_ARGS
    )
    node = DeploymentPlanner(parameter_overrides=params)
    limits, limit = _tap(node.pub_limits), _tap(node.pub_limit)
    assert _wait(lambda: node.plan is not None and limits)
    offline = make_plan(
        load_vehicle('tt2018'), load_track('jerez'), 'energy', PlanSettings(**PLAN_ARGS)
    )
    got = straights_in(limits[-1])
    want = [(g.start_m, g.end_m, g.torque_limit_nm) for g in offline.limits.segments]
    np.testing.assert_allclose(got, want, atol=0.05)  # labels carry 0.1 m
    # on plan: no re-plan; the current limit follows the distance
    d = 2000.0
    soc, temp = plan_drift(node.plan, d, 0.0, 0.0)
    node.inputs._battery(_battery(50.0, -soc, -temp))
    node.inputs._progress(_progress(d, 40.0, 50.0, 50.0))
    assert node.replans == 0
    seg = next(g for g in offline.limits.segments if g.start_m <= d < g.end_m)
    assert limit[-1].data == seg.torque_limit_nm  # 40 m/s is below the segment's speed limit
    assert seg.speed_limit_mps > 40.0
    # 3 % of SOC below the prediction: re-plan from the live state (its latency: bench/)
    state = MidLapState(distance_m=d + 10.0, speed_mps=40.0, soc=-soc - 0.03, cell_temp_c=-temp)
    node.inputs._progress(_progress(state.distance_m, 40.0, 50.2, 50.2))
    node.inputs._battery(_battery(50.1, state.soc, state.cell_temp_c))
    assert _wait(lambda: node.replans == 1 and not node.busy, 5.0)
    assert math.isfinite(node.latency_s)  # measured for /diagnostics
    assert node.latency_s > 0.0
    policy = ReplanPolicy(base=offline)  # the node's re-plan is the policy's
    assert policy.due(0.0, 0.0, state)
    assert policy.reason == 'drift'
    expect = policy.replan(0.0, state)
    got = straights_in(limits[-1])
    want = [(g.start_m, g.end_m, g.torque_limit_nm) for g in expect.limits.segments]
    np.testing.assert_allclose(got, want, atol=0.05)
    node.destroy_node()
    # a restarted planner publishes the persisted plan before planning again
    again = DeploymentPlanner(parameter_overrides=params)
    persisted = [(g.start_m, g.end_m, g.torque_limit_nm) for g in again.limits.segments]
    np.testing.assert_allclose(persisted, want)
    _wait(lambda: not again.busy)
    again.destroy_node()


@pytest.mark.parametrize(
    'name', ['telemetry', 'battery_estimator', 'lap_predictor', 'deployment_planner']
)
def test_params_file_lists_every_declared_parameter(name):
    import importlib

    path = params_dir() / 'nodes' / f'{name}.yaml'
    values = yaml.safe_load(path.read_text())[name]['ros__parameters']
    if 'track' in values:
        values['track'] = 'jerez'  # quicker to load than the default TT course
    cls = {
        'telemetry': 'Telemetry',
        'battery_estimator': 'BatteryEstimator',
        'lap_predictor': 'LapPredictor',
        'deployment_planner': 'DeploymentPlanner',
    }[name]
    node_cls = getattr(importlib.import_module(f'motorace.nodes.{name}'), cls)
    node = node_cls(parameter_overrides=_params(**values))
    declared = set(node._parameters) - {'use_sim_time', 'start_type_description_service'}
    assert declared == set(values)
    for descriptor in node.describe_parameters(sorted(declared)):
        assert descriptor.description, descriptor.name
    _wait(lambda: not getattr(node, 'busy', False))
    node.destroy_node()


def test_unknown_vehicle_exits_2_with_one_line():
    import subprocess
    import sys
    from pathlib import Path

    exe = Path(sys.executable).parent / 'battery_estimator'
    done = subprocess.run(
        [str(exe), '--ros-args', '-p', 'vehicle:=no_such_bike'],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert done.returncode == 2
    assert 'no_such_bike' in done.stderr
    assert 'Traceback' not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(
    ('name', 'cls', 'param', 'value', 'match'),
    [
        ('telemetry', 'Telemetry', 'imu_rate_hz', -5.0, 'imu.rate_hz'),
        ('telemetry', 'Telemetry', 'imu_lever_arm_m', [0.0, 9.0, 0.0], 'imu.lever_arm_m'),
        ('battery_estimator', 'BatteryEstimator', 'initial_soc', 1.5, 'initial_soc'),
        ('lap_predictor', 'LapPredictor', 'rate_hz', 0.0, 'rate_hz'),
        ('deployment_planner', 'DeploymentPlanner', 'strategy', 'fastest', 'strategy'),
    ],
)
def test_bad_parameter_is_a_config_error_naming_it(name, cls, param, value, match):
    import importlib

    node_cls = getattr(importlib.import_module(f'motorace.nodes.{name}'), cls)
    with pytest.raises(ConfigError, match=match):
        node_cls(parameter_overrides=_params(track='jerez', **{param: value}))


def test_message_conversions_known_answers():
    from motorace.frames import quaternion_rpy, rotation_rpy
    from motorace.nodes._msgs import RejectedError, battery_in

    # the quaternion is the same rotation as frames.rotation_rpy (z-y-x)
    roll, pitch, yaw = 0.4, -0.2, 1.1
    x, y, z, w = quaternion_rpy(roll, pitch, yaw)
    R_q = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    np.testing.assert_allclose(R_q, rotation_rpy(roll, pitch, yaw), atol=1e-12)
    # BatteryState discharges with negative current; the estimator's current is positive
    reading = battery_in(_battery(1.0, 0.5, 30.0))
    assert reading.current_a == 100.0
    assert reading.t_ns == T0_NS + NS
    # labelled arrays and straights survive a round trip; bad labels are rejected
    seg = Segment(start_m=12.3, end_m=456.7, speed_limit_mps=50.0, torque_limit_nm=180.0)
    assert straights_in(to_rclpy_cdr(straights_msg([seg]))) == [(12.3, 456.7, 180.0)]
    assert labelled_in(labelled_msg({'a_m': 1.0, 'b_s': 2.0})) == {'a_m': 1.0, 'b_s': 2.0}
    with pytest.raises(RejectedError, match='malformed'):
        straights_in(labelled_msg({'straight one': 1.0}))
    bad = labelled_msg({'a': 1.0})
    bad.data = [1.0, 2.0]
    with pytest.raises(RejectedError, match='2 values'):
        labelled_in(bad)


def to_rclpy_cdr(msg):
    from rclpy.serialization import deserialize_message, serialize_message

    return deserialize_message(serialize_message(msg), type(msg))


def test_virtual_bike_rides_an_infeasible_plan_file_and_says_so(tmp_path):
    from motorace.nodes.virtual_bike import VirtualBike

    vehicle, jerez = load_vehicle('tt2018'), load_track('jerez')
    plan = make_plan(vehicle, jerez, 'energy', PlanSettings(**PLAN_ARGS))
    path = tmp_path / 'plan.yaml'
    broken = ('peak cell 75.2 °C > 73.0 °C',)
    write_limits(dataclasses.replace(plan.limits, feasible=False, violations=broken), path)
    node = VirtualBike(
        parameter_overrides=_params(track='jerez', obey='plan', plan_file=str(path))
    )
    node._load_plan_file()
    assert node.infeasible_plans == 1
    assert node.ride.replans == 1  # still ridden: the planner's best deployment
    node._load_plan_file()  # the same file again: not counted twice
    assert node.infeasible_plans == 1
    node.destroy_node()
