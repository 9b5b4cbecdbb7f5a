"""The topic contract: every topic once, the maps derived from it, no topic literal elsewhere."""

import ast
import re
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

import motorace
from motorace import topics
from motorace.dashboard.messages import TOPICS as DASHBOARD_TOPICS
from motorace.errors import UsageError
from motorace.io.bags import INPUT_TOPICS
from motorace.replay import LIVE_TOPICS
from motorace.synth.sensors import TOPICS as SYNTH_TOPICS

ROOT = Path(motorace.__file__).parent
ABSOLUTE_NAME = re.compile(r'/[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z0-9_]+)*')
ALLOWED = {
    # HTTP routes of the pit-wall server, not ROS topics
    ('dashboard/server.py', '/api/state'),
    ('dashboard/server.py', '/api/history'),
    ('dashboard/server.py', '/api/info'),
    ('dashboard/server.py', '/ws'),
    # a file system path: Fast DDS's shared memory
    ('nodes/dds.py', '/dev/shm'),
}
QOS_CLASSES = {'SENSOR', 'STATE', 'PLAN', 'CLOCK', 'DIAGNOSTICS'}


def _docstrings(tree: ast.AST) -> set[int]:
    """Ids of the string constants that are docstrings (module, class, function, attribute)."""
    out = set()
    for node in ast.walk(tree):
        body = getattr(node, 'body', None)
        for stmt in body if isinstance(body, list) else []:
            if (
                isinstance(stmt, ast.Expr)
                and isinstance(stmt.value, ast.Constant)
                and isinstance(stmt.value.value, str)
            ):
                out.add(id(stmt.value))
    return out


def topic_literals(path: Path) -> list[tuple[int, str]]:
    """``(line, text)`` of the string literals in ``path`` that name a topic.

    A literal names a topic if it looks like an absolute ROS name (``/a/b``), is a relative
    name of the contract (``battery/measured``), or starts with a contract topic followed by
    a space, colon or dot (an f-string's message or key).
    """
    tree = ast.parse(path.read_text(), filename=str(path))
    skip = _docstrings(tree)
    paths = tuple(topics.REGISTRY)
    names = {t.name for t in topics.REGISTRY.values()}
    out = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Constant) and isinstance(node.value, str)):
            continue
        text = node.value
        if id(node) in skip:
            continue
        if (
            ABSOLUTE_NAME.fullmatch(text)
            or text in names
            or text.startswith(tuple(p + c for p in paths for c in ' :.'))
        ):
            out.append((node.lineno, text))
    return sorted(out)


def test_no_topic_literal_outside_the_contract():
    found = [
        f'{f.relative_to(ROOT)}:{line}: {text!r}'
        for f in sorted(ROOT.rglob('*.py'))
        if f != ROOT / 'topics.py'
        for line, text in topic_literals(f)
        if (str(f.relative_to(ROOT)), text) not in ALLOWED
    ]
    assert found == []


def test_the_scan_finds_topic_literals(tmp_path):
    sample = tmp_path / 'x.py'
    sample.write_text(
        '"""Docstring naming ``/gps/fix`` and\n/gps/vel."""\n'
        "A = '/gps/fix'\nB = 'lap/progress'\nC = f'/lap/progress lacks {A}'\n"
        "D = 'lap'\nE = 'sensor_msgs/msg/Imu'\nF = '/bike2/x'\n"
    )
    assert topic_literals(sample) == [(3, '/gps/fix'), (4, 'lap/progress'),
                                      (5, '/lap/progress lacks '), (8, '/bike2/x')]  # fmt: skip


def test_contract_imports_nothing_of_motorace_but_errors():
    tree = ast.parse((ROOT / 'topics.py').read_text())
    modules = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    modules |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert {m for m in modules if m and m.startswith('motorace')} == {'motorace.errors'}


def test_every_topic_once_with_a_type_a_qos_class_and_a_description():
    every = list(topics.REGISTRY.values())
    assert len({t.name for t in every}) == len(every) == 22
    for t in every:
        assert re.fullmatch(r'[a-z_]+/msg/[A-Z][A-Za-z0-9]+', t.msgtype), t
        assert t.qos in QOS_CLASSES, t
        assert t.description, t
        assert t.is_global == (t in (topics.DIAGNOSTICS, topics.CLOCK)), t
        assert topics.by_path(t.path) is t
    assert topics.by_path('/bike2/battery/measured') is None


def test_the_derived_maps_are_the_topics_of_today():
    assert INPUT_TOPICS == {
        '/imu/data_raw': 'sensor_msgs/msg/Imu',
        '/gps/fix': 'sensor_msgs/msg/NavSatFix',
        '/gps/vel': 'geometry_msgs/msg/TwistStamped',
        '/battery/measured': 'sensor_msgs/msg/BatteryState',
        '/motor/state': 'sensor_msgs/msg/JointState',
    }
    assert SYNTH_TOPICS == {**INPUT_TOPICS, '/motor/temperature': 'sensor_msgs/msg/Temperature'}
    outputs = {
        '/strategy/torque_limits': 'std_msgs/msg/Float64MultiArray',
        '/strategy/torque_limit': 'std_msgs/msg/Float64',
        '/battery/state': 'sensor_msgs/msg/BatteryState',
        '/vehicle/odom': 'nav_msgs/msg/Odometry',
        '/lap/progress': 'std_msgs/msg/Float64MultiArray',
        '/lap/prediction': 'std_msgs/msg/Float64MultiArray',
        '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    }
    assert outputs == DASHBOARD_TOPICS
    assert {
        **outputs,
        '/imu/cog': 'sensor_msgs/msg/Imu',
        '/battery/estimate': 'std_msgs/msg/Float64MultiArray',
    } == LIVE_TOPICS


def test_qos_classes_of_the_topics():
    assert {t.path for t in topics.REGISTRY.values() if t.qos == 'PLAN'} == {
        '/strategy/torque_limits',
        '/strategy/torque_limit',
    }
    assert all(t.qos == 'SENSOR' for t in topics.SYNTH)
    assert topics.DIAGNOSTICS.qos == 'DIAGNOSTICS'
    assert {t.qos for t in topics.LIVE} == {'STATE', 'PLAN', 'DIAGNOSTICS'}


def test_names_under_a_namespace():
    assert topics.BATTERY_MEASURED.path == '/battery/measured'
    assert topics.BATTERY_MEASURED.under('/bike2') == '/bike2/battery/measured'
    assert topics.TORQUE_LIMIT.under('/team/bike_2') == '/team/bike_2/strategy/torque_limit'
    assert topics.DIAGNOSTICS.under('/bike2') == '/diagnostics'
    assert topics.CLOCK.under('/bike2') == '/clock'
    assert topics.type_map(topics.INPUTS[:1], '/b') == {'/b/imu/data_raw': 'sensor_msgs/msg/Imu'}


@pytest.mark.parametrize('bad', ['', 'bike2', '/bike2/', '//', '/2bike', '/bike-2', '/a//b'])
def test_a_bad_namespace_is_refused(bad):
    with pytest.raises(UsageError, match='namespace'):
        topics.check_namespace(bad)


@given(st.lists(st.from_regex(r'[A-Za-z_][A-Za-z0-9_]{0,8}', fullmatch=True), max_size=3))
def test_under_is_the_namespace_then_the_name(parts):
    namespace = '/' + '/'.join(parts)
    for t in topics.REGISTRY.values():
        got = t.under(namespace)
        assert ABSOLUTE_NAME.fullmatch(got)
        assert got == (t.name if t.is_global else f'{namespace.rstrip("/")}/{t.name}')


def test_endpoints_are_made_from_the_contract_only():
    """Publishers and subscriptions come from ``nodes.qos`` (contract name, type and QoS);
    only the bag player and the recorder, which handle any topic of a bag, make their own."""
    own = {'nodes/qos.py', 'nodes/bag_player.py', 'nodes/recorder.py'}
    makers = set()
    for f in sorted(ROOT.rglob('*.py')):
        tree = ast.parse(f.read_text(), filename=str(f))
        calls = {
            n.func.attr
            for n in ast.walk(tree)
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)
        }
        if calls & {'create_publisher', 'create_subscription'}:
            makers.add(str(f.relative_to(ROOT)))
    assert makers == own
