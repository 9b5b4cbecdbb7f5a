import json
import subprocess
import sys

from motorace import __version__
from motorace.cli import main


def test_version_and_help(capsys):
    assert main(['--version']) == 0
    assert __version__ in capsys.readouterr().out
    assert main(['--help']) == 0
    assert 'params' in capsys.readouterr().out


def test_params_show_json_is_si(capsys):
    assert main(['--json', 'params', 'show', '--vehicle', 'tt2018']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['vehicle']['chassis']['mass_kg'] == 380.0
    assert out['vehicle']['battery']['r_dc_ohm'] == 0.03
    assert out['descriptions']['chassis']['mass_kg'] == 'mass with rider'


def test_params_show_text(capsys):
    assert main(['params', 'show', '--vehicle', 'pphic2019']) == 0
    assert 'chassis.mass_kg = 305.5  # mass with rider' in capsys.readouterr().out


def test_bad_input_exits_2_with_one_line(tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: x\n')
    assert main(['params', 'show', '--vehicle', str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count('\n') == 0
    assert str(bad) in err
    assert 'Traceback' not in err


def test_console_script_and_module_entry_points():
    exe = [sys.executable, '-m', 'motorace', '--version']
    done = subprocess.run(exe, capture_output=True, text=True, check=False)
    assert done.returncode == 0
    assert done.stdout.strip() == f'motorace {__version__}'
    done = subprocess.run(
        [sys.executable, '-m', 'motorace', 'params', 'show', '--vehicle', 'nope'],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 2
    assert 'nope' in done.stderr
    assert 'Traceback' not in done.stderr


def test_building_the_parser_imports_no_numpy():
    """Every subcommand keeps heavy imports inside run(): `motorace --help` stays fast."""
    code = (
        'import sys\nfrom motorace.cli import build_parser\nbuild_parser()\n'
        "print(sorted(m for m in ('numpy', 'scipy', 'matplotlib', 'rclpy') if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == '[]'
