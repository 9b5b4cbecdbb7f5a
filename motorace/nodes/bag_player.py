"""``bag_player``: replay a rosbag2 (MCAP or sqlite3) on its topics, driving ``/clock``.

Messages are republished as the serialized CDR stored in the bag (no decode/encode), at
``rate`` × real time, from ``start_offset_s`` into the bag, optionally looping. Each
message is preceded by a ``/clock`` update to its receive time, so nodes started with
``use_sim_time:=true`` see bag time. The bag's topics (root names, ``/gps/fix``) are
published under the node's namespace (``-r __ns:=/bike2``: ``/bike2/gps/fix``), but the
contract's global ones (``/diagnostics``, ``/clock``; :mod:`motorace.topics`). A damaged
bag is played up to the damage; the failure is reported on ``/diagnostics`` and in the log.

Parameters: ``bag_path``, ``rate``, ``start_offset_s``, ``loop``, ``topics``,
``publish_clock``, ``exit_at_end``, ``wait_for_subscribers_s``
(see ``params/nodes/bag_player.yaml``).
"""

from __future__ import annotations

import threading
import time
import traceback
from collections.abc import Sequence
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock

from motorace.errors import BagError, ConfigError
from motorace.io.bags import BagReader
from motorace.nodes._msgs import time_msg
from motorace.nodes._runtime import declare, spin_node
from motorace.nodes.qos import STATE, message_class, publisher, qos
from motorace.topics import CLOCK, DIAGNOSTICS, by_path
from motorace.units import NS_PER_S

__all__ = ['BagPlayer', 'create_node', 'main']


def _endpoint(path: str) -> tuple[str, QoSProfile]:
    """Name (relative, but a global one) and QoS (the contract's, else STATE) for ``path``."""
    topic = by_path(path)
    return (topic.name, qos(topic)) if topic else (path.lstrip('/'), STATE)


class BagPlayer(Node):
    """Publishes the messages of one bag in receive-time order."""

    def __init__(self) -> None:
        super().__init__('bag_player')
        self._path = declare(self, 'bag_path', '', 'rosbag2 directory, .mcap or .db3 file')
        self._rate = declare(self, 'rate', 1.0, 'playback speed as a multiple of real time')
        self._offset_s = declare(self, 'start_offset_s', 0.0, 'skip this much of the bag [s]')
        self._loop = declare(self, 'loop', False, 'start again at the end')
        topics = declare(self, 'topics', [''], 'topics to play (empty: all)')
        self._clock_on = declare(self, 'publish_clock', True, 'publish bag time on /clock')
        self._exit = declare(self, 'exit_at_end', True, 'shut down when playback ends')
        self._wait_s = declare(
            self, 'wait_for_subscribers_s', 0.0, 'wait up to this long for a subscriber per topic'
        )
        if not self._path:
            raise ConfigError('bag_player', 'bag_path', 'parameter is required')
        if not self._rate > 0.0:
            raise ConfigError('bag_player', 'rate', f'must be > 0, got {self._rate}')
        self._topics = {t for t in topics if t}
        self._reader = BagReader(Path(self._path))
        self._topic_types = {
            t: m for t, m in self._reader.topics.items() if not self._topics or t in self._topics
        }
        missing = self._topics - set(self._topic_types)
        if missing:
            raise BagError(f'{self._path}: topics not in bag: {sorted(missing)}')
        self._pubs = {
            topic: self.create_publisher(message_class(msgtype), *_endpoint(topic))
            for topic, msgtype in self._topic_types.items()
        }
        self._clock_pub = publisher(self, CLOCK)
        self._diag = publisher(self, DIAGNOSTICS)
        self.played = 0
        self.error = ''
        self._thread = threading.Thread(target=self._play, daemon=True)
        self._thread.start()

    def _play(self) -> None:
        try:
            deadline = time.monotonic() + self._wait_s
            while time.monotonic() < deadline and not all(
                p.get_subscription_count() for p in self._pubs.values()
            ):
                time.sleep(0.02)
            start_ns = self._reader.start_ns + int(self._offset_s * NS_PER_S)
            while True:
                self._play_once(start_ns)
                if not self._loop or self.error or not self.context.ok():
                    break
        except Exception as exc:  # an unreadable part: report it, stop playing, never hang
            if not self.context.ok():
                return
            self.error = f'playback failed after {self.played} messages: {exc}'
            self.get_logger().error(f'{self.error}\n{traceback.format_exc()}')
        finally:
            if self.context.ok():
                self._report()
            if self._exit and self.context.ok():
                self.context.try_shutdown()

    def _play_once(self, start_ns: int) -> None:
        wall0 = time.monotonic()
        for raw in self._reader.raw_messages(self._topic_types):
            if not self.context.ok():
                return
            if raw.log_time_ns < start_ns:
                continue
            delay = wall0 + (raw.log_time_ns - start_ns) / NS_PER_S / self._rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if self._clock_on:
                self._clock_pub.publish(Clock(clock=time_msg(raw.log_time_ns)))
            self._pubs[raw.topic].publish(bytes(raw.data))
            self.played += 1
        if self._reader.damage:
            self.error = f'bag damaged after {self.played} messages: {self._reader.damage}'
            self.get_logger().error(self.error)

    def _report(self) -> None:
        level = DiagnosticStatus.ERROR if self.error else DiagnosticStatus.OK
        status = DiagnosticStatus(
            level=level,
            name='bag_player',
            message=self.error or 'playback finished',
            hardware_id='motorace',
            values=[KeyValue(key='messages_played', value=str(self.played))],
        )
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag.publish(msg)
        self.get_logger().info(f'played {self.played} messages from {self._path}')


def create_node() -> Node:
    """The node, for ``main`` and for ``motorace run --single-process``."""
    return BagPlayer()


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run motorace bag_player``."""
    return spin_node(create_node, args)
