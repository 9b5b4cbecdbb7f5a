"""The topic contract of the node suite: every topic's name, message type and QoS class, once.

ROS-free (the lowest layer: imports nothing of motorace but :mod:`motorace.errors`). The
nodes create their publishers and subscriptions with :attr:`Topic.name`, which is
**relative** (``battery/measured``), so ``--ros-args -r __ns:=/bike2`` moves a whole
pipeline under ``/bike2``; with no namespace the topics are the same as ever
(``/battery/measured``). Two topics are **global** (absolute names, never namespaced):

- ``/diagnostics``: ``diagnostic_aggregator`` (and ``motorace run``'s status lines) listen
  there, whatever the namespace of the node reporting; one QoS class, ``DIAGNOSTICS``
  (reliable, volatile, keep-last), for every publisher and subscriber.
- ``/clock``: what ``use_sim_time`` listens to; a namespaced pipeline on its own clock
  remaps it (``-r /clock:=/bike2/clock``, as ``motorace run --namespace`` does).

Bags record root names (:attr:`Topic.path`, ``/battery/measured``), as the node suite
publishes them without a namespace; :meth:`Topic.under` gives the name under another one.

QoS classes (built into rclpy profiles by :mod:`motorace.nodes.qos`):

- ``SENSOR``: best-effort, keep-last 200 (raw measurements: a late sample is worthless).
- ``STATE``: reliable, keep-last 50, volatile (derived state).
- ``PLAN``: reliable, keep-last 1, transient-local (a late subscriber gets the plan at once).
- ``CLOCK``: reliable, keep-last 10.
- ``DIAGNOSTICS``: reliable, keep-last 50, volatile.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal

from motorace.errors import UsageError

__all__ = [
    'BATTERY_ESTIMATE',
    'BATTERY_MEASURED',
    'BATTERY_STATE',
    'CLOCK',
    'DASHBOARD',
    'DIAGNOSTICS',
    'EMOTO_BMS',
    'EMOTO_CONTROLLER',
    'EMOTO_SUSPENSION',
    'GPS_FIX',
    'GPS_VEL',
    'IMU_COG',
    'IMU_RAW',
    'INPUTS',
    'LAP_PREDICTION',
    'LAP_PROGRESS',
    'LIVE',
    'MOTOR_STATE',
    'MOTOR_TEMPERATURE',
    'PLAN_STAMP',
    'REGISTRY',
    'REPLAY_BATTERY_POWER',
    'REPLAY_SPEED',
    'SYNTH',
    'TORQUE_LIMIT',
    'TORQUE_LIMITS',
    'VEHICLE_ODOM',
    'QosClass',
    'Topic',
    'by_path',
    'check_namespace',
    'type_map',
]

QosClass = Literal['SENSOR', 'STATE', 'PLAN', 'CLOCK', 'DIAGNOSTICS']

_NAMESPACE = re.compile(r'/|(/[A-Za-z_][A-Za-z0-9_]*)+')


def check_namespace(namespace: str) -> str:
    """``namespace`` if it is an absolute ROS namespace (``/``, ``/bike2``), else UsageError."""
    if not _NAMESPACE.fullmatch(namespace):
        raise UsageError(
            f'namespace {namespace!r}: not an absolute ROS namespace (e.g. / or /bike2)'
        )
    return namespace


@dataclass(frozen=True)
class Topic:
    """One topic: its name (relative, or absolute for a global topic), type, QoS, meaning."""

    name: str
    msgtype: str
    qos: QosClass
    description: str

    @property
    def is_global(self) -> bool:
        """Absolute name: the same under every namespace (``/diagnostics``, ``/clock``)."""
        return self.name.startswith('/')

    @property
    def path(self) -> str:
        """The absolute name with no namespace, as recorded in bags (``/battery/measured``)."""
        return self.under('/')

    def under(self, namespace: str = '/') -> str:
        """The absolute name under ``namespace`` (a global topic's own name)."""
        if self.is_global:
            return self.name
        return f'{check_namespace(namespace).rstrip("/")}/{self.name}'


_F64 = 'std_msgs/msg/Float64'
_F64_ARRAY = 'std_msgs/msg/Float64MultiArray'
_BATTERY = 'sensor_msgs/msg/BatteryState'
_IMU = 'sensor_msgs/msg/Imu'

IMU_RAW = Topic('imu/data_raw', _IMU, 'SENSOR', 'raw IMU: specific force m/s², rate rad/s')
GPS_FIX = Topic('gps/fix', 'sensor_msgs/msg/NavSatFix', 'SENSOR', 'GNSS fix: deg, m')
GPS_VEL = Topic('gps/vel', 'geometry_msgs/msg/TwistStamped', 'SENSOR', 'GNSS velocity (ENU), m/s')
BATTERY_MEASURED = Topic(
    'battery/measured', _BATTERY, 'SENSOR', 'pack voltage V, current A, temperature °C'
)
MOTOR_STATE = Topic(
    'motor/state', 'sensor_msgs/msg/JointState', 'SENSOR', 'motor speed rad/s, torque N·m'
)
MOTOR_TEMPERATURE = Topic(
    'motor/temperature', 'sensor_msgs/msg/Temperature', 'SENSOR', 'winding temperature, °C'
)
IMU_COG = Topic('imu/cog', _IMU, 'STATE', 'IMU moved to the centre of gravity, levelled')
VEHICLE_ODOM = Topic(
    'vehicle/odom', 'nav_msgs/msg/Odometry', 'STATE', 'pose (ENU, m) and velocity (m/s)'
)
LAP_PROGRESS = Topic(
    'lap/progress', _F64_ARRAY, 'STATE', 'labelled: lap, distance m, speed m/s, stamp s'
)
BATTERY_STATE = Topic('battery/state', _BATTERY, 'STATE', 'estimated SOC (0–1), V, A, °C')
BATTERY_ESTIMATE = Topic(
    'battery/estimate',
    _F64_ARRAY,
    'STATE',
    'labelled: SOC, cell °C, resistance factor, their 1σ, RC current A, hysteresis, stamp s',
)
LAP_PREDICTION = Topic(
    'lap/prediction', _F64_ARRAY, 'STATE', 'labelled: lap time s, energy kWh, deltas to plan'
)
TORQUE_LIMITS = Topic(
    'strategy/torque_limits', _F64_ARRAY, 'PLAN', 'labelled: torque limit N·m per straight'
)
TORQUE_LIMIT = Topic('strategy/torque_limit', _F64, 'PLAN', 'torque limit now, N·m')
PLAN_STAMP = Topic(
    'strategy/stamp', _F64, 'STATE', 'stamp s of the newest progress the planner acted on'
)
DIAGNOSTICS = Topic(
    '/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', 'DIAGNOSTICS', 'node health'
)
CLOCK = Topic('/clock', 'rosgraph_msgs/msg/Clock', 'CLOCK', 'sim time of a replay, ns')
REPLAY_SPEED = Topic('replay/speed', _F64, 'STATE', 'replay: speed over ground, m/s')
REPLAY_BATTERY_POWER = Topic(
    'replay/battery_power', _F64, 'STATE', 'replay: pack discharge power, W'
)
EMOTO_CONTROLLER = Topic(
    'emoto/controller', _F64_ARRAY, 'SENSOR', 'eMoto log: labelled motor controller frames'
)
EMOTO_BMS = Topic('emoto/bms', _F64_ARRAY, 'SENSOR', 'eMoto log: labelled BMS frames')
EMOTO_SUSPENSION = Topic(
    'emoto/suspension', _F64_ARRAY, 'SENSOR', 'eMoto log: suspension travel, counts'
)

INPUTS = (IMU_RAW, GPS_FIX, GPS_VEL, BATTERY_MEASURED, MOTOR_STATE)
"""The node suite's inputs (what a bag to replay carries)."""
SYNTH = (*INPUTS, MOTOR_TEMPERATURE)
"""What the virtual bike publishes: the inputs plus the winding temperature."""
DASHBOARD = (
    TORQUE_LIMITS,
    TORQUE_LIMIT,
    BATTERY_STATE,
    VEHICLE_ODOM,
    LAP_PROGRESS,
    LAP_PREDICTION,
    DIAGNOSTICS,
)
"""What the dashboard subscribes to."""
LIVE = (
    IMU_COG,
    VEHICLE_ODOM,
    LAP_PROGRESS,
    BATTERY_STATE,
    BATTERY_ESTIMATE,
    LAP_PREDICTION,
    TORQUE_LIMITS,
    TORQUE_LIMIT,
    DIAGNOSTICS,
)
"""What the node suite publishes (recorded by the live replay and rehearse)."""

REGISTRY: Mapping[str, Topic] = MappingProxyType(
    {
        t.path: t
        for t in (
            *SYNTH,
            *LIVE,
            PLAN_STAMP,
            CLOCK,
            REPLAY_SPEED,
            REPLAY_BATTERY_POWER,
            EMOTO_CONTROLLER,
            EMOTO_BMS,
            EMOTO_SUSPENSION,
        )
    }
)
"""Every topic of the contract by its root name (``/battery/measured``)."""


def by_path(path: str) -> Topic | None:
    """The topic recorded as ``path`` (``/battery/measured``), None if not in the contract."""
    return REGISTRY.get(path)


def type_map(topics: Iterable[Topic], namespace: str = '/') -> dict[str, str]:
    """Absolute name under ``namespace`` -> message type, for ``topics`` in their order."""
    return {t.under(namespace): t.msgtype for t in topics}
