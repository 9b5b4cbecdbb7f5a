"""MCAP record layouts: the file format's, not the ``rosbags`` writer's.

The parts that the index read, the damage recovery and the bulk writer parse and pack
directly.
"""

from __future__ import annotations

import struct

__all__ = [
    'CHUNK_HEAD',
    'FOOTER',
    'MAGIC',
    'MSG_HEAD',
    'MSG_RECORD',
    'U64',
    'read_string',
]

MAGIC = b'\x89MCAP0\r\n'
U64 = struct.Struct('<Q')
MSG_HEAD = struct.Struct('<HIQ')  # message record: channel id, sequence, log time
MSG_RECORD = struct.Struct('<BQHIQQ')  # opcode, length, channel, sequence, log/publish time
CHUNK_HEAD = struct.Struct('<QQQI')  # chunk record: start, end, uncompressed size, CRC
FOOTER = 1 + 8 + 20 + len(MAGIC)  # footer record and the closing magic


def read_string(buf: bytes, pos: int) -> tuple[str, int]:
    """The length-prefixed UTF-8 string at ``pos``: (text, next position)."""
    (size,) = struct.unpack_from('<I', buf, pos)
    pos += 4
    if pos + size > len(buf):
        raise struct.error('string past end of record')
    return buf[pos : pos + size].decode(), pos + size
