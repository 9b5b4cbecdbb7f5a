"""Shared node plumbing: init/spin/shutdown, parameter declaration, input health.

:class:`Health` is every node's ``/diagnostics`` heartbeat. It counts, per input topic,
the messages used and those rejected (``nan``, ``malformed``, ``no_fix``,
``out_of_order``: a header stamp not after the previous one, ``error``: the estimator
refused the value), so a bad message is counted and reported, never a crash. The level is
STALE while a required input has not arrived for ``stale_after_s`` (wall time, so a paused
``/clock`` cannot make dead data look live), ERROR when the node reports it or a callback
raised an unexpected exception since the last beat (counted as ``exception``, logged with
its traceback, the node keeps running), WARN when messages were rejected since the last
beat, else OK.
"""

from __future__ import annotations

import math
import sys
import time
import traceback
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import BatteryState
from std_msgs.msg import Float64MultiArray

from motorace.errors import ConfigError, MotoraceError
from motorace.nodes._msgs import RejectedError, diagnostics_msg, labelled_in, stamp_ns
from motorace.nodes._qos import STATE

__all__ = ['Health', 'NodeStatus', 'RaceInputs', 'declare', 'declare_positive', 'spin_node']

NodeStatus = tuple[str, str, Mapping[str, object]]
"""``(level, message, key-values)`` a node adds to its heartbeat."""
_RANK = {'OK': 0, 'WARN': 1, 'ERROR': 2, 'STALE': 3}


def declare(node: Node, name: str, default: Any, description: str) -> Any:
    """Declare a parameter with a description and return its value."""
    descriptor = ParameterDescriptor(description=description)
    return node.declare_parameter(name, default, descriptor).value


def declare_positive(node: Node, name: str, default: float, description: str) -> float:
    """Declare a parameter that must be > 0 (a ConfigError naming it otherwise)."""
    value = declare(node, name, default, description)
    if not value > 0.0:
        raise ConfigError(node.get_name(), name, f'must be > 0, got {value}')
    return float(value)


class Health:
    """Input counters and the ``/diagnostics`` heartbeat of one node (module docstring).

    Parameters
    ----------
    node
        The node (its name is the status name).
    required
        Input topics whose silence makes the status STALE.
    status
        Callback giving the node's own ``(level, message, key-values)``.
    rate_hz, stale_after_s
        Heartbeat rate and input silence limit (wall time).
    """

    def __init__(
        self,
        node: Node,
        required: Sequence[str],
        status: Callable[[], NodeStatus],
        *,
        rate_hz: float,
        stale_after_s: float,
    ) -> None:
        self.node = node
        self.required = tuple(required)
        self.counts: dict[str, Counter[str]] = {t: Counter() for t in self.required}
        self.last_error = ''
        self._status = status
        self._stale_s = stale_after_s
        self._last_ns: dict[str, int] = {}
        self._last_rx: dict[str, float] = {}
        self._rejected_at_beat = 0
        self._bugs_at_beat = 0
        self._pub = node.create_publisher(DiagnosticArray, '/diagnostics', STATE)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        node.create_timer(1.0 / rate_hz, self.beat, clock=steady)

    def _count(self, topic: str, what: str) -> None:
        self.counts.setdefault(topic, Counter())[what] += 1

    def accept(self, topic: str, t_ns: int) -> bool:
        """Count a decoded message; False (counted ``out_of_order``) if its stamp is not new."""
        self._last_rx[topic] = time.monotonic()
        last = self._last_ns.get(topic)
        if last is not None and t_ns <= last:
            self._count(topic, 'out_of_order')
            return False
        self._last_ns[topic] = t_ns
        self._count(topic, 'used')
        return True

    def reject(self, topic: str, reason: str, detail: str = '') -> None:
        """Count a message that could not be used."""
        self._last_rx[topic] = time.monotonic()
        self._count(topic, reason)
        if detail:
            self.last_error = f'{topic}: {detail}'

    def guard(self, topic: str, callback: Callable[..., None]) -> Callable[..., None]:
        """``callback`` that counts instead of raising (bad messages, estimator refusals)."""

        def guarded(*args: Any) -> None:
            try:
                callback(*args)
            except RejectedError as exc:
                self.reject(topic, exc.reason, str(exc))
            except MotoraceError as exc:
                self.reject(topic, 'error', str(exc))
            except Exception as exc:  # a bug must not stop the race: count, log, go on
                if not self.node.context.ok():  # shutting down: handles are going away
                    return
                self.reject(topic, 'exception', f'{type(exc).__name__}: {exc}')
                self.node.get_logger().error(
                    f'{topic}: {traceback.format_exc()}', throttle_duration_sec=10.0
                )

        return guarded

    def rejected_total(self) -> int:
        """Messages rejected so far, over every topic."""
        return sum(n for c in self.counts.values() for k, n in c.items() if k != 'used')

    def beat(self) -> None:
        """Publish the status now (also called by the heartbeat timer)."""
        level, message, values = self._status()
        now = time.monotonic()
        silent = [
            t for t in self.required if now - self._last_rx.get(t, -float('inf')) > self._stale_s
        ]
        rejected = self.rejected_total()
        bugs = sum(c['exception'] for c in self.counts.values())
        if silent:
            level, message = 'STALE', f'no input on {", ".join(silent)}'
        elif bugs > self._bugs_at_beat:
            level, message = 'ERROR', f'callback failed: {self.last_error}'
        elif rejected > self._rejected_at_beat and _RANK[level] < _RANK['WARN']:
            level, message = 'WARN', f'rejected input: {self.last_error}'
        self._rejected_at_beat, self._bugs_at_beat = rejected, bugs
        pairs = {
            f'{topic}.{what}': n
            for topic, counter in sorted(self.counts.items())
            for what, n in sorted(counter.items())
        }
        pairs.update(values)
        stamp = self.node.get_clock().now().nanoseconds
        self._pub.publish(diagnostics_msg(stamp, self.node.get_name(), level, message, pairs))


def spin_node(factory: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """Create the node from ``factory``, spin it until shutdown, and clean up.

    A :class:`~motorace.errors.MotoraceError` (bad parameter, unreadable file) is logged
    as one line and gives exit code 2; Ctrl-C, SIGTERM and external shutdown exit cleanly,
    also when they arrive while the node is still being built.
    """
    rclpy.init(args=sys.argv if args is None else list(args))
    node = None
    code = 0
    try:
        node = factory()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except MotoraceError as exc:
        print(f'motorace: error: {exc}', file=sys.stderr)
        code = 2
    except Exception:
        if rclpy.ok():
            raise
        # SIGINT/SIGTERM shut the context down while the node was starting or waiting
    finally:
        try:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
        except KeyboardInterrupt:  # a second Ctrl-C while closing: closing anyway
            pass
    return code


class RaceInputs:
    """The latest ``/lap/progress`` and ``/battery/state``, as the planner and predictor need.

    Subscribes both (STATE QoS) through ``health``; :meth:`state` combines them into the
    fields of a :class:`~motorace.strategy.laps.MidLapState` once both have arrived.
    """

    PROGRESS, BATTERY = '/lap/progress', '/battery/state'

    def __init__(self, node: Node, health: Health) -> None:
        self.progress: dict[str, float] = {}
        self.soc = math.nan
        self.cell_temp_c = math.nan
        self.on_progress: Callable[[], None] | None = None
        self.on_battery: Callable[[], None] | None = None
        node.create_subscription(
            Float64MultiArray, self.PROGRESS, health.guard(self.PROGRESS, self._progress), STATE
        )
        node.create_subscription(
            BatteryState, self.BATTERY, health.guard(self.BATTERY, self._battery), STATE
        )
        self._health = health

    def _progress(self, msg: Float64MultiArray) -> None:
        fields = labelled_in(msg)
        for key in ('lap', 'distance_m', 'speed_mps', 'stamp_s'):
            if not math.isfinite(fields.get(key, math.nan)):
                raise RejectedError('malformed', f'/lap/progress lacks a finite {key!r}')
        if self._health.accept(self.PROGRESS, round(fields['stamp_s'] * 1e9)):
            self.progress = fields
            if self.on_progress is not None:
                self.on_progress()

    def _battery(self, msg: BatteryState) -> None:
        if not (math.isfinite(msg.percentage) and math.isfinite(msg.temperature)):
            raise RejectedError('nan', 'BatteryState percentage/temperature is NaN')
        if self._health.accept(self.BATTERY, stamp_ns(msg.header.stamp)):
            self.soc, self.cell_temp_c = float(msg.percentage), float(msg.temperature)
            if self.on_battery is not None:
                self.on_battery()

    def state(self) -> dict[str, float] | None:
        """Distance, speed, SOC and cell temperature now; None before both have arrived."""
        if not self.progress or not math.isfinite(self.soc):
            return None
        return {
            'distance_m': self.progress['distance_m'],
            'speed_mps': max(self.progress['speed_mps'], 0.0),
            'soc': self.soc,
            'cell_temp_c': self.cell_temp_c,
        }
