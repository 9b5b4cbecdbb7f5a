"""``can_bridge`` on a python-can ``virtual`` bus: kiro_4's frames give the imported bag's
messages (and the battery core's outputs on them); bad frames and a bus-off are survived."""

from __future__ import annotations

import threading
import time
from collections import defaultdict
from typing import ClassVar

import can
import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from motorace.estimation.live import BatteryCore
from motorace.io import bags, canlog, emoto
from motorace.io.candecode import Frame
from motorace.io.params import load_vehicle
from motorace.nodes._msgs import battery_in
from motorace.nodes.can_bridge import CanBridge
from motorace.nodes.qos import subscription
from motorace.resources import data_dir
from motorace.topics import BATTERY_MEASURED, DIAGNOSTICS, by_path

KIRO_4 = data_dir() / 'emoto' / 'kiro_4.txt'
TOPICS = ('/battery/measured', '/motor/state', '/emoto/controller', '/emoto/bms')


def _frames(n: int) -> list[Frame]:
    """``n`` frames from just before the controller's first (the log starts BMS-only)."""
    frames = emoto.read_frames(KIRO_4)
    first = next(k for k, f in enumerate(frames) if f.can_id == 14) - 10
    return frames[first : first + n]


def _send(frames: list[Frame], channel: str, speed: float, on_half=None) -> None:
    """Send ``frames`` at ``speed`` x real time, keeping their timestamps (the logger's)."""
    bus = can.Bus(interface='virtual', channel=channel, preserve_timestamps=True)
    wall0, t0 = time.monotonic(), frames[0].t_ns
    for k, f in enumerate(frames):
        delay = wall0 + (f.t_ns - t0) / 1e9 / speed - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        if on_half is not None and k == len(frames) // 2:
            on_half()
        msg = can.Message(
            timestamp=f.t_ns / 1e9, arbitration_id=f.can_id, data=f.data, is_extended_id=False
        )
        bus.send(msg)
    bus.shutdown()


class _Run:
    """The bridge and a collector in one context; the sender in a thread."""

    def __init__(self, channel: str, open_bus=None) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        params = [Parameter('channel', value=channel), Parameter('reconnect_s', value=0.2)]
        self.bridge = CanBridge(open_bus, context=self.context, parameter_overrides=params)
        self.node = Node('collector', context=self.context)
        self.got: dict[str, list[bytes]] = defaultdict(list)
        self.diagnostics: list = []
        for path in TOPICS:
            subscription(self.node, by_path(path), self.got[path].append, raw=True)
        subscription(self.node, DIAGNOSTICS, self.diagnostics.append)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.bridge)
        self.executor.add_node(self.node)

    def spin_while(self, thread: threading.Thread, settle_s: float = 1.0) -> None:
        end = time.monotonic() + 10.0
        while not self.bridge.bus.up and time.monotonic() < end:  # else frames are lost
            self.executor.spin_once(timeout_sec=0.01)
        thread.start()
        while thread.is_alive():
            self.executor.spin_once(timeout_sec=0.01)
        end = time.monotonic() + settle_s
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        self.executor.shutdown()
        self.bridge.destroy_node()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _bag(frames: list[Frame], tmp_path) -> dict[str, list[bytes]]:
    """The messages of ``log import --format can`` of the same frames (a candump log)."""
    log = tmp_path / 'live.log'
    log.write_text(
        ''.join(f'({f.t_ns / 1e9:.6f}) can0 {f.can_id:03X}#{f.data.hex()}\n' for f in frames)
    )
    canlog.import_can(log, 'emoto', tmp_path / 'live.mcap')
    out: dict[str, list[bytes]] = defaultdict(list)
    with bags.BagReader(tmp_path / 'live.mcap') as reader:
        for raw in reader.raw_messages():
            out[raw.topic].append(bytes(raw.data))
    return out


def _battery_outputs(raws: list[bytes]) -> list:
    core = BatteryCore(load_vehicle('emoto'))
    out = []
    for data in raws:
        msg = bags.RawMessage(BATTERY_MEASURED.path, BATTERY_MEASURED.msgtype, 0, data).decode()
        r = battery_in(msg)
        out.append(core.measured(bags.stamp_ns(msg), r.voltage_v, r.current_a, r.temperature_c))
    return out


@pytest.mark.parametrize('speed', [1.0, 10.0])
def test_kiro_4_frames_live_equal_the_imported_bag(tmp_path, speed):
    frames = _frames(100 if speed == 1.0 else 600)  # 4.5 s of the log at 1x, 28 s at 10x
    run = _Run(f'kiro4_{speed}')
    try:
        run.spin_while(threading.Thread(target=_send, args=(frames, f'kiro4_{speed}', speed)))
    finally:
        run.close()
    bag = _bag(frames, tmp_path)
    for topic in TOPICS:
        assert run.got[topic] == bag[topic], topic  # every message, CDR byte for byte
    assert len(bag['/battery/measured']) > (5 if speed == 1.0 else 60)
    live, replayed = (
        _battery_outputs(run.got[BATTERY_MEASURED.path]),
        _battery_outputs(bag[BATTERY_MEASURED.path]),
    )
    assert live == replayed
    assert all(o is not None and 0.0 <= o['soc'] <= 1.0 for o in live)


class _FlakyBus:
    """A virtual bus whose ``recv`` fails (bus-off) while ``window`` is open."""

    window: ClassVar[list[float]] = []

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface='virtual', channel=channel)

    def recv(self, timeout: float):
        if self.window and self.window[0] <= time.monotonic() < self.window[1]:
            raise can.CanOperationError('bus-off')
        return self.bus.recv(timeout)

    def shutdown(self) -> None:
        self.bus.shutdown()


def test_bad_frames_and_a_bus_off_are_counted_and_survived(tmp_path):
    rng = np.random.default_rng(25)
    frames = _frames(1200)
    bad = rng.random(len(frames)) < 0.05
    corrupted = []
    for f, b in zip(frames, bad, strict=True):
        if b and rng.random() < 0.5:
            f = f._replace(data=f.data[: int(rng.integers(0, 8))])  # wrong DLC
        elif b:
            f = f._replace(can_id=int(rng.integers(0x600, 0x7FF)))  # an id the DBC lacks
        corrupted.append(f)
    channel = 'flaky'
    _FlakyBus.window = []

    def bus_off() -> None:
        """2 s of bus-off, then wait until the bridge has reopened its bus (a loaded machine)."""
        now = time.monotonic()
        _FlakyBus.window[:] = [now, now + 2.0]
        end = now + 20.0
        while time.monotonic() < end and not (
            time.monotonic() > now + 2.0 and run.bridge.bus.up and run.bridge.bus.reconnects
        ):
            time.sleep(0.05)

    run = _Run(channel, open_bus=lambda: _FlakyBus(channel))
    try:
        sender = threading.Thread(target=_send, args=(corrupted, channel, 10.0, bus_off))
        run.spin_while(sender, settle_s=1.5)
        bridge = run.bridge
        counted = sum(
            n
            for (reason, where), n in bridge.decoder.rejected.items()
            if reason == 'wrong_dlc' or (reason == 'unknown_id' and where != '0x080')
        )  # id 128 is on the bike's bus, unknown to its DBC: not one of ours
        assert 0.5 * bad.sum() < counted <= bad.sum()  # those sent while the bus was up
        assert bridge.bus.errors >= 5  # reopened every 0.2 s during the 2 s bus-off
        assert bridge.bus.reconnects >= 1
        assert bridge.bus.up
        after = run.got['/battery/measured']
        assert len(after) > 30  # it resumed: samples before and after the bus-off
        stamps = [
            bags.stamp_ns(
                bags.RawMessage(BATTERY_MEASURED.path, BATTERY_MEASURED.msgtype, 0, d).decode()
            )
            for d in after
        ]
        assert stamps[-1] > corrupted[len(corrupted) // 2].t_ns + 2_000_000_000
        keys = {
            kv.key
            for d in run.diagnostics
            for s in d.status
            if s.name == 'can_bridge'
            for kv in s.values
        }
        assert {'bus.errors', 'frames', 'bus.errors_total'} <= keys
        assert any(k.startswith('can.') for k in keys)
    finally:
        run.close()
