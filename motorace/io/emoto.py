"""Import the eMoto race-bike logger text format (CAN frames, suspension, truncated NMEA).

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
  the id 14 frame of the same controller cycle (NaN if none within 100 ms).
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
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from motorace.errors import DataError
from motorace.io import bags
from motorace.topics import (
    BATTERY_MEASURED,
    EMOTO_BMS,
    EMOTO_CONTROLLER,
    EMOTO_SUSPENSION,
    GPS_FIX,
    GPS_VEL,
    MOTOR_STATE,
)

__all__ = ['BMS_LABELS', 'CONTROLLER_LABELS', 'EmotoImport', 'import_emoto', 'read_emoto']

_MS = 1_000_000
_GPS_RE = re.compile(r'^\$GPGGA,[0-9.]+,\d{4}\.\d+,[NS],\d{5}\.\d+,[EW],\$GPVTG,')
_CAN_WORD_IDS = {'11', '12', '13', '14', '15', '128'}
_CAN_BYTE_IDS = {'50', '51', '52', '53', '54', '55', '123'}
_CELL_MIN_V, _CELL_MAX_V, _CELL_SPREAD_V = 2.5, 4.25, 0.4
_PAIR_NS = 100 * _MS
_TEMP_MIN_C, _TEMP_MAX_C = 1, 100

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


def _s16(x: int) -> int:
    return x - 65536 if x >= 32768 else x


def _int8(x: int) -> int:
    return x - 256 if x >= 128 else x


class _State:
    """Sample-and-hold decoder state and the output being built."""

    def __init__(self) -> None:
        self.ctrl = dict.fromkeys(CONTROLLER_LABELS, math.nan)
        self.bms = dict.fromkeys(BMS_LABELS, math.nan)
        self.cells = np.full(29, np.nan)
        self.out: list[tuple[str, Any, int]] = []
        self.kept: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.rejected_values: Counter[str] = Counter()
        self.torque: list[tuple[int, float]] = []  # (t_ns, torque) of id 14 frames
        self.speed: list[tuple[int, float]] = []  # (t_ns, rad/s) of id 15 frames

    def bad_value(self, reason: str, count: int) -> None:
        """Count values set to NaN inside an otherwise kept record."""
        if count:
            self.rejected_values[reason] += count


def _controller(state: _State, rid: str, w: list[int], t: int) -> None:
    c = state.ctrl
    if rid == '11':
        for key, x in zip(CONTROLLER_LABELS[:4], w, strict=True):
            c[key] = _s16(x) * 0.0625
    elif rid == '12':
        c['ud_v'], c['uq_v'] = _s16(w[0]) * 0.0625, _s16(w[1]) * 0.0625
        c['modulation_pct'], c['ac_voltage_v'] = _s16(w[2]) * 0.3922, _s16(w[3]) * 0.0625
    elif rid == '13':
        c['ac_current_raw'], c['max_iq_raw'] = float(w[0]), float(w[1])
        c['motor_temperature_c'], c['battery_voltage_v'] = float(w[2]), w[3] * 0.0625
    elif rid == '14':
        bus = w[0] * 0.0625
        heatsink = _int8(w[1] & 0xFF)
        current = _s16((w[1] >> 8) | (w[2] & 0xFF) << 8) * 0.0625
        torque = _s16((w[2] >> 8) | (w[3] & 0xFF) << 8) * 0.0625
        if not (abs(current) <= 1000 and abs(torque) <= 300 and -40 <= heatsink <= 150):
            state.rejected['controller_14_implausible'] += 1
            return
        c['bus_voltage_v'], c['heatsink_temperature_c'] = bus, float(heatsink)
        c['battery_current_a'], c['torque_nm'] = current, torque
        state.torque.append((t, torque))
        temps = [state.bms[f'pack_temperature{i}_c'] for i in (1, 2, 3)]
        finite = [x for x in temps if math.isfinite(x)]
        state.out.append(
            (
                BATTERY_MEASURED.path,
                bags.battery_msg(
                    t,
                    voltage_v=bus,
                    current_a=-current,
                    temperature_c=max(finite) if finite else math.nan,
                    cell_voltage_v=state.cells,
                ),
                t,
            )
        )
    elif rid == '15':
        rpm = w[0] + w[1] * 65536
        rpm = rpm - 2**32 if rpm >= 2**31 else rpm
        if abs(rpm) > 20000:
            state.rejected['controller_15_implausible'] += 1
            return
        c['motor_speed_rpm'], c['throttle_v'], c['throttle'] = rpm, w[2] * 0.0039, w[3] / 32767
        state.speed.append((t, rpm * 2 * math.pi / 60))
        values = [c[k] for k in CONTROLLER_LABELS]
        state.out.append(
            (EMOTO_CONTROLLER.path, bags.labelled_array_msg(CONTROLLER_LABELS, values), t)
        )
    state.kept[rid] += 1


def _bms(state: _State, rid: str, b: list[int], t: int) -> None:
    if not any(b):
        state.rejected['bms_all_zero'] += 1
        return
    if rid == '50':
        packs = np.array(b[:5]) / 10
        cells = np.array((5, 6, 6, 6, 6))
        bad = (packs < cells * _CELL_MIN_V) | (packs > cells * _CELL_MAX_V)
        state.bad_value('bms_pack_voltage_implausible', int(bad.sum()))
        packs[bad] = np.nan
        for i, v in enumerate(packs, start=1):
            state.bms[f'pack{i}_v'] = float(v)
        total = float(b[5])
        if bad.any() or abs(total - packs.sum()) > 0.1 * packs.sum():
            state.bad_value('bms_total_implausible', 1)
            total = math.nan
        state.bms['total_v'] = total
    elif rid == '123':
        if not all(_TEMP_MIN_C <= x <= _TEMP_MAX_C for x in b[:3]):
            state.rejected['bms_temperature_misassembled'] += 1
            return
        for i, x in enumerate(b[:3], start=1):
            state.bms[f'pack_temperature{i}_c'] = float(x)
    else:
        pack = int(rid) - 51
        raw = b[1:6] if pack == 0 else b[:6]
        if not all(raw) or b[6] or b[7]:
            state.rejected['bms_cells_misassembled'] += 1
            return
        first = 0 if pack == 0 else 5 + 6 * (pack - 1)
        volts = np.array(raw) / 100 + 2.0
        bad = (volts < _CELL_MIN_V) | (volts > _CELL_MAX_V)
        bad |= np.abs(volts - np.median(volts)) > _CELL_SPREAD_V
        state.bad_value('bms_cell_glitch', int(bad.sum()))
        volts[bad] = np.nan
        state.cells = state.cells.copy()
        state.cells[first : first + len(raw)] = volts
    state.kept[rid] += 1
    values = [state.bms[k] for k in BMS_LABELS]
    state.out.append((EMOTO_BMS.path, bags.labelled_array_msg(BMS_LABELS, values), t))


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


def _motor_states(state: _State) -> None:
    """One JointState per id 15 frame, paired with the id 14 torque of the same cycle."""
    if not state.speed:
        return
    t_torque = np.array([t for t, _ in state.torque], dtype=np.int64)
    torque = np.array([x for _, x in state.torque])
    for t, omega in state.speed:
        effort = math.nan
        if len(t_torque):
            i = int(np.clip(np.searchsorted(t_torque, t), 1, len(t_torque)) - 1)
            j = min(i + 1, len(t_torque) - 1)
            k = i if abs(t_torque[i] - t) <= abs(t_torque[j] - t) else j
            if abs(t_torque[k] - t) <= _PAIR_NS:
                effort = float(torque[k])
        state.out.append(
            (
                MOTOR_STATE.path,
                bags.joint_state_msg(t, velocity=[omega], effort=[effort]),
                t,
            )
        )


def read_emoto(path: str | Path) -> EmotoImport:
    """Parse an eMoto log into input-topic messages with counts of kept and rejected records.

    Raises
    ------
    DataError
        If the file cannot be read or holds no record of the format.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding='ascii', errors='replace')
    except OSError as exc:
        raise DataError(f'{path}: cannot read ({exc.strerror or exc})') from exc
    state = _State()
    records: list[tuple[int, str, list[str], str]] = []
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
            state.rejected['no_timestamp'] += 1
            continue
        if t_ms < previous:
            reordered += 1
        previous = t_ms
        if line in seen:
            state.rejected['duplicate_line'] += 1
            continue
        seen.add(line)
        records.append((t_ms, fields[0], fields, line))
    if not records:
        raise DataError(f'{path}: no eMoto records (expected CAN id, susp or $GPGGA lines)')
    records.sort(key=lambda r: r[0])
    for t_ms, rid, fields, line in records:
        t = t_ms * _MS
        if rid == '$GPGGA':
            _gps(state, fields, line, t)
            continue
        expect = 4 if rid == 'susp' else (6 if rid in _CAN_WORD_IDS else 10)
        if rid not in _CAN_WORD_IDS | _CAN_BYTE_IDS | {'susp'}:
            state.rejected['unknown_record'] += 1
            continue
        try:
            values = [int(x) for x in fields[1:-1]]
        except ValueError:
            values = []
        limit = 65535 if rid in _CAN_WORD_IDS or rid == 'susp' else 255
        if len(fields) != expect or not all(0 <= x <= limit for x in values):
            state.rejected['malformed'] += 1
        elif rid == '128':
            state.rejected['undecoded_id_128'] += 1
        elif rid == 'susp':
            labels = ('front_counts', 'rear_counts')
            msg = bags.labelled_array_msg(labels, values)
            state.out.append((EMOTO_SUSPENSION.path, msg, t))
            state.kept['susp'] += 1
        elif rid in _CAN_WORD_IDS:
            _controller(state, rid, values, t)
        else:
            _bms(state, rid, values, t)
    _motor_states(state)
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
        rejected_values=dict(sorted(state.rejected_values.items())),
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
