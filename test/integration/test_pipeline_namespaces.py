"""Two bikes side by side: ``motorace run --namespace`` keeps each pipeline on its own topics.

Two pipelines (telemetry and battery estimator, each in one process) each replay their own
bag under ``/bike1`` and ``/bike2`` at the same time. The bags cover different stretches of
a lap, so every output's stamp says which input it came from: each bike's battery states and
lap progress must carry stamps of its own bag only, nothing may appear on the root topics,
and ``/diagnostics`` stays global.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from ros_helpers import ros_node, spin_until
from sensor_msgs.msg import BatteryState
from std_msgs.msg import Float64MultiArray
from test_pipeline_bag import NS, race_session

from motorace.io.bags import write_bag
from motorace.nodes._msgs import labelled_in, stamp_ns
from motorace.nodes.qos import qos
from motorace.topics import BATTERY_STATE, DIAGNOSTICS, LAP_PROGRESS

BIN = Path(sys.executable).parent
BIKES = {'/bike1': 44.0, '/bike2': 120.0}  # namespace -> start of its bag in the lap [s]


def _bag(tmp_path: Path, name: str, start_s: float) -> tuple[Path, set[int], set[int]]:
    """The bag and the stamps [ns] of its battery measurements and GPS fixes."""
    items, _ = race_session(6.0, start_s=start_s, imu_hz=100.0, seed=int(start_s))
    bag = tmp_path / f'{name}.mcap'
    write_bag(bag, items)
    stamps = {
        topic: {stamp_ns(m.header.stamp) for t, m, _ in items if t == topic}
        for topic in ('/battery/measured', '/gps/fix')
    }
    return bag, stamps['/battery/measured'], stamps['/gps/fix']


@pytest.mark.slow
def test_two_namespaced_pipelines_keep_to_their_own_inputs(tmp_path):
    params = tmp_path / 'params.yaml'
    params.write_text(yaml.safe_dump({'telemetry': {'ros__parameters': {'imu_rate_hz': 100.0}}}))
    bags = {ns: _bag(tmp_path, ns.strip('/'), start) for ns, start in BIKES.items()}
    got: dict[str, list] = {}
    with ros_node('namespaces_watch') as (node, ex):
        for ns in ('/', *BIKES):
            for topic, cls in ((BATTERY_STATE, BatteryState), (LAP_PROGRESS, Float64MultiArray)):
                name = topic.under(ns)
                got[name] = []
                node.create_subscription(cls, name, got[name].append, qos(topic))
        diagnostics: list = []
        node.create_subscription(DiagnosticArray, DIAGNOSTICS.name, diagnostics.append, 50)
        procs = []
        for ns, (bag, _, _) in bags.items():
            cmd = [str(BIN / 'motorace'), 'run', '--bag', str(bag), '--track', 'jerez']
            cmd += ['--namespace', ns, '--nodes', 'telemetry,battery_estimator', '--rate', '1']
            cmd += ['--params-file', str(params), '--state-dir', '', '--status-every', '0']
            cmd += ['--single-process']
            procs.append(subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True))
        try:
            spin_until(ex, lambda: all(p.poll() is not None for p in procs), 90)
            spin_until(ex, lambda: False, 0.3)
        finally:
            errs = [p.communicate(timeout=30)[1] for p in procs]
    for proc, err in zip(procs, errs, strict=True):
        assert proc.returncode == 0, err
        assert 'Traceback' not in err
    assert got[BATTERY_STATE.path] == got[LAP_PROGRESS.path] == []  # nothing at the root
    for ns, (_, battery_ns, fixes_ns) in bags.items():
        states = {stamp_ns(m.header.stamp) for m in got[BATTERY_STATE.under(ns)]}
        progress = {round(labelled_in(m)['stamp_s'] * NS) for m in got[LAP_PROGRESS.under(ns)]}
        # 6 s of 50 Hz pack messages at best effort: a loaded machine drops some of them
        assert len(states) > 30, ns
        assert len(progress) > 10, ns
        assert states <= battery_ns, ns
        # stamp_s is a float of s since 1970: within a µs of the fix it came from
        assert all(min(abs(p - f) for f in fixes_ns) < 1_000 for p in progress), ns
    first, second = (bags[ns][1] for ns in BIKES)
    assert not first & second  # the stamps tell the bikes apart
    names = {s.name for m in diagnostics for s in m.status}
    assert {'telemetry', 'battery_estimator', 'bag_player'} <= names  # global, not namespaced


def test_every_qos_class_has_its_profile():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

    from motorace.nodes import qos as profiles
    from motorace.topics import REGISTRY, TORQUE_LIMIT

    assert {t.qos for t in REGISTRY.values()} == {
        'SENSOR', 'STATE', 'PLAN', 'CLOCK', 'DIAGNOSTICS'
    }  # fmt: skip
    profile = qos(DIAGNOSTICS)
    assert profile is profiles.DIAGNOSTICS
    assert profile.reliability == ReliabilityPolicy.RELIABLE
    assert profile.durability == DurabilityPolicy.VOLATILE
    assert (profile.history, profile.depth) == (HistoryPolicy.KEEP_LAST, 50)
    assert qos(BATTERY_STATE) is profiles.STATE
    assert qos(TORQUE_LIMIT) is profiles.PLAN
