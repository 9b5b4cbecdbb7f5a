import math
from pathlib import Path

import pytest
import yaml

from motorace.config import as_dict, available
from motorace.errors import ConfigError, MotoraceError
from motorace.io.params import load_vehicle
from motorace.resources import params_dir


def _write_variant(tmp_path: Path, edit) -> Path:
    data = yaml.safe_load((params_dir() / 'vehicles' / 'tt2018.yaml').read_text())
    edit(data)
    path = tmp_path / 'bike.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def test_shipped_vehicles_load_with_appendix_b_values():
    assert {'pphic2019', 'tt2018'} <= set(available('vehicles'))
    tt = load_vehicle('tt2018')
    pp = load_vehicle('pphic2019')
    assert tt.chassis.mass_kg == 380.0
    assert pp.chassis.mass_kg == 305.5
    assert tt.aero.cd_a_m2 == pytest.approx(0.335)
    assert (tt.battery.cells_series, tt.battery.cells_parallel) == (171, 4)
    assert (pp.battery.cells_series, pp.battery.cells_parallel) == (171, 2)
    assert (tt.motor.turns, pp.motor.turns) == (165, 205)
    assert (tt.driveline.motor_sprocket_teeth, pp.driveline.motor_sprocket_teeth) == (18, 17)
    # i_max ∝ 1/N (5.1)
    assert pp.motor.current_limit_a == pytest.approx(tt.motor.current_limit_a * 165 / 205, 0.01)


def test_pack_energy_from_parameters_matches_thesis():
    tt = load_vehicle('tt2018').battery
    nominal_cell_v = 633.0 / 171
    kwh = tt.cells_series * tt.cells_parallel * tt.cell_capacity_ah * nominal_cell_v / 1e3
    assert kwh == pytest.approx(25.3, rel=0.01)
    mass = tt.cells_series * tt.cells_parallel * tt.cell_mass_kg
    assert mass == pytest.approx(135.0, rel=0.01)


def test_parameters_are_frozen():
    tt = load_vehicle('tt2018')
    with pytest.raises(AttributeError):
        tt.chassis.mass_kg = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ('edit', 'key', 'words'),
    [
        (lambda d: d['chassis'].update(mass_kg=-3), 'chassis.mass_kg', 'out of range'),
        (
            lambda d: d['chassis'].update(mas_kg=d['chassis'].pop('mass_kg')),
            'chassis.mas_kg',
            "did you mean 'mass_kg'",
        ),
        (lambda d: d['aero'].pop('cd_a_m2'), 'aero.cd_a_m2', 'missing'),
        (lambda d: d['aero'].update(cd_a_m2='big'), 'aero.cd_a_m2', 'expected a number'),
        (lambda d: d['aero'].update(cd_a_m2=math.nan), 'aero.cd_a_m2', 'finite'),
        (lambda d: d['battery'].update(cells_series=171.5), 'battery.cells_series', 'integer'),
        (lambda d: d['driveline'].update(layout='front'), 'driveline.layout', 'not one of'),
        (lambda d: d['battery'].update(r0_coeffs=[1, 2]), 'battery.r0_coeffs', '8 coeff'),
        (lambda d: d['chassis'].update(l_cg_m=2.0), 'chassis.l_cg_m', 'wheelbase'),
        (lambda d: d['motor'].update(demand_torque_nm=[1.0]), 'motor.demand_torque_nm', 'as many'),
        (lambda d: d.pop('battery'), 'battery', 'missing'),
    ],
)
def test_bad_values_name_file_and_key(tmp_path, edit, key, words):
    path = _write_variant(tmp_path, edit)
    with pytest.raises(ConfigError) as info:
        load_vehicle(str(path))
    message = str(info.value)
    assert str(path) in message
    assert key in message
    assert words in message
    assert info.value.key == key
    assert isinstance(info.value, MotoraceError)


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match='file not found'):
        load_vehicle(str(tmp_path / 'missing.yaml'))
    bad = tmp_path / 'bad.yaml'
    bad.write_text('chassis: [unclosed\n')
    with pytest.raises(ConfigError, match='invalid YAML'):
        load_vehicle(str(bad))
    bad.write_text('- a list\n')
    with pytest.raises(ConfigError, match='mapping'):
        load_vehicle(str(bad))
    with pytest.raises(ConfigError, match='unknown name in params/vehicles'):
        load_vehicle('no_such_bike')


def test_as_dict_round_trip_through_yaml(tmp_path):
    tt = load_vehicle('tt2018')
    path = tmp_path / 'copy.yaml'
    path.write_text(yaml.safe_dump(as_dict(tt)))
    assert load_vehicle(str(path)) == tt
