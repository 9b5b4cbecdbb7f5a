"""Sweep grids, parameter names, overrides through validation, cache keys (no laps run)."""

import dataclasses
import json

import pytest

from motorace.config import as_dict, build
from motorace.errors import ConfigError
from motorace.io.params import load_vehicle
from motorace.model.cooling import duct_cd_a_m2
from motorace.model.vehicle import Vehicle
from motorace.resources import params_dir
from motorace.sweep.cache import PointCache, code_version, digest
from motorace.sweep.grid import expand, load_study, make_axis, parse_assignment, parse_values
from motorace.sweep.overrides import RunOptions, apply_overrides, build_point, resolve_key


@pytest.fixture(scope='module')
def tt():
    return load_vehicle('tt2018')


def test_range_spec_includes_both_ends_and_keeps_integers():
    assert parse_values('300:400:11', 'cli', 'mass_kg') == tuple(range(300, 401, 10))
    assert parse_values('0.30:0.36:3', 'cli', 'cd_a_m2') == (0.3, 0.33, 0.36)
    assert parse_values({'from': 165, 'to': 205, 'points': 3}, 'f', 'turns') == (165, 185, 205)
    assert parse_values('1:2:1', 'cli', 'x') == (1,)


def test_list_and_scalar_specs_are_yaml_scalars():
    assert parse_values('0.30, 0.335,0.36', 'cli', 'cd_a_m2') == (0.3, 0.335, 0.36)
    assert parse_values('true', 'cli', 'duct.enabled') == (True,)
    assert parse_values([3, 4], 'f', 'cells_parallel') == (3, 4)
    assert parse_values(0.04, 'f', 'duct.height_m') == (0.04,)


@pytest.mark.parametrize(
    ('spec', 'message'),
    [
        ('1:2:0', 'must be an integer >= 1'),
        ('a:2:3', 'is not a finite number'),
        ('1:2:2.5', 'must be an integer >= 1'),
        (',', 'no values given'),
        ({'from': 1, 'to': 2}, 'exactly the keys'),
        ('[1]', 'not a single value'),
        ('[1, 2]', 'cannot read value'),
    ],
)
def test_bad_specs_name_source_and_parameter(spec, message):
    with pytest.raises(ConfigError, match=message) as err:
        parse_values(spec, 'study.yaml', 'mass_kg')
    assert str(err.value).startswith('study.yaml: mass_kg: ')


def test_assignment_needs_name_and_values():
    assert parse_assignment(' mass_kg = 300:400:3', '--vary') == ('mass_kg', '300:400:3')
    with pytest.raises(ConfigError, match='expected NAME=VALUES'):
        parse_assignment('mass_kg', '--vary')


@pytest.mark.parametrize(
    ('name', 'key'),
    [
        ('mass_kg', 'chassis.mass_kg'),
        ('cd_a_m2', 'aero.cd_a_m2'),
        ('turns', 'motor.turns'),
        ('duct.height_m', 'battery.duct.height_m'),
        ('cells_parallel', 'battery.cells_parallel'),
        ('chassis.mass_kg', 'chassis.mass_kg'),
        ('energy_kwh', 'run.energy_kwh'),
        ('strategy', 'run.strategy'),
    ],
)
def test_short_names_resolve_to_one_key(name, key):
    assert resolve_key(name, 'cli') == key


def test_ambiguous_and_unknown_names_are_errors():
    with pytest.raises(ConfigError, match='ambiguous') as err:
        resolve_key('rate_hz', '--vary')
    assert 'sensors.imu.rate_hz' in str(err.value)
    assert 'sensors.gps.rate_hz' in str(err.value)
    with pytest.raises(ConfigError, match=r"did you mean 'chassis\.mass_kg'"):
        resolve_key('mass_kgg', '--vary')


def test_axis_values_take_the_declared_type():
    mass = make_axis('mass_kg', '300:400:3', 'cli')
    assert mass.key == 'chassis.mass_kg'
    assert mass.values == (300.0, 350.0, 400.0)
    assert all(type(v) is float for v in mass.values)
    turns = make_axis('turns', '165.0,205.0', 'cli')
    assert turns.values == (165, 205)
    assert all(type(v) is int for v in turns.values)
    with pytest.raises(ConfigError, match='repeated values'):
        make_axis('mass_kg', '300,300.0', 'cli')


def test_expand_is_the_cartesian_product_last_axis_fastest():
    mass = make_axis('mass_kg', '300:400:3', 'cli')
    cd = make_axis('cd_a_m2', '0.30,0.335,0.36', 'cli')
    points = expand([mass, cd], [('battery.duct.enabled', True)])
    assert len(points) == 9
    assert [p.index for p in points] == list(range(9))
    assert points[1].as_dict() == {
        'chassis.mass_kg': 300.0,
        'aero.cd_a_m2': 0.335,
        'battery.duct.enabled': True,
    }
    assert points[5].label == 'mass_kg=350.0, cd_a_m2=0.36'
    with pytest.raises(ConfigError, match='set more than once'):
        expand([mass, make_axis('chassis.mass_kg', '1,2', 'cli')])


def test_overrides_rebuild_through_validation(tt):
    data = as_dict(tt)
    assert build(Vehicle, data, 'x') == tt  # the plain form round-trips exactly
    values = {'chassis.mass_kg': 300.0, 'motor.turns': 205, 'run.energy_kwh': 20.0}
    vehicle_data, run_data = apply_overrides(data, values)
    assert data['chassis']['mass_kg'] == 380.0  # base untouched
    vehicle, options = build_point(vehicle_data, run_data, RunOptions(), 'tt2018.yaml [p]')
    assert vehicle.chassis.mass_kg == 300.0
    assert vehicle.motor.turns == 205
    assert vehicle.aero.cd_a_m2 == tt.aero.cd_a_m2  # no duct fitted: no drag added
    assert options.energy_kwh == 20.0
    assert dataclasses.replace(vehicle, chassis=tt.chassis, motor=tt.motor) == tt


def test_impossible_vehicle_is_the_config_error_of_a_bad_file(tt):
    vehicle_data, run_data = apply_overrides(as_dict(tt), {'chassis.mass_kg': -3.0})
    with pytest.raises(ConfigError) as err:
        build_point(vehicle_data, run_data, RunOptions(), 'tt2018.yaml [mass_kg=-3.0]')
    assert str(err.value) == (
        'tt2018.yaml [mass_kg=-3.0]: chassis.mass_kg: -3.0 is out of range (must be > 0.0)'
    )
    vehicle_data, run_data = apply_overrides(as_dict(tt), {'motor.turns': 185.5})
    with pytest.raises(ConfigError, match=r'motor\.turns: expected an integer, got 185\.5'):
        build_point(vehicle_data, run_data, RunOptions(), 'p')
    vehicle_data, run_data = apply_overrides(as_dict(tt), {'run.initial_soc': 1.5})
    with pytest.raises(ConfigError, match=r'run.initial_soc: 1.5 is out of range \(must be <='):
        build_point(vehicle_data, run_data, RunOptions(), 'p')


def test_fitted_duct_adds_its_drag_area(tt):
    values = {'battery.duct.enabled': True, 'battery.duct.height_m': 0.06}
    vehicle, _ = build_point(*apply_overrides(as_dict(tt), values), RunOptions(), 'p')
    duct = dataclasses.replace(tt.battery.duct, enabled=True, height_m=0.06)
    # f L / D_h · A · channels with the thesis' 40x6 mm geometry scaled to 60 mm
    assert duct_cd_a_m2(duct) > 0.0
    assert vehicle.aero.cd_a_m2 == tt.aero.cd_a_m2 + duct_cd_a_m2(duct)


def test_digest_is_canonical_and_exact():
    a = digest({'x': 0.1, 'y': [1, 2]})
    assert a == digest({'y': (1, 2), 'x': 0.1})
    assert a != digest({'x': 0.1 + 2**-56, 'y': [1, 2]})  # one ulp changes the key
    assert len(a) == 64
    assert code_version() == code_version()
    assert code_version().startswith('0.1.0+')


def test_point_cache_round_trip_and_bad_files(tmp_path):
    cache = PointCache(tmp_path / 'c')
    assert cache.get('ab' * 32) is None
    record = {'value': {'lap_time_s': 109.37506254782849}, 'error': None, 'runtime_s': 0.5}
    cache.put('ab' * 32, record)
    assert cache.get('ab' * 32) == {**record, 'key': 'ab' * 32}
    assert len(cache) == 1
    assert not list((tmp_path / 'c').rglob('.tmp-*'))
    (cache.path('ab' * 32).parent / '.tmp-x1y2.part').write_text('{"val')  # a killed put
    assert len(cache) == 1  # what a rerun can use
    cache.path('cd' * 32).parent.mkdir(parents=True)
    cache.path('cd' * 32).write_text('{"value": ')  # torn file: recomputed, not trusted
    assert cache.get('cd' * 32) is None
    cache.path('ef' * 32).parent.mkdir(parents=True)
    cache.path('ef' * 32).write_text(json.dumps({**record, 'key': 'other'}))
    assert cache.get('ef' * 32) is None


def test_shipped_studies_load():
    studies = sorted((params_dir() / 'studies').glob('*.yaml'))
    assert len(studies) >= 2
    iom = load_study(params_dir() / 'studies' / 'tt2018_mass_drag.yaml')
    assert iom.n_points == 33
    assert iom.options.strategy == 'temperature'
    assert [a.key for a in iom.axes] == ['chassis.mass_kg', 'aero.cd_a_m2']
    duct = load_study(params_dir() / 'studies' / 'tt2018_duct_cells.yaml')
    assert duct.fixed == (('battery.duct.enabled', True),)


@pytest.mark.parametrize(
    ('text', 'where'),
    [
        ('vehicle: tt2018\ntrack: assen\nvary: {mass_kg: [1, 2]}\nspeed: 3\n', 'speed'),
        ('vehicle: tt2018\ntrack: assen\n', 'vary'),
        (
            'vehicle: tt2018\ntrack: assen\nvary: {mass_kg: [1]}\noptions: {strategy: fastest}\n',
            'options.strategy',
        ),
        ('vehicle: tt2018\ntrack: assen\nvary: {masss_kg: [1, 2]}\n', 'masss_kg'),
        ('vehicle: tt2018\ntrack: assen\nvary: {mass_kg: [1]}\nstep_m: 0.1\n', 'step_m'),
    ],
)
def test_bad_study_files_name_file_and_key(tmp_path, text, where):
    path = tmp_path / 'study.yaml'
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_study(path)
    assert str(err.value).startswith(f'{path}: {where}: ')


def test_command_line_overrides_the_study_file():
    from motorace.cli import build_parser
    from motorace.commands.sweep import study_from_args

    path = params_dir() / 'studies' / 'tt2018_mass_drag.yaml'
    argv = ['sweep', '--study', str(path), '--track', 'assen', '--vary', 'mass_kg=300,350']
    argv += ['--vary', 'turns=165,205', '--set', 'duct.enabled=true', '--energy-kwh', '20']
    study = study_from_args(build_parser().parse_args(argv))
    assert (study.vehicle, study.track) == ('tt2018', 'assen')
    assert [(a.key, a.values) for a in study.axes] == [
        ('aero.cd_a_m2', (0.3, 0.335, 0.36)),
        ('chassis.mass_kg', (300.0, 350.0)),
        ('motor.turns', (165, 205)),
    ]
    assert study.fixed == (('battery.duct.enabled', True),)
    assert (study.options.strategy, study.options.energy_kwh) == ('temperature', 20.0)
    assert study.n_points == 12
