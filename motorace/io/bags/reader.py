"""Reading a rosbag2 (directory, ``.mcap`` or ``.db3``) in receive-time order.

A sound bag is read with ``rosbags``' reader, an indexed MCAP file chunk by chunk
(:class:`~motorace.io.bags.index.McapIndex`); a bag that cannot be opened is recovered up to
its damage (:mod:`motorace.io.bags.recovery`).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from motorace.errors import BagError
from motorace.io.bags import compat
from motorace.io.bags.core import NS_PER_S, RawMessage, Storage, typestore
from motorace.io.bags.index import McapIndex
from motorace.io.bags.recovery import scan_mcap, scan_sqlite

__all__ = ['BagReader', 'storage_files', 'timing_stats']


def timing_stats(log_time_ns: np.ndarray, gap_factor: float = 5.0) -> dict[str, Any]:
    """Rate statistics of one topic's receive times, as ``ros2 bag info`` with rates.

    The rate is one over the median interval; a gap is an interval longer than
    ``gap_factor`` times the median of the intervals that are not zero. Messages received in
    batches (a recorder on a coarse ``/clock``: most intervals zero) get the mean rate and
    gaps against the batch interval.
    """
    t = np.sort(np.asarray(log_time_ns, dtype=np.int64))
    stats: dict[str, Any] = {'count': len(t)}
    if len(t) < 2:
        return stats | {'rate_hz': None, 'gaps': 0, 'longest_gap_s': None}
    dt = np.diff(t) / NS_PER_S
    span = (t[-1] - t[0]) / NS_PER_S
    median = float(np.median(dt))
    moving = dt[dt > 0]
    typical = float(np.median(moving)) if moving.size else 0.0
    gaps = dt > gap_factor * typical if typical > 0 else np.zeros(len(dt), dtype=bool)
    rate = 1 / median if median > 0 else len(dt) / span if span > 0 else None
    return stats | {
        'first_s': t[0] / NS_PER_S,
        'last_s': t[-1] / NS_PER_S,
        'rate_hz': None if rate is None else round(rate, 3),
        'mean_rate_hz': round(len(dt) / span, 3) if span > 0 else None,
        'min_interval_s': float(dt.min()),
        'max_interval_s': float(dt.max()),
        'gaps': int(gaps.sum()),
        'longest_gap_s': float(dt.max()) if gaps.any() else 0.0,
    }


def _storage_kind(path: Path) -> Storage:
    if path.is_dir():
        files = sorted(path.glob('*.mcap')) + sorted(path.glob('*.db3'))
        if not files:
            raise BagError(f'{path}: no .mcap or .db3 storage file in the bag directory')
        return 'mcap' if files[0].suffix == '.mcap' else 'sqlite3'
    if path.suffix == '.mcap':
        return 'mcap'
    if path.suffix == '.db3':
        return 'sqlite3'
    raise BagError(f'{path}: not a rosbag2 (expected a directory, .mcap or .db3 file)')


def storage_files(path: Path) -> list[Path]:
    """The storage files of a bag (a directory's, in name order; a file itself)."""
    if path.is_dir():
        return sorted(path.glob('*.mcap')) + sorted(path.glob('*.db3'))
    return [path]


class BagReader:
    """Read a rosbag2 (directory, ``.mcap`` or ``.db3``) in receive-time order.

    Parameters
    ----------
    path
        The bag directory or storage file.

    Raises
    ------
    BagError
        If the path does not exist or nothing in it is readable.

    Attributes
    ----------
    topics : dict[str, str]
        Topic -> message type of every connection (unknown topics included).
    counts : dict[str, int]
        Messages per topic (of the intact part when damaged).
    damage : str | None
        ``None`` for a sound bag, else "<file>: <problem>" (set when the damage is met).
    undecodable : dict[str, int]
        Messages per topic whose payload could not be deserialised (so far).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f'{self.path}: bag not found')
        self.kind = _storage_kind(self.path)
        self.damage: str | None = None
        self.undecodable: dict[str, int] = {}
        self._reader: Any = None
        self._recovered: list[RawMessage] | None = None
        self._index: McapIndex | None = None
        try:
            from rosbags.rosbag2 import Reader

            reader = Reader(self.path)
            reader.open()
            self._reader = reader
            self.topics = {c.topic: c.msgtype for c in reader.connections}
            self.counts = {c.topic: 0 for c in reader.connections}
            for c in reader.connections:
                self.counts[c.topic] += c.msgcount
            self._register(
                (c.msgtype for c in reader.connections),
                {c.msgtype: c.msgdef.data for c in reader.connections},
            )
            files = storage_files(self.path)
            if len(files) == 1 and self.kind == 'mcap' and not compat.missing():
                self._index = McapIndex.load(files[0])
        except Exception as exc:  # any failure means: recover what is intact
            self._close_reader()
            self._recover(exc)

    # -- context manager
    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Release the files."""
        self._close_reader()
        self._recovered = None

    def _close_reader(self) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    @staticmethod
    def _register(msgtypes: Iterable[str], defs: dict[str, str] | None = None) -> None:
        """Add message types the Jazzy store lacks from their stored ``.msg`` definitions.

        A definition that does not parse leaves the type unknown: its messages are still
        listed and copied, and count as undecodable if a reader asks to decode them.
        """
        from rosbags.typesys import get_types_from_msg

        store = typestore()
        for msgtype in set(msgtypes):
            text = (defs or {}).get(msgtype, '')
            if msgtype in store.types or not text:
                continue
            main = text.split('=' * 80)[0]  # dependencies follow in ==== sections
            with contextlib.suppress(Exception):
                store.register(get_types_from_msg(main, msgtype))

    def _recover(self, cause: BaseException) -> None:
        messages: list[RawMessage] = []
        topics: dict[str, str] = {}
        problems = []
        for file in storage_files(self.path):
            scan = scan_mcap if file.suffix == '.mcap' else scan_sqlite
            try:
                got, file_topics, defs, problem = scan(file)
            except OSError as exc:
                raise BagError(f'{file}: cannot read ({exc})') from exc
            if problem:
                problems.append(f'{file}: {problem}')
            messages.extend(got)
            topics.update(file_topics)
            self._register(file_topics.values(), defs)
        if not topics and not messages:
            reason = problems[0] if problems else f'{self.path}: {cause}'
            raise BagError(f'unreadable bag: {reason}') from cause
        messages.sort(key=lambda m: m.log_time_ns)
        self._recovered = messages
        self.topics = topics
        self.counts = dict.fromkeys(topics, 0)
        for m in messages:
            self.counts[m.topic] = self.counts.get(m.topic, 0) + 1
        self.damage = '; '.join(problems) or f'{self.path}: {cause}'

    # -- queries
    @property
    def start_ns(self) -> int:
        """Receive time of the first message [ns] (0 for an empty bag)."""
        if self._reader is not None:
            return int(self._reader.start_time) if self._reader.message_count else 0
        return self._recovered[0].log_time_ns if self._recovered else 0

    @property
    def end_ns(self) -> int:
        """Receive time of the last message [ns] (0 for an empty bag)."""
        if self._reader is not None:
            return int(self._reader.end_time) - 1 if self._reader.message_count else 0
        return self._recovered[-1].log_time_ns if self._recovered else 0

    @property
    def message_count(self) -> int:
        """Total number of messages."""
        return sum(self.counts.values())

    def missing(self, topics: Iterable[str]) -> list[str]:
        """The topics of ``topics`` with no message in this bag."""
        return [t for t in topics if not self.counts.get(t)]

    def require(self, topics: Iterable[str]) -> None:
        """Raise a BagError naming the file and every required topic with no message."""
        gone = self.missing(topics)
        if gone:
            have = ', '.join(sorted(t for t, n in self.counts.items() if n)) or 'none'
            raise BagError(f'{self.path}: missing topics {", ".join(gone)} (has: {have})')

    def raw_messages(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
        """Serialised messages in receive-time order; unknown topics are fine.

        A read error mid-file sets :attr:`damage`; what was read stays delivered and, for
        MCAP, the records after it that a sequential scan can still read follow. Fewer
        messages than the index promises also sets :attr:`damage`.
        """
        wanted = None if topics is None else set(topics)
        if self._recovered is not None:
            for m in self._recovered:
                if wanted is None or m.topic in wanted:
                    yield m
            return
        conns = [c for c in self._reader.connections if wanted is None or c.topic in wanted]
        if not conns:
            return
        expected = sum(c.msgcount for c in conns)
        got, last = 0, -1
        try:
            if self._index is not None:
                problems: list[str] = []
                for chunk in self._index.chunks(wanted, problems):
                    yield from chunk
                    got, last = got + len(chunk), chunk[-1].log_time_ns if chunk else last
                    if problems:
                        self.damage = f'{self.path}: {"; ".join(problems)}'
            else:
                for conn, timestamp, data in self._reader.messages(connections=conns):
                    got, last = got + 1, timestamp
                    yield RawMessage(conn.topic, conn.msgtype, timestamp, bytes(data))
        except Exception as exc:  # report the damage, keep what was read
            self.damage = f'{self.path}: read stopped after {got} messages ({exc})'
            if self.kind == 'mcap':
                rest = []
                for file in storage_files(self.path):
                    rest.extend(scan_mcap(file)[0])
                rest.sort(key=lambda m: m.log_time_ns)
                for m in rest:
                    if m.log_time_ns > last and (wanted is None or m.topic in wanted):
                        got += 1
                        yield m
        if got < expected:
            lost = f'{expected - got} indexed messages unreadable'
            self.damage = f'{self.damage}, {lost}' if self.damage else f'{self.path}: {lost}'

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[RawMessage, Any]]:
        """``(raw, decoded)`` pairs in time order; undecodable ones skipped and counted."""
        for raw in self.raw_messages(topics):
            try:
                msg = raw.decode()
            except Exception:  # a corrupt payload is data, not a crash
                self.undecodable[raw.topic] = self.undecodable.get(raw.topic, 0) + 1
                continue
            yield raw, msg
