"""rosbag2 read/write: round trips, typed series, damaged files, missing topics."""

import itertools

import numpy as np
import pytest
from session_synth import synthetic_session

from motorace.errors import BagError
from motorace.io import bags
from motorace.io.bags.cdr import columns_fast
from motorace.io.bags.core import FLOAT64

NS = 1_000_000_000


def _messages():
    """One message of every input type with distinctive values, plus an unknown topic."""
    return [
        (
            '/imu/data_raw',
            bags.imu_msg(
                1_500_000_001,
                angular_velocity_rad_s=(0.1, -0.2, 0.3),
                linear_acceleration_m_s2=(1.0, 2.0, 9.81),
                orientation_xyzw=(0.0, 0.0, 0.6, 0.8),
                orientation_covariance=np.arange(9.0),
            ),
            1_500_900_000,
        ),
        (
            '/gps/fix',
            bags.navsatfix_msg(
                1_600_000_000,
                latitude_deg=54.1667,
                longitude_deg=-4.4821,
                altitude_m=123.4,
                position_covariance=np.eye(3).ravel() * 4,
                covariance_type=2,
            ),
            1_600_000_001,
        ),
        ('/gps/vel', bags.twist_msg(1_700_000_000, linear_m_s=(3.0, 4.0, 0.0)), 1_700_000_000),
        (
            '/battery/measured',
            bags.battery_msg(
                1_800_000_000,
                voltage_v=118.5,
                current_a=-250.0,
                temperature_c=31.0,
                cell_voltage_v=np.linspace(3.6, 4.1, 29),
                cell_temperature_c=[30.0, 31.0],
            ),
            1_800_000_002,
        ),
        (
            '/motor/state',
            bags.joint_state_msg(1_900_000_000, name=('motor',), velocity=[400.0], effort=[95.5]),
            1_900_000_000,
        ),
        ('/something/else', bags.float64_msg(7.0), 2_000_000_000),
    ]


def _same(a, b):
    """Field-by-field equality of two rosbags messages (arrays compared exactly)."""
    assert type(a).__name__ == type(b).__name__
    for name in a.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        if hasattr(x, '__dataclass_fields__'):
            _same(x, y)
        elif isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y)
        else:
            np.testing.assert_equal(x, y, err_msg=name)  # NaN == NaN here


@pytest.mark.parametrize('target', ['bag.mcap', 'bag.db3', 'dir_mcap', 'dir_sqlite3'])
def test_round_trip_is_identical_for_every_input_type(tmp_path, target):
    storage = 'sqlite3' if target.endswith('sqlite3') else 'mcap'
    path = tmp_path / target
    counts = bags.write_bag(path, _messages(), storage=storage)
    assert sum(counts.values()) == 6
    with bags.BagReader(path) as reader:
        assert reader.kind == ('sqlite3' if 'db3' in target or 'sqlite' in target else 'mcap')
        assert reader.damage is None
        got = list(reader.messages())
        assert reader.missing(bags.INPUT_TOPICS) == []
    assert [raw.topic for raw, _ in got] == [topic for topic, _, _ in _messages()]
    for (raw, msg), (_, sent, log_time) in zip(got, _messages(), strict=True):
        assert raw.log_time_ns == log_time  # receive time kept...
        _same(msg, sent)  # ...and the header stamp inside the message
    assert bags.stamp_ns(got[0][1]) == 1_500_000_001


def test_typed_series_hold_the_written_values(tmp_path):
    path = tmp_path / 'b.mcap'
    bags.write_bag(path, _messages())
    with bags.BagReader(path) as reader:
        imu = bags.read_series(reader, '/imu/data_raw')
        fix = bags.read_series(reader, '/gps/fix')
        vel = bags.read_series(reader, '/gps/vel')
        bat = bags.read_series(reader, '/battery/measured')
        mot = bags.read_series(reader, '/motor/state')
    assert imu.stamp_ns.tolist() == [1_500_000_001]
    assert imu.log_time_ns.tolist() == [1_500_900_000]
    assert imu.frame_id == 'imu_link'
    np.testing.assert_array_equal(imu.orientation_xyzw, [[0.0, 0.0, 0.6, 0.8]])
    np.testing.assert_array_equal(imu.orientation_covariance, [np.arange(9.0)])
    np.testing.assert_array_equal(imu.linear_acceleration_m_s2, [[1.0, 2.0, 9.81]])
    assert fix.latitude_deg[0] == 54.1667
    assert fix.covariance_type[0] == 2
    assert vel.speed_m_s[0] == 5.0
    assert bat.discharge_power_w[0] == pytest.approx(118.5 * 250.0)
    assert bat.cell_voltage_v.shape == (1, 29)
    np.testing.assert_allclose(bat.cell_voltage_v[0], np.linspace(3.6, 4.1, 29), rtol=1e-6)
    assert mot.name == ('motor',)
    assert mot.effort[0, 0] == 95.5
    assert all(s.valid.all() for s in (imu, fix, vel, bat, mot))


def _series_equal(a, b):
    for name in a.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        np.testing.assert_array_equal(x, y, err_msg=name)
        assert np.asarray(x).dtype == np.asarray(y).dtype, name


@pytest.mark.parametrize('topic', list(bags.INPUT_TOPICS))
def test_vectorised_decoders_match_the_message_decoder(topic):
    raws = [m for m in synthetic_session(2.0, seed=3) if m.topic == topic]
    msgtype = bags.INPUT_TOPICS[topic]
    assert columns_fast(msgtype, raws) is not None  # one layout: decoded from bytes
    fast, bad = bags.decode_series(msgtype, raws)
    slow, slow_bad = bags.decode_series(msgtype, raws, vectorised=False)
    assert bad == slow_bad == 0
    assert len(fast) == len(raws) > 0
    _series_equal(fast, slow)
    assert fast.frame_id == raws[0].decode().header.frame_id


def test_mixed_layouts_are_decoded_message_by_message():
    """Other cell counts, frame ids or string lengths: the per-message path, NaN-padded."""
    store = bags.typestore()
    msgs = [
        bags.battery_msg(1, voltage_v=118.0, current_a=-5.0, cell_voltage_v=[4.0, 4.1]),
        bags.battery_msg(2, voltage_v=117.0, current_a=-6.0, cell_voltage_v=[4.0, 4.1, 3.9]),
        bags.battery_msg(
            3, voltage_v=116.0, current_a=-7.0, cell_voltage_v=[4.0, 4.1], location='x'
        ),
    ]
    raws = [
        bags.RawMessage(
            '/battery/measured', bags.BATTERY, k, bytes(store.serialize_cdr(m, bags.BATTERY))
        )
        for k, m in enumerate(msgs)
    ]
    assert columns_fast(bags.BATTERY, raws) is None
    assert columns_fast(bags.BATTERY, raws[:1]) is not None
    series, bad = bags.decode_series(bags.BATTERY, raws)
    assert bad == 0
    np.testing.assert_array_equal(series.voltage_v, [118.0, 117.0, 116.0])
    np.testing.assert_allclose(
        series.cell_voltage_v, [[4.0, 4.1, np.nan], [4.0, 4.1, 3.9], [4.0, 4.1, np.nan]], rtol=1e-6
    )
    for one in raws:  # each alone takes the fast path and agrees
        _series_equal(
            bags.decode_series(bags.BATTERY, [one])[0],
            bags.decode_series(bags.BATTERY, [one], vectorised=False)[0],
        )


def test_nan_and_undecodable_messages_are_flagged_not_fatal():
    good = bags.imu_msg(0, angular_velocity_rad_s=(0, 0, 0), linear_acceleration_m_s2=(0, 0, 9.8))
    nan = bags.imu_msg(
        1, angular_velocity_rad_s=(np.nan, 0, 0), linear_acceleration_m_s2=(0, 0, 9.8)
    )
    store = bags.typestore()
    raws = [
        bags.RawMessage('/imu/data_raw', bags.IMU, i, bytes(store.serialize_cdr(m, bags.IMU)))
        for i, m in enumerate([good, nan, good])
    ]
    series, bad = bags.decode_series(bags.IMU, raws)
    assert series.valid.tolist() == [True, False, True]
    raws.append(bags.RawMessage('/imu/data_raw', bags.IMU, 9, b'\x00\x01\x00\x00garbage'))
    series, bad = bags.decode_series(bags.IMU, raws)
    assert (len(series), bad) == (3, 1)


def _session_bag(tmp_path, name, seconds=20.0):
    path = tmp_path / name
    with bags.BagWriter(path) as writer:
        for m in synthetic_session(seconds, seed=1):
            writer.write_raw(m)
    return path


@pytest.mark.parametrize('name', ['s.mcap', 's.db3'])
def test_truncated_bag_keeps_everything_before_the_damage(tmp_path, name):
    path = _session_bag(tmp_path, name)
    with bags.BagReader(path) as reader:
        full = list(reader.raw_messages())
    data = path.read_bytes()
    cut = tmp_path / f'cut{path.suffix}'
    cut.write_bytes(data[: int(len(data) * 0.6) + 777])  # mid-chunk / mid-page
    with bags.BagReader(cut) as reader:
        assert reader.damage is not None
        assert str(cut) in reader.damage
        part = list(reader.raw_messages())
    # a prefix of the file order; for MCAP that is the time order (about 60 % of it)
    assert 0.4 * len(full) < len(part) < 0.7 * len(full)
    full_by_key = {(m.topic, m.log_time_ns): m.data for m in full}
    assert all(full_by_key[(m.topic, m.log_time_ns)] == m.data for m in part)
    if path.suffix == '.mcap':
        last = part[-1].log_time_ns
        assert [m for m in full if m.log_time_ns < last - 1] == [
            m for m in part if m.log_time_ns < last - 1
        ]


def test_unreadable_files_raise_bag_error_naming_the_file(tmp_path):
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not a bag at all')
    with pytest.raises(BagError, match='junk'):
        bags.BagReader(junk)
    with pytest.raises(BagError, match='nowhere'):
        bags.BagReader(tmp_path / 'nowhere.mcap')
    odd = tmp_path / 'x.txt'
    odd.write_text('x')
    with pytest.raises(BagError, match='not a rosbag2'):
        bags.BagReader(odd)


def test_missing_topics_are_named(tmp_path):
    path = tmp_path / 'b.mcap'
    bags.write_bag(path, _messages()[2:3])
    with bags.BagReader(path) as reader:
        assert reader.missing(['/gps/vel', '/imu/data_raw']) == ['/imu/data_raw']
        with pytest.raises(BagError, match=r'missing topics /imu/data_raw.*has: /gps/vel'):
            bags.read_series(reader, '/imu/data_raw')


def test_writer_refuses_to_overwrite_unless_asked(tmp_path):
    path = tmp_path / 'b.mcap'
    bags.write_bag(path, _messages()[:1])
    with pytest.raises(BagError, match='exists already'):
        bags.write_bag(path, _messages()[:1])
    bags.write_bag(path, _messages()[:2], overwrite=True)
    with bags.BagReader(path) as reader:
        assert reader.message_count == 2


def test_timing_stats_known_answer():
    t = np.concatenate((np.arange(0, 10, 0.1), np.arange(40, 50, 0.1))) * NS
    stats = bags.timing_stats(t.astype(np.int64))
    assert stats['count'] == 200
    assert stats['rate_hz'] == pytest.approx(10.0)
    assert stats['gaps'] == 1
    assert stats['longest_gap_s'] == pytest.approx(30.1)
    assert stats['mean_rate_hz'] == pytest.approx(199 / 49.9, abs=1e-3)


def test_timing_stats_of_messages_received_in_batches():
    """400 Hz delivered 20 at a time every 50 ms (a recorder on a 20 Hz /clock)."""
    t = np.repeat(np.arange(0.0, 10.0, 0.05), 20)
    t = np.concatenate((t, 20.0 + t)) * NS
    stats = bags.timing_stats(t.astype(np.int64))
    assert stats['rate_hz'] == pytest.approx(7999 / 29.95, abs=1e-3)  # the mean: no median
    assert stats['gaps'] == 1
    assert stats['longest_gap_s'] == pytest.approx(10.05)


def test_unknown_message_types_are_registered_from_the_bag(tmp_path):
    import struct

    from rosbags.rosbag2 import StoragePlugin, Writer

    path = tmp_path / 'custom'
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection(
            '/lap/custom',
            'motorace_test/msg/Lap',
            msgdef='float64 lap_time_s\nuint32 lap\n',
            rihs01='RIHS01_' + '0' * 64,
        )
        writer.write(conn, 5, b'\x00\x01\x00\x00' + struct.pack('<dI', 91.5, 3))
    with bags.BagReader(path) as reader:
        ((raw, msg),) = list(reader.messages())
    assert (raw.topic, raw.log_time_ns) == ('/lap/custom', 5)
    assert (msg.lap_time_s, msg.lap) == (91.5, 3)


@pytest.mark.parametrize('fill', [b'\xff', b'\x00'])
def test_corrupt_middle_of_an_indexed_mcap_is_reported(tmp_path, fill):
    path = _session_bag(tmp_path, 's.mcap')
    with bags.BagReader(path) as reader:
        full = list(reader.raw_messages())
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 1000] = fill * 1000
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(bytes(data))
    with bags.BagReader(bad) as reader:
        part = list(reader.raw_messages())
        assert 'runs past the chunk end' in reader.damage
        assert f'{len(full) - len(part)} indexed messages unreadable' in reader.damage
    # only the damaged chunk's tail is lost: the chunks after it are read from the index
    # (a chunk is 1 MiB, about 3200 of these messages)
    assert len(full) - 3300 < len(part) < len(full)
    assert [m.log_time_ns for m in part] == sorted(m.log_time_ns for m in part)
    # rosbags writes chunks without CRC: the few payloads under the 1000 overwritten bytes
    # can come through altered (records are ~330 B); everything else is byte-identical
    assert len(set(part) - set(full)) <= 4


def test_bulk_copy_writes_the_bytes_of_the_rosbags_writer(tmp_path):
    """write_many fills rosbags' MCAP chunks itself: the file must be rosbags' own, byte for byte
    (several chunks, topics appearing mid-stream, batches of every size)."""
    raws = list(synthetic_session(20.0, seed=2))
    late = [
        bags.serialized('/late/topic', bags.float64_msg(k), raws[-1].log_time_ns + k)
        for k in range(3)
    ]
    raws += late
    (tmp_path / 'bulk').mkdir()
    (tmp_path / 'single').mkdir()
    with bags.BagWriter(tmp_path / 'bulk' / 'x.mcap') as writer:
        assert writer._mcap is not None  # the bulk path is the one under test
        start = 0
        for size in itertools.cycle([1, 700, 5, 3000, 0, 42]):
            writer.write_many(raws[start : start + size])
            start += size
            if start >= len(raws):
                break
        assert writer.count == len(raws)
    with bags.BagWriter(tmp_path / 'single' / 'x.mcap') as writer:
        for raw in raws:  # rosbags' own per-message write
            writer._writer.write(
                writer.connection(raw.topic, raw.msgtype), raw.log_time_ns, raw.data
            )
    bulk = (tmp_path / 'bulk' / 'x.mcap').read_bytes()
    assert len(bulk) > 3 * 2**20  # several 1 MiB chunks
    assert bulk == (tmp_path / 'single' / 'x.mcap').read_bytes()
    with bags.BagReader(tmp_path / 'bulk' / 'x.mcap') as reader:
        assert reader._index is not None
        assert reader.damage is None
        assert list(reader.raw_messages()) == raws


def test_float64_cdr_and_the_encoder_write_the_bytes_of_rosbags():
    store = bags.typestore()
    for v in (1.5, -0.0, np.nan, 1e300):
        assert bags.float64_cdr(v).data == bytes(store.serialize_cdr(bags.float64_msg(v), FLOAT64))
    rng = np.random.default_rng(4)
    paths = ('header.stamp.sec', 'header.stamp.nanosec', 'voltage', 'percentage', 'cell_voltage')
    template = bags.battery_msg(
        0, voltage_v=0.0, current_a=0.0, cell_voltage_v=[0.0] * 3, location='pit'
    )
    enc = bags.CdrEncoder(template, paths)
    for _ in range(20):
        stamp, v, soc = int(rng.integers(0, 10**12)), rng.uniform(90, 130), rng.uniform()
        cells = rng.uniform(3, 4.2, 3)
        want = bags.battery_msg(
            stamp, voltage_v=v, current_a=0.0, percentage=soc, cell_voltage_v=cells, location='pit'
        )
        got = enc.encode(stamp // NS, stamp % NS, v, soc, cells)
        assert got.data == bytes(store.serialize_cdr(want, bags.BATTERY))
    with pytest.raises(BagError, match='no numeric field'):
        bags.CdrEncoder(template, ['location'])
