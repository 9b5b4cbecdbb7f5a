"""QoS profiles of the topic contract, chosen once for every node.

- Sensor streams (IMU, GPS, battery, motor): best-effort, keep-last 200 — a late sample
  is worthless and must not stall the logger; depth covers 0.5 s of 400 Hz IMU.
- Derived state (``/imu/cog``, ``/vehicle/odom``, ``/battery/state``, ...): reliable,
  keep-last 50, volatile.
- Plans (``/strategy/torque_limits``, ``/strategy/torque_limit``): reliable +
  transient-local, depth 1, so a late subscriber (a restarted dashboard or controller
  bridge) gets the current plan at once.
- ``/clock``: as ``rclpy`` expects it (best-effort would also do; reliable keeps replay exact).
"""

from __future__ import annotations

import importlib

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

__all__ = ['CLOCK', 'PLAN', 'SENSOR', 'STATE', 'message_class']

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


def message_class(msgtype: str) -> type:
    """The rclpy message class for a type name such as ``sensor_msgs/msg/Imu``."""
    package, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)
