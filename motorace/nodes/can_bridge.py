"""``can_bridge``: a bike's CAN bus -> the standard input topics, through a DBC and a mapping.

Reads a bus through python-can (``interface``: ``socketcan``, ``virtual``, ``slcan``, ...,
``channel``, ``bitrate``), decodes the frames by the one path of
:mod:`motorace.io.candecode` with the mapping ``mapping`` (a shipped name, ``emoto``, or a
YAML path; ``dbc`` overrides its DBC) and publishes what it maps (``/battery/measured``,
``/motor/state``, ``/motor/temperature``, ``/imu/data_raw``, ...; SENSOR QoS) as the CDR
bytes a ``log import --format can`` of the same frames stores, so a live run and the replay
of the imported log feed the nodes the same messages.

Stamps: ``stamp: bus`` (default) is python-can's frame timestamp (the interface's receive
time: the kernel's on socketcan, the sender's on a ``virtual`` bus that preserves it);
``stamp: receive`` is this node's clock at the frame. A sample with a ``nearest`` field
waits for its window (the mapping's ``window_s``), or until the bus has been silent that
long (wall time).

Never fatal: a bad frame (unknown id, wrong DLC, out-of-range value, an error frame) is
counted under ``can.<reason>`` on ``/diagnostics`` (WARN); a bus that cannot be opened or
fails (bus-off, an interface going down) is counted ``bus.errors``, closed and reopened
every ``reconnect_s`` (ERROR while it is down); silence longer than ``stale_after_s`` is
STALE. The bus is read in its own thread; decoding and publishing run in the executor.
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from rclpy.node import Node

from motorace.errors import ConfigError
from motorace.io import bags
from motorace.io.candecode import CanDecoder, Frame
from motorace.io.canlog import frame_of
from motorace.io.canmap import load_mapping
from motorace.nodes._runtime import Health, NodeStatus, declare, declare_positive, spin_node
from motorace.nodes.qos import publisher
from motorace.topics import by_path

__all__ = ['BusThread', 'CanBridge', 'create_node', 'main']

_CAN = 'can'
BusFactory = Callable[[], Any]


class BusThread:
    """Reads frames from a bus in a thread into :attr:`frames`; reopens a failed bus.

    ``frames`` receives python-can messages and, for a bus failure, the error text (str).
    """

    def __init__(self, open_bus: BusFactory, reconnect_s: float) -> None:
        self.frames: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self.up = False
        self.errors = 0
        self.reconnects = 0
        self._open, self._reconnect_s = open_bus, reconnect_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='can_bridge.bus', daemon=True)
        self._thread.start()

    def _failed(self, bus: Any, exc: Exception) -> None:
        self.up = False
        self.errors += 1
        self.frames.put(f'{type(exc).__name__}: {exc}')
        if bus is not None:  # a bus that failed may fail to close: it is dropped anyway
            with contextlib.suppress(Exception):
                bus.shutdown()
        self._stop.wait(self._reconnect_s)

    def _run(self) -> None:
        while not self._stop.is_set():
            bus = None
            try:
                bus = self._open()
                if self.errors:
                    self.reconnects += 1
                self.up = True
                while not self._stop.is_set():
                    msg = bus.recv(timeout=0.05)
                    if msg is not None:
                        self.frames.put(msg)
            except Exception as exc:  # bus-off, interface down, driver errors: reopen
                self._failed(bus, exc)
                continue
            bus.shutdown()

    def stop(self) -> None:
        """Stop reading and close the bus."""
        self._stop.set()
        self._thread.join(timeout=2.0)


def _python_can_bus(interface: str, channel: str, bitrate: int) -> BusFactory:
    def open_bus() -> Any:
        import can

        if bitrate > 0:
            return can.Bus(interface=interface, channel=channel, bitrate=bitrate)
        return can.Bus(interface=interface, channel=channel)

    return open_bus


class CanBridge(Node):
    """Publishes the input topics decoded from a CAN bus (module docstring)."""

    def __init__(self, open_bus: BusFactory | None = None, **kwargs: Any) -> None:
        super().__init__('can_bridge', **kwargs)
        interface = declare(self, 'interface', 'virtual', 'python-can interface')
        channel = declare(self, 'channel', 'vcan0', 'python-can channel')
        bitrate = declare(self, 'bitrate', 500000, 'bit rate [bit/s] (0: the interface default)')
        mapping = declare(self, 'mapping', 'emoto', 'CAN mapping: shipped name or YAML path')
        dbc = declare(self, 'dbc', '', "DBC file (empty: the mapping's dbc:)")
        self.stamp = declare(self, 'stamp', 'bus', 'bus: the frame timestamp; receive: now')
        reconnect = declare_positive(self, 'reconnect_s', 1.0, 'wait before reopening [s]')
        rate = declare_positive(self, 'diagnostics_rate_hz', 1.0, 'heartbeat on /diagnostics')
        self.stale_s = declare_positive(self, 'stale_after_s', 2.0, 'bus silence that is STALE')
        if self.stamp not in ('bus', 'receive'):
            raise ConfigError('can_bridge', 'stamp', f'{self.stamp!r}: use bus or receive')
        self.decoder = CanDecoder(load_mapping(mapping, dbc or None))
        contract = [by_path(t.path) for t in self.decoder.mapping.topics]  # checked on load
        self.pubs = {t.path: publisher(self, t) for t in contract if t is not None}
        self.published = 0
        self.frames = 0
        self._last_rx = time.monotonic()
        self._window_s = self.decoder.mapping.window_ns / 1e9
        self.health = Health(self, (), self._status, rate_hz=rate, stale_after_s=self.stale_s)
        self.bus = BusThread(open_bus or _python_can_bus(interface, channel, bitrate), reconnect)
        self.create_timer(0.01, self.health.guard(_CAN, self.drain))

    def drain(self) -> None:
        """Decode and publish every frame read since the last call (in the executor)."""
        while True:
            try:
                item = self.bus.frames.get_nowait()
            except queue.Empty:
                break
            if isinstance(item, str):
                self.health.reject('bus', 'errors', item)
                continue
            self._frame(frame_of(item))
        if time.monotonic() - self._last_rx > self._window_s:
            self._publish(self.decoder.flush())

    def _frame(self, frame: Frame) -> None:
        self.frames += 1
        self._last_rx = time.monotonic()
        if self.stamp == 'receive':
            frame = frame._replace(t_ns=self.get_clock().now().nanoseconds)
        before = self.decoder.rejected_total
        samples = self.decoder.feed(frame)
        if self.decoder.rejected_total > before:
            self.health.reject(_CAN, self.decoder.last_reason, self.decoder.last_error)
        self._publish(samples)

    def _publish(self, samples: Sequence[tuple[str, Any, int]]) -> None:
        for topic, msg, t_ns in samples:
            raw = bags.serialized(topic, msg, t_ns)
            self.pubs[topic].publish(raw.data)
            self.published += 1

    def _status(self) -> NodeStatus:
        d, bus = self.decoder, self.bus
        values: dict[str, object] = {
            'frames': self.frames,
            'published': self.published,
            'bus.up': bus.up,
            'bus.errors_total': bus.errors,
            'bus.reconnects': bus.reconnects,
            **{f'kept.{name}': n for name, n in sorted(d.kept.items())},
            **{f'rejected.{r}.{w}': n for (r, w), n in sorted(d.rejected.items())},
            **{f'values_nan.{r}': n for r, n in sorted(d.rejected_values.items())},
        }
        if not bus.up:
            return 'ERROR', f'bus down ({bus.errors} error(s)), reopening', values
        if time.monotonic() - self._last_rx > self.stale_s:
            return 'STALE', f'no CAN frame for {self.stale_s:g} s', values
        return 'OK', f'{self.frames} frames, {self.published} samples', values

    def destroy_node(self) -> None:
        """Stop the bus thread, then the node."""
        self.bus.stop()
        super().destroy_node()


def create_node() -> Node:
    """The node, for ``main`` and for ``motorace run --single-process``."""
    return CanBridge()


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run motorace can_bridge``."""
    return spin_node(create_node, args)
