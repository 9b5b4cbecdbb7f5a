"""CDR by layout: where each field of a message sits in its bytes, from the typestore.

Messages of one type that share a layout (same size, strings and sequence lengths: a
sensor's stream) are decoded at once from their bytes (:func:`columns_fast`), and
:class:`CdrEncoder` serialises derived messages by writing numbers into a template.
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Sequence
from functools import cache
from typing import Any

import numpy as np

from motorace.errors import BagError
from motorace.io.bags.core import DATA, Cdr, RawMessage, typestore

__all__ = ['CdrEncoder', 'cdr_layout', 'columns_fast', 'columns_slow']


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
def cdr_layout(msgtype: str, prefix: str = '') -> _Layout:
    """The CDR layout of ``msgtype``, nested fields flattened to dotted paths."""
    from rosbags.interfaces import Nodetype

    def element(node: tuple) -> Any:
        kind, detail = node
        if kind == Nodetype.BASE:
            if detail[0] not in _BASE_DTYPES:
                raise BagError(f'no CDR layout for {detail[0]} fields ({msgtype})')
            return _BASE_DTYPES[detail[0]]
        return cdr_layout(detail)  # a nested message

    out: list[tuple[str, Any]] = []
    for name, (kind, detail) in typestore().fielddefs[msgtype][1]:
        path = prefix + name
        if kind == Nodetype.NAME:
            out += cdr_layout(detail, path + '.')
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
        found = _cdr_fields(self.template, cdr_layout(self.msgtype))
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


def columns_fast(msgtype: str, raws: Sequence[RawMessage]) -> dict[str, Any] | None:
    """Columns of messages sharing one CDR layout, straight from their bytes (else None).

    All messages must have the first one's size and, outside its numeric fields, its very
    bytes (strings, sequence lengths, padding): then every field sits at the same offset.
    """
    datas = list(map(DATA, raws))
    first = datas[0]
    size = len(first)
    if min(map(len, datas)) != size or max(map(len, datas)) != size:
        return None
    try:
        found = _cdr_fields(first, cdr_layout(msgtype))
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


def columns_slow(msgtype: str, msgs: Sequence[Any]) -> dict[str, Any]:
    """The same columns from deserialised messages (sequences padded with NaN)."""
    columns: dict[str, Any] = {}
    for path, kind in cdr_layout(msgtype):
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


def _padded(rows: list[np.ndarray]) -> np.ndarray:
    width = max((len(r) for r in rows), default=0)
    out = np.full((len(rows), width), np.nan)
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return out
