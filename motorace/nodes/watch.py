"""What ``motorace run`` shows of its nodes: the last ``/diagnostics`` status of each.

:class:`DiagnosticsWatch` is a listener in the supervising process (its own rclpy context,
no signal handlers of rclpy's, so the supervisor keeps SIGINT/SIGTERM); :meth:`wait` spins it
for the supervisor loop's pause. Without ROS (init fails) it only sleeps.
"""

from __future__ import annotations

import math
import time

from motorace import interrupts

__all__ = ['DiagnosticsWatch']


class DiagnosticsWatch:
    """Last ``(level, message, when)`` per status name on ``/diagnostics``."""

    def __init__(self, name: str = 'motorace_run') -> None:
        self.last: dict[str, tuple[str, str, float]] = {}
        self._executor = None
        try:
            import rclpy
            from rclpy.context import Context
            from rclpy.executors import SingleThreadedExecutor
            from rclpy.node import Node
            from rclpy.signals import SignalHandlerOptions

            from motorace.nodes._msgs import LEVELS
            from motorace.nodes.qos import subscription
            from motorace.topics import DIAGNOSTICS

            self._levels = {v: k for k, v in LEVELS.items()}

            self._context = Context()
            with interrupts.held():  # Ctrl-C once DDS is up (its threads never see it)
                rclpy.init(context=self._context, signal_handler_options=SignalHandlerOptions.NO)
                self._node = Node(name, context=self._context)
                subscription(self._node, DIAGNOSTICS, self._on)
                self._executor = SingleThreadedExecutor(context=self._context)
                self._executor.add_node(self._node)
        except Exception:  # no ROS here: the status lines show the processes only
            self._executor = None

    def _on(self, msg: object) -> None:
        now = time.monotonic()
        for status in msg.status:  # type: ignore[attr-defined]
            level = self._levels.get(status.level, '?')
            self.last[status.name] = (level, status.message, now)

    def wait(self, timeout_s: float) -> None:
        """Take in ``/diagnostics`` for up to ``timeout_s`` (or sleep without ROS)."""
        if self._executor is None:
            time.sleep(timeout_s)
            return
        self._executor.spin_once(timeout_sec=timeout_s)

    def detail(self, name: str, since_s: float = -math.inf) -> str:
        """``OK plan of 12 segments (0.4 s ago)`` for ``name``; '' if none since ``since_s``."""
        level, message, when = self.last.get(name, ('', '', -math.inf))
        if when < since_s:
            return ''
        return f'{level} {message} ({time.monotonic() - when:.1f} s ago)'

    def close(self) -> None:
        """Leave the ROS graph."""
        if self._executor is None:
            return
        import rclpy

        self._executor.shutdown()
        self._node.destroy_node()
        rclpy.try_shutdown(context=self._context)
        self._executor = None
