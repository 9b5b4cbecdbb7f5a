"""Damage recovery: what is intact of a bag that the indexed reader cannot open.

An MCAP file is read record by record up to its first damage; a sqlite3 file from its
intact table leaf pages. Each scan returns the messages, topic -> type, type -> ``.msg``
definition and the problem found (None: none).
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any

from motorace.io.bags import compat
from motorace.io.bags.core import RawMessage
from motorace.io.bags.mcap import MAGIC, read_string

__all__ = ['Scan', 'scan_mcap', 'scan_sqlite']

Scan = tuple[list[RawMessage], dict[str, str], dict[str, str], str | None]


class _McapWalk:
    """The records of an MCAP byte range read one by one: schemas, channels, messages."""

    def __init__(self) -> None:
        self.schemas: dict[int, tuple[str, str]] = {}
        self.channels: dict[int, tuple[str, str]] = {}
        self.messages: list[RawMessage] = []

    def walk(self, data: bytes, pos: int, end: int) -> tuple[int, str | None]:
        """Records from ``pos`` to ``end``: (where it stopped, the problem or None)."""
        while pos < end:
            if pos + 9 > end:
                return pos, f'truncated at byte {pos}'
            op = data[pos]
            (size,) = struct.unpack_from('<Q', data, pos + 1)
            body_start, body_end = pos + 9, pos + 9 + size
            if op == 0x06:  # chunk: read its records even when the chunk is cut short
                problem = self._chunk(data, pos, end)
                if problem or body_end > end:
                    return pos, problem or f'truncated inside a chunk at byte {pos}'
            elif body_end > end:
                return pos, f'truncated record at byte {pos}'
            elif op == 0x02:  # footer: the file is complete
                return body_end, None
            else:
                self._record(op, data, body_start, body_end)
            pos = body_end
        return pos, None

    def _chunk(self, data: bytes, pos: int, end: int) -> str | None:
        """The records of the chunk at ``pos``; a truncated compressed chunk is lost."""
        body_start = pos + 9
        (size,) = struct.unpack_from('<Q', data, pos + 1)
        p = body_start + 28
        compression, p = read_string(data, p)
        (clen,) = struct.unpack_from('<Q', data, p)
        p += 8
        if not compression:
            return self.walk(data, p, min(p + clen, end))[1]
        if body_start + size > end:
            return f'truncated inside a {compression} chunk at byte {pos}'
        (usize,) = struct.unpack_from('<Q', data, body_start + 16)
        inner = compat.decompress(data[p : p + clen], compression, usize, 0)
        return self.walk(inner, 0, len(inner))[1]

    def _record(self, op: int, data: bytes, body_start: int, body_end: int) -> None:
        """A schema (0x03), channel (0x04) or message (0x05) record; others are skipped."""
        if op == 0x03:
            p = body_start + 2
            name, p = read_string(data, p)
            _, p = read_string(data, p)
            text, _ = read_string(data, p)
            self.schemas[struct.unpack_from('<H', data, body_start)[0]] = (name, text)
        elif op == 0x04:
            cid, sid = struct.unpack_from('<HH', data, body_start)
            topic, _ = read_string(data, body_start + 4)
            self.channels[cid] = (topic, self.schemas.get(sid, ('', ''))[0])
        elif op == 0x05:
            cid, _, log_time = struct.unpack_from('<HIQ', data, body_start)
            if cid in self.channels:
                topic, msgtype = self.channels[cid]
                payload = bytes(data[body_start + 22 : body_end])
                self.messages.append(RawMessage(topic, msgtype, log_time, payload))


def scan_mcap(path: Path) -> Scan:
    """Read an MCAP file record by record, keeping everything before the first damage.

    Returns messages, topic -> type, type -> definition and the problem (or None).
    Unchunked and uncompressed-chunk records are read up to the last complete record;
    a truncated compressed chunk is lost as a whole.
    """
    buf = path.read_bytes()
    if not buf.startswith(MAGIC):
        return [], {}, {}, 'not an MCAP file (bad magic)'
    walk = _McapWalk()
    try:
        _, problem = walk.walk(buf, len(MAGIC), len(buf))
    except (struct.error, UnicodeDecodeError, ValueError) as exc:
        problem = f'corrupt record ({exc})'
    except Exception as exc:  # decompression errors of any library
        problem = f'corrupt chunk ({exc})'
    if problem is None and not buf.endswith(MAGIC):
        problem = 'truncated (no footer)'
    topics = dict(walk.channels.values())
    defs = {name: text for name, text in walk.schemas.values()}
    return walk.messages, topics, defs, problem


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


def scan_sqlite(path: Path) -> Scan:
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
