"""Recording the node suite's topics into a rosbag2 while it runs (rehearse, live replay).

:func:`recording` starts rclpy, a sim-time node that writes every message of the given
topics as received (CDR bytes, log time = its ``/clock``), spun on a daemon thread, and on
exit shuts it all down and closes the bag (written atomically: an exception out of the
block, Ctrl-C included, discards it). Stop the processes being recorded inside the
``with`` block, before it ends.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from motorace import interrupts
from motorace.nodes.dds import clean_shared_memory

__all__ = ['recording']


def _recorder(topics: Mapping[str, str], name: str) -> Any:
    """An rclpy node on sim time writing every message of ``topics`` (CDR) to its ``writer``."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from motorace.io.bags import RawMessage
    from motorace.nodes.qos import STATE, message_class, qos
    from motorace.topics import by_path

    class Recorder(Node):
        def __init__(self) -> None:
            super().__init__(
                f'{name}_recorder',
                parameter_overrides=[Parameter('use_sim_time', value=True)],
            )
            self.lock = threading.Lock()
            self.writer: Any = None  # set before the node spins
            self.count = 0
            for topic, kind in topics.items():
                known = by_path(topic)
                self.create_subscription(
                    message_class(kind),
                    topic,
                    self._make(topic, kind),
                    qos(known) if known else STATE,
                    raw=True,
                )

        def _make(self, topic: str, kind: str) -> Any:
            def on(data: bytes) -> None:
                t = self.get_clock().now().nanoseconds
                with self.lock:
                    self.writer.write_raw(RawMessage(topic, kind, t, bytes(data)))
                    self.count += 1

            return on

    return Recorder()


def _stop(executor: Any, recorder: Any) -> None:
    executor.shutdown()
    recorder.destroy_node()


@contextlib.contextmanager
def recording(
    path: str | Path, topics: Mapping[str, str], *, name: str, overwrite: bool = False
) -> Iterator[Any]:
    """Record ``topics`` (name → type) into the bag ``path``; yields the recorder node.

    The node is ``<name>_recorder``; its ``count`` is the number of messages written.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from motorace.io.bags import BagWriter

    # no rclpy signal handlers: Ctrl-C is a KeyboardInterrupt here, the context stays valid
    # for the spinning thread until the block below shuts it down in order
    clean_shared_memory()  # a killed earlier run's zombie ports would hang this start
    writer = recorder = executor = None
    try:
        with interrupts.held():  # Ctrl-C once DDS is up (its threads never see it)
            rclpy.init(args=[f'motorace-{name}'], signal_handler_options=SignalHandlerOptions.NO)
            recorder = _recorder(topics, name)
        writer = recorder.writer = BagWriter(path, overwrite=overwrite)
        executor = SingleThreadedExecutor()
        executor.add_node(recorder)
        threading.Thread(target=executor.spin, daemon=True).start()
        yield recorder
    except BaseException:  # interrupted or failed: no bag under the name (atomic)
        if executor is not None:
            _stop(executor, recorder)
        if writer is not None and recorder is not None:
            with recorder.lock:
                writer.abort()
        raise
    else:
        _stop(executor, recorder)
        with recorder.lock:
            writer.close()
    finally:
        rclpy.try_shutdown()
