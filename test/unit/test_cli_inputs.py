"""User errors are one line and exit 2: option ranges, YAML files, tracks; --json anywhere."""

import argparse
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motorace.cli import main
from motorace.commands._args import integer, number
from motorace.config import MAX_YAML_BYTES, read_yaml
from motorace.errors import ConfigError
from motorace.io.tracks import load_track, read_json_trace, resolve_track
from motorace.model.track import process_track


def _one_line_exit_2(capsys, argv, *needles):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1, err
    assert err.startswith('motorace: error: ')
    assert 'Traceback' not in err
    for needle in needles:
        assert needle in err
    return err


@pytest.mark.parametrize(
    ('argv', 'needles'),
    [
        (['envelope', '--vehicle', 'tt2018', '--speed-mps', '1e9'], ('--speed-mps', '1e+09')),
        (['envelope', '--vehicle', 'tt2018', '--speed-mps', 'nan'], ("'nan'", 'finite')),
        (['envelope', '--vehicle', 'tt2018', '--points', '1'], ('--points', '>= 2')),
        (['simulate', '--vehicle', 'tt2018', '--track', 'assen', '--soc', '1.5'], ('--soc',)),
        (['simulate', '--vehicle', 'tt2018', '--track', 'assen', '--laps', '0'], ('--laps',)),
        (['simulate', '--vehicle', 'tt2018', '--track', 'assen', '--wind', '-3'], ('--wind',)),
        (['simulate', '--vehicle', 'tt2018', '--track', 'assen', '--step', '0.1'], ('--step',)),
        (['plan', '--vehicle', 'tt2018', '--track', 'assen', '--samples', '2'], ('--samples',)),
        (['plan', '--vehicle', 'tt2018', '--track', 'assen', '--energy-kwh', '0'], ('> 0',)),
        (['powertrain', '--vehicle', 'tt2018', '--vdc-v', 'inf'], ('--vdc-v', 'finite')),
        (['powertrain', '--vehicle', 'tt2018', '--winding-c', '-300'], ('--winding-c',)),
        (['synth', '--track', 'assen', '--out', 'x.mcap', '--seed', '-1'], ('--seed',)),
        (['replay', 'x.mcap', '--window', '0'], ('--window',)),
        (['dashboard', '--port', '70000'], ('--port', '65535')),
        (['stability', '--vehicle', 'tt2018', '--max-speed', '1e6'], ('--max-speed',)),
        (['squat', '--vehicle', 'tt2018', '--travel', '-1'], ('--travel',)),
        (['diagnose', '--log', 'x.mcap', '--fit-fraction', '1'], ('--fit-fraction', '< 1')),
        (['battery', 'simulate', '--cycle', 'c.csv', '--h0', '2'], ('battery simulate',)),
        (['rehearse', '--rate', '0'], ('--rate',)),
        (['sweep', '--vehicle', 'tt2018', '--track', 'assen', '--workers', '0'], ('--workers',)),
        (['track', 'info', '--track', 'assen', '--lap', '-1'], ('track info', '--lap')),
    ],
)
def test_out_of_range_options_are_one_line_exit_2(capsys, argv, needles):
    _one_line_exit_2(capsys, argv, *needles)


def test_number_and_integer_types():
    speed = number(ge=0.0, le=150.0)
    assert speed('75') == 75.0
    assert speed('0') == 0.0
    for bad, why in (('150.5', '<= 150'), ('-0.1', '>= 0'), ('1e400', 'finite'), ('x', 'not')):
        with pytest.raises(argparse.ArgumentTypeError, match=why):
            speed(bad)
    with pytest.raises(argparse.ArgumentTypeError, match='must be > 0'):
        number(gt=0.0)('0')
    assert integer(ge=1)('3') == 3
    with pytest.raises(argparse.ArgumentTypeError, match='not an integer'):
        integer(ge=1)('2.5')


def test_json_after_the_subcommand(capsys):
    assert main(['params', 'show', '--vehicle', 'tt2018', '--json']) == 0
    assert json.loads(capsys.readouterr().out)['vehicle']['chassis']['mass_kg'] == 380.0
    assert main(['track', 'info', '--track', 'assen', '--json']) == 0
    assert json.loads(capsys.readouterr().out)['length_m'] == pytest.approx(4488.7, abs=0.1)
    assert main(['--json', 'track', 'info', '--track', 'assen']) == 0
    json.loads(capsys.readouterr().out)
    assert main(['track', 'info', '--track', 'assen']) == 0
    assert capsys.readouterr().out.startswith('name: TT Assen')


def test_powertrain_defaults_to_the_rated_633_v(capsys):
    assert main(['--json', 'powertrain', '--vehicle', 'tt2018']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['v_dc_v'] == 633.0
    assert out['v_dc_source'] == 'rated pack nominal: 171 S × 3.702 V'
    assert out['peak_wheel_power_kw'] == pytest.approx(170.5, abs=0.1)  # the README's
    assert out['fw_knee_rpm'] == pytest.approx(7040, abs=1)


@pytest.mark.parametrize(
    ('content', 'needle'),
    [
        (b'name: t\xe9st\n', 'not UTF-8 text (byte 0xe9 at offset 7)'),
        (b'\x7fELF\x02\x01\x01\x00\x00\x00\xff\xfe', 'not UTF-8 text (byte 0xff at offset 10)'),
        (b'a: b\x00c\n', 'invalid YAML: unacceptable character #x0000'),
        (b'a: [1, 2\n', 'invalid YAML at line 2'),
        (b'a: 2020-13-45\n', 'invalid YAML: month must be in 1..12'),
    ],
)
def test_bad_yaml_files_are_one_line_everywhere(tmp_path, capsys, content, needle):
    path = tmp_path / 'bad.yaml'
    path.write_bytes(content)
    _one_line_exit_2(capsys, ['params', 'show', '--vehicle', str(path)], str(path), needle)
    argv = ['simulate', '--vehicle', 'tt2018', '--track', 'assen', '--torque-limits', str(path)]
    _one_line_exit_2(capsys, argv, needle)
    _one_line_exit_2(capsys, ['sweep', '--study', str(path)], needle)


def test_an_oversized_yaml_is_refused_before_parsing(tmp_path, capsys):
    path = tmp_path / 'big.yaml'
    with path.open('wb') as fh:  # sparse: MAX + 1 bytes that would be slow to parse
        fh.truncate(MAX_YAML_BYTES + 1)
    with pytest.raises(ConfigError, match=r'5.0 MiB is too large \(limit 5 MiB\)'):
        read_yaml(path)
    _one_line_exit_2(capsys, ['params', 'show', '--vehicle', str(path)], 'too large')


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.one_of(st.binary(max_size=200), st.text(max_size=200).map(str.encode)))
def test_read_yaml_of_any_bytes_returns_or_raises_one_line(tmp_path_factory, data):
    path = tmp_path_factory.mktemp('y') / 'f.yaml'
    path.write_bytes(data)
    message = ''
    try:
        read_yaml(path)
    except ConfigError as exc:
        message = str(exc)
    assert '\n' not in message
    assert not message or message.startswith(f'{path}: ')


def test_a_track_logged_in_pairs_is_repaired_and_reported(tmp_path):
    """A 1 Hz GPS logged at twice its rate: every point twice (Assen, closing point too)."""
    src = resolve_track('assen')
    data = json.loads(src.read_text(encoding='utf-8'))
    data['pts'] = [p for p in data['pts'] for _ in range(2)]
    doubled = tmp_path / 'pairs.json'
    doubled.write_text(json.dumps(data), encoding='utf-8')
    original = load_track('assen')
    track = process_track(read_json_trace(doubled))
    assert track.closed
    assert track.length_m == pytest.approx(original.length_m, abs=0.05)
    np.testing.assert_allclose(track.curvature_1pm, original.curvature_1pm, atol=1e-9)
    n = len(json.loads(src.read_text(encoding='utf-8'))['pts'])
    assert track.repairs[0] == (
        f'dropped {n} repeated consecutive points (zero-length segments): the logger '
        'repeats its fixes, e.g. a 1 Hz GPS logged at 10 Hz'
    )
    assert 'dropped the repeated closing point (last point = first point)' in track.repairs
