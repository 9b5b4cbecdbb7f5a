"""The replay's windows: the :class:`Stage` protocol, the windows of a bag and their decoder.

:func:`iter_windows` cuts a bag (receive-time order) into windows of log time; :class:`Decoder`
decodes the input topics the stages ask for into typed series (:mod:`motorace.io.bags`) and
counts what it cannot use. The run loop (:mod:`motorace.replay.engine`) and the fork worker
(:mod:`motorace.replay.worker`) both cut and decode the bag with them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from motorace.io import bags

__all__ = [
    'Decoder',
    'Emit',
    'Emitted',
    'Stage',
    'Window',
    'collect',
    'finish_stage',
    'iter_windows',
    'processor',
]


Emit = Callable[[str, Any, int], None]
"""``emit(topic, msg, log_time_ns)``: publish a derived message (rosbags message or
:class:`~motorace.io.bags.Cdr`)."""


@dataclass(frozen=True, kw_only=True)
class Window:
    """Messages of ``[start_ns, end_ns)``: raw per topic and decoded series per input topic."""

    start_ns: int
    end_ns: int
    raw: dict[str, list[bags.RawMessage]]
    series: dict[str, Any] = field(default_factory=dict)


class Stage(Protocol):
    """What :func:`~motorace.replay.replay` needs of an analysis stage."""

    @property
    def name(self) -> str:
        """Section name in the summary and report."""

    @property
    def topics(self) -> tuple[str, ...]:
        """The input topics the stage needs decoded."""

    def process(self, window: Window, emit: Emit) -> None:
        """Consume one window (time order), emitting derived messages."""

    def summary(self) -> dict[str, Any]:
        """Section of ``summary.json``."""

    def figures(self, directory: Path) -> list[str]:
        """Write PNGs into ``directory``; return their file names."""


class Decoder:
    """Typed series of the wanted input topics of each window; counts what it cannot use."""

    def __init__(self, wanted: set[str], window_ns: int) -> None:
        self.wanted, self.window_ns = wanted, window_ns
        self.undecodable: dict[str, int] = {}
        self.unknown: set[str] = set()
        self.wrong_type: dict[str, str] = {}

    def window(self, start: int, raw: dict[str, list[bags.RawMessage]]) -> Window:
        """The window at ``start`` with the series of its wanted input topics."""
        series = {}
        for topic, msgs in raw.items():
            msgtype = msgs[0].msgtype
            expected = bags.INPUT_TOPICS.get(topic)
            if topic in self.wanted and expected == msgtype:
                series[topic], bad = bags.decode_series(msgtype, msgs)
                if bad:
                    self.undecodable[topic] = self.undecodable.get(topic, 0) + bad
            elif expected is not None and expected != msgtype:
                self.wrong_type[topic] = msgtype
            elif expected is None:
                self.unknown.add(topic)
        return Window(start_ns=start, end_ns=start + self.window_ns, raw=raw, series=series)


def iter_windows(
    reader: bags.BagReader, window_ns: int
) -> Iterator[tuple[int, dict[str, list[bags.RawMessage]], list[bags.RawMessage]]]:
    """``(start_ns, messages per topic, messages in order)`` of each non-empty window."""
    start: int | None = None
    raw: dict[str, list[bags.RawMessage]] = {}
    batch: list[bags.RawMessage] = []
    for m in reader.raw_messages():
        if start is None:
            start = m.log_time_ns
        elif m.log_time_ns >= start + window_ns:
            yield start, raw, batch
            start += (m.log_time_ns - start) // window_ns * window_ns
            raw, batch = {}, []
        raw.setdefault(m.topic, []).append(m)
        batch.append(m)
    if batch and start is not None:
        yield start, raw, batch


Emitted = list[tuple[str, Any, int]]
"""Derived messages ``(topic, msg, log_time_ns)`` of one stage in one window."""


def collect(out: Emitted) -> Emit:
    """An :data:`Emit` that appends to ``out``."""

    def emit(topic: str, msg: Any, log_time_ns: int) -> None:
        out.append((topic, msg, log_time_ns))

    return emit


def finish_stage(stage: Stage, emit: Emit) -> None:
    """After the last window: the stage's optional ``finish(emit)``."""
    if hasattr(stage, 'finish'):
        stage.finish(emit)


def processor(window: Window) -> Callable[[Stage, Emit], None]:
    """``call(stage, emit)``: the stage's ``process`` of ``window``."""
    return lambda stage, emit: stage.process(window, emit)
