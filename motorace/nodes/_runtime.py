"""Shared node plumbing: init/spin/shutdown, parameter declaration, input health.

:class:`Health` is every node's ``/diagnostics`` heartbeat. It counts, per input topic,
the messages used and those rejected (``nan``, ``range``: outside the gate of
:mod:`motorace.estimation.gates`, ``malformed``, ``no_fix``, ``out_of_order``: a header
stamp not after the previous one, ``error``: the estimator refused the value), so a bad
message is counted and reported, never a crash. After :data:`RESYNC_AFTER` out-of-order
messages in a row the topic's clock is taken to have restarted (``time_reset``), so one
stamp from the far future cannot lock a topic out. Every output goes through
:meth:`Health.publish`: a message with a non-finite field is not published but counted
(``withheld``). The level is STALE while a required input has not arrived for
``stale_after_s`` (wall time, so a paused ``/clock`` cannot make dead data look live);
ERROR when the node reports it, an output was withheld, a filter re-initialised
(:meth:`Health.watch` of a core's :class:`~motorace.estimation.live.FaultLog`) or a
callback or the status itself raised an unexpected exception since the last beat
(counted as ``exception``, logged with its traceback at most every 10 s, the node keeps
running); WARN when inputs were rejected since the last beat; else OK. The message says
what happened and how many times since the last beat.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
import traceback
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import BatteryState
from std_msgs.msg import Float64MultiArray

from motorace.errors import ConfigError, MotoraceError
from motorace.estimation.gates import Gate, InputGates, RejectedError
from motorace.estimation.live import FaultLog
from motorace.model.atmosphere import Conditions, load_conditions
from motorace.nodes._msgs import diagnostics_msg, labelled_in, nonfinite_field, stamp_ns
from motorace.nodes.qos import publisher, subscription
from motorace.topics import BATTERY_STATE, DIAGNOSTICS, LAP_PROGRESS
from motorace.units import NS_PER_S

__all__ = [
    'RESYNC_AFTER',
    'Health',
    'NodeStatus',
    'RaceInputs',
    'declare',
    'declare_conditions',
    'declare_positive',
    'guarded',
    'spin_node',
]

NodeStatus = tuple[str, str, Mapping[str, object]]
"""``(level, message, key-values)`` a node adds to its heartbeat."""
_RANK = {'OK': 0, 'WARN': 1, 'ERROR': 2, 'STALE': 3}
RESYNC_AFTER = 20
"""Out-of-order messages in a row after which a topic's clock is taken to have restarted."""
_BUG_KINDS = ('exception', 'withheld')
_LAPS = Gate(field='completed laps', unit='', lo=0.0, hi=1.0e5)
_LAP_TIME = Gate(field='lap time', unit='s', lo=0.0, hi=1.0e6)


def guarded(
    node: Node,
    name: str,
    callback: Callable[..., Any],
    on_bug: Callable[[str], None],
    fatal: tuple[type[Exception], ...] = (),
) -> Callable[..., Any]:
    """``callback`` that never raises into the executor (except the ``fatal`` exceptions).

    An exception is logged with its traceback (at most every 10 s per ``name``) and
    reported to ``on_bug(detail)``; the callback then returns None. ``fatal`` ones (an
    output that cannot be written) propagate, so :func:`spin_node` exits 2 with one line.
    """

    def run(*args: Any) -> Any:
        try:
            return callback(*args)
        except fatal:
            raise
        except Exception as exc:  # a bug must not stop the race: count, log, go on
            if not node.context.ok():  # shutting down: handles are going away
                return None
            on_bug(f'{type(exc).__name__}: {exc}')
            node.get_logger().error(
                f'{name}: {traceback.format_exc()}', throttle_duration_sec=10.0
            )
            return None

    return run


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


def declare_conditions(node: Node) -> Conditions:
    """The race-day conditions parameters (those of ``--conditions``; NaN = not given).

    ``conditions_file`` is a conditions YAML; ``air_temp_c``, ``pressure_pa``,
    ``altitude_m``, ``wind_mps`` and ``wind_from_deg`` override its keys. Nothing given:
    the vehicle file's air and 25 °C, as before. ConfigError naming the node and parameter.
    """
    path = declare(node, 'conditions_file', '', 'race-day conditions YAML (empty: none)')
    base = load_conditions(path) if path else Conditions()
    given = {}
    for f in dataclasses.fields(Conditions):
        value = float(declare(node, f.name, math.nan, f'{f.metadata["doc"]} (NaN: not given)'))
        if not math.isnan(value):
            given[f.name] = value
    try:
        return dataclasses.replace(base, **given)
    except ConfigError as exc:
        raise ConfigError(node.get_name(), exc.key, exc.message) from None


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
        self.last_bug = ''
        self._status = status
        self._stale_s = stale_after_s
        self._last_ns: dict[str, int] = {}
        self._last_rx: dict[str, float] = {}
        self._late: Counter[str] = Counter()  # out-of-order messages in a row, per topic
        self._faults: dict[str, FaultLog] = {}
        self._at_beat: Counter[str] = Counter()
        self._pub = publisher(node, DIAGNOSTICS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        node.create_timer(1.0 / rate_hz, self.beat, clock=steady)

    def _count(self, topic: str, what: str) -> None:
        self.counts.setdefault(topic, Counter())[what] += 1

    def accept(self, topic: str, t_ns: int) -> bool:
        """Count a decoded message; False (counted ``out_of_order``) if its stamp is not new.

        After :data:`RESYNC_AFTER` such messages in a row the stamp is taken as the topic's
        new clock (counted ``time_reset``).
        """
        self._last_rx[topic] = time.monotonic()
        last = self._last_ns.get(topic)
        if last is not None and t_ns <= last:
            self._late[topic] += 1
            if self._late[topic] < RESYNC_AFTER:
                self._count(topic, 'out_of_order')
                self.last_error = f'{topic}: stamp {t_ns} ns not after {last} ns'
                return False
            self._count(topic, 'time_reset')
        self._late[topic] = 0
        self._last_ns[topic] = t_ns
        self._count(topic, 'used')
        return True

    def reject(self, topic: str, reason: str, detail: str = '') -> None:
        """Count a message that could not be used (``exception``: a bug, logged apart)."""
        self._last_rx[topic] = time.monotonic()
        self._count(topic, reason)
        if detail and reason == 'exception':
            self.last_bug = f'{topic}: {detail}'
        elif detail:
            self.last_error = f'{topic}: {detail}'

    def guard(self, topic: str, callback: Callable[..., None]) -> Callable[..., None]:
        """``callback`` that counts instead of raising (bad messages, estimator refusals)."""

        def counted(*args: Any) -> None:
            try:
                callback(*args)
            except RejectedError as exc:
                self.reject(topic, exc.reason, str(exc))
            except MotoraceError as exc:
                self.reject(topic, 'error', str(exc))

        return guarded(self.node, topic, counted, lambda d: self.reject(topic, 'exception', d))

    def watch(self, name: str, faults: FaultLog) -> None:
        """Report the filter re-initialisations of a core (ERROR at the beat after one)."""
        self._faults[name] = faults

    def publish(self, publisher: Any, topic: str, msg: Any) -> bool:
        """Publish ``msg`` unless a field is non-finite (then counted ``withheld``, ERROR)."""
        bad = nonfinite_field(msg)
        if bad:
            self._count(topic, 'withheld')
            self.last_bug = f'{topic} withheld: {bad} is not finite'
            return False
        publisher.publish(msg)
        return True

    def rejected_total(self) -> int:
        """Input messages rejected so far, over every topic."""
        skip = ('used', 'time_reset', *_BUG_KINDS)
        return sum(n for c in self.counts.values() for k, n in c.items() if k not in skip)

    def _totals(self) -> Counter[str]:
        """Running totals the beat compares with the last beat's."""
        out: Counter[str] = Counter(rejected=self.rejected_total())
        for kind in _BUG_KINDS:
            out[kind] = sum(c[kind] for c in self.counts.values())
        out['resets'] = sum(f.total for f in self._faults.values())
        return out

    def _level(self, level: str, message: str) -> tuple[str, str]:
        """The heartbeat level and message from the counts since the last beat."""
        now = time.monotonic()
        silent = [
            t for t in self.required if now - self._last_rx.get(t, -float('inf')) > self._stale_s
        ]
        totals = self._totals()
        new = totals - self._at_beat
        self._at_beat = totals
        last_fault = '; '.join(f.last for f in self._faults.values() if f.last)
        if silent:
            return 'STALE', f'no input on {", ".join(silent)}'
        if new['exception']:
            return 'ERROR', f'{new["exception"]} callback(s) failed: {self.last_bug}'
        if new['withheld']:
            return 'ERROR', f'{new["withheld"]} non-finite output(s) withheld: {self.last_bug}'
        if new['resets']:
            return 'ERROR', f'{new["resets"]} filter re-initialisation(s): {last_fault}'
        if new['rejected'] and _RANK[level] < _RANK['WARN']:
            return 'WARN', f'{new["rejected"]} input(s) rejected: {self.last_error}'
        return level, message

    def _own_status(self) -> NodeStatus:
        try:
            return self._status()
        except Exception as exc:  # a status that cannot be computed is itself a failure
            self.reject('diagnostics', 'exception', f'{type(exc).__name__}: {exc}')
            self.node.get_logger().error(
                f'status: {traceback.format_exc()}', throttle_duration_sec=10.0
            )
            return 'ERROR', 'status failed', {}

    def beat(self) -> None:
        """Publish the status now (also called by the heartbeat timer)."""
        level, message, values = self._own_status()
        level, message = self._level(level, message)
        pairs: dict[str, object] = {
            f'{topic}.{what}': n
            for topic, counter in sorted(self.counts.items())
            for what, n in sorted(counter.items())
        }
        for name, faults in sorted(self._faults.items()):
            pairs.update({f'{name}.resets.{k}': n for k, n in sorted(faults.counts.items())})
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

    Subscribes both (STATE QoS) through ``health``, gated by ``gates`` (distance, speed,
    SOC and cell temperature in their ranges); :meth:`state` combines them into the fields
    of a :class:`~motorace.strategy.laps.MidLapState` once both have arrived.
    """

    PROGRESS, BATTERY = LAP_PROGRESS.path, BATTERY_STATE.path

    def __init__(self, node: Node, health: Health, gates: InputGates) -> None:
        self.progress: dict[str, float] = {}
        self.soc = math.nan
        self.cell_temp_c = math.nan
        self.on_progress: Callable[[], None] | None = None
        self.on_battery: Callable[[], None] | None = None
        self.gates = gates
        subscription(node, LAP_PROGRESS, health.guard(self.PROGRESS, self._progress))
        subscription(node, BATTERY_STATE, health.guard(self.BATTERY, self._battery))
        self._health = health

    def _progress(self, msg: Float64MultiArray) -> None:
        fields = labelled_in(msg)
        for key in ('lap', 'distance_m', 'speed_mps', 'stamp_s'):
            if not math.isfinite(fields.get(key, math.nan)):
                raise RejectedError('malformed', f'{self.PROGRESS} lacks a finite {key!r}')
        g = self.gates
        g.distance_m.check(fields['distance_m'])
        g.road_speed_mps.check(fields['speed_mps'])
        _LAPS.check(fields['lap'])
        if not math.isnan(fields.get('lap_time_s', math.nan)):
            _LAP_TIME.check(fields['lap_time_s'])
        if self._health.accept(self.PROGRESS, round(fields['stamp_s'] * NS_PER_S)):
            self.progress = fields
            if self.on_progress is not None:
                self.on_progress()

    def _battery(self, msg: BatteryState) -> None:
        if not (math.isfinite(msg.percentage) and math.isfinite(msg.temperature)):
            raise RejectedError('nan', 'BatteryState percentage/temperature is NaN')
        soc = self.gates.soc.check(msg.percentage)
        temp = self.gates.temperature_c.check(msg.temperature)
        if self._health.accept(self.BATTERY, stamp_ns(msg.header.stamp)):
            self.soc, self.cell_temp_c = soc, temp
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
