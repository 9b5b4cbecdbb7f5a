"""Test helper: an eMoto text log re-expressed as the CAN frames it logged, as a candump log.

Independent of :mod:`motorace.io.emoto` (its own reading of the format in
``motorace/data/emoto/README.md``): every CAN record line with a clock and the right number
of in-range values becomes one frame (ids 11–15 and 128: four little-endian 16-bit words;
50–55 and 123: eight bytes) at the logger clock; exact duplicate lines (the logger's clock
steps back) are logged once. Suspension and GPS lines are not CAN and are left out.
"""

from __future__ import annotations

import struct
from pathlib import Path

WORD_IDS = frozenset({11, 12, 13, 14, 15, 128})
BYTE_IDS = frozenset({50, 51, 52, 53, 54, 55, 123})


def _frame(fields: list[str]) -> tuple[int, int, bytes] | None:
    try:
        can_id, t_ms, values = int(fields[0]), int(fields[-1]), [int(x) for x in fields[1:-1]]
    except ValueError:
        return None
    if can_id in WORD_IDS and len(values) == 4 and all(0 <= v <= 0xFFFF for v in values):
        return t_ms, can_id, struct.pack('<4H', *values)
    if can_id in BYTE_IDS and len(values) == 8 and all(0 <= v <= 0xFF for v in values):
        return t_ms, can_id, bytes(values)
    return None


def emoto_frames(path: Path) -> list[tuple[int, int, bytes]]:
    """``(t_ms, can_id, payload)`` of every CAN record of an eMoto log, in file order."""
    seen: set[str] = set()
    out = []
    for raw in path.read_text(encoding='ascii', errors='replace').splitlines():
        line = raw.strip()
        if not line or not line[0].isdigit() or line in seen:
            continue
        seen.add(line)
        frame = _frame(line.split(','))
        if frame is not None:
            out.append(frame)
    return out


def write_candump(frames: list[tuple[int, int, bytes]], path: Path, channel: str = 'can0') -> Path:
    """A candump ``-l`` log of ``frames`` (time in s since logger start, µs resolution)."""
    lines = [
        f'({t_ms / 1000:.6f}) {channel} {cid:03X}#{data.hex().upper()}'
        for t_ms, cid, data in frames
    ]
    path.write_text('\n'.join(lines) + '\n', encoding='ascii')
    return path
