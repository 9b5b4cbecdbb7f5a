"""Synthetic publisher of the dashboard's topic contract, for demos, tests and the bench.

``python -m motorace.nodes.dashboard_feed --groups planner battery --rate 10`` publishes, at
``rate`` Hz, a deterministic session (values are functions of the step ``k``, see
:func:`frame`) with the contract QoS and each feeding node's ``/diagnostics`` heartbeat.
It stands in for the suite's nodes while they are not running; it is not a simulator.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import BatteryState
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension

from motorace.dashboard.state import PANELS
from motorace.nodes.qos import publisher
from motorace.topics import (
    BATTERY_STATE,
    DASHBOARD,
    DIAGNOSTICS,
    LAP_PREDICTION,
    LAP_PROGRESS,
    TORQUE_LIMIT,
    TORQUE_LIMITS,
    VEHICLE_ODOM,
)

__all__ = ['GROUPS', 'ContractFeed', 'frame', 'main']

GROUPS = tuple(PANELS)
STRAIGHTS = ('S1:100-600', 'S2:900-1500', 'S3:2000-2600', 'S4:3200-3900')
PREDICTION = (
    'lap_time_s',
    'delta_to_plan_s',
    'energy_kwh',
    'end_soc',
    'end_soc_std',
    'end_temp_c',
    'end_temp_std_c',
)


def frame(k: int, lap_length_m: float = 4485.0) -> dict[str, Any]:
    """The values of step ``k`` (10 steps per simulated second)."""
    t = k / 10.0
    distance = (55.0 * t) % lap_length_m
    return {
        'torque_limits': [300.0 + 5.0 * ((k + 7 * i) % 20) for i in range(len(STRAIGHTS))],
        'torque_limit': 250.0 + (k % 50),
        'soc': 0.95 - 0.0005 * k,
        'temperature_c': 30.0 + 0.02 * k,
        'voltage_v': 700.0 - 0.05 * k,
        'current_a': -200.0,
        'speed_mps': 55.0,
        'lap': float(int(55.0 * t // lap_length_m)),
        'distance_m': distance,
        'prediction': [
            1100.0 + 0.01 * k,
            0.5 - 0.001 * k,
            6.0,
            0.2,
            0.01,
            55.0,
            1.5,
        ],
    }


def _labelled(labels: Sequence[str], values: Sequence[float]) -> Float64MultiArray:
    dim = MultiArrayDimension(label=','.join(labels), size=len(values), stride=len(values))
    msg = Float64MultiArray(data=[float(v) for v in values])
    msg.layout.dim = [dim]
    return msg


class ContractFeed:
    """Publishers of the contract topics of ``groups`` (panels) on an existing node."""

    def __init__(self, node: Node, groups: Sequence[str] = GROUPS) -> None:
        self.node = node
        self.groups = tuple(groups)
        self._pubs = {topic: publisher(node, topic) for topic in DASHBOARD}

    def matched(self) -> bool:
        """True once every publisher has a subscriber (discovery done)."""
        return all(p.get_subscription_count() for p in self._pubs.values())

    def publish(self, k: int) -> dict[str, Any]:
        """Publish step ``k`` of every group; returns :func:`frame` (what was sent)."""
        f = frame(k)
        p = self._pubs
        if 'planner' in self.groups:
            p[TORQUE_LIMITS].publish(_labelled(STRAIGHTS, f['torque_limits']))
            p[TORQUE_LIMIT].publish(Float64(data=f['torque_limit']))
        if 'battery' in self.groups:
            msg = BatteryState(
                voltage=f['voltage_v'],
                current=f['current_a'],
                percentage=f['soc'],
                temperature=f['temperature_c'],
                present=True,
            )
            msg.header.stamp = self.node.get_clock().now().to_msg()
            p[BATTERY_STATE].publish(msg)
        if 'vehicle' in self.groups:
            odom = Odometry()
            odom.twist.twist.linear.x = f['speed_mps']
            odom.pose.pose.position.x = math.cos(f['distance_m'] / 700.0) * 700.0
            odom.pose.pose.position.y = math.sin(f['distance_m'] / 700.0) * 700.0
            p[VEHICLE_ODOM].publish(odom)
            progress = _labelled(('lap', 'distance_m'), [f['lap'], f['distance_m']])
            p[LAP_PROGRESS].publish(progress)
        if 'prediction' in self.groups:
            p[LAP_PREDICTION].publish(_labelled(PREDICTION, f['prediction']))
        statuses = [
            DiagnosticStatus(level=DiagnosticStatus.OK, name=PANELS[g][1], message='feed')
            for g in self.groups
        ]
        p[DIAGNOSTICS].publish(DiagnosticArray(status=statuses))
        return f


def main(argv: Sequence[str] | None = None) -> int:
    """Publish the feed until interrupted (or ``--steps`` are done)."""
    import rclpy

    parser = argparse.ArgumentParser(prog='python -m motorace.nodes.dashboard_feed')
    parser.add_argument('--groups', nargs='+', choices=GROUPS, default=list(GROUPS))
    parser.add_argument('--rate', type=float, default=10.0, help='steps per second')
    parser.add_argument('--start', type=int, default=0, help='first step')
    parser.add_argument('--steps', type=int, default=0, help='stop after this many (0: never)')
    args = parser.parse_args(argv)
    rclpy.init()
    node = Node('dashboard_feed')
    feed = ContractFeed(node, args.groups)
    k = args.start
    try:
        while args.steps <= 0 or k < args.start + args.steps:
            feed.publish(k)
            k += 1
            time.sleep(1.0 / args.rate)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
