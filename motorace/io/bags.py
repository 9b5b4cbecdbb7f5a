"""rosbag2 read and write (MCAP and sqlite3) with the ROS 2 Jazzy typestore of ``rosbags``.

No rclpy: messages are the ``rosbags`` dataclasses of the Jazzy typestore, serialised as
CDR. A bag is a rosbag2 directory (``metadata.yaml`` + storage files) or a single storage
file (``X.mcap`` or ``X.db3``, which carry their own metadata). Times are int ns; every
message keeps its **receive time** (the bag's log time, ``log_time_ns``) and, for stamped
types, its **header stamp** (``stamp_ns``).

Damaged files: a bag that the indexed reader cannot open (truncated MCAP without summary
or footer, truncated sqlite3) is read record by record up to the damage; a record that
fails mid-stream stops the read there (a damaged chunk of a sound indexed MCAP loses only
its rest: the chunks after it are read from the index). :attr:`BagReader.damage` then
names the file and the problem, and every intact message before it is still delivered. A
file with nothing readable raises :class:`~motorace.errors.BagError` naming the file.

Bulk paths (what a replay at ``--rate 0`` needs): an indexed MCAP file whose chunks follow
in time is read chunk by chunk with its records parsed directly; :meth:`BagWriter.write_many`
puts records straight into the ``rosbags`` MCAP writer's chunks (its very bytes); messages
that share a CDR layout (:func:`_layout`, from the typestore) are decoded from their bytes
at once, and :class:`CdrEncoder` serialises derived messages by template.

The input topics of the node suite (issue 9) have typed, vectorised readers returning
frozen dataclasses of numpy arrays (:func:`read_series`), and message builders for
importers (:func:`imu_msg`, :func:`navsatfix_msg`, ...).
"""

from __future__ import annotations

import collections
import contextlib
import heapq
import io
import itertools
import math
import operator
import struct
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np

from motorace.errors import BagError
from motorace.topics import (
    BATTERY_MEASURED,
    GPS_FIX,
    GPS_VEL,
    IMU_RAW,
    INPUTS,
    MOTOR_STATE,
    type_map,
)

__all__ = [
    'INPUT_TOPICS',
    'BagReader',
    'BagWriter',
    'BatterySeries',
    'Cdr',
    'CdrEncoder',
    'GpsFixSeries',
    'GpsVelSeries',
    'ImuSeries',
    'JointSeries',
    'RawMessage',
    'Series',
    'Storage',
    'battery_msg',
    'decode_series',
    'float64_cdr',
    'float64_msg',
    'imu_msg',
    'imu_payloads',
    'joint_state_msg',
    'labelled_array_msg',
    'navsatfix_msg',
    'read_series',
    'serialized',
    'stamp_ns',
    'synthetic_session',
    'timing_stats',
    'twist_msg',
    'typestore',
    'write_bag',
]

Storage = Literal['mcap', 'sqlite3']

IMU = IMU_RAW.msgtype
NAVSATFIX = GPS_FIX.msgtype
TWIST = GPS_VEL.msgtype
BATTERY = BATTERY_MEASURED.msgtype
JOINT = MOTOR_STATE.msgtype

INPUT_TOPICS: dict[str, str] = type_map(INPUTS)
"""The node suite's inputs as bags record them (:data:`motorace.topics.INPUTS`): topic ->
message type."""

_NS = 1_000_000_000
_MCAP_MAGIC = b'\x89MCAP0\r\n'


@cache
def typestore() -> Any:
    """The ROS 2 Jazzy typestore of ``rosbags`` (built once)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


class RawMessage(NamedTuple):
    """One serialised message: topic, type, receive time [ns] and CDR bytes.

    An immutable named tuple rather than a dataclass: a replay makes one per message of
    the log (hundreds of thousands), and a tuple is built three times faster.
    """

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes

    def decode(self) -> Any:
        """Deserialise to the Jazzy ``rosbags`` message dataclass."""
        return typestore().deserialize_cdr(self.data, self.msgtype)


class Cdr(NamedTuple):
    """A message already serialised (CDR bytes of ``msgtype``), written as it is."""

    msgtype: str
    data: bytes


_FLOAT64 = 'std_msgs/msg/Float64'
_FLOAT64_CDR = struct.Struct('<4sd')


def float64_cdr(value: float) -> Cdr:
    """std_msgs/Float64 serialised directly (what :func:`float64_msg` serialises to)."""
    return Cdr(_FLOAT64, _FLOAT64_CDR.pack(b'\x00\x01\x00\x00', value))


def serialized(topic: str, msg: Any, log_time_ns: int) -> RawMessage:
    """A ``rosbags`` message (or a :class:`Cdr`) as CDR for ``topic`` at ``log_time_ns``."""
    if isinstance(msg, Cdr):
        return RawMessage(topic, msg.msgtype, int(log_time_ns), msg.data)
    return RawMessage(
        topic,
        msg.__msgtype__,
        int(log_time_ns),
        bytes(typestore().serialize_cdr(msg, msg.__msgtype__)),
    )


def stamp_ns(msg: Any) -> int:
    """Header stamp of a stamped message as int ns."""
    stamp = msg.header.stamp
    return int(stamp.sec) * _NS + int(stamp.nanosec)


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
    dt = np.diff(t) / _NS
    span = (t[-1] - t[0]) / _NS
    median = float(np.median(dt))
    moving = dt[dt > 0]
    typical = float(np.median(moving)) if moving.size else 0.0
    gaps = dt > gap_factor * typical if typical > 0 else np.zeros(len(dt), dtype=bool)
    rate = 1 / median if median > 0 else len(dt) / span if span > 0 else None
    return stats | {
        'first_s': t[0] / _NS,
        'last_s': t[-1] / _NS,
        'rate_hz': None if rate is None else round(rate, 3),
        'mean_rate_hz': round(len(dt) / span, 3) if span > 0 else None,
        'min_interval_s': float(dt.min()),
        'max_interval_s': float(dt.max()),
        'gaps': int(gaps.sum()),
        'longest_gap_s': float(dt.max()) if gaps.any() else 0.0,
    }


# --------------------------------------------------------------------------- reading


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


def _storage_files(path: Path) -> list[Path]:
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
        self._index: _McapIndex | None = None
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
            files = _storage_files(self.path)
            if len(files) == 1 and self.kind == 'mcap':
                self._index = _McapIndex.load(files[0])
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
        for file in _storage_files(self.path):
            scan = _scan_mcap if file.suffix == '.mcap' else _scan_sqlite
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
                for file in _storage_files(self.path):
                    rest.extend(_scan_mcap(file)[0])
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


_U64 = struct.Struct('<Q')
_MSG_HEAD = struct.Struct('<HIQ')  # message record: channel id, sequence, log time
_CHUNK_HEAD = struct.Struct('<QQQI')  # chunk record: start, end, uncompressed size, CRC
_FOOTER = 1 + 8 + 20 + len(_MCAP_MAGIC)  # footer record and the closing magic


@dataclass(frozen=True, kw_only=True)
class _McapIndex:
    """Channels and chunks of an indexed MCAP file, from its summary section.

    The fast sequential read of a sound file: chunks in file order, each read once and its
    message records parsed directly. Used only when the chunks follow one another in time
    (each starts at or after the end of the ones before), so chunk order is time order and
    sorting within each chunk gives the receive-time order of the ``rosbags`` reader.
    """

    path: Path
    channels: dict[int, tuple[str, str]]
    chunks_at: tuple[tuple[int, frozenset[int]], ...]  # chunk offset, its channel ids

    @classmethod
    def load(cls, path: Path) -> _McapIndex | None:
        """The index, or None (no summary, no chunk index, chunks overlapping in time)."""
        with path.open('rb') as f:
            size = f.seek(0, 2)
            if size < len(_MCAP_MAGIC) + _FOOTER:
                return None
            f.seek(size - _FOOTER)
            tail = f.read(_FOOTER)
            (start,) = _U64.unpack_from(tail, 9)
            if tail[0] != 0x02 or not tail.endswith(_MCAP_MAGIC) or not 0 < start < size:
                return None
            f.seek(start)
            summary = f.read(size - _FOOTER - start)
        schemas: dict[int, str] = {}
        channels: dict[int, tuple[str, str]] = {}
        chunks: list[tuple[int, int, int, frozenset[int]]] = []
        pos = 0
        while pos + 9 <= len(summary):
            op = summary[pos]
            body, pos = pos + 9, pos + 9 + _U64.unpack_from(summary, pos + 1)[0]
            if op == 0x03:
                schemas[struct.unpack_from('<H', summary, body)[0]] = _string(summary, body + 2)[0]
            elif op == 0x04:
                cid, sid = struct.unpack_from('<HH', summary, body)
                channels[cid] = (_string(summary, body + 4)[0], schemas.get(sid, ''))
            elif op == 0x08:
                t0, t1, offset, _, n = struct.unpack_from('<QQQQI', summary, body)
                ids = struct.unpack_from('<' + 'HQ' * (n // 10), summary, body + 36)[::2]
                chunks.append((offset, t0, t1, frozenset(ids)))
        chunks.sort()
        ends: np.ndarray | list[int] = (
            np.maximum.accumulate([c[2] for c in chunks]) if chunks else []
        )
        if not chunks or any(c[1] < e for c, e in zip(chunks[1:], ends[:-1], strict=True)):
            return None
        return cls(path=path, channels=channels, chunks_at=tuple((c[0], c[3]) for c in chunks))

    def chunks(self, topics: set[str] | None, problems: list[str]) -> Iterator[list[RawMessage]]:
        """The messages of ``topics`` (None: all) of each chunk, in receive-time order.

        A damaged chunk gives its messages before the damage and appends the problem to
        ``problems``; the chunks after it are still read (the summary says where they are).
        """
        from rosbags.rosbag2.storage_mcap import decompress

        wanted = {
            cid: ch for cid, ch in self.channels.items() if topics is None or ch[0] in topics
        }
        with self.path.open('rb') as f:
            for offset, ids in self.chunks_at:
                if ids.isdisjoint(wanted):
                    continue
                f.seek(offset)
                head = f.read(9)
                try:
                    if len(head) < 9 or head[0] != 0x06:
                        raise ValueError('no chunk record there')
                    body = f.read(_U64.unpack_from(head, 1)[0])
                    _, _, usize, crc = _CHUNK_HEAD.unpack_from(body, 0)
                    compression, p = _string(body, 28)
                    (clen,) = _U64.unpack_from(body, p)
                    data = body[p + 8 : p + 8 + clen]
                    inner = decompress(data, compression, usize, crc) if compression else data
                except Exception as exc:  # struct, decoding, decompression, size errors
                    problems.append(f'chunk at byte {offset} unreadable ({exc})')
                    continue
                messages, problem = _chunk_messages(inner, wanted)
                if problem:
                    problems.append(f'chunk at byte {offset}: {problem}')
                yield messages


def _chunk_messages(
    inner: bytes, channels: dict[int, tuple[str, str]]
) -> tuple[list[RawMessage], str | None]:
    """Message records of ``channels`` in a chunk's records, sorted by receive time.

    Returns the messages up to the first record that runs past the chunk, and that problem.
    """
    out: list[RawMessage] = []
    pos, end, last, ordered, problem = 0, len(inner), -1, True, None
    unpack_size, unpack_head = _U64.unpack_from, _MSG_HEAD.unpack_from
    while pos < end:
        op = inner[pos]
        body = pos + 9
        pos = body + (unpack_size(inner, pos + 1)[0] if body <= end else 0)
        if pos > end:
            problem = f'a record at byte {body - 9} runs past the chunk end'
            break
        if op == 0x05:
            cid, _, t = unpack_head(inner, body)
            ch = channels.get(cid)
            if ch is not None:
                out.append(RawMessage(ch[0], ch[1], t, inner[body + 22 : pos]))
                ordered = ordered and t >= last
                last = t
    if not ordered:
        out.sort(key=_LOG_TIME)
    return out, problem


_LOG_TIME = operator.itemgetter(2)  # RawMessage.log_time_ns
_DATA = operator.itemgetter(3)  # RawMessage.data


def _u32(buf: bytes, pos: int) -> tuple[int, int]:
    return struct.unpack_from('<I', buf, pos)[0], pos + 4


def _string(buf: bytes, pos: int) -> tuple[str, int]:
    size, pos = _u32(buf, pos)
    if pos + size > len(buf):
        raise struct.error('string past end of record')
    return buf[pos : pos + size].decode(), pos + size


def _scan_mcap(
    path: Path,
) -> tuple[list[RawMessage], dict[str, str], dict[str, str], str | None]:
    """Read an MCAP file record by record, keeping everything before the first damage.

    Returns messages, topic -> type, type -> definition and the problem (or None).
    Unchunked and uncompressed-chunk records are read up to the last complete record;
    a truncated compressed chunk is lost as a whole.
    """
    buf = path.read_bytes()
    if not buf.startswith(_MCAP_MAGIC):
        return [], {}, {}, 'not an MCAP file (bad magic)'
    schemas: dict[int, tuple[str, str]] = {}
    channels: dict[int, tuple[str, str]] = {}
    messages: list[RawMessage] = []

    def walk(data: bytes, pos: int, end: int) -> tuple[int, str | None]:
        while pos < end:
            if pos + 9 > end:
                return pos, f'truncated at byte {pos}'
            op = data[pos]
            (size,) = struct.unpack_from('<Q', data, pos + 1)
            body_start, body_end = pos + 9, pos + 9 + size
            if op == 0x06:  # chunk: read its records even when the chunk is cut short
                p = body_start + 28
                compression, p = _string(data, p)
                (clen,) = struct.unpack_from('<Q', data, p)
                p += 8
                if compression:
                    if body_end > end:
                        return pos, f'truncated inside a {compression} chunk at byte {pos}'
                    from rosbags.rosbag2.storage_mcap import decompress

                    (usize,) = struct.unpack_from('<Q', data, body_start + 16)
                    inner = decompress(data[p : p + clen], compression, usize, 0)
                    _, problem = walk(inner, 0, len(inner))
                else:
                    _, problem = walk(data, p, min(p + clen, end))
                if problem or body_end > end:
                    return pos, problem or f'truncated inside a chunk at byte {pos}'
            elif body_end > end:
                return pos, f'truncated record at byte {pos}'
            elif op == 0x03:
                p = body_start + 2
                name, p = _string(data, p)
                _, p = _string(data, p)
                text, _ = _string(data, p)
                schemas[struct.unpack_from('<H', data, body_start)[0]] = (name, text)
            elif op == 0x04:
                cid, sid = struct.unpack_from('<HH', data, body_start)
                topic, _ = _string(data, body_start + 4)
                channels[cid] = (topic, schemas.get(sid, ('', ''))[0])
            elif op == 0x05:
                cid, _, log_time = struct.unpack_from('<HIQ', data, body_start)
                if cid in channels:
                    topic, msgtype = channels[cid]
                    payload = bytes(data[body_start + 22 : body_end])
                    messages.append(RawMessage(topic, msgtype, log_time, payload))
            elif op == 0x02:  # footer: the file is complete
                return body_end, None
            pos = body_end
        return pos, None

    start = len(_MCAP_MAGIC)
    try:
        _, problem = walk(buf, start, len(buf))
    except (struct.error, UnicodeDecodeError, ValueError) as exc:
        problem = f'corrupt record ({exc})'
    except Exception as exc:  # decompression errors of any library
        problem = f'corrupt chunk ({exc})'
    if problem is None and not buf.endswith(_MCAP_MAGIC):
        problem = 'truncated (no footer)'
    topics = dict(channels.values())
    defs = {name: text for name, text in schemas.values()}
    return messages, topics, defs, problem


def _varint(buf: bytes, pos: int) -> tuple[int, int]:
    """SQLite big-endian varint at ``pos``: (value, next position)."""
    value = 0
    for i in range(8):
        byte = buf[pos + i]
        value = (value << 7) | (byte & 0x7F)
        if byte < 0x80:
            return value, pos + i + 1
    return (value << 8) | buf[pos + 8], pos + 9


_INT_SIZES = {1: 1, 2: 2, 3: 3, 4: 4, 5: 6, 6: 8}


def _record(rec: bytes) -> list[Any]:
    """Decode one SQLite record (header of serial types, then the values)."""
    header_len, q = _varint(rec, 0)
    types = []
    while q < header_len:
        t, q = _varint(rec, q)
        types.append(t)
    values: list[Any] = []
    pos = header_len
    for t in types:
        if t in _INT_SIZES:
            n = _INT_SIZES[t]
            values.append(int.from_bytes(rec[pos : pos + n], 'big', signed=True))
            pos += n
        elif t == 7:
            values.append(struct.unpack_from('>d', rec, pos)[0])
            pos += 8
        elif t in (8, 9):
            values.append(t - 8)
        elif t >= 12:
            n = (t - 12) // 2
            chunk = bytes(rec[pos : pos + n])
            values.append(chunk if t % 2 == 0 else chunk.decode(errors='replace'))
            pos += n
        else:
            values.append(None)
    return values


def _scan_sqlite(
    path: Path,
) -> tuple[list[RawMessage], dict[str, str], dict[str, str], str | None]:
    """Recover a damaged sqlite3 rosbag2 from its intact table leaf pages.

    SQLite's own traversal fails as soon as one interior page is lost (and the interior
    pages of a growing table sit at the end of the file), so the leaf pages are read
    directly: rows of ``topics`` (6 columns) and ``messages`` (id, topic_id, timestamp,
    data). Rows spilling into overflow pages (> about a page) are skipped.
    """
    buf = path.read_bytes()
    if not buf.startswith(b'SQLite format 3\x00'):
        return [], {}, {}, 'not a sqlite3 file (bad header)'
    page = struct.unpack_from('>H', buf, 16)[0] or 65536
    usable = page - buf[20]
    promised = struct.unpack_from('>I', buf, 28)[0] * page
    topics: dict[int, tuple[str, str]] = {}
    rows: list[tuple[int, int, int, bytes]] = []
    skipped = 0
    for base in range(0, len(buf) - page + 1, page):
        hdr = base + (100 if base == 0 else 0)
        if buf[hdr] != 0x0D:  # table b-tree leaf
            continue
        for k in range(struct.unpack_from('>H', buf, hdr + 3)[0]):
            try:
                p = base + struct.unpack_from('>H', buf, hdr + 8 + 2 * k)[0]
                size, p = _varint(buf, p)
                rowid, p = _varint(buf, p)
                if size > usable - 35:
                    skipped += 1
                    continue
                values = _record(buf[p : p + size])
            except (IndexError, struct.error):
                skipped += 1
                continue
            kinds = [type(v) for v in values]
            if kinds[:3] == [type(None), str, str] and len(values) == 6:
                topics[rowid] = (values[1], values[2])
            elif kinds == [type(None), int, int, bytes]:
                rows.append((rowid, values[1], values[2], values[3]))
    rows.sort()
    messages = [RawMessage(*topics[tid], ts, data) for _, tid, ts, data in rows if tid in topics]
    lost = f', {skipped} unreadable rows' if skipped else ''
    if len(buf) < promised:
        problem = f'truncated at byte {len(buf)} of {promised}{lost}'
    else:
        problem = f'sqlite3 index or metadata unreadable{lost}'
    return messages, dict(topics.values()), {}, problem


# --------------------------------------------------------------------------- writing


class BagWriter:
    """Write a rosbag2: ``X.mcap`` / ``X.db3`` single file, or a directory.

    Parameters
    ----------
    path
        Target. A ``.mcap`` or ``.db3`` suffix writes one self-describing storage file;
        any other path is a rosbag2 directory using ``storage``.
    storage
        Storage plugin for a directory target.
    overwrite
        Replace an existing target (only once the new bag is complete).

    The bag is written into a hidden temporary sibling (:mod:`motorace.atomic`) and renamed
    over ``path`` by :meth:`close`, after it is flushed to disk. Leaving the ``with`` block
    by an exception (Ctrl-C included), or :meth:`abort`, discards it: ``path`` then either
    does not exist or still holds what it held before, never a partial bag.
    """

    def __init__(
        self, path: str | Path, *, storage: Storage = 'mcap', overwrite: bool = False
    ) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        from motorace.atomic import replacing

        self.path = Path(path)
        suffix = self.path.suffix
        self._single = suffix in ('.mcap', '.db3')
        if self._single:
            storage = 'mcap' if suffix == '.mcap' else 'sqlite3'
        if self.path.exists() and not overwrite:
            raise BagError(f'{self.path}: exists already (not overwriting; use --force)')
        self._writer: Any = None
        self._target = replacing(
            self.path, directory=not self._single, overwrite=overwrite, marker='metadata.yaml'
        )
        self._built = self._target.__enter__()
        self._dir = self._built.parent / '.bag'  # rosbags writes a new directory
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        try:
            self._writer = Writer(self._dir, version=9, storage_plugin=plugin)
            self._writer.open()
        except BaseException as exc:
            self._discard(exc)
            raise
        self._conns: dict[str, Any] = {}
        self._ids: dict[tuple[str, str], int] = {}  # (topic, type) -> connection id
        self._mcap = _bulk_mcap(self._writer)
        self.count = 0

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def connection(self, topic: str, msgtype: str) -> Any:
        """The connection of ``topic``, added on first use."""
        conn = self._conns.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=typestore())
            self._conns[topic] = conn
        elif conn.msgtype != msgtype:
            raise BagError(f'{self.path}: topic {topic} is {conn.msgtype}, not {msgtype}')
        return conn

    def write(self, topic: str, msg: Any, log_time_ns: int) -> None:
        """Serialise and write one ``rosbags`` message at receive time ``log_time_ns``."""
        self.write_many([serialized(topic, msg, log_time_ns)])

    def write_raw(self, raw: RawMessage) -> None:
        """Copy one serialised message unchanged."""
        self.write_many([raw])

    def write_many(self, raws: Iterable[RawMessage]) -> None:
        """Copy serialised messages unchanged, in the given order.

        MCAP storage takes the records straight into the ``rosbags`` MCAP writer's open chunk
        (the bytes its own per-message ``write`` produces, a test checks it), which makes a
        bulk copy several times faster; sqlite3 storage writes message by message.
        """
        if self._mcap is None:
            for raw in raws:
                self._writer.write(
                    self.connection(raw.topic, raw.msgtype), raw.log_time_ns, raw.data
                )
                self.count += 1
            return
        st, pack = self._mcap, _MSG_RECORD.pack
        raws = list(raws)
        done = 0
        while done < len(raws):  # one pass per chunk the messages fill
            chunk = st.chunk
            pos = chunk.bio.tell()
            parts: list[bytes] = []
            times: list[int] = []
            ids: list[int] = []
            for raw in itertools.islice(raws, done, None):
                cid = self._ids.get((raw.topic, raw.msgtype))
                if cid is None:  # its schema and channel records go into the chunk first
                    break
                t, data = raw.log_time_ns, raw.data
                chunk.msgs[cid].append((t, pos))
                parts += (pack(0x05, 22 + len(data), cid, 0, t, t), data)
                times.append(t)
                ids.append(cid)
                pos += 31 + len(data)
                if pos > _CHUNK_BYTES:  # as rosbags: the record that fills the chunk closes it
                    break
            chunk.bio.write(b''.join(parts))
            if times:
                self._account(ids, min(times), max(times))
            done += len(times)
            if pos > _CHUNK_BYTES:
                _close_chunk(st)
            elif done < len(raws):
                raw = raws[done]
                self._ids[raw.topic, raw.msgtype] = self.connection(raw.topic, raw.msgtype).id

    def _account(self, ids: list[int], t_min: int, t_max: int) -> None:
        """Counts and time bounds of messages just put into the open chunk, as rosbags."""
        w, st = self._writer, self._mcap
        for cid, n in collections.Counter(ids).items():
            w.counts[cid] += n
            st.channel_stats[cid] += n
        chunk = st.chunk
        chunk.message_start_time = min(chunk.message_start_time, t_min)
        chunk.message_end_time = max(chunk.message_end_time, t_max)
        w.min_timestamp = st.message_start_time = min(w.min_timestamp, t_min)
        w.max_timestamp = st.message_end_time = max(w.max_timestamp, t_max)
        self.count += len(ids)

    def close(self) -> None:
        """Finish the bag (index, summary, metadata), flush it and put it under ``path``."""
        if self._writer is None:
            return
        try:
            self._writer.close()
            self._writer = None
            if self._single:
                _storage_files(self._dir)[0].rename(self._built)
            else:
                self._built.rmdir()
                self._dir.rename(self._built)
        except BaseException as exc:
            self._discard(exc)
            raise
        self._target.__exit__(None, None, None)

    def abort(self) -> None:
        """Discard the bag being written: ``path`` is left as it was."""
        if self._writer is not None:
            self._discard(_AbortedError())

    def _discard(self, exc: BaseException) -> None:
        writer, self._writer = self._writer, None
        if writer is not None:
            with contextlib.suppress(Exception):
                writer.close()
        self._target.__exit__(type(exc), exc, exc.__traceback__)


class _AbortedError(Exception):
    """Why a bag was discarded by :meth:`BagWriter.abort`."""


_MSG_RECORD = struct.Struct('<BQHIQQ')  # opcode, length, channel, sequence, log/publish time
_CHUNK_BYTES = 2**20  # the rosbags MCAP writer's chunk size


def _close_chunk(st: Any) -> None:
    """``McapWriter.close_chunk`` of rosbags with the message indexes packed at once."""
    from rosbags.rosbag2.storage_mcap import PendingChunk

    chunk, bio = st.chunk, st.bio
    data = chunk.bio.getvalue()
    compressed = st.compressor(data)
    comp = st.compression.encode()
    chunk_start = bio.tell()
    bio.write(struct.pack('<BQ', 0x06, 8 * 3 + 4 + 4 + len(comp) + 8 + len(compressed)))
    bio.write(_CHUNK_HEAD.pack(chunk.message_start_time, chunk.message_end_time, len(data), 0))
    bio.write(struct.pack('<I', len(comp)) + comp + _U64.pack(len(compressed)))
    bio.write(compressed)
    chunk_end = bio.tell()
    offsets = []
    for cid, msgs in chunk.msgs.items():
        offsets.append((cid, bio.tell()))
        index = np.array(msgs, dtype='<u8').tobytes()
        bio.write(struct.pack('<BQHI', 0x07, 2 + 4 + len(index), cid, len(index)) + index)
    rec = io.BytesIO()
    rec.write(struct.pack('<QQQQI', chunk.message_start_time, chunk.message_end_time,
                          chunk_start, chunk_end - chunk_start, len(offsets) * 10))  # fmt: skip
    for cid, offset in offsets:
        rec.write(struct.pack('<HQ', cid, offset))
    rec.write(_U64.pack(bio.tell() - chunk_end))
    rec.write(struct.pack('<I', len(comp)) + comp)
    rec.write(struct.pack('<QQ', len(compressed), len(data)))
    st.chunks.append(rec)
    st.chunk = PendingChunk(2**63 - 1, 0, io.BytesIO(), collections.defaultdict(list))


def _bulk_mcap(writer: Any) -> Any:
    """The ``rosbags`` MCAP storage writer if its chunk state is the one bulk writes know."""
    from rosbags.rosbag2.enums import CompressionMode

    try:
        from rosbags.rosbag2.storage_mcap import McapWriter
    except ImportError:  # another rosbags layout: message by message
        return None
    st = writer.storage
    known = all(
        hasattr(st, a) for a in ('chunk', 'channel_stats', 'message_start_time', 'close_chunk')
    )
    plain = writer.compression_mode != CompressionMode.MESSAGE
    return st if isinstance(st, McapWriter) and known and plain else None


def write_bag(
    path: str | Path,
    items: Iterable[tuple[str, Any, int]],
    *,
    storage: Storage = 'mcap',
    overwrite: bool = False,
) -> dict[str, int]:
    """Write ``(topic, msg, log_time_ns)`` items in receive-time order; counts per topic."""
    counts: dict[str, int] = {}
    with BagWriter(path, storage=storage, overwrite=overwrite) as writer:
        for topic, msg, log_time in sorted(items, key=lambda item: item[2]):
            writer.write(topic, msg, log_time)
            counts[topic] = counts.get(topic, 0) + 1
    return counts


# --------------------------------------------------------------------------- builders


def _header(stamp: int, frame_id: str) -> Any:
    t = typestore().types
    return t['std_msgs/msg/Header'](
        stamp=t['builtin_interfaces/msg/Time'](sec=int(stamp // _NS), nanosec=int(stamp % _NS)),
        frame_id=frame_id,
    )


def _vec(values: Sequence[float]) -> Any:
    x, y, z = (float(v) for v in values)
    return typestore().types['geometry_msgs/msg/Vector3'](x=x, y=y, z=z)


def _cov(values: Sequence[float] | None, first: float = 0.0) -> np.ndarray:
    """Row-major 3x3 covariance; ``None`` gives zeros with ``first`` in element 0."""
    if values is None:
        out = np.zeros(9)
        out[0] = first
        return out
    return np.asarray(values, dtype=np.float64).reshape(9)


def imu_msg(
    stamp: int,
    *,
    frame_id: str = 'imu_link',
    angular_velocity_rad_s: Sequence[float],
    linear_acceleration_m_s2: Sequence[float],
    orientation_xyzw: Sequence[float] | None = None,
    orientation_covariance: Sequence[float] | None = None,
    angular_velocity_covariance: Sequence[float] | None = None,
    linear_acceleration_covariance: Sequence[float] | None = None,
) -> Any:
    """sensor_msgs/Imu; no orientation gives the REP-145 "unknown" (covariance[0] = -1)."""
    t = typestore().types
    q = (0.0, 0.0, 0.0, 1.0) if orientation_xyzw is None else orientation_xyzw
    return t[IMU](
        header=_header(stamp, frame_id),
        orientation=t['geometry_msgs/msg/Quaternion'](
            x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])
        ),
        orientation_covariance=_cov(
            orientation_covariance, -1.0 if orientation_xyzw is None else 0.0
        ),
        angular_velocity=_vec(angular_velocity_rad_s),
        angular_velocity_covariance=_cov(angular_velocity_covariance),
        linear_acceleration=_vec(linear_acceleration_m_s2),
        linear_acceleration_covariance=_cov(linear_acceleration_covariance),
    )


def navsatfix_msg(
    stamp: int,
    *,
    latitude_deg: float,
    longitude_deg: float,
    altitude_m: float = float('nan'),
    status: int = 0,
    frame_id: str = 'gps',
    position_covariance: Sequence[float] | None = None,
    covariance_type: int = 0,
) -> Any:
    """sensor_msgs/NavSatFix (status 0 = STATUS_FIX, -1 = no fix; service GPS)."""
    t = typestore().types
    return t[NAVSATFIX](
        header=_header(stamp, frame_id),
        status=t['sensor_msgs/msg/NavSatStatus'](status=int(status), service=1),
        latitude=float(latitude_deg),
        longitude=float(longitude_deg),
        altitude=float(altitude_m),
        position_covariance=_cov(position_covariance),
        position_covariance_type=int(covariance_type),
    )


def twist_msg(
    stamp: int,
    *,
    linear_m_s: Sequence[float],
    angular_rad_s: Sequence[float] = (0.0, 0.0, 0.0),
    frame_id: str = 'gps',
) -> Any:
    """geometry_msgs/TwistStamped."""
    t = typestore().types
    return t[TWIST](
        header=_header(stamp, frame_id),
        twist=t['geometry_msgs/msg/Twist'](linear=_vec(linear_m_s), angular=_vec(angular_rad_s)),
    )


def battery_msg(
    stamp: int,
    *,
    voltage_v: float,
    current_a: float,
    temperature_c: float = float('nan'),
    percentage: float = float('nan'),
    charge_ah: float = float('nan'),
    capacity_ah: float = float('nan'),
    cell_voltage_v: Sequence[float] | np.ndarray = (),
    cell_temperature_c: Sequence[float] | np.ndarray = (),
    frame_id: str = 'battery',
    location: str = '',
) -> Any:
    """sensor_msgs/BatteryState; ``current_a`` < 0 while discharging (BatteryState sign)."""
    t = typestore().types
    status = 2 if current_a < 0 else (1 if current_a > 0 else 0)
    return t[BATTERY](
        header=_header(stamp, frame_id),
        voltage=float(voltage_v),
        temperature=float(temperature_c),
        current=float(current_a),
        charge=float(charge_ah),
        capacity=float(capacity_ah),
        design_capacity=float(capacity_ah),
        percentage=float(percentage),
        power_supply_status=status,
        power_supply_health=0,
        power_supply_technology=2,
        present=True,
        cell_voltage=np.asarray(cell_voltage_v, dtype=np.float32),
        cell_temperature=np.asarray(cell_temperature_c, dtype=np.float32),
        location=location,
        serial_number='',
    )


def joint_state_msg(
    stamp: int,
    *,
    name: Sequence[str] = ('motor',),
    position: Sequence[float] = (),
    velocity: Sequence[float] = (),
    effort: Sequence[float] = (),
    frame_id: str = '',
) -> Any:
    """sensor_msgs/JointState (motor: velocity rad/s, effort N·m)."""
    return typestore().types[JOINT](
        header=_header(stamp, frame_id),
        name=list(name),
        position=np.asarray(position, dtype=np.float64),
        velocity=np.asarray(velocity, dtype=np.float64),
        effort=np.asarray(effort, dtype=np.float64),
    )


def float64_msg(value: float) -> Any:
    """std_msgs/Float64."""
    return typestore().types[_FLOAT64](data=float(value))


def labelled_array_msg(labels: Sequence[str], values: Sequence[float]) -> Any:
    """std_msgs/Float64MultiArray, one dimension whose label lists the fields (with units)."""
    t = typestore().types
    dim = t['std_msgs/msg/MultiArrayDimension'](
        label=','.join(labels), size=len(labels), stride=len(labels)
    )
    return t['std_msgs/msg/Float64MultiArray'](
        layout=t['std_msgs/msg/MultiArrayLayout'](dim=[dim], data_offset=0),
        data=np.asarray(values, dtype=np.float64),
    )


# --------------------------------------------------------------------------- series


@dataclass(frozen=True, kw_only=True)
class Series:
    """Common columns: receive time and header stamp [ns], and a finite-values mask."""

    log_time_ns: np.ndarray
    stamp_ns: np.ndarray
    frame_id: str
    valid: np.ndarray = field(repr=False)

    def __len__(self) -> int:
        return len(self.log_time_ns)


@dataclass(frozen=True, kw_only=True)
class ImuSeries(Series):
    """``sensor_msgs/Imu`` columns (N,4 quaternion xyzw; N,3 vectors; N,9 covariances)."""

    orientation_xyzw: np.ndarray
    orientation_covariance: np.ndarray
    angular_velocity_rad_s: np.ndarray
    angular_velocity_covariance: np.ndarray
    linear_acceleration_m_s2: np.ndarray
    linear_acceleration_covariance: np.ndarray


@dataclass(frozen=True, kw_only=True)
class GpsFixSeries(Series):
    """``sensor_msgs/NavSatFix`` columns; ``valid`` also needs status >= 0."""

    status: np.ndarray
    latitude_deg: np.ndarray
    longitude_deg: np.ndarray
    altitude_m: np.ndarray
    position_covariance: np.ndarray
    covariance_type: np.ndarray


@dataclass(frozen=True, kw_only=True)
class GpsVelSeries(Series):
    """``geometry_msgs/TwistStamped`` columns (N,3)."""

    linear_m_s: np.ndarray
    angular_rad_s: np.ndarray

    @property
    def speed_m_s(self) -> np.ndarray:
        """Horizontal speed |(v_x, v_y)|."""
        return np.hypot(self.linear_m_s[:, 0], self.linear_m_s[:, 1])


@dataclass(frozen=True, kw_only=True)
class BatterySeries(Series):
    """``sensor_msgs/BatteryState`` columns; cell arrays (N, cells) padded with NaN."""

    voltage_v: np.ndarray
    current_a: np.ndarray
    temperature_c: np.ndarray
    percentage: np.ndarray
    charge_ah: np.ndarray
    capacity_ah: np.ndarray
    cell_voltage_v: np.ndarray
    cell_temperature_c: np.ndarray

    @property
    def discharge_power_w(self) -> np.ndarray:
        """Power out of the pack, V·(−I), positive while discharging."""
        return -self.voltage_v * self.current_a


@dataclass(frozen=True, kw_only=True)
class JointSeries(Series):
    """``sensor_msgs/JointState`` columns (N, joints) padded with NaN."""

    name: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


def _padded(rows: list[np.ndarray]) -> np.ndarray:
    width = max((len(r) for r in rows), default=0)
    out = np.full((len(rows), width), np.nan)
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return out


def _finite_rows(*arrays: np.ndarray) -> np.ndarray:
    n = len(arrays[0])
    ok = np.ones(n, dtype=bool)
    for a in arrays:
        ok &= np.isfinite(a.reshape(n, -1)).all(axis=1) if a.size else True
    return ok


# CDR layouts, from the typestore's field definitions: (attribute path, kind) where kind is
# a numpy scalar type, (type, n) a fixed array, 'str' a string, ('seq', type) a sequence
# of numbers or strings ('str') and ('seq', layout) a sequence of messages.
_BASE_DTYPES = {
    'bool': '?', 'byte': 'u1', 'char': 'u1', 'octet': 'u1', 'int8': 'i1', 'uint8': 'u1',
    'int16': 'i2', 'uint16': 'u2', 'int32': 'i4', 'uint32': 'u4', 'int64': 'i8',
    'uint64': 'u8', 'float32': 'f4', 'float64': 'f8', 'string': 'str',
}  # fmt: skip
_Layout = tuple[tuple[str, Any], ...]


@cache
def _layout(msgtype: str, prefix: str = '') -> _Layout:
    """The CDR layout of ``msgtype``, nested fields flattened to dotted paths."""
    from rosbags.typesys.base import Nodetype

    def element(node: tuple) -> Any:
        kind, detail = node
        if kind == Nodetype.BASE:
            if detail[0] not in _BASE_DTYPES:
                raise BagError(f'no CDR layout for {detail[0]} fields ({msgtype})')
            return _BASE_DTYPES[detail[0]]
        return _layout(detail)  # a nested message

    out: list[tuple[str, Any]] = []
    for name, (kind, detail) in typestore().fielddefs[msgtype][1]:
        path = prefix + name
        if kind == Nodetype.NAME:
            out += _layout(detail, path + '.')
        elif kind == Nodetype.BASE:
            out.append((path, element((kind, detail))))
        else:
            inner = element(detail[0])
            if kind == Nodetype.SEQUENCE:
                out.append((path, ('seq', inner)))
            elif isinstance(inner, str) and inner != 'str':
                out.append((path, (inner, detail[1])))
            else:  # a fixed array of strings or messages: one entry per element
                for k in range(detail[1]):
                    sub = f'{path}.{k}'
                    out += [(sub, inner)] if inner == 'str' else _prefixed(inner, sub + '.')
    return tuple(out)


def _prefixed(layout: _Layout, prefix: str) -> list[tuple[str, Any]]:
    return [(prefix + path, kind) for path, kind in layout]


def _cdr_fields(data: bytes, layout: _Layout) -> tuple[list, dict] | None:
    """Where each numeric field of one little-endian CDR message is, and its text fields.

    Returns ``([(path, dtype, offset, count, is_array), ...], {path: text})`` (the elements
    of a sequence of messages as ``path.k.field``), or None if the message is not
    little-endian CDR or does not end where the layout does.
    """
    if data[:2] != b'\x00\x01':
        return None
    numeric: list[tuple[str, np.dtype, int, int, bool]] = []
    texts: dict[str, Any] = {}

    def align(p: int, n: int) -> int:
        return 4 + -(-(p - 4) // n) * n

    def string(p: int) -> tuple[str, int]:
        (size,) = struct.unpack_from('<I', data, align(p, 4))
        start = align(p, 4) + 4
        return data[start : start + size - 1].decode(), start + size

    def walk(layout: _Layout, pos: int, prefix: str) -> int:
        for name, kind in layout:
            path = prefix + name
            if kind == 'str':
                texts[path], pos = string(pos)
                continue
            count, array = 1, False
            if isinstance(kind, tuple):
                array = True
                if kind[0] == 'seq':
                    pos = align(pos, 4)
                    (count,) = struct.unpack_from('<I', data, pos)
                    pos += 4
                    if isinstance(kind[1], tuple):  # messages
                        for k in range(count):
                            pos = walk(kind[1], pos, f'{path}.{k}.')
                        continue
                    if kind[1] == 'str':
                        names = []
                        for _ in range(count):
                            text, pos = string(pos)
                            names.append(text)
                        texts[path] = tuple(names)
                        continue
                    kind = kind[1]
                else:
                    kind, count = kind
            dtype = np.dtype('<' + kind)
            if count:  # an empty sequence is not padded to its element size
                pos = align(pos, dtype.itemsize)
            numeric.append((path, dtype, pos, count, array))
            pos += dtype.itemsize * count
        return pos

    return (numeric, texts) if walk(layout, 4, '') == len(data) else None


class CdrEncoder:
    """Serialises messages of one type by writing numbers into a template's CDR bytes.

    Everything else (strings, sequence lengths) is the template's, so every message
    encoded must share it: the replay's derived topics, one frame id and field list each.
    ``encode(*values)`` takes one value per path of ``paths`` (a sequence for an array);
    the bytes are those ``rosbags`` serialises (a test checks it).
    """

    def __init__(self, template: Any, paths: Sequence[str]) -> None:
        self.msgtype = template.__msgtype__
        self.template = bytes(typestore().serialize_cdr(template, self.msgtype))
        found = _cdr_fields(self.template, _layout(self.msgtype))
        if found is None:
            raise BagError(f'no CDR layout for {self.msgtype}')
        where = {p: (dtype, offset, count, array) for p, dtype, offset, count, array in found[0]}
        unknown = [p for p in paths if p not in where]
        if unknown:
            raise BagError(f'{self.msgtype} has no numeric field {unknown[0]!r}')
        self._fields = [
            (struct.Struct(f'<{where[p][2]}{where[p][0].char}'), where[p][1], where[p][3])
            for p in paths
        ]

    def encode(self, *values: Any) -> Cdr:
        """The message with these values (in the order of ``paths``)."""
        buf = bytearray(self.template)
        for (st, offset, array), value in zip(self._fields, values, strict=True):
            if array:
                st.pack_into(buf, offset, *value)
            else:
                st.pack_into(buf, offset, value)
        return Cdr(self.msgtype, bytes(buf))


def _columns_fast(msgtype: str, raws: Sequence[RawMessage]) -> dict[str, Any] | None:
    """Columns of messages sharing one CDR layout, straight from their bytes (else None).

    All messages must have the first one's size and, outside its numeric fields, its very
    bytes (strings, sequence lengths, padding): then every field sits at the same offset.
    """
    datas = list(map(_DATA, raws))
    first = datas[0]
    size = len(first)
    if min(map(len, datas)) != size or max(map(len, datas)) != size:
        return None
    try:
        found = _cdr_fields(first, _layout(msgtype))
    except (struct.error, UnicodeDecodeError):
        return None
    if found is None:
        return None
    numeric, columns = found
    blob = np.frombuffer(b''.join(datas), dtype=np.uint8).reshape(len(raws), size)
    fixed = np.ones(size, dtype=bool)
    for _, dtype, offset, count, _ in numeric:
        fixed[offset : offset + dtype.itemsize * count] = False
    if not (blob[:, fixed] == blob[0, fixed]).all():
        return None
    run: list[tuple[str, int, bool]] = []  # adjacent fields of one type: one copy, then views
    for k, (path, dtype, offset, count, array) in enumerate(numeric):
        run.append((path, count, array))
        nxt = numeric[k + 1] if k + 1 < len(numeric) else None
        if nxt is None or nxt[1] != dtype or nxt[2] != offset + dtype.itemsize * count:
            size = dtype.itemsize * sum(c for _, c, _ in run)
            end = offset + dtype.itemsize * count
            values = blob[:, end - size : end].copy().view(dtype)
            at = 0
            for name, n, is_array in run:
                columns[name] = values[:, at : at + n] if is_array else values[:, at]
                at += n
            run = []
    return columns


def _columns_slow(msgtype: str, msgs: Sequence[Any]) -> dict[str, Any]:
    """The same columns from deserialised messages (sequences padded with NaN)."""
    columns: dict[str, Any] = {}
    for path, kind in _layout(msgtype):
        get = operator.attrgetter(path)
        if kind == 'str' or kind == ('seq', 'str'):
            columns[path] = get(msgs[0]) if msgs else ''
            if kind != 'str':
                columns[path] = tuple(columns[path])
        elif isinstance(kind, tuple) and kind[0] == 'seq':
            if isinstance(kind[1], tuple):  # a sequence of messages: not a column
                continue
            columns[path] = _padded([np.asarray(get(m), dtype=np.float64) for m in msgs])
        elif isinstance(kind, tuple):
            columns[path] = np.array([get(m) for m in msgs], dtype=np.float64).reshape(-1, kind[1])
        else:
            columns[path] = np.array([get(m) for m in msgs], dtype=kind)
    return columns


_VEC = ('x', 'y', 'z')


def _f8(c: dict[str, Any], *paths: str) -> np.ndarray:
    """Columns stacked as float64 (N, len(paths)), or one column (N,)."""
    if len(paths) == 1:
        return np.asarray(c[paths[0]], dtype=np.float64)
    return np.column_stack([np.asarray(c[p], dtype=np.float64) for p in paths])


def _base(log_time_ns: np.ndarray, c: dict[str, Any]) -> dict[str, Any]:
    sec = c['header.stamp.sec'].astype(np.int64)
    return {
        'log_time_ns': log_time_ns,
        'stamp_ns': sec * _NS + c['header.stamp.nanosec'].astype(np.int64),
        'frame_id': c['header.frame_id'],
    }


def _imu(log_time_ns: np.ndarray, c: dict[str, Any]) -> ImuSeries:
    q = _f8(c, *(f'orientation.{k}' for k in ('x', 'y', 'z', 'w'))).reshape(-1, 4)
    w = _f8(c, *(f'angular_velocity.{k}' for k in _VEC)).reshape(-1, 3)
    a = _f8(c, *(f'linear_acceleration.{k}' for k in _VEC)).reshape(-1, 3)
    return ImuSeries(
        **_base(log_time_ns, c),
        valid=_finite_rows(q, w, a),
        orientation_xyzw=q,
        orientation_covariance=_f8(c, 'orientation_covariance'),
        angular_velocity_rad_s=w,
        angular_velocity_covariance=_f8(c, 'angular_velocity_covariance'),
        linear_acceleration_m_s2=a,
        linear_acceleration_covariance=_f8(c, 'linear_acceleration_covariance'),
    )


def _fix(log_time_ns: np.ndarray, c: dict[str, Any]) -> GpsFixSeries:
    status = c['status.status'].astype(np.int8)
    lat, lon = _f8(c, 'latitude'), _f8(c, 'longitude')
    return GpsFixSeries(
        **_base(log_time_ns, c),
        valid=_finite_rows(lat, lon) & (status >= 0),
        status=status,
        latitude_deg=lat,
        longitude_deg=lon,
        altitude_m=_f8(c, 'altitude'),
        position_covariance=_f8(c, 'position_covariance'),
        covariance_type=c['position_covariance_type'].astype(np.uint8),
    )


def _vel(log_time_ns: np.ndarray, c: dict[str, Any]) -> GpsVelSeries:
    lin = _f8(c, *(f'twist.linear.{k}' for k in _VEC)).reshape(-1, 3)
    ang = _f8(c, *(f'twist.angular.{k}' for k in _VEC)).reshape(-1, 3)
    return GpsVelSeries(
        **_base(log_time_ns, c), valid=_finite_rows(lin), linear_m_s=lin, angular_rad_s=ang
    )


def _battery(log_time_ns: np.ndarray, c: dict[str, Any]) -> BatterySeries:
    voltage, current = _f8(c, 'voltage'), _f8(c, 'current')
    return BatterySeries(
        **_base(log_time_ns, c),
        valid=_finite_rows(voltage, current),
        voltage_v=voltage,
        current_a=current,
        temperature_c=_f8(c, 'temperature'),
        percentage=_f8(c, 'percentage'),
        charge_ah=_f8(c, 'charge'),
        capacity_ah=_f8(c, 'capacity'),
        cell_voltage_v=_f8(c, 'cell_voltage'),
        cell_temperature_c=_f8(c, 'cell_temperature'),
    )


def _joint(log_time_ns: np.ndarray, c: dict[str, Any]) -> JointSeries:
    vel, eff = _f8(c, 'velocity'), _f8(c, 'effort')
    return JointSeries(
        **_base(log_time_ns, c),
        valid=_finite_rows(vel, eff),
        name=tuple(c['name']),
        position=_f8(c, 'position'),
        velocity=vel,
        effort=eff,
    )


_DECODERS = {IMU: _imu, NAVSATFIX: _fix, TWIST: _vel, BATTERY: _battery, JOINT: _joint}


def decode_series(
    msgtype: str, raws: Sequence[RawMessage], *, vectorised: bool = True
) -> tuple[Series, int]:
    """Typed columns of serialised messages of one input type.

    Messages sharing one CDR layout (same size, strings and sequence lengths: a sensor's
    stream) are decoded at once from their bytes; otherwise (or ``vectorised=False``) one by
    one, sequences padded with NaN to the longest.

    Returns
    -------
    series, undecodable
        The series of the decodable messages and how many could not be deserialised.
    """
    if msgtype not in _DECODERS:
        raise BagError(f'no typed reader for {msgtype} (have: {", ".join(_DECODERS)})')
    columns = _columns_fast(msgtype, raws) if raws and vectorised else None
    kept = raws
    if columns is None:
        kept, msgs = [], []
        for raw in raws:
            try:
                msgs.append(raw.decode())
            except Exception:  # corrupt payloads are counted, not fatal
                continue
            kept.append(raw)
        columns = _columns_slow(msgtype, msgs)
    log_time = np.fromiter(map(_LOG_TIME, kept), dtype=np.int64, count=len(kept))
    return _DECODERS[msgtype](log_time, columns), len(raws) - len(kept)


def read_series(reader: BagReader, topic: str) -> Series:
    """Typed columns of one input topic of a bag (its type from :data:`INPUT_TOPICS`).

    Raises
    ------
    BagError
        If the topic is absent or has another type.
    """
    reader.require([topic])
    msgtype = reader.topics[topic]
    expected = INPUT_TOPICS.get(topic, msgtype)
    if msgtype != expected:
        raise BagError(f'{reader.path}: {topic} is {msgtype}, expected {expected}')
    series, bad = decode_series(msgtype, list(reader.raw_messages([topic])))
    if bad:
        reader.undecodable[topic] = reader.undecodable.get(topic, 0) + bad
    return series


def imu_payloads(stamps: np.ndarray, gyro: np.ndarray, acc: np.ndarray, frame_id: str) -> list:
    """CDR payloads of many Imu messages at once (the inverse of the fast decoder)."""
    template = typestore().serialize_cdr(
        imu_msg(
            0,
            frame_id=frame_id,
            angular_velocity_rad_s=(0, 0, 0),
            linear_acceleration_m_s2=(0, 0, 0),
        ),
        IMU,
    )
    size = len(template)
    floats_at = size - 37 * 8
    blob = np.tile(np.frombuffer(template, dtype=np.uint8), (len(stamps), 1))
    blob[:, 4:8] = (stamps // _NS).astype('<i4').view(np.uint8).reshape(-1, 4)
    blob[:, 8:12] = (stamps % _NS).astype('<u4').view(np.uint8).reshape(-1, 4)
    f = blob[:, floats_at:].copy().view('<f8')
    f[:, 13:16], f[:, 25:28] = gyro, acc
    blob[:, floats_at:] = f.view(np.uint8)
    return [row.tobytes() for row in blob]


def synthetic_session(
    duration_s: float,
    *,
    imu_hz: float = 400.0,
    gps_hz: float = 10.0,
    battery_hz: float = 50.0,
    seed: int = 0,
) -> Iterator[RawMessage]:
    """Plausible input topics of a bike lapping a 1 km circle, for tests and benchmarks.

    Speed 30 +- 15 m/s (60 s period), lateral acceleration v^2/R, pack 120 V - sag,
    discharge current from v·a; ``/motor/state`` at the battery rate. Seeded noise.
    Messages come out in receive-time order (receive = stamp + 1 ms).
    """
    rng = np.random.default_rng(seed)
    radius = 1000 / (2 * math.pi)

    def times(hz: float) -> np.ndarray:
        return np.arange(0, round(duration_s * _NS), round(_NS / hz), dtype=np.int64)

    def speed(t: np.ndarray) -> np.ndarray:
        return 30 + 15 * np.sin(2 * np.pi * t / _NS / 60)

    t_imu = times(imu_hz)
    v = speed(t_imu)
    acc = np.column_stack(
        (
            np.gradient(v, t_imu / _NS) if len(v) > 1 else 0 * v,
            v**2 / radius,
            np.full(len(v), 9.81),
        )
    )
    gyro = np.column_stack((np.zeros(len(v)), np.zeros(len(v)), v / radius))
    acc += rng.normal(0, 0.2, acc.shape)
    gyro += rng.normal(0, 0.01, gyro.shape)
    streams: list[list[RawMessage]] = [
        [
            RawMessage(IMU_RAW.path, IMU, int(t) + 1_000_000, data)
            for t, data in zip(t_imu, imu_payloads(t_imu, gyro, acc, 'imu_link'), strict=True)
        ]
    ]
    store = typestore()

    def stream(topic: str, hz: float, build: Any) -> list[RawMessage]:
        return [
            RawMessage(
                topic,
                INPUT_TOPICS[topic],
                int(t) + 1_000_000,
                bytes(store.serialize_cdr(m := build(int(t)), m.__msgtype__)),
            )
            for t in times(hz)
        ]

    def heading(t: int) -> float:
        distance = 30 * t / _NS - 15 * 60 / (2 * math.pi) * (
            math.cos(2 * math.pi * t / _NS / 60) - 1
        )
        return distance / radius

    def fix(t: int) -> Any:
        h = heading(t)
        return navsatfix_msg(
            t,
            latitude_deg=54.0 + radius * math.sin(h) / 111_320,
            longitude_deg=-4.5 + radius * (1 - math.cos(h)) / 65_450,
            altitude_m=100.0,
        )

    def vel(t: int) -> Any:
        h, u = heading(t), float(speed(np.array([t]))[0])
        return twist_msg(t, linear_m_s=(u * math.sin(h), u * math.cos(h), 0.0))

    def battery(t: int) -> Any:
        u = float(speed(np.array([t]))[0])
        current = 0.15 * u**2 + rng.normal(0, 2)
        voltage = 120 - 0.01 * t / _NS - 0.05 * current
        return battery_msg(
            t,
            voltage_v=voltage,
            current_a=-current,
            temperature_c=25 + 0.01 * t / _NS,
            cell_voltage_v=np.full(29, voltage / 29),
        )

    def motor(t: int) -> Any:
        u = float(speed(np.array([t]))[0])
        return joint_state_msg(t, velocity=[u / 0.3 * 4], effort=[60 + rng.normal(0, 1)])

    streams.append(stream(GPS_FIX.path, gps_hz, fix))
    streams.append(stream(GPS_VEL.path, gps_hz, vel))
    streams.append(stream(BATTERY_MEASURED.path, battery_hz, battery))
    streams.append(stream(MOTOR_STATE.path, battery_hz, motor))
    return heapq.merge(*streams, key=lambda m: m.log_time_ns)
