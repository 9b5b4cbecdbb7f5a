"""The CAN decoding path: the eMoto DBC against byte arithmetic, the assembly rule, bad frames."""

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motorace.errors import ConfigError
from motorace.io.candecode import CanDecoder, Frame, decode_frames
from motorace.io.canmap import convert_unit, expand, load_mapping
from motorace.resources import params_dir

MAPPING = load_mapping('emoto')
MS = 1_000_000


def _frame(t_ms, can_id, *words):
    return Frame(t_ms * MS, can_id, struct.pack('<4H', *words))


def _by_topic(samples, topic):
    return [(msg, t) for top, msg, t in samples if top == topic]


@settings(max_examples=200, deadline=None)
@given(st.binary(min_size=8, max_size=8))
def test_id_14_non_aligned_signals_decode_like_the_bytes(payload):
    decoder = CanDecoder(MAPPING)
    samples = decoder.feed(Frame(1000 * MS, 14, payload))
    bus = struct.unpack('<H', payload[0:2])[0] / 16
    heatsink = struct.unpack('<b', payload[2:3])[0]
    current = struct.unpack('<h', payload[3:5])[0] * 0.0625
    torque = struct.unpack('<h', payload[5:7])[0] * 0.0625
    plausible = abs(current) <= 1000 and abs(torque) <= 300 and -40 <= heatsink <= 150
    battery = _by_topic(samples, '/battery/measured')
    if not plausible:  # the DBC's ranges: counted, never raised, no sample
        assert battery == []
        assert decoder.rejected == {('out_of_range', 'CTRL_DC'): 1}
        return
    ((msg, t),) = battery
    assert t == 1000 * MS
    assert msg.voltage == bus
    assert msg.current == -current  # BatteryState: negative while discharging
    assert math.isnan(msg.temperature)  # no BMS frame yet: held values are NaN
    assert len(msg.cell_voltage) == 29
    assert np.isnan(np.asarray(msg.cell_voltage)).all()


def test_speed_pairs_with_the_nearest_torque_of_its_cycle():
    frames = [
        _frame(1000, 14, 1900, 0, 16 << 8, 0),  # torque raw 16 (high byte of w3): 1 N.m
        _frame(1050, 15, 1000, 0, 0, 0),  # 50 ms after: pairs with the 1000 ms torque
        _frame(1130, 14, 1900, 0, 32 << 8, 0),
        _frame(1090, 15, 2000, 0, 0, 0),  # nearer the later torque (40 ms vs 90 ms)
        _frame(1500, 15, 3000, 0, 0, 0),  # none within 100 ms: NaN
        _frame(1700, 11, 0, 0, 0, 0),
    ]
    frames.sort(key=lambda f: f.t_ns)
    samples, decoder = decode_frames(MAPPING, frames)
    motor = _by_topic(samples, '/motor/state')
    assert [t for _, t in motor] == [1050 * MS, 1090 * MS, 1500 * MS]
    efforts = [m.effort[0] for m, _ in motor]
    # torque = s16((w3 >> 8) | (w4 & 0xFF) << 8) / 16: w3 = 16 << 8 -> 16 raw -> 1.0 N.m
    assert efforts[:2] == [1.0, 2.0]
    assert math.isnan(efforts[2])
    assert [m.velocity[0] for m, _ in motor] == pytest.approx(
        [1000 * 2 * math.pi / 60, 2000 * 2 * math.pi / 60, 3000 * 2 * math.pi / 60]
    )
    assert decoder.kept == {'CTRL_DC': 2, 'CTRL_SPEED': 3, 'CTRL_CURRENTS': 1}


def test_a_speed_sample_waits_for_its_window_then_completes():
    decoder = CanDecoder(MAPPING)
    assert _by_topic(decoder.feed(_frame(1000, 15, 10, 0, 0, 0)), '/motor/state') == []
    assert decoder.feed(_frame(1100, 11, 0, 0, 0, 0)) == []  # t + window: still open
    (done,) = decoder.feed(_frame(1101, 11, 0, 0, 0, 0))
    assert done[0] == '/motor/state'
    assert done[2] == 1000 * MS


def test_held_bms_values_reach_the_battery_sample():
    frames = [
        Frame(100 * MS, 123, bytes((24, 31, 27, 0, 255, 255, 255, 255))),
        Frame(110 * MS, 52, bytes((204, 208, 209, 207, 208, 210, 0, 0))),
        _frame(200, 14, 1900, 0, 0, 0),
    ]
    samples, _ = decode_frames(MAPPING, frames)
    ((battery, _),) = _by_topic(samples, '/battery/measured')
    assert battery.temperature == 31.0  # the hottest sensor
    cells = np.asarray(battery.cell_voltage, dtype=float)
    np.testing.assert_allclose(cells[5:11], np.array([204, 208, 209, 207, 208, 210]) / 100 + 2)
    assert np.isnan(cells[:5]).all()
    assert np.isnan(cells[11:]).all()


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.integers(0, 0x7FF), st.binary(min_size=0, max_size=12), st.booleans(), st.booleans()
        ),
        max_size=40,
    )
)
def test_no_frame_ever_raises_and_every_frame_is_counted(frames):
    decoder = CanDecoder(MAPPING)
    for k, (can_id, data, extended, error) in enumerate(frames):
        decoder.feed(Frame(k * MS, can_id, data, extended, error))
    decoder.flush()
    assert sum(decoder.kept.values()) + decoder.rejected_total == len(frames)


def test_bad_frames_are_counted_by_reason():
    decoder = CanDecoder(MAPPING)
    decoder.feed(Frame(0, 0x80, bytes(8)))  # id 128: not in the DBC
    decoder.feed(Frame(1, 14, bytes(7)))  # short payload
    decoder.feed(Frame(2, 0, b'', error=True))
    decoder.feed(Frame(3, 14, bytes(8), extended=True))  # an extended id 14 is another id
    assert decoder.rejected_by_reason() == {'bus_error': 1, 'unknown_id': 2, 'wrong_dlc': 1}
    assert 'CTRL_DC' in str(decoder.rejected)


def _mapping(tmp_path, text):
    path = tmp_path / 'bike.yaml'
    path.write_text(f'dbc: {params_dir() / "can" / "emoto.dbc"}\n{text}')
    return path


@pytest.mark.parametrize(
    ('text', 'match'),
    [
        (
            'topics: {/battery/measured: {trigger: CTRL_DC, fields: {voltage_v: '
            '{signal: CTRL_DC.bus_voltage, unit: A}, current_a: CTRL_DC.battery_current}}}',
            r'voltage_v\.unit: .A. but the DBC says .V.',
        ),
        (
            'topics: {/motor/state: {trigger: CTRL_SPEED, fields: {velocity: CTRL_DC.torque}}}',
            r'velocity: the DBC unit .Nm. does not convert to .rad/s.',
        ),
        (
            'topics: {/motor/state: {trigger: CTRL_SPEED, fields: {velocity: CTRL_SPEED.rpm}}}',
            r'CTRL_SPEED\.rpm: no such DBC signal',
        ),
        ('topics: {/motor/state: {trigger: NOPE, fields: {}}}', r'trigger: no DBC message'),
        ('topics: {/battery/state: {trigger: CTRL_DC, fields: {}}}', r'not an input topic'),
        (
            'topics: {/battery/measured: {trigger: CTRL_DC, fields: {voltage_v: '
            'CTRL_DC.bus_voltage}}}',
            r'current_a is required',
        ),
        ('window_s: -1\ntopics: {}', r'window_s'),
        ('checks: nope\ntopics: {}', r'known check sets'),
    ],
)
def test_a_bad_mapping_names_its_key(tmp_path, text, match):
    with pytest.raises(ConfigError, match=match):
        load_mapping(_mapping(tmp_path, text))


def test_units_convert_to_si():
    assert convert_unit('rpm', 'rad/s') == (2 * math.pi, 60.0)
    assert convert_unit('N.m', 'Nm') == (1.0, 1.0)
    assert convert_unit('km/h', 'm/s') == (1.0, 3.6)
    assert convert_unit('V', 'A') is None
    assert expand('P{1..2}.c_{1..3}') == [f'P{p}.c_{c}' for p in (1, 2) for c in (1, 2, 3)]


def test_decimal_scalings_are_the_nearest_float():
    sig = next(s for s in MAPPING.by_name('BMS_PACKS').signals if s.name == 'pack_1')
    assert [sig.physical(r) for r in range(256)] == [r / 10 for r in range(256)]
    assert sig.physical(3) == 0.3 != 3 * 0.1  # raw * 0.1 would be 1 ulp off
