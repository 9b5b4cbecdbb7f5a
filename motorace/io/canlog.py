"""Import CAN logs (candump ``.log``, Vector ``.asc``, ``.blf``) through a DBC and a mapping.

The frames are read with python-can's readers (:class:`can.CanutilsLogReader`,
:class:`can.ASCReader`, :class:`can.BLFReader`, chosen by the file suffix, ``.gz`` too),
put in time order (a stable sort: merged channels may interleave) and decoded by the one
path of :mod:`motorace.io.candecode` (the eMoto text importer and the live ``can_bridge``
use the same). Times are the log's, in whole microseconds (candump's resolution; python-can
gives float seconds, which hold no more for epoch times), as int ns.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from motorace.errors import DataError
from motorace.io import bags
from motorace.io.candecode import Frame, Sample, decode_frames
from motorace.io.canmap import CanMapping, load_mapping

__all__ = ['SUFFIXES', 'CanImport', 'frame_of', 'import_can', 'read_can', 'read_frames']

SUFFIXES = ('.log', '.asc', '.blf')
"""The log formats read (optionally gzip-compressed: ``.log.gz``)."""


@dataclass(frozen=True, kw_only=True)
class CanImport:
    """Result of decoding one CAN log (the counts of :class:`~motorace.io.candecode.CanDecoder`).

    ``rejected`` is per reason, ``rejected_frames`` per ``reason: message or id``.
    """

    source: str
    messages: tuple[Sample, ...]
    frames: int
    kept: dict[str, int]
    rejected: dict[str, int]
    rejected_frames: dict[str, int]
    rejected_values: dict[str, int]
    reordered: int
    duration_s: float


def frame_of(msg: Any) -> Frame:
    """A python-can ``Message`` as a :class:`Frame` (time to whole µs, in ns)."""
    return Frame(
        t_ns=round(msg.timestamp * 1e6) * 1000,
        can_id=int(msg.arbitration_id),
        data=bytes(msg.data),
        extended=bool(msg.is_extended_id),
        error=bool(msg.is_error_frame),
        remote=bool(msg.is_remote_frame),
    )


def read_frames(path: str | Path) -> list[Frame]:
    """Every frame of a candump/ASC/BLF log, in file order.

    Raises
    ------
    DataError
        An unknown suffix, an unreadable file or a part python-can cannot parse (naming the
        file and the frames read before it).
    """
    import can

    path = Path(path)
    suffix = path.suffix if path.suffix != '.gz' else Path(path.stem).suffix
    if suffix not in SUFFIXES:
        raise DataError(f'{path}: not a CAN log ({", ".join(SUFFIXES)}, optionally .gz)')
    frames: list[Frame] = []
    try:
        with can.LogReader(path) as reader:
            for msg in reader:
                frames.append(frame_of(msg))
    except OSError as exc:
        raise DataError(f'{path}: cannot read ({exc.strerror or exc})') from exc
    except Exception as exc:  # python-can's parsers raise ValueError, struct.error, ...
        raise DataError(
            f'{path}: unreadable {suffix} log after {len(frames)} frames '
            f'({type(exc).__name__}: {exc})'
        ) from exc
    if not frames:
        raise DataError(f'{path}: no CAN frame in the log')
    return frames


def read_can(path: str | Path, mapping: CanMapping) -> CanImport:
    """Decode a CAN log into input-topic messages with the counts of every frame."""
    frames = read_frames(path)
    reordered = sum(b.t_ns < a.t_ns for a, b in itertools.pairwise(frames))
    frames.sort(key=lambda f: f.t_ns)
    out, decoder = decode_frames(mapping, frames)
    if not out:
        raise DataError(
            f'{path}: no sample decoded from {len(frames)} frames with {mapping.source} '
            f'(rejected: {decoder.rejected_by_reason() or "none"}); is it the right DBC?'
        )
    out.sort(key=lambda item: item[2])
    return CanImport(
        source=str(path),
        messages=tuple(out),
        frames=len(frames),
        kept=dict(sorted(decoder.kept.items())),
        rejected=decoder.rejected_by_reason(),
        rejected_frames={f'{r}: {w}': n for (r, w), n in sorted(decoder.rejected.items())},
        rejected_values=dict(sorted(decoder.rejected_values.items())),
        reordered=reordered,
        duration_s=(frames[-1].t_ns - frames[0].t_ns) / 1e9,
    )


def import_can(
    path: str | Path,
    mapping: str | Path,
    out: str | Path,
    *,
    dbc: str | Path | None = None,
    overwrite: bool = False,
) -> tuple[CanImport, dict[str, int]]:
    """Convert a CAN log to a rosbag2 through ``mapping`` (a name or YAML path) and its DBC.

    Returns the decode result and the messages written per topic.
    """
    result = read_can(path, load_mapping(mapping, dbc))
    counts = bags.write_bag(out, result.messages, overwrite=overwrite)
    return result, counts
