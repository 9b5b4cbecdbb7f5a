"""Fuzz of every node's message handlers, in process, through the real subscriptions.

Each node is built with rclpy; its subscription callbacks (``node.subscriptions``, exactly
what the executor calls) get bursts of generated messages (NaN, inf, 1e30 within the
field's float type, negatives, empty and wrong-length arrays, bad labels, zero, backwards
and far-future stamps), then a good stream. Every publisher is tapped: no message with a
non-finite field may ever leave (``lap_time_s`` may be NaN before a crossing, by contract),
no callback may raise, and the outputs must be back within a bounded good stream. Example
count and report: test/unit/fuzz_inputs.py.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from hypothesis import given
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from sensor_msgs.msg import BatteryState, Imu, JointState, NavSatFix
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension

sys.path.insert(0, str(Path(__file__).parents[1] / 'unit'))
from fuzz_inputs import (
    BURST,
    FUZZ,
    MIN_BURST,
    Ride,
    count,
    outcome,
    stamp,
    stamp_offset_ns,
    value,
    write_report,
)

from motorace.estimation.live import ESTIMATE_FIELDS, PROGRESS_FIELDS
from motorace.io.tracks import load_track
from motorace.nodes._msgs import nonfinite_field, time_msg

NODE_BURST = 3 * BURST
SIZES = {'min_size': min(MIN_BURST, NODE_BURST), 'max_size': NODE_BURST}
TRACK = load_track('jerez')
F32 = 3.4e38


@pytest.fixture(scope='module', autouse=True)
def ros():
    rclpy.init()
    yield
    write_report()
    rclpy.shutdown()


def _f32(v: float) -> float:
    """A float32 field's value: what can arrive on the wire."""
    return v if not math.isfinite(v) else max(min(v, F32), -F32)


class Tap:
    """Every publish of a node, checked finite as it happens (and counted if not)."""

    def __init__(self, node) -> None:
        self.name = node.get_name()
        self.sent: list[tuple[str, object]] = []
        for pub in node.publishers:
            pub.publish = self._record(pub.topic_name)
        self.callbacks = {s.topic_name: s.callback for s in node.subscriptions}

    def _record(self, topic: str):
        def publish(msg) -> None:
            if not isinstance(msg, DiagnosticArray | bytes):
                outcome(self.name, 'nonfinite', nonfinite_field(msg) != '')
                assert nonfinite_field(msg) == '', f'{topic}: {msg}'
            self.sent.append((topic, msg))

        return publish

    def since(self, k: int, topic: str) -> list:
        return [m for t, m in self.sent[k:] if t == topic]

    def close(self, node) -> None:
        """Count the node's callback exceptions and withheld outputs; destroy it."""
        crashes, withheld = 0, 0
        for c in getattr(getattr(node, 'health', None), 'counts', {}).values():
            crashes, withheld = crashes + c['exception'], withheld + c['withheld']
        failures = getattr(node, 'failures', 0)  # virtual_bike, dashboard: their own counts
        crashes += failures if isinstance(failures, int) else failures.total()
        outcome(self.name, 'crashes', crashes)
        outcome(self.name, 'withheld', withheld)
        outcome(self.name, 'nonfinite', 0)
        node.destroy_node()


def _header(msg, t_ns: int):
    msg.header.stamp = time_msg(t_ns)
    return msg


VEC3 = st.tuples(value(-5.0, 5.0), value(-5.0, 5.0), value(-5.0, 15.0))


def _imu(t_ns: int, gyro, accel) -> Imu:
    m = _header(Imu(), t_ns)
    m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = gyro
    m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = accel
    return m


def _fix(t_ns: int, status: int, lat: float, lon: float) -> NavSatFix:
    m = _header(NavSatFix(), t_ns)
    m.status.status, m.latitude, m.longitude = status, lat, lon
    return m


def _vel(t_ns: int, v) -> object:
    from geometry_msgs.msg import TwistStamped

    m = _header(TwistStamped(), t_ns)
    m.twist.linear.x, m.twist.linear.y, m.twist.linear.z = v
    return m


def _joint(t_ns: int, names, velocity, effort) -> JointState:
    m = _header(JointState(), t_ns)
    m.name, m.velocity, m.effort = list(names), list(velocity), list(effort)
    return m


def _battery(t_ns: int, v, i, temp, cells=()) -> BatteryState:
    m = _header(BatteryState(), t_ns)
    m.voltage, m.current, m.temperature = _f32(v), _f32(i), _f32(temp)
    m.cell_temperature = [_f32(c) for c in cells]
    return m


def _state(t_ns: int, soc, temp) -> BatteryState:
    m = _header(BatteryState(), t_ns)
    m.percentage, m.temperature = _f32(soc), _f32(temp)
    return m


def _labelled(labels, values) -> Float64MultiArray:
    m = Float64MultiArray()
    m.layout.dim = [MultiArrayDimension(label=','.join(labels), size=len(values), stride=0)]
    m.data = [float(v) for v in values]
    return m


def _feed(node: str, tap: Tap, topic: str, msg) -> None:
    count(node, topic)
    tap.callbacks[topic](msg)


def _node(cls, **params):
    return cls(parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


# ---- battery_estimator --------------------------------------------------------------------
MEASURED = st.tuples(
    st.just('/battery/measured'),
    stamp_offset_ns(),
    st.tuples(
        value(400.0, 700.0),
        value(-300.0, 300.0),
        value(0.0, 60.0),
        st.lists(value(0.0, 60.0), max_size=3),
    ),
)
ODOM = st.tuples(st.just('/vehicle/odom'), stamp_offset_ns(), value(0.0, 90.0))


@pytest.fixture(scope='module')
def battery_node():
    from motorace.nodes.battery_estimator import BatteryEstimator

    node = _node(BatteryEstimator)
    tap = Tap(node)
    yield node, tap, [10**12]
    tap.close(node)


@FUZZ
@given(burst=st.lists(st.one_of(MEASURED, ODOM), **SIZES))
def test_battery_estimator_handlers(battery_node, burst):
    node, tap, clock = battery_node
    for topic, offset, x in burst:
        t = stamp(clock[0], offset)
        if topic == '/vehicle/odom':
            msg = _header(Odometry(), t)
            msg.twist.twist.linear.x = x
        else:
            msg = _battery(t, *x)
        _feed('battery_estimator', tap, topic, msg)
    node.health.beat()
    k = len(tap.sent)
    for _ in range(40):
        clock[0] += 20_000_000
        tap.callbacks['/battery/measured'](_battery(clock[0], 600.0, -50.0, 30.0))
    states = tap.since(k, '/battery/state')
    assert states, 'no /battery/state after the burst'
    assert all(0.0 <= s.percentage <= 1.0 for s in states)
    assert states[-1].header.stamp == time_msg(clock[0])
    node.health.beat()
    assert node.health.counts['/battery/measured']['exception'] == 0


# ---- telemetry ----------------------------------------------------------------------------
TELEMETRY = st.one_of(
    st.tuples(st.just('/imu/data_raw'), stamp_offset_ns(), st.tuples(VEC3, VEC3)),
    st.tuples(st.just('/gps/vel'), stamp_offset_ns(), VEC3),
    st.tuples(
        st.just('/gps/fix'),
        stamp_offset_ns(),
        st.tuples(st.integers(-2, 2), value(36.70, 36.71), value(-6.04, -6.03)),
    ),
    st.tuples(
        st.just('/motor/state'),
        stamp_offset_ns(),
        st.tuples(
            st.sampled_from([['motor'], [], ['x', 'motor'], ['x']]),
            st.lists(value(-100.0, 1200.0), max_size=3),
            st.lists(value(-300.0, 300.0), max_size=3),
        ),
    ),
)
_TELEMETRY_MSG = {
    '/imu/data_raw': lambda t, x: _imu(t, *x),
    '/gps/vel': _vel,
    '/gps/fix': lambda t, x: _fix(t, *x),
    '/motor/state': lambda t, x: _joint(t, *x),
}


@pytest.fixture(scope='module')
def telemetry_node():
    from motorace.nodes.telemetry import Telemetry

    node = _node(Telemetry, track='jerez', imu_rate_hz=100.0)
    tap = Tap(node)
    yield node, tap, Ride(TRACK, 100.0)
    tap.close(node)


def _good_telemetry(tap: Tap, ride: Ride, joint_speed: float) -> None:
    t = ride.advance()
    tap.callbacks['/imu/data_raw'](_imu(t, (0.0, 0.0, 0.0), (0.0, 0.0, 9.81)))
    if ride.k % 2 == 0:
        tap.callbacks['/gps/vel'](_vel(t, tuple(ride.velocity())))
        tap.callbacks['/gps/fix'](_fix(t, 0, *ride.lat_lon()))
        tap.callbacks['/motor/state'](_joint(t, ['motor'], [joint_speed], [10.0]))


@FUZZ
@given(burst=st.lists(TELEMETRY, **SIZES))
def test_telemetry_handlers(telemetry_node, burst):
    node, tap, ride = telemetry_node
    for topic, offset, x in burst:
        _feed('telemetry', tap, topic, _TELEMETRY_MSG[topic](stamp(ride.t_ns, offset), x))
    node.health.beat()
    k = len(tap.sent)
    joint = 30.0 / node.core.wheel_m_per_rad
    for _ in range(120):  # 20 late stamps to resync at 50 Hz GPS, 21 IMU samples of window
        _good_telemetry(tap, ride, joint)
    assert tap.since(k, '/imu/cog'), 'no /imu/cog after the burst'
    progress = tap.since(k, '/lap/progress')
    assert progress, 'no /lap/progress after the burst'
    assert tap.since(len(tap.sent) - 20, '/imu/cog'), 'not back for good'
    node.health.beat()
    assert all(c['exception'] == 0 for c in node.health.counts.values())


# ---- lap_predictor and deployment_planner (RaceInputs) ------------------------------------
PROGRESS = st.tuples(
    st.just('/lap/progress'),
    stamp_offset_ns(),
    st.tuples(
        st.one_of(
            st.just(list(PROGRESS_FIELDS)),
            st.just(list(PROGRESS_FIELDS)),
            st.lists(st.sampled_from([*PROGRESS_FIELDS, 'x']), max_size=9),
        ),
        st.lists(value(0.0, 4000.0), min_size=0, max_size=9),
    ),
)
STATE = st.tuples(
    st.just('/battery/state'), stamp_offset_ns(), st.tuples(value(0.0, 1.0), value(10.0, 70.0))
)
_ESTIMATE_RANGES = {  # plausible ranges of the /battery/estimate fields (ESTIMATE_FIELDS)
    'soc': (0.0, 1.0),
    'soc_std': (0.001, 0.2),
    'cell_temp_c': (10.0, 70.0),
    'cell_temp_std_c': (0.01, 3.0),
    'resistance_factor': (0.6, 1.8),
    'resistance_factor_std': (0.001, 0.3),
    'rc_current_a': (-100.0, 100.0),
    'hysteresis': (-1.0, 1.0),
}
ESTIMATE = st.tuples(  # what the planner learns: each field plausible half the time
    st.just('/battery/estimate'),
    stamp_offset_ns(),
    st.tuples(
        st.one_of(
            st.just([*ESTIMATE_FIELDS, 'stamp_s']),
            st.just([*ESTIMATE_FIELDS, 'stamp_s']),
            st.lists(st.sampled_from([*ESTIMATE_FIELDS, 'stamp_s', 'x']), max_size=11),
        ),
        st.tuples(*(value(*_ESTIMATE_RANGES[k]) for k in ESTIMATE_FIELDS), value(0.0, 1e4)),
    ),
)
PLAN = st.tuples(
    st.just('/strategy/torque_limits'),
    st.just(0),
    st.lists(st.tuples(value(0.0, 4000.0), value(0.0, 4400.0), value(0.0, 300.0)), max_size=4),
)


def _race_msg(topic: str, t_ns: int, x):
    if topic == '/battery/state':
        return _state(t_ns, *x)
    if topic == '/strategy/torque_limits':
        labels = [f'S{k}:{a:.1f}-{b:.1f}' for k, (a, b, _) in enumerate(x, start=1)]
        return _labelled(labels, [c for _, _, c in x])
    labels, values = x[0], list(x[1])
    if labels[-1:] == ['stamp_s'] and len(values) == len(labels):
        values = [*values[:-1], t_ns * 1e-9]  # stamp_s: the generated stamp
    return _labelled(labels, values)


def _good_race(tap: Tap, t_ns: int, distance_m: float) -> None:
    progress = dict.fromkeys(PROGRESS_FIELDS, 0.0) | {
        'lap': 1.0,
        'distance_m': distance_m,
        'speed_mps': 40.0,
        'lap_fraction': distance_m / TRACK.length_m,
        'lap_time_s': 50.0,
        'stamp_s': t_ns * 1e-9,
    }
    tap.callbacks['/lap/progress'](_labelled(list(progress), list(progress.values())))
    tap.callbacks['/battery/state'](_state(t_ns, 0.7, 35.0))


@pytest.fixture(scope='module')
def predictor_node():
    from motorace.nodes.lap_predictor import LapPredictor

    node = _node(LapPredictor, track='jerez')
    tap = Tap(node)
    yield node, tap, [10**12]
    tap.close(node)


@FUZZ
@given(burst=st.lists(st.one_of(PROGRESS, STATE, PLAN), **SIZES))
def test_lap_predictor_handlers(predictor_node, burst):
    node, tap, clock = predictor_node
    for topic, offset, x in burst:
        _feed('lap_predictor', tap, topic, _race_msg(topic, stamp(clock[0], offset), x))
    for timer in node.timers:  # the prediction and the heartbeat, guarded as the executor's
        timer.callback()
    k = len(tap.sent)
    for j in range(25):
        clock[0] += 100_000_000
        _good_race(tap, clock[0], 1000.0 + 10.0 * j)
    for timer in node.timers:
        timer.callback()
    out = tap.since(k, '/lap/prediction')
    assert out, 'no /lap/prediction after the burst'
    assert all(c['exception'] == 0 for c in node.health.counts.values())


@pytest.fixture(scope='module')
def planner_node(tmp_path_factory):
    from motorace.nodes.deployment_planner import DeploymentPlanner

    node = _node(
        DeploymentPlanner, track='jerez', min_replan_interval_s=1e9, strategy='energy',
        energy_kwh=1.3,
    )  # fmt: skip
    tap = Tap(node)
    import time

    end = time.monotonic() + 300
    while node.plan is None and time.monotonic() < end:
        time.sleep(0.1)
    assert node.plan is not None, node.error
    yield node, tap, [10**12]
    tap.close(node)


@FUZZ
@given(burst=st.lists(st.one_of(PROGRESS, STATE, ESTIMATE), **SIZES))
def test_deployment_planner_handlers(planner_node, burst):
    node, tap, clock = planner_node
    for topic, offset, x in burst:
        _feed('deployment_planner', tap, topic, _race_msg(topic, stamp(clock[0], offset), x))
    node.health.beat()
    for j in range(25):
        clock[0] += 100_000_000
        _good_race(tap, clock[0], 1000.0 + 10.0 * j)
    assert node.current is not None
    assert math.isfinite(node.current)
    assert all(math.isfinite(f) and f > 0 for f in node.policy.factors)  # learned: finite
    assert all(c['exception'] == 0 for c in node.health.counts.values())


# ---- virtual_bike -------------------------------------------------------------------------
LIMIT = st.tuples(st.just('/strategy/torque_limit'), st.just(0), value(0.0, 300.0))


@pytest.fixture(scope='module')
def bike_node():
    from motorace.nodes.virtual_bike import VirtualBike

    node = _node(VirtualBike, track='jerez', obey='plan', start_delay_s=1e6)
    tap = Tap(node)
    yield node, tap
    tap.close(node)


@FUZZ
@given(burst=st.lists(st.one_of(LIMIT, PLAN), **SIZES))
def test_virtual_bike_handlers(bike_node, burst):
    node, tap = bike_node
    for topic, _, x in burst:
        msg = Float64(data=x) if topic == '/strategy/torque_limit' else _race_msg(topic, 0, x)
        _feed('virtual_bike', tap, topic, msg)
    rejected = node.rejected.total()
    good = _race_msg('/strategy/torque_limits', 0, [(100.0, 900.0, 120.0)])
    tap.callbacks['/strategy/torque_limits'](good)
    tap.callbacks['/strategy/torque_limit'](Float64(data=150.0))
    assert node.rejected.total() == rejected  # good input after garbage is taken
    assert node.failures.total() == 0, node.last_problem
    for timer in node.timers:
        timer.callback()  # tick (held at the start) and report: never raise


# ---- dashboard ----------------------------------------------------------------------------
def _diag(level: int, name: str, pairs) -> DiagnosticArray:
    status = DiagnosticStatus(level=bytes([level]), name=name, message='m')
    status.values = [KeyValue(key=k, value=v) for k, v in pairs]
    return DiagnosticArray(status=[status])


DASH = st.one_of(
    st.tuples(st.just('/strategy/torque_limits'), PLAN.map(lambda p: p[2])),
    st.tuples(st.just('/strategy/torque_limit'), value(0.0, 300.0)),
    st.tuples(st.just('/battery/state'), st.tuples(value(0.0, 1.0), value(10.0, 70.0))),
    st.tuples(st.just('/vehicle/odom'), st.tuples(value(-3e3, 3e3), value(-3e3, 3e3))),
    st.tuples(st.just('/lap/progress'), PROGRESS.map(lambda p: p[2])),
    st.tuples(st.just('/lap/prediction'), PROGRESS.map(lambda p: p[2])),
    st.tuples(
        st.just('/diagnostics'),
        st.tuples(
            st.integers(0, 4),
            st.sampled_from(['telemetry', '', 'x' * 300]),
            st.lists(
                st.tuples(st.text(max_size=5), st.sampled_from(['1', 'nan', '', 'x'])), max_size=3
            ),
        ),
    ),
)


def _dash_msg(topic: str, x):
    if topic == '/strategy/torque_limit':
        return Float64(data=x)
    if topic == '/battery/state':
        return _state(0, *x)
    if topic == '/vehicle/odom':
        m = Odometry()
        m.pose.pose.position.x, m.pose.pose.position.y = x
        return m
    if topic == '/diagnostics':
        return _diag(*x)
    return _race_msg('/strategy/torque_limits' if topic.startswith('/strategy') else topic, 0, x)


@pytest.fixture(scope='module')
def dashboard_node():
    from motorace.nodes.dashboard import Dashboard

    node = _node(Dashboard, port=0)
    tap = Tap(node)
    yield node, tap
    tap.close(node)


@FUZZ
@given(burst=st.lists(DASH, **SIZES))
def test_dashboard_handlers(dashboard_node, burst):
    node, tap = dashboard_node
    for topic, x in burst:
        _feed('dashboard', tap, topic, _dash_msg(topic, x))
    before = node.state.received.get('/battery/state', 0)
    tap.callbacks['/battery/state'](_state(0, 0.5, 30.0))
    assert node.state.received['/battery/state'] == before + 1
    for timer in node.timers:
        timer.callback()
    assert node.failures == 0, node.last_failure
