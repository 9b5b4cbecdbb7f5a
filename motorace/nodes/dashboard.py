"""``dashboard``: pit-wall web view of the live strategy.

Subscribes to the suite's outputs (:data:`motorace.dashboard.messages.TOPICS`; the plans
with the PLAN QoS, reliable + transient-local, so a restarted dashboard gets the current
plan at once) and serves the page at ``http://<host>:<port>/`` (default 127.0.0.1:8080),
pushing snapshots over a WebSocket at ``update_rate_hz``. With ``foxglove:=true`` the same
topics are also streamed, as received (CDR), through the Foxglove SDK WebSocket server on
``foxglove_port`` for the Foxglove app (layout: ``docs/foxglove-layout.json``).

Threading: ``rclpy`` spins this node in the main thread (callbacks only convert and store
under the state's lock); aiohttp runs on its own asyncio loop in a daemon thread
(:class:`motorace.dashboard.server.DashboardServer`). Staleness uses the monotonic receive
time, so a paused ``/clock`` cannot make dead data look live.

A message the state cannot convert is counted as rejected (WARN); an exception in a
callback or the heartbeat is logged and counted (ERROR on ``/diagnostics``), never stops
the node.

Parameters: see ``params/nodes/dashboard.yaml``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.serialization import deserialize_message

from motorace.dashboard.foxglove_bridge import FoxgloveBridge
from motorace.dashboard.messages import TOPICS
from motorace.dashboard.server import ServerConfig
from motorace.dashboard.session import build_state, start_server
from motorace.errors import ConfigError
from motorace.nodes._runtime import declare, guarded, spin_node
from motorace.nodes.qos import message_class, publisher, subscription
from motorace.topics import DASHBOARD, DIAGNOSTICS

__all__ = ['Dashboard', 'main']


class Dashboard(Node):
    """Subscribes to the contract topics and serves the pit-wall page."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('dashboard', **kwargs)
        host = declare(self, 'host', '127.0.0.1', 'bind address (127.0.0.1: this laptop only)')
        port = declare(self, 'port', 8080, 'HTTP port (0: any free port)')
        rate = declare(self, 'update_rate_hz', 10.0, 'WebSocket push rate [Hz]')
        stale = declare(self, 'stale_after_s', 1.5, 'a panel with no input for this long is stale')
        history = declare(self, 'history_s', 1200.0, 'length of the SOC/temperature history [s]')
        track = declare(self, 'track', '', 'track name or file for the map (empty: odometry)')
        plan = declare(self, 'plan_file', '', 'plan YAML/JSON with straights (start_m, end_m)')
        max_bytes = declare(self, 'max_message_bytes', 4096, 'largest WebSocket client message')
        diag_rate = declare(self, 'diagnostics_rate_hz', 1.0, 'own heartbeat on /diagnostics')
        foxglove = declare(self, 'foxglove', False, 'also serve the topics to the Foxglove app')
        fox_port = declare(self, 'foxglove_port', 8765, 'Foxglove WebSocket port (0: any free)')
        if not diag_rate > 0.0:
            raise ConfigError('dashboard', 'diagnostics_rate_hz', f'must be > 0, got {diag_rate}')
        self.state = build_state(
            stale_after_s=stale, history_s=history, track=track, plan_file=plan
        )
        self.foxglove = FoxgloveBridge(TOPICS, host=host, port=fox_port) if foxglove else None
        for topic in DASHBOARD:
            on = self._callback(topic.path, message_class(topic.msgtype))
            on = guarded(self, topic.path, on, self._bug)
            subscription(self, topic, on, raw=self.foxglove is not None)
        config = ServerConfig(host=host, port=port, rate_hz=rate, max_message_bytes=max_bytes)
        self.server = start_server(self.state, time.monotonic, config)
        self.get_logger().info(f'pit wall at {self.server.url}')
        if self.foxglove is not None:
            self.get_logger().info(f'foxglove at ws://{host}:{self.foxglove.port}')
        self._diag = publisher(self, DIAGNOSTICS)
        self.failures = 0
        self._failures_at_beat = 0
        self.last_failure = ''
        self.create_timer(1.0 / diag_rate, guarded(self, 'diagnostics', self._beat, self._bug))

    def _callback(self, topic: str, cls: type) -> Callable[[Any], None]:
        """Store each message; with Foxglove, forward its CDR bytes and decode it here."""
        bridge = self.foxglove
        if bridge is None:

            def store(msg: Any) -> None:
                self.state.update(topic, msg, time.monotonic())

            return store

        def forward(cdr: bytes) -> None:
            bridge.log(topic, cdr, self.get_clock().now().nanoseconds)
            self.state.update(topic, deserialize_message(cdr, cls), time.monotonic())

        return forward

    def _bug(self, detail: str) -> None:
        self.failures += 1
        self.last_failure = detail

    def _beat(self) -> None:
        rejected = sum(self.state.rejected.values())
        level, message = DiagnosticStatus.OK, f'serving {self.server.url}'
        if rejected:
            level = DiagnosticStatus.WARN
        if self.failures > self._failures_at_beat:
            n = self.failures - self._failures_at_beat
            level, message = DiagnosticStatus.ERROR, f'{n} callback(s) failed: {self.last_failure}'
        self._failures_at_beat = self.failures
        status = DiagnosticStatus(
            level=level,
            name='dashboard',
            message=message,
            hardware_id='motorace',
            values=[
                KeyValue(key='received', value=str(sum(self.state.received.values()))),
                KeyValue(key='rejected', value=str(rejected)),
                KeyValue(key='exceptions', value=str(self.failures)),
            ],
        )
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag.publish(msg)

    def destroy_node(self) -> None:
        """Stop the web server, then the node."""
        self.server.stop()
        if self.foxglove is not None:
            self.foxglove.stop()
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run motorace dashboard``."""
    return spin_node(Dashboard, args)
