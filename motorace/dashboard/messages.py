"""Message -> plain-dict converters for the topic contract (duck-typed, no ROS imports).

rclpy messages and ``rosbags`` dataclasses have the same field names; the one difference
that matters, ``DiagnosticStatus.level`` (``bytes`` in rclpy, ``int`` in rosbags), is
handled here. Non-finite numbers become ``None`` so the JSON sent to the page is valid and
"no value" is never shown as a number.
"""

from __future__ import annotations

import math
from typing import Any

from motorace.topics import (
    BATTERY_STATE,
    DASHBOARD,
    DIAGNOSTICS,
    LAP_PREDICTION,
    LAP_PROGRESS,
    TORQUE_LIMIT,
    TORQUE_LIMITS,
    VEHICLE_ODOM,
    type_map,
)

__all__ = [
    'DIAGNOSTIC_LEVELS',
    'TOPICS',
    'battery_fields',
    'convert',
    'diagnostic_fields',
    'finite',
    'float_fields',
    'labelled_fields',
    'odom_fields',
]

TOPICS: dict[str, str] = type_map(DASHBOARD)
"""The topics the dashboard subscribes to (:data:`motorace.topics.DASHBOARD`): topic -> type."""

DIAGNOSTIC_LEVELS = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}


def finite(value: Any) -> float | None:
    """``float(value)`` if finite, else ``None``."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        return None
    return out if math.isfinite(out) else None


def labelled_fields(msg: Any) -> list[tuple[str, float | None]]:
    """``(label, value)`` pairs of a Float64MultiArray labelled as in ``labelled_array_msg``.

    The first layout dimension's label is the comma-separated list of field labels (with
    units). Missing or mismatching labels fall back to ``v0``, ``v1``, ...
    """
    data = [finite(v) for v in msg.data]
    dims = list(msg.layout.dim)
    labels = [s.strip() for s in dims[0].label.split(',')] if dims else []
    if len(labels) != len(data):
        labels = [f'v{i}' for i in range(len(data))]
    return list(zip(labels, data, strict=True))


def float_fields(msg: Any) -> dict[str, float | None]:
    """std_msgs/Float64 -> ``{'value': ...}``."""
    return {'value': finite(msg.data)}


def battery_fields(msg: Any) -> dict[str, float | None]:
    """sensor_msgs/BatteryState -> SOC (0..1), voltage, current, mean/max cell temperature."""
    cells = [t for t in (finite(v) for v in msg.cell_temperature) if t is not None]
    return {
        'soc': finite(msg.percentage),
        'voltage_v': finite(msg.voltage),
        'current_a': finite(msg.current),
        'temperature_c': finite(msg.temperature),
        'cell_temperature_max_c': max(cells) if cells else None,
    }


def odom_fields(msg: Any) -> dict[str, float | None]:
    """nav_msgs/Odometry -> position (odom frame) and ground speed."""
    p = msg.pose.pose.position
    v = msg.twist.twist.linear
    vx, vy = finite(v.x), finite(v.y)
    speed = math.hypot(vx, vy) if vx is not None and vy is not None else None
    return {'x_m': finite(p.x), 'y_m': finite(p.y), 'speed_mps': speed}


def _level(level: Any) -> int:
    return level[0] if isinstance(level, bytes | bytearray) else int(level)


def diagnostic_fields(msg: Any) -> list[dict[str, Any]]:
    """diagnostic_msgs/DiagnosticArray -> one dict per status (name, level, message, values)."""
    return [
        {
            'name': str(s.name),
            'level': _level(s.level),
            'message': str(s.message),
            'values': {str(kv.key): str(kv.value) for kv in s.values},
        }
        for s in msg.status
    ]


_CONVERTERS = {
    TORQUE_LIMITS.path: labelled_fields,
    TORQUE_LIMIT.path: float_fields,
    BATTERY_STATE.path: battery_fields,
    VEHICLE_ODOM.path: odom_fields,
    LAP_PROGRESS.path: lambda m: dict(labelled_fields(m)),
    LAP_PREDICTION.path: lambda m: dict(labelled_fields(m)),
    DIAGNOSTICS.path: diagnostic_fields,
}


def convert(topic: str, msg: Any) -> Any:
    """Plain Python value of a message on one of :data:`TOPICS`.

    Raises
    ------
    KeyError
        For a topic outside the contract.
    """
    return _CONVERTERS[topic](msg)
