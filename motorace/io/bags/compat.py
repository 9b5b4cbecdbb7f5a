"""Everything the bags package relies on beyond the public ``rosbags`` API, behind one check.

The public API (``rosbags.rosbag2.Reader`` / ``Writer``, ``rosbags.typesys``,
``rosbags.interfaces.Nodetype``) is used where it is needed. Two fast paths go further, into
the MCAP storage of ``rosbags`` (``rosbags.rosbag2.storage_mcap``, no public API):

- reading: its chunk ``decompress`` (size and CRC checked), for the chunk-by-chunk read of
  an indexed MCAP file and for the recovery of a damaged one;
- writing: :class:`McapChunks` puts message records straight into the open chunk of its
  ``McapWriter`` and closes chunks as ``McapWriter.close_chunk`` does, keeping the counters
  of ``rosbags``' ``Writer`` and storage as its own ``write`` keeps them, so that the file
  is byte for byte what ``rosbags`` writes (``test_bags`` checks it).

:func:`missing` is the one feature check: what of that the installed ``rosbags`` lacks.
With anything missing :func:`mcap_chunks` gives None and the index read is not used: the
bags code then takes the public paths (``rosbags``' own reader, message-by-message writes),
slower but the same. ``test_rosbags_pin`` pins all this to the ``rosbags`` version of
``constraints.txt``.
"""

from __future__ import annotations

import collections
import dataclasses
import importlib
import io
import itertools
import struct
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np

from motorace.io.bags.core import RawMessage
from motorace.io.bags.mcap import CHUNK_HEAD, MSG_RECORD, U64

__all__ = ['CHUNK_BYTES', 'McapChunks', 'decompress', 'mcap_chunks', 'missing']

CHUNK_BYTES = 2**20
"""``McapWriter.write`` closes its chunk after the record that takes it past this size."""

_MODULE = 'rosbags.rosbag2.storage_mcap'
_NAMES = ('McapWriter', 'PendingChunk', 'decompress')
_CHUNK_FIELDS = ('message_start_time', 'message_end_time', 'bio', 'msgs')  # PendingChunk
_STORAGE_STATE = (  # of an open McapWriter
    'bio',
    'chunk',
    'chunks',
    'channel_stats',
    'compression',
    'compressor',
    'message_start_time',
    'message_end_time',
)
_WRITER_STATE = ('storage', 'counts', 'min_timestamp', 'max_timestamp', 'compression_mode')


@dataclass(frozen=True)
class _Internals:
    decompress: Callable[[bytes, str, int, int], bytes]
    pending_chunk: Callable[..., Any]
    mcap_writer: type


@cache
def _internals() -> tuple[_Internals | None, tuple[str, ...]]:
    """The storage internals, or None and what of them is missing (checked once)."""
    try:
        module = importlib.import_module(_MODULE)
    except ImportError as exc:
        return None, (f'{_MODULE} ({exc})',)
    gone = [f'{_MODULE}.{n}' for n in _NAMES if not hasattr(module, n)]
    if not gone:
        chunk = module.PendingChunk
        fields = (
            {f.name for f in dataclasses.fields(chunk)}
            if dataclasses.is_dataclass(chunk)
            else set()
        )
        gone += [f'PendingChunk.{f}' for f in _CHUNK_FIELDS if f not in fields]
        gone += [
            f'McapWriter.{m}'
            for m in ('write', 'close_chunk')
            if not hasattr(module.McapWriter, m)
        ]
    if gone:
        return None, tuple(gone)
    return _Internals(module.decompress, module.PendingChunk, module.McapWriter), ()


def missing(writer: Any = None) -> list[str]:
    """What the bags code relies on that the installed ``rosbags`` lacks (empty: nothing).

    With ``writer``, an open ``rosbags.rosbag2.Writer`` of MCAP storage, also the state of
    it and of its storage that :class:`McapChunks` keeps.
    """
    internals, gone = _internals()
    out = list(gone)
    if writer is not None:
        out += [f'Writer.{a}' for a in _WRITER_STATE if not hasattr(writer, a)]
        storage = getattr(writer, 'storage', None)
        if internals is not None and not isinstance(storage, internals.mcap_writer):
            out.append(f'Writer.storage is {type(storage).__name__}, not McapWriter')
        else:
            out += [f'McapWriter.{a}' for a in _STORAGE_STATE if not hasattr(storage, a)]
    return out


def decompress(data: bytes, compression: str, size: int, crc: int) -> bytes:
    """An MCAP chunk's records, by ``rosbags``' decompression (size checked; CRC unless 0).

    Raises ValueError without the ``rosbags`` internals.
    """
    internals, gone = _internals()
    if internals is None:
        raise ValueError(f'cannot decompress a {compression} chunk ({", ".join(gone)} missing)')
    return internals.decompress(data, compression, size, crc)


def mcap_chunks(writer: Any) -> McapChunks | None:
    """Bulk writes into an open ``rosbags`` ``Writer``, or None: write message by message.

    None for sqlite3 storage, for per-message compression, and if :func:`missing` finds
    anything missing.
    """
    from rosbags.rosbag2 import CompressionMode

    internals, _ = _internals()
    if internals is None or not isinstance(
        getattr(writer, 'storage', None), internals.mcap_writer
    ):
        return None
    if missing(writer) or writer.compression_mode == CompressionMode.MESSAGE:
        return None
    return McapChunks(writer, internals)


class McapChunks:
    """Message records written straight into the chunks of a ``rosbags`` MCAP writer.

    The records, message indexes and chunk index records are those ``McapWriter.write``
    and ``close_chunk`` produce; only one Python call per batch instead of one per message.
    """

    def __init__(self, writer: Any, internals: _Internals) -> None:
        self._writer = writer
        self._storage = writer.storage
        self._new_chunk = internals.pending_chunk

    def fill(
        self, raws: Sequence[RawMessage], start: int, ids: Mapping[tuple[str, str], int]
    ) -> int:
        """Put ``raws[start:]`` into the open chunk; the index of the first one not written.

        Stops at a message whose (topic, type) has no connection id in ``ids`` yet (its
        schema and channel records go into the chunk first), or after the record that
        fills the chunk, which is then closed.
        """
        chunk = self._storage.chunk
        pos = chunk.bio.tell()
        pack = MSG_RECORD.pack
        parts: list[bytes] = []
        times: list[int] = []
        written: list[int] = []
        for raw in itertools.islice(raws, start, None):
            cid = ids.get((raw.topic, raw.msgtype))
            if cid is None:
                break
            t, data = raw.log_time_ns, raw.data
            chunk.msgs[cid].append((t, pos))
            parts += (pack(0x05, 22 + len(data), cid, 0, t, t), data)
            times.append(t)
            written.append(cid)
            pos += 31 + len(data)
            if pos > CHUNK_BYTES:  # as rosbags: the record that fills the chunk closes it
                break
        chunk.bio.write(b''.join(parts))
        if times:
            self._account(written, min(times), max(times))
        if pos > CHUNK_BYTES:
            self._close_chunk()
        return start + len(times)

    def _account(self, ids: list[int], t_min: int, t_max: int) -> None:
        """Counts and time bounds of messages just put into the open chunk, as rosbags."""
        w, st = self._writer, self._storage
        for cid, n in collections.Counter(ids).items():
            w.counts[cid] += n
            st.channel_stats[cid] += n
        chunk = st.chunk
        chunk.message_start_time = min(chunk.message_start_time, t_min)
        chunk.message_end_time = max(chunk.message_end_time, t_max)
        w.min_timestamp = st.message_start_time = min(w.min_timestamp, t_min)
        w.max_timestamp = st.message_end_time = max(w.max_timestamp, t_max)

    def _close_chunk(self) -> None:
        """``McapWriter.close_chunk`` of rosbags with the message indexes packed at once."""
        st = self._storage
        chunk, bio = st.chunk, st.bio
        data = chunk.bio.getvalue()
        compressed = st.compressor(data)
        comp = st.compression.encode()
        chunk_start = bio.tell()
        bio.write(struct.pack('<BQ', 0x06, 8 * 3 + 4 + 4 + len(comp) + 8 + len(compressed)))
        bio.write(CHUNK_HEAD.pack(chunk.message_start_time, chunk.message_end_time, len(data), 0))
        bio.write(struct.pack('<I', len(comp)) + comp + U64.pack(len(compressed)))
        bio.write(compressed)
        chunk_end = bio.tell()
        offsets = []
        for cid, msgs in chunk.msgs.items():
            offsets.append((cid, bio.tell()))
            index = np.array(msgs, dtype='<u8').tobytes()
            bio.write(struct.pack('<BQHI', 0x07, 2 + 4 + len(index), cid, len(index)) + index)
        rec = io.BytesIO()
        start, end = chunk.message_start_time, chunk.message_end_time
        size = chunk_end - chunk_start
        rec.write(struct.pack('<QQQQI', start, end, chunk_start, size, len(offsets) * 10))
        for cid, offset in offsets:
            rec.write(struct.pack('<HQ', cid, offset))
        rec.write(U64.pack(bio.tell() - chunk_end))
        rec.write(struct.pack('<I', len(comp)) + comp)
        rec.write(struct.pack('<QQ', len(compressed), len(data)))
        st.chunks.append(rec)
        st.chunk = self._new_chunk(2**63 - 1, 0, io.BytesIO(), collections.defaultdict(list))
