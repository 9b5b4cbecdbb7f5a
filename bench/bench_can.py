"""CAN ingestion: kiro_4's frames through the one decoding path, in frames per second.

- ``can decode``: :class:`~motorace.io.candecode.CanDecoder` (cantools bit layout, range
  gates, the eMoto checks, sample assembly, rosbags messages) plus the CDR serialisation the
  ``can_bridge`` publishes, over all 30 769 CAN frames of kiro_4 (best of 3).
- ``can_bridge virtual``: the frames sent as fast as python-can's ``virtual`` bus takes them,
  through the ``can_bridge`` node's bus thread, decoder and publishers (one run).

Goal: 20x the eMoto's own frame rate (30 769 frames in 1 453 s: 21.2 frames/s).
"""

from __future__ import annotations

import time

from bench import Figure, best_time
from motorace.resources import data_dir

KIRO_4 = data_dir() / 'emoto' / 'kiro_4.txt'


def _decode(frames, mapping) -> None:
    from motorace.io import bags
    from motorace.io.candecode import CanDecoder

    decoder = CanDecoder(mapping)
    for frame in frames:
        for topic, msg, t in decoder.feed(frame):
            bags.serialized(topic, msg, t)
    for topic, msg, t in decoder.flush():
        bags.serialized(topic, msg, t)


def _bridge(frames) -> float:
    import can
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from motorace.nodes.can_bridge import CanBridge

    context = Context()
    rclpy.init(context=context)
    node = CanBridge(context=context, parameter_overrides=[Parameter('channel', value='bench')])
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    bus = can.Bus(interface='virtual', channel='bench', preserve_timestamps=True)
    while not node.bus.up:  # frames sent before the bridge listens are lost
        time.sleep(0.01)
    start = time.perf_counter()
    for f in frames:
        bus.send(can.Message(timestamp=f.t_ns / 1e9, arbitration_id=f.can_id, data=f.data,
                             is_extended_id=False))  # fmt: skip
        if node.bus.frames.qsize() > 1000:
            executor.spin_once(timeout_sec=0.0)
    while node.frames < len(frames) and time.perf_counter() - start < 120:
        executor.spin_once(timeout_sec=0.01)
    elapsed = time.perf_counter() - start
    done = node.frames
    bus.shutdown()
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    return done / elapsed


def run() -> list[Figure]:
    from motorace.io import emoto
    from motorace.io.canmap import load_mapping

    frames = emoto.read_frames(KIRO_4)
    rate = len(frames) / ((frames[-1].t_ns - frames[0].t_ns) / 1e9)
    mapping = load_mapping('emoto')
    seconds = best_time(lambda: _decode(frames, mapping), repeat=3)
    goal = f'>= {20 * rate:.0f} (20x eMoto)'
    return [
        Figure('can decode (kiro_4)', len(frames) / seconds, 'frames/s', goal),
        Figure('can_bridge virtual (kiro_4)', _bridge(frames), 'frames/s', goal),
    ]
