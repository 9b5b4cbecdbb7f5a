"""The chunk-by-chunk read of a sound indexed MCAP file, its records parsed directly."""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motorace.io.bags import compat
from motorace.io.bags.core import LOG_TIME, RawMessage
from motorace.io.bags.mcap import CHUNK_HEAD, FOOTER, MAGIC, MSG_HEAD, U64, read_string

__all__ = ['McapIndex']


@dataclass(frozen=True, kw_only=True)
class McapIndex:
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
    def load(cls, path: Path) -> McapIndex | None:
        """The index, or None (no summary, no chunk index, chunks overlapping in time)."""
        with path.open('rb') as f:
            size = f.seek(0, 2)
            if size < len(MAGIC) + FOOTER:
                return None
            f.seek(size - FOOTER)
            tail = f.read(FOOTER)
            (start,) = U64.unpack_from(tail, 9)
            if tail[0] != 0x02 or not tail.endswith(MAGIC) or not 0 < start < size:
                return None
            f.seek(start)
            summary = f.read(size - FOOTER - start)
        schemas: dict[int, str] = {}
        channels: dict[int, tuple[str, str]] = {}
        chunks: list[tuple[int, int, int, frozenset[int]]] = []
        pos = 0
        while pos + 9 <= len(summary):
            op = summary[pos]
            body, pos = pos + 9, pos + 9 + U64.unpack_from(summary, pos + 1)[0]
            if op == 0x03:
                sid = struct.unpack_from('<H', summary, body)[0]
                schemas[sid] = read_string(summary, body + 2)[0]
            elif op == 0x04:
                cid, sid = struct.unpack_from('<HH', summary, body)
                channels[cid] = (read_string(summary, body + 4)[0], schemas.get(sid, ''))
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
                    body = f.read(U64.unpack_from(head, 1)[0])
                    _, _, usize, crc = CHUNK_HEAD.unpack_from(body, 0)
                    compression, p = read_string(body, 28)
                    (clen,) = U64.unpack_from(body, p)
                    data = body[p + 8 : p + 8 + clen]
                    inner = (
                        compat.decompress(data, compression, usize, crc) if compression else data
                    )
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
    unpack_size, unpack_head = U64.unpack_from, MSG_HEAD.unpack_from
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
        out.sort(key=LOG_TIME)
    return out, problem
