"""``log import --format can``: candump/ASC/BLF logs through the DBC give the eMoto samples."""

import json
from pathlib import Path

import can
import pytest
from can_frames import emoto_frames, write_candump

from motorace.cli import main
from motorace.errors import ConfigError, DataError
from motorace.io import bags, canlog
from motorace.io.canmap import load_mapping
from motorace.resources import data_dir, params_dir

EXCERPT = Path(__file__).resolve().parents[1] / 'data' / 'emoto' / 'kiro_4_excerpt.txt'
KIRO_4 = data_dir() / 'emoto' / 'kiro_4.txt'
CAN_TOPICS = ('/battery/measured', '/motor/state', '/emoto/controller', '/emoto/bms')


def _import(tmp_path, capsys, name, *args):
    out = tmp_path / f'{name}.mcap'
    assert main(['--json', 'log', 'import', *args, '--out', str(out)]) == 0
    report = json.loads(capsys.readouterr().out)
    with bags.BagReader(out) as reader:
        raw = {t: [] for t in reader.topics}
        for m in reader.raw_messages():
            raw[m.topic].append((m.log_time_ns, m.data))
    return report, raw


def _same_as_emoto(tmp_path, capsys, text_log):
    log = write_candump(emoto_frames(text_log), tmp_path / 'bike.log')
    emoto_report, emoto = _import(tmp_path, capsys, 'emoto', str(text_log), '--format', 'emoto')
    report, from_can = _import(
        tmp_path,
        capsys,
        'can',
        str(log),
        '--format',
        'can',
        '--map',
        'emoto',
        '--dbc',
        str(params_dir() / 'can' / 'emoto.dbc'),
    )
    assert set(from_can) == set(CAN_TOPICS)
    for topic in CAN_TOPICS:  # every sample, its stamp and CDR bytes: bit for bit
        assert from_can[topic] == emoto[topic], topic
    assert report['written'] == {t: emoto_report['written'][t] for t in CAN_TOPICS}
    # the same frames rejected for the same reasons (id 128 is unknown to the DBC)
    assert report['rejected_values'] == emoto_report['rejected_values']
    legacy = dict(emoto_report['rejected'])
    assert report['rejected'].pop('unknown_id') == legacy.pop('undecoded_id_128')
    for text_only in ('duplicate_line', 'gps_garbled', 'gps_no_fix', 'malformed'):
        legacy.pop(text_only, None)
    assert report['rejected'] == legacy
    return report


def test_candump_of_the_excerpt_gives_the_emoto_samples(tmp_path, capsys):
    report = _same_as_emoto(tmp_path, capsys, EXCERPT)
    assert report['kept']['CTRL_DC'] == report['written']['/battery/measured'] > 100


@pytest.mark.slow
def test_candump_of_kiro_4_gives_the_emoto_samples(tmp_path, capsys):
    report = _same_as_emoto(tmp_path, capsys, KIRO_4)
    assert report['written']['/battery/measured'] == 3846
    assert report['frames'] == 30769


@pytest.mark.parametrize('suffix', ['.asc', '.blf'])
def test_vector_logs_decode_like_candump(tmp_path, suffix):
    frames = emoto_frames(EXCERPT)
    frames = [(t - frames[0][0], cid, data) for t, cid, data in frames]  # ASC: from 0 s
    mapping = load_mapping('emoto')
    reference = canlog.read_can(write_candump(frames, tmp_path / 'ref.log'), mapping)
    path = tmp_path / f'bike{suffix}'
    with can.Logger(str(path)) as writer:
        for t_ms, cid, data in frames:
            msg = can.Message(
                timestamp=t_ms / 1000, arbitration_id=cid, data=data, is_extended_id=False
            )
            writer.on_message_received(msg)
    result = canlog.read_can(path, mapping)
    assert result.frames == len(frames)
    assert result.kept == reference.kept
    assert [bags.serialized(*m) for m in result.messages] == [
        bags.serialized(*m) for m in reference.messages
    ]


def test_bad_logs_are_one_line_errors(tmp_path, capsys):
    junk = tmp_path / 'junk.log'
    junk.write_text('(0.1) can0 14#00\nnot a candump line at all\n')
    with pytest.raises(DataError, match=r'junk\.log: .*after 1 frames'):
        canlog.read_frames(junk)
    with pytest.raises(DataError, match=r'not a CAN log'):
        canlog.read_frames(tmp_path / 'x.mf4')
    other = write_candump([(1, 0x700, bytes(8))], tmp_path / 'other.log')
    with pytest.raises(DataError, match=r'no sample decoded .*unknown_id.*right DBC'):
        canlog.read_can(other, load_mapping('emoto'))
    with pytest.raises(ConfigError, match=r'not a valid DBC'):
        load_mapping('emoto', dbc=junk)
    out = tmp_path / 'x.mcap'
    assert main(['log', 'import', str(other), '--format', 'can', '--out', str(out)]) == 2
    assert '--map' in capsys.readouterr().err
    args = ['log', 'import', str(other), '--format', 'emoto', '--dbc', 'x.dbc', '--out', str(out)]
    assert main(args) == 2
    assert '--dbc is only for --format can' in capsys.readouterr().err
