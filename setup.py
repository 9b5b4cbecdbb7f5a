"""ament_python / setuptools build of motorace (see README: venv and colcon installs)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'motorace'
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


def _data_files():
    files = [
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/launch', sorted(glob('launch/*.launch.py'))),
    ]
    shipped = [*glob('params/**/*.yaml', recursive=True), *glob('params/**/*.dbc', recursive=True)]
    for sub in sorted({p.rsplit('/', 1)[0] for p in shipped}):
        files.append((f'share/{PACKAGE}/{sub}', sorted(p for p in shipped if p.rsplit('/', 1)[0] == sub)))
    return files


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=[PACKAGE, f'{PACKAGE}.*']),
    package_data={PACKAGE: ['data/**/*', 'dashboard/static/*']},
    include_package_data=True,
    data_files=_data_files(),
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='motorace developers',
    maintainer_email='motorace@example.com',
    description='Electric race-motorcycle lap simulation and deployment planning for ROS 2',
    license='MIT',
    python_requires='>=3.11',
    entry_points={
        'console_scripts': [f'{PACKAGE} = {PACKAGE}.cli:main']
        + [f'{node} = {PACKAGE}.nodes.{node}:main' for node in NODES],
    },
)
