"""Replay framework: damaged input, NaN, GPS dropout, report, pluggable stages, CLI."""

import json

import numpy as np
import pytest
from report_html import PNG_MAGIC, image_sources
from session_synth import synthetic_session

from motorace import replay
from motorace.cli import main
from motorace.io import bags

NS = 1_000_000_000
NAN_AT = (10 * NS, 10 * NS + 200_000_000)  # battery NaN for 0.2 s (10 messages at 50 Hz)
DROP = (20 * NS, 50 * NS)  # 30 s GPS dropout


def _damaged_session(tmp_path):
    """90 s session with NaN battery values and a GPS dropout, truncated at 85 %."""
    path = tmp_path / 'session.mcap'
    nan = float('nan')
    with bags.BagWriter(path) as writer:
        for m in synthetic_session(90.0, seed=2):
            t = m.log_time_ns
            if m.topic.startswith('/gps/') and DROP[0] <= t < DROP[1]:
                continue
            if m.topic == '/battery/measured' and NAN_AT[0] <= t < NAN_AT[1]:
                writer.write(
                    '/battery/measured', bags.battery_msg(t, voltage_v=nan, current_a=nan), t
                )
                continue
            writer.write_raw(m)
    data = path.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[: int(len(data) * 0.85)])
    return path, cut


def test_damaged_log_replays_and_the_report_counts_the_damage(tmp_path):
    full, cut = _damaged_session(tmp_path)
    with bags.BagReader(cut) as reader:
        intact = list(reader.raw_messages())
    with bags.BagReader(full) as reader:
        original = list(reader.raw_messages())
    last = intact[-1].log_time_ns

    def before(messages):
        return sorted((m.log_time_ns, m.topic, m.data) for m in messages if m.log_time_ns < last)

    assert 0.7 * len(original) < len(intact) < 0.9 * len(original)
    assert before(intact) == before(original)  # the intact part is complete
    out, report = tmp_path / 'derived.mcap', tmp_path / 'report'
    summary = replay.replay(cut, replay.ReplayOptions(out=out, report=report, progress=False))

    assert str(cut) in summary['damage']
    assert summary['messages_read'] == len(intact)
    assert summary['bad_messages']['nan_or_invalid']['/battery/measured'] == 10
    gps = summary['inputs']['/gps/fix']
    assert gps['dropouts'] == 1
    assert gps['longest_dropout_s'] == pytest.approx(30.1, abs=0.01)
    assert summary['inputs']['missing'] == []
    # nothing before the damage is lost: the derived bag holds every intact input message
    with bags.BagReader(out) as reader:
        assert reader.damage is None
        copied = [m for m in reader.raw_messages() if not m.topic.startswith('/replay/')]
        speeds = list(reader.messages(['/replay/speed']))
    assert copied == intact
    valid_vel = sum(1 for m in intact if m.topic == '/gps/vel')
    assert len(speeds) == valid_vel
    assert all(15 - 1e-6 <= msg.data <= 45 + 1e-6 for _, msg in speeds)  # 30 +- 15 m/s

    # the report renders and every image exists as a PNG
    images = image_sources(report)
    assert sorted(images) == sorted(summary['report']['images'])
    assert {'speed.png', 'battery.png', 'motor.png', 'input_rates.png'} <= set(images)
    for name in images:
        assert (report / name).read_bytes()[:8] == PNG_MAGIC
    assert 'Damaged bag' in (report / 'index.html').read_text()
    saved = json.loads((report / 'summary.json').read_text())
    assert saved['bad_messages']['gps_dropouts'] == 1


def test_battery_energy_is_the_integral_of_power(tmp_path):
    path = tmp_path / 's.mcap'
    t = np.arange(0, 10 * NS + 1, NS // 50)
    items = [
        ('/battery/measured', bags.battery_msg(int(ti), voltage_v=100.0, current_a=-36.0), int(ti))
        for ti in t
    ]
    bags.write_bag(path, items)
    summary = replay.replay(path, replay.ReplayOptions(progress=False))
    assert summary['battery']['energy_wh'] == pytest.approx(3600 * 10 / 3600)  # 3.6 kW, 10 s
    assert summary['battery']['peak_power_w'] == pytest.approx(3600)
    assert summary['inputs']['missing'] == [
        '/imu/data_raw',
        '/gps/fix',
        '/gps/vel',
        '/motor/state',
    ]


def test_a_replay_leaves_no_thread_behind(tmp_path):
    """No progress-bar monitor or queue thread outlives a replay: the next one can fork."""
    import threading

    path = tmp_path / 's.mcap'
    bags.write_bag(path, [('/gps/vel', bags.twist_msg(0, linear_m_s=(1, 0, 0)), 0)])
    before = threading.active_count()
    for progress in (False, True):
        replay.replay(
            path, replay.ReplayOptions(report=tmp_path / 'r', progress=progress, overwrite=True)
        )
    assert threading.active_count() == before


def test_input_topic_with_another_type_is_reported(tmp_path):
    path = tmp_path / 's.mcap'
    bags.write_bag(
        path, [('/gps/fix', bags.float64_msg(1.0), 0), ('/x', bags.float64_msg(2.0), 1)]
    )
    summary = replay.replay(path, replay.ReplayOptions(progress=False))
    assert summary['bad_messages']['wrong_type'] == {'/gps/fix': 'std_msgs/msg/Float64'}
    assert summary['unknown_topics'] == ['/x']


class _Recorder:
    """A user stage: checks time order and emits one message per window."""

    name = 'recorder'
    topics = ('/imu/data_raw',)

    def __init__(self):
        self.starts, self.imu = [], 0

    def process(self, window, emit):
        self.starts.append(window.start_ns)
        series = window.series.get('/imu/data_raw')
        if series is not None:
            assert (series.log_time_ns >= window.start_ns).all()
            assert (series.log_time_ns < window.end_ns).all()
            self.imu += len(series)
        emit('/replay/windows', bags.float64_msg(len(self.starts)), window.start_ns)

    def summary(self):
        return {'windows': len(self.starts), 'imu': self.imu}

    def figures(self, directory):
        return []


def test_pluggable_stage_sees_every_window_in_time_order(tmp_path):
    path = tmp_path / 's.mcap'
    with bags.BagWriter(path) as writer:
        for m in synthetic_session(5.0):
            writer.write_raw(m)
    stage = _Recorder()
    out = tmp_path / 'd.db3'
    summary = replay.replay(
        path, replay.ReplayOptions(out=out, stages=[stage], window_s=0.5, progress=False)
    )
    assert summary['recorder'] == {'windows': 10, 'imu': 2000}
    assert stage.starts == sorted(stage.starts)
    with bags.BagReader(out) as reader:
        assert reader.counts['/replay/windows'] == 10


def test_cli_replay(tmp_path, capsys):
    path = tmp_path / 's.mcap'
    with bags.BagWriter(path) as writer:
        for m in synthetic_session(3.0):
            writer.write_raw(m)
    report = tmp_path / 'r'
    args = [
        'replay',
        str(path),
        '--vehicle',
        'tt2018',
        '--track',
        'isle_of_man_tt',
        '--report',
        str(report),
        '--out',
        str(tmp_path / 'o.mcap'),
        '--rate',
        '0',
    ]
    # the synthetic session's fixes lie off the TT course: replayed, reported, flagged, exit 3
    assert main(['--json', *args]) == 3
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    assert result['context']['vehicle'].endswith('tt2018.yaml')
    assert (report / 'index.html').is_file()
    assert result['track_matched'] is False
    assert 'none of the 30 GPS fixes' in captured.err
    assert main([*args[:2], '--rate', '-1']) == 2
    assert 'must be >= 0' in capsys.readouterr().err
    assert main([*args[:2], '--stages', 'inputs,nope']) == 2
    assert "unknown stage 'nope'" in capsys.readouterr().err
    assert main(['replay', str(tmp_path / 'absent.mcap')]) == 2
    assert 'absent.mcap' in capsys.readouterr().err


def test_cli_log_info_reports_rates_and_gaps(tmp_path, capsys):
    full, cut = _damaged_session(tmp_path)
    assert main(['--json', 'log', 'info', str(full)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info['topics']['/imu/data_raw']['rate_hz'] == pytest.approx(400)
    assert info['topics']['/gps/fix']['gaps'] == 1
    assert info['topics']['/gps/fix']['longest_gap_s'] == pytest.approx(30.1, abs=0.01)
    assert info['duration_s'] == pytest.approx(90, abs=0.01)
    assert info['damage'] is None
    assert main(['log', 'info', str(cut)]) == 0
    assert 'DAMAGED' in capsys.readouterr().out
