"""`colcon build` of a workspace with motorace gives the layout `ros2 run` resolves."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
NODES = [
    'telemetry',
    'battery_estimator',
    'lap_predictor',
    'deployment_planner',
    'bag_player',
    'virtual_bike',
    'dashboard',
    'can_bridge',
]
COPY = ['package.xml', 'setup.py', 'setup.cfg', 'resource', 'motorace', 'params', 'launch']


@pytest.fixture(scope='module')
def install(tmp_path_factory) -> Path:
    ws = tmp_path_factory.mktemp('ws')
    src = ws / 'src' / 'motorace'
    src.mkdir(parents=True)
    ignore = shutil.ignore_patterns('__pycache__', '*.egg-info')
    for name in COPY:
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=ignore)
        else:
            shutil.copy2(path, src / name)
    done = subprocess.run(
        [str(BIN / 'colcon'), 'build', '--base-paths', 'src'],
        cwd=ws,
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    return ws / 'install' / 'motorace'


def _env(prefix: Path) -> dict[str, str]:
    env = dict(os.environ)
    site = next((prefix / 'lib').glob('python3*/site-packages'))
    env['AMENT_PREFIX_PATH'] = str(prefix)
    env['PYTHONPATH'] = str(site)
    return env


def test_every_executable_is_under_lib_motorace(install):
    for exe in [*NODES, 'motorace']:
        path = install / 'lib' / 'motorace' / exe
        assert path.is_file(), path
        assert os.access(path, os.X_OK)
    assert (
        install / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'motorace'
    ).is_file()
    assert (install / 'share' / 'motorace' / 'package.xml').is_file()
    assert (install / 'share' / 'motorace' / 'launch' / 'motorace.launch.py').is_file()
    assert (install / 'share' / 'motorace' / 'params' / 'vehicles' / 'tt2018.yaml').is_file()


def test_ament_index_finds_the_built_prefix(install):
    code = (
        'from ament_index_python.packages import get_package_prefix, '
        'get_package_share_directory\n'
        "print(get_package_prefix('motorace'))\n"
        "print(get_package_share_directory('motorace'))"
    )
    done = subprocess.run(
        [sys.executable, '-c', code], env=_env(install), capture_output=True, text=True, check=True
    )
    prefix, share = done.stdout.split()
    assert Path(prefix) == install
    assert Path(share) == install / 'share' / 'motorace'


def test_installed_cli_reads_params_from_share(install):
    exe = install / 'lib' / 'motorace' / 'motorace'
    done = subprocess.run(
        [str(exe), '--json', 'params', 'show', '--vehicle', 'tt2018'],
        env=_env(install),
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert str(install / 'share' / 'motorace' / 'params') in done.stdout
