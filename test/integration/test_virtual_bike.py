"""virtual_bike over real DDS: sensor topics on sim time, /clock, and an obeyed torque limit."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from ros_helpers import ros_node, spin_until
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState, Imu, JointState, NavSatFix
from std_msgs.msg import Float64

from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.effects import apply_effects
from motorace.nodes.qos import PLAN, SENSOR
from motorace.synth.session import RideSpec, ride

BIN = Path(sys.executable).parent
RATE = 20.0
IMU_HZ = 50.0  # 1000 IMU messages per wall second: a Python subscriber keeps up
BMS_HZ = 10.0

pytestmark = pytest.mark.slow


def _bike(tmp_path: Path) -> subprocess.Popen:
    params = {
        'track': 'assen',
        'rate': RATE,
        'seed': 3,
        'imu_rate_hz': IMU_HZ,
        'battery_rate_hz': BMS_HZ,
        'start_delay_s': 3.0,  # discovery of the limit's transient-local publisher
        'summary_path': tmp_path / 'summary.json',
    }
    args = [a for k, v in params.items() for a in ('-p', f'{k}:={v}')]
    return subprocess.Popen([str(BIN / 'virtual_bike'), '--ros-args', *args])


def _stamp(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def _on_grid(stamps_s, period_s: float) -> None:
    """Stamps increasing by whole numbers of ``period_s``, the smallest step one period."""
    steps = np.diff(stamps_s) / period_s
    assert steps.size > 10
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-3)
    assert steps.min() == pytest.approx(1.0, abs=1e-3)


def test_rides_a_lap_on_sim_time(tmp_path):
    got = {k: [] for k in ('imu', 'fix', 'battery', 'motor', 'clock', 'diag')}
    with ros_node('bike_watch') as (node, executor):
        node.create_subscription(Imu, '/imu/data_raw', got['imu'].append, SENSOR)
        node.create_subscription(NavSatFix, '/gps/fix', got['fix'].append, SENSOR)
        node.create_subscription(BatteryState, '/battery/measured', got['battery'].append, SENSOR)
        node.create_subscription(JointState, '/motor/state', got['motor'].append, SENSOR)
        node.create_subscription(Clock, '/clock', got['clock'].append, 10)
        node.create_subscription(DiagnosticArray, '/diagnostics', got['diag'].append, 10)
        proc = _bike(tmp_path)
        try:
            spin_until(executor, lambda: proc.poll() is not None, 60.0)
            spin_until(executor, lambda: False, 0.3)
        finally:
            proc.kill()
    assert proc.returncode == 0
    summary = json.loads((tmp_path / 'summary.json').read_text())
    lap = summary['laps'][0]
    # the live ride is the offline ride of the same bike and rider (lap time within 0.5 %)
    offline = ride(
        apply_effects(load_vehicle('tt2018'), {}), load_track('assen'), RideSpec(laps=1)
    )
    assert lap['lap_time_s'] == pytest.approx(offline.result.lap_time_s, rel=0.005)
    assert lap['energy_kwh'] == pytest.approx(offline.result.energy_kwh, rel=0.02)
    clock = np.array([c.clock.sec + 1e-9 * c.clock.nanosec for c in got['clock']])
    assert np.all(np.diff(clock) >= 0.0)
    assert 0.95 * summary['race_time_s'] < clock[-1] <= summary['race_time_s'] + 1e-3
    # best effort: a loaded Python subscriber drops some (over half at load 15-20), but what
    # arrives keeps the rate: every spacing of the stamps is a whole number of periods
    assert len(got['imu']) > 0.2 * IMU_HZ * lap['lap_time_s']
    _on_grid([_stamp(m) for m in got['imu']], 1 / IMU_HZ)
    assert {m.header.frame_id for m in got['imu']} == {'imu_link'}
    _on_grid([_stamp(m) for m in got['battery']], 1 / BMS_HZ)
    _on_grid([_stamp(m) for m in got['fix']], 0.1)
    assert np.mean([m.current for m in got['battery']]) < 0.0  # discharging
    assert len(got['battery'][0].cell_voltage) == 171
    assert len(got['motor']) > 0.2 * BMS_HZ * lap['lap_time_s']
    assert any(s.name == 'virtual_bike' for d in got['diag'] for s in d.status)


def test_obeys_the_torque_limit(tmp_path):
    torque = []
    with ros_node('bike_limit') as (node, executor):
        pub = node.create_publisher(Float64, '/strategy/torque_limit', PLAN)
        pub.publish(Float64(data=80.0))  # transient-local: the bike gets it on start-up
        node.create_subscription(JointState, '/motor/state', torque.append, SENSOR)
        proc = _bike(tmp_path)
        try:
            spin_until(executor, lambda: proc.poll() is not None, 60.0)
        finally:
            proc.kill()
    assert proc.returncode == 0
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert summary['limits_received'] >= 1
    effort = np.array([m.effort[0] for m in torque])
    t = np.array([_stamp(m) for m in torque])
    late = t > 2.0  # from the first course point after the limit arrived
    assert effort[late].max() < 80.0 + 4 * 2.0  # noise σ 2 N·m
    unlimited = ride(
        apply_effects(load_vehicle('tt2018'), {}), load_track('assen'), RideSpec(laps=1)
    )
    assert unlimited.result.motor_torque_nm.max() > 200.0
    assert summary['laps'][0]['lap_time_s'] > unlimited.result.lap_time_s + 2.0
    assert summary['laps'][0]['energy_kwh'] < unlimited.result.energy_kwh


def test_lockstep_pacing_holds_while_the_pipeline_trails_and_rides_past_a_silent_one():
    from motorace.nodes.virtual_bike import _Pacing

    p = _Pacing(lag_s=0.2, grace_s=1.0, timeout_s=5.0)
    assert not p.holding(0.0)  # nothing sent yet
    p.advanced(1.0)
    for k in range(10):  # fixes sent up to 0.9 s (at the tick ending at 1.0 s), no output
        p.sent('/gps/fix', 0.1 * k)
    assert not p.holding(0.0)  # within the grace
    p.advanced(1.6)
    p.sent('/gps/fix', 1.5)  # 0.5 s past the grace without an output: behind
    assert p.holding(1.0)
    assert p.holds == 1
    p.sample(1.6)  # nothing answered: the first fix has been out since 1.0 s
    p.got('/lap/progress', 1.2)  # the progress of the fix at 1.2 s: 0.3 s behind still
    assert p.holding(2.0)
    p.got('/lap/progress', 0.9)  # an older one, late: the newest answered stays
    assert p.holding(2.5)
    p.got('/lap/progress', 1.5)  # caught up: every fix sent is answered
    assert not p.holding(3.0)
    p.advanced(1.8)
    p.advanced(2.0)  # a GPS dropout: nothing sent, nothing to answer
    p.sample(2.0)
    p.advanced(2.2)
    p.sent('/gps/fix', 2.1)
    p.sample(2.6)  # the fix out at 2.2 s unanswered at 2.6 s (the dropout is no lag)
    s = p.summary()
    assert s['held_wall_s'] == pytest.approx(2.0)
    assert s['lag']['/lap/progress']['max_s'] == pytest.approx(0.6)
    assert s['lag']['/lap/progress']['p50_s'] == pytest.approx(0.4)
    assert s['lag']['/lap/progress']['count'] == 3
    p.sent('/battery/measured', 10.0)
    p.got('/battery/state', 8.0)
    assert p.holding(10.0)
    assert not p.holding(16.0)  # silent for over 5 wall s: ridden past, counted
    assert p.timeouts == 1
    assert not p.holding(16.1)
    assert not _Pacing(lag_s=0.0, grace_s=1.0, timeout_s=5.0).holding(0.0)  # off


def test_lockstep_waits_for_a_replan_once_the_planner_has_answered():
    """``/strategy/stamp``: a re-plan in flight holds sim time (a loaded CPU costs no race)."""
    from motorace.nodes.virtual_bike import _Pacing

    p = _Pacing(lag_s=0.2, grace_s=1.0, timeout_s=5.0)
    p.advanced(1.0)
    p.sent('/gps/fix', 0.9)
    p.got('/lap/progress', 0.9)
    assert not p.holding(0.0)  # no planner heard (a rehearsal without one): not watched
    p.sample(1.0)
    assert '/strategy/stamp' not in p.summary()['lag']
    p.got('/strategy/stamp', 0.5)  # acted on the fix at 0.5 s, then began a re-plan
    assert p.holding(0.1)
    p.got('/strategy/stamp', 0.9)  # the re-plan is out: it acted on the newest fix
    assert not p.holding(0.4)
    p.sample(1.0)
    assert p.summary()['lag']['/strategy/stamp'] == {
        'count': 1,
        'p50_s': 0.0,
        'p99_s': 0.0,
        'max_s': 0.0,
    }
