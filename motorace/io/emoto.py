"""Import the eMoto race-bike logger text format (CAN frames, suspension, truncated NMEA).

This module is a *frame reader*: each CAN record line becomes the CAN frame it logged
(four little-endian words or eight bytes) and goes through the one decoding path of
:mod:`motorace.io.candecode` with the eMoto DBC and mapping (``params/can/emoto.dbc``,
``params/can/emoto.yaml``: scalings, plausible ranges, the BMS repairs of the ``emoto``
check set, the 100 ms pairing of torque with speed), as a candump log or the live
``can_bridge`` would. Suspension and GPS lines are not CAN and are decoded here.

The format and its faults are documented in ``motorace/data/emoto/README.md`` (logs from
github.com/AugustoPerboni/eMoto-data-insight-lab, MIT, "Copyright (c) 2023 Augusto
Perboni"). One record a line, first field the record type, last field the logger clock in
ms. Lines are written in blocks out of time order, so records are stably sorted by the
logger clock; exact duplicate lines (the clock "steps back" of ids 11/123) are dropped.

Every valid sample is kept and every rejected one counted by reason
(:attr:`EmotoImport.rejected`, and BMS values set to NaN in
:attr:`EmotoImport.rejected_values`). Output topics (header stamp = receive time = logger clock
since logger start; the date is not recorded):

- ``/motor/state`` JointState ``motor``: velocity [rad/s] from id 15, effort [N·m] from
  the id 14 frame of the same controller cycle (the nearest within 100 ms, NaN if none).
- ``/battery/measured`` BatteryState per id 14: DC-bus voltage, current (BatteryState
  sign: negative while discharging), temperature = hottest BMS pack sensor (id 123),
  29 cell voltages (ids 51–55, NaN where unknown or rejected) held from the last BMS frame.
- ``/gps/fix`` NavSatFix (no altitude: NaN) and ``/gps/vel`` TwistStamped (x east,
  y north [m/s], as nmea_navsat_driver) per valid GPS line.
- ``/emoto/controller``, ``/emoto/bms``, ``/emoto/suspension``: Float64MultiArray of the
  remaining decoded signals, fields named in the layout label.
"""

from __future__ import annotations

import math
import re
import struct
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from motorace.errors import DataError
from motorace.io import bags
from motorace.io.candecode import CanDecoder, Frame
from motorace.io.canmap import load_mapping
from motorace.topics import EMOTO_SUSPENSION, GPS_FIX, GPS_VEL

__all__ = [
    'BMS_LABELS',
    'CONTROLLER_LABELS',
    'EmotoImport',
    'import_emoto',
    'read_emoto',
    'read_frames',
]

_MS = 1_000_000
_GPS_RE = re.compile(r'^\$GPGGA,[0-9.]+,\d{4}\.\d+,[NS],\d{5}\.\d+,[EW],\$GPVTG,')
_CAN_WORD_IDS = {'11', '12', '13', '14', '15', '128'}
_CAN_BYTE_IDS = {'50', '51', '52', '53', '54', '55', '123'}
# the decoder's reasons under the names this importer has always counted them by
_REASONS = {
    ('out_of_range', 'CTRL_DC'): 'controller_14_implausible',
    ('out_of_range', 'CTRL_SPEED'): 'controller_15_implausible',
    ('unknown_id', '0x080'): 'undecoded_id_128',
}

_Record = tuple[int, str, list[str], str]  # t_ms, record type, fields, line

CONTROLLER_LABELS = (
    'target_id_a', 'target_iq_a', 'id_a', 'iq_a', 'ud_v', 'uq_v', 'modulation_pct',
    'ac_voltage_v', 'ac_current_raw', 'max_iq_raw', 'motor_temperature_c',
    'battery_voltage_v', 'bus_voltage_v', 'heatsink_temperature_c', 'battery_current_a',
    'torque_nm', 'motor_speed_rpm', 'throttle_v', 'throttle',
)  # fmt: skip
"""Fields of ``/emoto/controller`` (ids 11–15, held at the last frame of each id)."""

BMS_LABELS = (
    'pack1_v', 'pack2_v', 'pack3_v', 'pack4_v', 'pack5_v', 'total_v',
    'pack_temperature1_c', 'pack_temperature2_c', 'pack_temperature3_c',
)  # fmt: skip
"""Fields of ``/emoto/bms`` (ids 50 and 123)."""


@dataclass(frozen=True, kw_only=True)
class EmotoImport:
    """Result of parsing one log.

    Attributes
    ----------
    messages
        ``(topic, msg, log_time_ns)`` in time order.
    kept
        Valid records per record type.
    rejected
        Rejected records per reason (kept + rejected = non-empty lines).
    rejected_values
        Values set to NaN inside kept records (BMS glitches) per reason.
    reordered
        Lines whose clock is earlier than the line before (fixed by sorting).
    """

    source: str
    messages: tuple[tuple[str, Any, int], ...]
    kept: dict[str, int]
    rejected: dict[str, int]
    rejected_values: dict[str, int]
    reordered: int
    duration_s: float


class _State:
    """The output being built and the counts of the text-level faults."""

    def __init__(self) -> None:
        self.decoder = CanDecoder(load_mapping('emoto'))
        self.out: list[tuple[str, Any, int]] = []
        self.kept: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()

    def finish(self) -> None:
        """Complete the waiting samples; merge the decoder's counts (as record types)."""
        decoder = self.decoder
        self.out.extend(decoder.flush())
        for name, n in decoder.kept.items():
            self.kept[str(decoder.mapping.by_name(name).frame_id)] += n
        for (reason, where), n in decoder.rejected.items():
            self.rejected[_REASONS.get((reason, where), reason)] += n


def _gps(state: _State, fields: list[str], line: str, t: int) -> None:
    if len(fields) != 16 or not _GPS_RE.match(line):
        empty = len(fields) == 16 and fields[2:6] == ['', '', '', '']
        state.rejected['gps_no_fix' if empty else 'gps_garbled'] += 1
        return
    try:
        lat = int(fields[2][:2]) + float(fields[2][2:]) / 60
        lon = int(fields[4][:3]) + float(fields[4][3:]) / 60
        course = math.radians(float(fields[7]))
        speed = float(fields[13]) / 3.6
    except ValueError:
        state.rejected['gps_garbled'] += 1
        return
    lat = -lat if fields[3] == 'S' else lat
    lon = -lon if fields[5] == 'W' else lon
    v = (speed * math.sin(course), speed * math.cos(course), 0.0)
    state.out.append((GPS_FIX.path, bags.navsatfix_msg(t, latitude_deg=lat, longitude_deg=lon), t))
    state.out.append((GPS_VEL.path, bags.twist_msg(t, linear_m_s=v), t))
    state.kept['gps'] += 1


def _records(path: Path, rejected: Counter[str]) -> tuple[list[_Record], int]:
    """The records with a clock, duplicates dropped, stably sorted; lines out of order."""
    try:
        text = path.read_text(encoding='ascii', errors='replace')
    except OSError as exc:
        raise DataError(f'{path}: cannot read ({exc.strerror or exc})') from exc
    records: list[_Record] = []
    seen: set[str] = set()
    previous = -1
    reordered = 0
    for raw_line in text.splitlines():
        line = raw_line.strip()
        if not line:
            continue
        fields = (
            line.replace(' ', ',', 1).split(',') if line.startswith('susp') else line.split(',')
        )
        try:
            t_ms = int(fields[-1])
        except ValueError:
            rejected['no_timestamp'] += 1
            continue
        if t_ms < previous:
            reordered += 1
        previous = t_ms
        if line in seen:
            rejected['duplicate_line'] += 1
            continue
        seen.add(line)
        records.append((t_ms, fields[0], fields, line))
    if not records:
        raise DataError(f'{path}: no eMoto records (expected CAN id, susp or $GPGGA lines)')
    records.sort(key=lambda r: r[0])
    return records, reordered


def _values(rid: str, fields: list[str]) -> list[int] | None:
    """The integer values of a CAN or susp record, None if malformed."""
    expect = 4 if rid == 'susp' else (6 if rid in _CAN_WORD_IDS else 10)
    try:
        values = [int(x) for x in fields[1:-1]]
    except ValueError:
        return None
    limit = 65535 if rid in _CAN_WORD_IDS or rid == 'susp' else 255
    if len(fields) != expect or not all(0 <= x <= limit for x in values):
        return None
    return values


def _frame(rid: str, values: list[int], t_ns: int) -> Frame:
    """A CAN record as the frame it logged: 4 little-endian words or 8 bytes."""
    packed = struct.pack('<4H', *values) if rid in _CAN_WORD_IDS else bytes(values)
    return Frame(t_ns, int(rid), packed)


def read_frames(path: str | Path) -> list[Frame]:
    """The CAN frames of an eMoto log in time order (what ``can_bridge`` would have read)."""
    records, _ = _records(Path(path), Counter())
    out = []
    for t_ms, rid, fields, _line in records:
        values = _values(rid, fields) if rid in _CAN_WORD_IDS | _CAN_BYTE_IDS else None
        if values is not None:
            out.append(_frame(rid, values, t_ms * _MS))
    return out


def read_emoto(path: str | Path) -> EmotoImport:
    """Parse an eMoto log into input-topic messages with counts of kept and rejected records.

    Raises
    ------
    DataError
        If the file cannot be read or holds no record of the format.
    """
    path = Path(path)
    state = _State()
    records, reordered = _records(path, state.rejected)
    for t_ms, rid, fields, line in records:
        t = t_ms * _MS
        if rid == '$GPGGA':
            _gps(state, fields, line, t)
            continue
        if rid not in _CAN_WORD_IDS | _CAN_BYTE_IDS | {'susp'}:
            state.rejected['unknown_record'] += 1
            continue
        values = _values(rid, fields)
        if values is None:
            state.rejected['malformed'] += 1
        elif rid == 'susp':
            labels = ('front_counts', 'rear_counts')
            msg = bags.labelled_array_msg(labels, values)
            state.out.append((EMOTO_SUSPENSION.path, msg, t))
            state.kept['susp'] += 1
        else:
            state.out.extend(state.decoder.feed(_frame(rid, values, t)))
    state.finish()
    if not state.out:
        raise DataError(
            f'{path}: no eMoto record decoded (rejected: {_counts(state.rejected)}); '
            'expected an eMoto data-logger text file (CAN id, susp or $GPGGA lines)'
        )
    state.out.sort(key=lambda item: item[2])
    return EmotoImport(
        source=str(path),
        messages=tuple(state.out),
        kept=dict(sorted(state.kept.items())),
        rejected=dict(sorted(state.rejected.items())),
        rejected_values=dict(sorted(state.decoder.rejected_values.items())),
        reordered=reordered,
        duration_s=(records[-1][0] - records[0][0]) / 1e3,
    )


def _counts(counter: dict[str, int]) -> str:
    """``a 3, b 1``: the largest counts first."""
    top = sorted(counter.items(), key=lambda kv: -kv[1])
    return ', '.join(f'{k} {v}' for k, v in top) or 'none'


def import_emoto(
    path: str | Path, out: str | Path, *, overwrite: bool = False
) -> tuple[EmotoImport, dict[str, int]]:
    """Convert an eMoto log to a rosbag2 (``.mcap``, ``.db3`` or directory).

    Returns the parse result and the messages written per topic.
    """
    result = read_emoto(path)
    counts = bags.write_bag(out, result.messages, overwrite=overwrite)
    return result, counts
