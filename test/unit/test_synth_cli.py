"""``motorace synth``: effect list, log and truth files, one-line user errors."""

import json

from motorace.cli import main
from motorace.io import bags
from motorace.model.effects import EFFECTS


def test_list_effects_json(capsys):
    assert main(['--json', 'synth', '--list-effects']) == 0
    rows = json.loads(capsys.readouterr().out)['effects']
    assert [r['name'] for r in rows] == list(EFFECTS)
    assert {r['name']: r['unit'] for r in rows}['headwind_mps'] == 'm/s'


def test_list_effects_text(capsys):
    assert main(['synth', '--list-effects']) == 0
    out = capsys.readouterr().out
    assert 'battery_hysteresis' in out
    assert '0.03' in out


def test_user_errors_exit_2(capsys, tmp_path):
    out = str(tmp_path / 'x.mcap')
    assert main(['synth', '--track', 'assen', '--out', out, '--effect', 'grip=0.9']) == 2
    assert 'unknown effect' in capsys.readouterr().err
    assert main(['synth', '--track', 'assen', '--out', out, '--effect', 'aero_drag=9']) == 2
    assert 'documented range' in capsys.readouterr().err
    assert main(['synth', '--out', out]) == 2
    assert '--track' in capsys.readouterr().err
    assert main(['synth', '--track', 'nowhere', '--out', out]) == 2
    assert not (tmp_path / 'x.mcap').exists()


def test_synth_writes_log_and_truth(capsys, tmp_path):
    out, truth = tmp_path / 'log.mcap', tmp_path / 'truth.json'
    args = ['--track', 'assen', '--seed', '3', '--out', str(out), '--truth', str(truth)]
    assert main(['--json', 'synth', *args, '--effect', 'battery_resistance=1.5']) == 0
    result = json.loads(capsys.readouterr().out)
    assert result['effects'] == {'battery_resistance': 1.5}
    with bags.BagReader(out) as reader:
        assert reader.missing(bags.INPUT_TOPICS) == []
    assert 'roll_rad' in json.loads(truth.read_text())['truth']
    assert main(['synth', *args]) == 2  # exists already
    assert 'exists' in capsys.readouterr().err
