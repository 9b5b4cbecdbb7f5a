"""``motorace run --bag``: the pipeline as processes or in one process publishes the limits."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from ros_helpers import ros_node, spin_until
from sensor_msgs.msg import BatteryState
from std_msgs.msg import Float64, Float64MultiArray
from test_nodes import PLAN_ARGS
from test_pipeline_bag import race_session

from motorace.io.bags import write_bag
from motorace.nodes.qos import PLAN, STATE
from motorace.strategy.limits import Limits, Segment, write_limits

BIN = Path(sys.executable).parent


@pytest.mark.slow
@pytest.mark.parametrize('mode', ['--single-process', None])
def test_run_replays_a_bag_through_the_pipeline(tmp_path, mode):
    items, _ = race_session(8.0, start_s=44.0, imu_hz=100.0, seed=11)
    bag = tmp_path / 'ride.mcap'
    write_bag(bag, items)
    plan = tmp_path / 'plan.yaml'  # published at start-up, whatever the machine's load
    segment = Segment(start_m=0.0, end_m=4000.0, speed_limit_mps=80.0, torque_limit_nm=200.0)
    write_limits(
        Limits(vehicle='tt2018', track='jerez', strategy='energy', lap_length_m=4377.3,
               segments=(segment,)),
        plan,
    )  # fmt: skip
    planner = {**PLAN_ARGS, 'plan_file': str(plan)}
    params = tmp_path / 'params.yaml'
    params.write_text(
        yaml.safe_dump(
            {
                'telemetry': {'ros__parameters': {'imu_rate_hz': 100.0}},
                'deployment_planner': {'ros__parameters': planner},
            }
        )
    )
    limits, limit, battery = [], [], []
    with ros_node(f'run_watch_{bool(mode)}') as (node, ex):
        node.create_subscription(Float64MultiArray, '/strategy/torque_limits', limits.append, PLAN)
        node.create_subscription(Float64, '/strategy/torque_limit', limit.append, PLAN)
        node.create_subscription(BatteryState, '/battery/state', battery.append, STATE)
        cmd = [str(BIN / 'motorace'), '--json', 'run', '--bag', str(bag), '--track', 'jerez']
        cmd += ['--rate', '2', '--params-file', str(params), *([mode] if mode else [])]
        cmd += ['--state-dir', str(tmp_path / 'state'), '--status-every', '1']
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            spin_until(ex, lambda: proc.poll() is not None, 60)
            spin_until(ex, lambda: False, 0.3)
        finally:
            out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert 'Traceback' not in err
    result = json.loads(out)
    assert result['track'] == 'jerez'
    assert 'warning' not in err  # --track jerez is the bag's course
    if mode:
        assert result['nodes'] == [
            'telemetry',
            'battery_estimator',
            'lap_predictor',
            'deployment_planner',
            'bag_player',
        ]
    else:
        assert result['stopped_by'] == 'bag end'
        assert re.search(r'\] deployment_planner +up +[\d.]+ s +pid \d+', err), err
        assert result['exit_codes'] == {
            name: 0
            for name in (
                'telemetry',
                'battery_estimator',
                'lap_predictor',
                'deployment_planner',
                'bag_player',
            )
        }
    assert limits
    assert all(0.0 <= m.data <= 257.5 for m in limit)  # N·m, within the motor peak
    assert limit
    # 8 s of 10 Hz pack messages at best effort: a loaded machine drops some of them
    assert len(battery) > 20
    assert all(0.5 < m.percentage < 1.0 for m in battery)
