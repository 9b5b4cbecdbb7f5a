"""The planner's persisted plan: republished first after a restart, validated, replaced atomically.

The node in this process (no DDS): what it holds and has published right after it is built,
before its worker thread has planned the lap, and the file after that plan.
"""

from __future__ import annotations

import time

import pytest
import rclpy
from rclpy.parameter import Parameter
from test_nodes import PLAN_ARGS

from motorace.nodes.deployment_planner import DeploymentPlanner
from motorace.strategy.limits import Limits, Segment, read_limits, write_limits


@pytest.fixture(scope='module', autouse=True)
def ros():
    rclpy.init()
    yield
    rclpy.shutdown()


def _plan(**changes):
    fields = dict(vehicle='tt2018', track='jerez', strategy='energy', lap_length_m=4377.3,
                  segments=(Segment(start_m=100.0, end_m=900.0, speed_limit_mps=70.0,
                                    torque_limit_nm=200.0),))  # fmt: skip
    return Limits(**{**fields, **changes})


def _planner(plan_file):
    params = {'track': 'jerez', 'plan_file': str(plan_file), **PLAN_ARGS}
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return DeploymentPlanner(parameter_overrides=overrides)


def _planned(node, timeout=120.0):
    end = time.monotonic() + timeout
    while (node.plan is None or node.busy) and time.monotonic() < end:
        time.sleep(0.02)
    return node.plan is not None


def test_a_restarted_planner_republishes_the_persisted_plan_then_replaces_it(tmp_path):
    path = tmp_path / 'state' / 'plan.yaml'
    path.parent.mkdir()
    write_limits(_plan(), path)
    node = _planner(path)
    try:
        assert node.plan is None  # nothing planned yet: the limits are the file's
        assert node.limits.segments == _plan().segments
        assert _planned(node)
        # the lap's plan replaced the file atomically: no temporary sibling is left
        assert read_limits(path).segments == node.limits.segments != _plan().segments
        assert sorted(p.name for p in path.parent.iterdir()) == ['plan.yaml']
    finally:
        node.destroy_node()


def test_a_corrupt_persisted_plan_is_ignored_with_a_warning(tmp_path, capfd):
    path = tmp_path / 'plan.yaml'
    path.write_bytes(b'\xff\xfe\x00 binary, not a limits file')
    node = _planner(path)
    try:
        assert node.limits is None
        err = capfd.readouterr().err
        assert f'ignoring the persisted plan {path}: ConfigError' in err
        assert 'not UTF-8 text (byte 0xff at offset 0)' in err
        assert _planned(node)
        assert read_limits(path).track == 'jerez'  # the new plan took its place
    finally:
        node.destroy_node()
