"""The whole chain over real DDS: bag_player → telemetry/battery → predictor → planner.

Every node is its own process (the executables ``ros2 run`` starts), on sim time from the
bag's ``/clock``; this process only listens. Mid-replay the planner is killed and restarted:
the others keep publishing, and a subscriber that joins after the restart gets the plan the
killed planner had persisted (transient-local). How fast: ``bench/bench_restart.py``.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from ros_helpers import ros_node, spin_until
from sensor_msgs.msg import BatteryState, Imu
from std_msgs.msg import Float64, Float64MultiArray
from test_nodes import FIELDS, PLAN_ARGS
from test_pipeline_bag import NS, T0_NS, race_session

from motorace.estimation.live import BatteryCore
from motorace.io.bags import write_bag
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.nodes._msgs import labelled_in, stamp_ns, straights_in
from motorace.nodes.qos import PLAN, STATE
from motorace.strategy.limits import read_limits
from motorace.strategy.strategies import PlanSettings, make_plan

BIN = Path(sys.executable).parent
PIPELINE = ('telemetry', 'battery_estimator', 'lap_predictor', 'deployment_planner')
BAG_S, START_S, RATE = 36.0, 100.0, 2.0


def _slack() -> float:
    """Time limits stretch with the machine's load (2 s on an idle machine is 2 s)."""
    return max(1.0, os.getloadavg()[0] / (os.cpu_count() or 1))


def _start(exe, *params):
    args = [str(BIN / exe), '--ros-args', '-p', 'use_sim_time:=true']
    for p in params:
        args += ['-p', p]
    return subprocess.Popen(args, stderr=subprocess.PIPE, text=True)


def _stop(proc):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    return err


@pytest.mark.slow
def test_chain_publishes_limits_live_and_survives_a_planner_restart(tmp_path):
    items, truth = race_session(BAG_S, start_s=START_S, imu_hz=100.0, seed=7)
    bag = tmp_path / 'ride.mcap'
    counts = write_bag(bag, items)
    plan_file = tmp_path / 'plan.yaml'
    common = ['track:=jerez', 'diagnostics_rate_hz:=4.0']
    planner_params = [
        *common,
        f'plan_file:={plan_file}',
        'min_replan_interval_s:=1.0',
        'soc_tolerance:=0.003',  # tight: it re-plans as the SOC estimate moves
        *(f'{k}:={v}' for k, v in PLAN_ARGS.items()),
    ]
    params = {
        'telemetry': [*common, 'imu_rate_hz:=100.0'],
        'battery_estimator': common,
        'lap_predictor': [*common, 'rate_hz:=2.0'],
        'deployment_planner': planner_params,
    }
    got = {
        k: [] for k in ('limit', 'limits', 'cog', 'battery', 'progress', 'pred', 'diag', 'odom')
    }
    procs = {name: _start(name, *params[name]) for name in PIPELINE}
    errors = {}
    try:
        with ros_node('pipeline_watch') as (node, ex):
            subs = (
                (Float64, '/strategy/torque_limit', 'limit', PLAN),
                (Float64MultiArray, '/strategy/torque_limits', 'limits', PLAN),
                (Imu, '/imu/cog', 'cog', STATE),
                (BatteryState, '/battery/state', 'battery', STATE),
                (Float64MultiArray, '/lap/progress', 'progress', STATE),
                (Float64MultiArray, '/lap/prediction', 'pred', STATE),
                (Odometry, '/vehicle/odom', 'odom', STATE),
                (DiagnosticArray, '/diagnostics', 'diag', STATE),
            )
            for cls, topic, key, qos in subs:
                node.create_subscription(
                    cls, topic, lambda m, k=key: got[k].append((time.monotonic(), m)), qos
                )

            def up():
                names = {s.name for _, m in got['diag'] for s in m.status}
                return set(PIPELINE) <= names and got['limits']

            assert spin_until(ex, up, 40), {n: p.poll() for n, p in procs.items()}
            first_plan = straights_in(got['limits'][0][1])
            player = _start(
                'bag_player', f'bag_path:={bag}', f'rate:={RATE}', 'wait_for_subscribers_s:=5.0'
            )
            spin_until(ex, lambda: False, BAG_S / RATE / 2)
            # kill the planner mid-replay, restart it, then a late subscriber joins
            procs['deployment_planner'].kill()
            procs['deployment_planner'].wait()
            killed = time.monotonic()
            persisted = read_limits(plan_file).segments
            n_progress = len(got['progress'])
            procs['deployment_planner'] = _start('deployment_planner', *planner_params)
            restarted = time.monotonic()
            late = []
            with ros_node('late_subscriber') as (late_node, late_ex):
                late_node.create_subscription(
                    Float64MultiArray, '/strategy/torque_limits', late.append, PLAN
                )
                while not late and time.monotonic() - restarted < 30:
                    late_ex.spin_once(timeout_sec=0.05)
                    ex.spin_once(timeout_sec=0.0)
            assert late, 'no plan reached the late subscriber'
            assert spin_until(ex, lambda: player.poll() is not None, BAG_S / RATE + 20)
            # the plan the killed planner had published and persisted (the restarted one
            # re-plans the lap only RECOMPUTE_DELAY_S after republishing it; on a loaded
            # machine the late subscriber may be matched after that re-plan: then it gets
            # the restarted planner's own plan, which this listener received as well)
            persisted_plan = [(g.start_m, g.end_m, g.torque_limit_nm) for g in persisted]
            replanned = [straights_in(m) for t, m in got['limits'] if t > killed]
            late_plan = np.array(straights_in(late[0]))
            assert any(
                np.shape(plan) == late_plan.shape and np.allclose(plan, late_plan, atol=0.05)
                for plan in [persisted_plan, *replanned]
            ), (late_plan, persisted_plan)
            spin_until(ex, lambda: False, 1.0)
            assert len(got['progress']) > n_progress + 10  # telemetry kept going
            errors['bag_player'] = _stop(player)
    finally:
        for name, proc in procs.items():
            errors[name] = _stop(proc)
    for name, err in errors.items():
        assert 'Traceback' not in err, f'{name}: {err}'
    # the start-up plan is the offline plan of the same settings
    offline = make_plan(
        load_vehicle('tt2018'), load_track('jerez'), 'energy', PlanSettings(**PLAN_ARGS)
    )
    want = [(g.start_m, g.end_m, g.torque_limit_nm) for g in offline.limits.segments]
    np.testing.assert_allclose(first_plan, want, atol=0.05)
    # torque limit updates while the race runs, also from the restarted planner
    during = [t for t, _ in got['limit'] if t > killed]
    assert len(got['limit']) >= 5
    assert during
    assert {m.data for _, m in got['limit']} >= {0.0, 257.5}  # the motor's peak
    # outputs: frames, units, values against the truth (matched by stamp)
    assert {m.header.frame_id for _, m in got['cog']} == {'base_link'}
    progress = [labelled_in(m) for _, m in got['progress']]
    ts = np.array([p['stamp_s'] for p in progress]) - T0_NS / NS
    dist = np.array([p['distance_m'] for p in progress])
    true_s = np.interp(ts, truth.t_s, truth.s_m) % truth.lap_length_m
    err = np.abs(
        (dist - true_s + truth.lap_length_m / 2) % truth.lap_length_m - truth.lap_length_m / 2
    )
    assert np.median(err) < 5.0
    assert max(p['lap'] for p in progress) == 1  # crossed the line at 112.8 s
    # SOC follows the offline estimator run on the same bag messages (a loaded machine may
    # drop a best-effort pack message before the node: its current is then held one interval
    # longer, a few 1e-4 of SOC; the test's own reliable subscriber may miss node states)
    bat = [m for topic, m, _ in items if topic == '/battery/measured']
    f32 = [np.array([getattr(m, k) for m in bat], np.float32).astype(float) for k in FIELDS]
    current, voltage, temperature = f32
    core = BatteryCore(load_vehicle('tt2018'))  # the node's estimator, run offline
    t_bat = np.array([stamp_ns(m.header.stamp) for m in bat])
    offline = np.array([
        core.measured(int(t), v, -i, c)['soc']
        for t, v, i, c in zip(t_bat, voltage, current, temperature, strict=True)
    ])  # fmt: skip
    live_t = np.array([stamp_ns(m.header.stamp) for _, m in got['battery']])
    live_soc = np.array([m.percentage for _, m in got['battery']])
    assert len(live_soc) > 100
    diff = np.abs(live_soc - np.interp(live_t, t_bat, offline))
    assert np.median(diff) < 1e-6
    assert diff.max() < 5e-3
    assert {m.header.frame_id for _, m in got['battery']} == {'battery'}
    # predictions made inside the lap (after the line the bag ends and the bike stops)
    preds = [labelled_in(m) for _, m in got['pred']]
    inside = [p for p in preds if 0.1 < p['elapsed_s'] / truth.lap_time_s < 0.9]
    assert inside, preds[-3:]
    assert inside[-1]['lap_time_s'] == pytest.approx(truth.lap_time_s, rel=0.05)
    # telemetry used every IMU message of the bag (loopback, best effort: an overloaded
    # machine drops some, and that is what best effort is for)
    last = {}
    for _, m in got['diag']:
        for s in m.status:
            last[s.name] = {kv.key: kv.value for kv in s.values}
    share = 0.99 if _slack() == 1.0 else 0.5
    assert int(last['telemetry']['/imu/data_raw.used']) >= share * counts['/imu/data_raw']
    # the planner re-planned live as the estimated SOC drifted from its plan (how fast:
    # bench/bench_nodes.py)
    beats = [
        {kv.key: kv.value for kv in s.values}
        for _, m in got['diag']
        for s in m.status
        if s.name == 'deployment_planner'
    ]
    # a restarted planner reports NaN until its own first re-plan
    latencies = [
        float(b['replan_latency_s'])
        for b in beats
        if int(b['replans']) and math.isfinite(float(b['replan_latency_s']))
    ]
    assert latencies
    assert min(latencies) > 0.0
