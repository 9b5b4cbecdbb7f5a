"""QoS profiles of the topic contract, chosen once for every node.

- Sensor streams (IMU, GPS, battery, motor): best-effort, keep-last 200 — a late sample
  is worthless and must not stall the logger; depth covers 0.5 s of 400 Hz IMU.
- Derived state (``/imu/cog``, ``/vehicle/odom``, ``/battery/state``, ...): reliable,
  keep-last 50, volatile.
- Plans (``/strategy/torque_limits``, ``/strategy/torque_limit``): reliable +
  transient-local, depth 1, so a late subscriber (a restarted dashboard or controller
  bridge) gets the current plan at once.
- ``/clock``: as ``rclpy`` expects it (best-effort would also do; reliable keeps replay exact).
- ``/diagnostics``: reliable, keep-last 50, volatile, in every publisher and subscriber (the
  ROS convention: reliable/volatile keep-last, as ``diagnostic_aggregator`` subscribes).

Which topic has which class is the contract's (:mod:`motorace.topics`); :func:`qos` gives
a topic's profile.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

from motorace.topics import Topic

__all__ = [
    'CLOCK',
    'DIAGNOSTICS',
    'PLAN',
    'SENSOR',
    'STATE',
    'message_class',
    'publisher',
    'qos',
    'subscription',
]

SENSOR = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=200,
    reliability=qos_profile_sensor_data.reliability,
    durability=DurabilityPolicy.VOLATILE,
)
STATE = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=50,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
PLAN = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
CLOCK = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE
)
DIAGNOSTICS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=50,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
_PROFILES = {
    'SENSOR': SENSOR, 'STATE': STATE, 'PLAN': PLAN, 'CLOCK': CLOCK, 'DIAGNOSTICS': DIAGNOSTICS
}  # fmt: skip


def qos(topic: Topic) -> QoSProfile:
    """The rclpy profile of ``topic``'s QoS class."""
    return _PROFILES[topic.qos]


def message_class(msgtype: str) -> type:
    """The rclpy message class for a type name such as ``sensor_msgs/msg/Imu``."""
    package, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def publisher(node: Any, topic: Topic) -> Any:
    """``node``'s publisher of ``topic`` (contract name: relative, so namespaced; type, QoS)."""
    return node.create_publisher(message_class(topic.msgtype), topic.name, qos(topic))


def subscription(
    node: Any, topic: Topic, callback: Callable[[Any], None], *, raw: bool = False
) -> Any:
    """``node``'s subscription to ``topic`` (contract name, type and QoS; ``raw``: CDR bytes)."""
    return node.create_subscription(
        message_class(topic.msgtype), topic.name, callback, qos(topic), raw=raw
    )
