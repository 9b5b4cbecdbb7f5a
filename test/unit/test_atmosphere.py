"""Race-day conditions: the ISA barometric formula and the air along the lap."""

import dataclasses
import math

import numpy as np
import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st
from scipy import optimize
from test_lapsim import make_track

from motorace.config import as_dict
from motorace.errors import ConfigError
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.atmosphere import (
    Conditions,
    air_along,
    air_density_kgpm3,
    isa_pressure_pa,
    isa_temperature_k,
    load_conditions,
)
from motorace.model.cooling import duct_conductance_wpk
from motorace.model.lapsim import LapOptions, LapSimulator
from motorace.model.tyre import load_tyre_coefficients

# Standard atmosphere table by geopotential altitude (ISO 2533, U.S. Standard Atmosphere 1976):
# altitude m -> (T K, p Pa, rho kg/m³)
ISA_TABLE = {
    0.0: (288.15, 101_325.0, 1.2250),
    1000.0: (281.65, 89_874.6, 1.1117),
    2000.0: (275.15, 79_495.2, 1.0066),
    3000.0: (268.65, 70_108.5, 0.90913),
    4000.0: (262.15, 61_640.2, 0.81913),
    5000.0: (255.65, 54_019.9, 0.73612),
}


@pytest.mark.parametrize('altitude_m', sorted(ISA_TABLE))
def test_barometric_formula_matches_the_isa_table(altitude_m):
    t_k, p_pa, rho = ISA_TABLE[altitude_m]
    assert isa_temperature_k(altitude_m) == pytest.approx(t_k, abs=1e-9)
    assert isa_pressure_pa(altitude_m) == pytest.approx(p_pa, rel=2e-5)
    assert air_density_kgpm3(isa_pressure_pa(altitude_m), t_k) == pytest.approx(rho, rel=2e-4)


def test_air_along_a_course_from_the_start_line():
    z = np.array([2862.0, 3500.0, 4302.0])  # Pikes Peak start, middle, summit
    air = air_along(Conditions(altitude_m=2862.0), z, 1.2)
    expected = [air_density_kgpm3(isa_pressure_pa(h), isa_temperature_k(h)) for h in z]
    np.testing.assert_allclose(air.density_kgpm3, expected, rtol=1e-12)
    assert air.density_kgpm3[0] == pytest.approx(0.922, abs=2e-3)
    assert air.density_kgpm3[-1] == pytest.approx(0.790, abs=5e-3)
    # a warm day at the same start pressure: thinner air, the same lapse rate
    warm = air_along(Conditions(altitude_m=2862.0, air_temp_c=20.0), z, 1.2)
    np.testing.assert_allclose(warm.temperature_c - air.temperature_c, 20.0 + 3.603, atol=1e-9)
    assert np.all(warm.density_kgpm3 < air.density_kgpm3)
    # a flat course file at a given altitude; nothing given: the vehicle's density, 25 °C
    flat = air_along(Conditions(altitude_m=3000.0), np.zeros(3), 1.2)
    np.testing.assert_allclose(flat.density_kgpm3, ISA_TABLE[3000.0][2], rtol=2e-4)
    none = air_along(Conditions(), z, 1.2)
    assert np.all(none.density_kgpm3 == 1.2)
    assert np.all(none.temperature_c == 25.0)


@given(st.floats(0.0, 30.0), st.floats(-360.0, 360.0), st.floats(0.0, 30.0), st.floats(-360, 360))
def test_winds_add_as_vectors(speed_a, from_a, speed_b, from_b):
    both = Conditions(wind_mps=speed_a, wind_from_deg=from_a).with_wind(speed_b, from_b)

    def vec(speed, deg):
        return np.array([math.sin(math.radians(deg)), math.cos(math.radians(deg))]) * speed

    total = vec(both.wind_mps, both.wind_from_deg)
    np.testing.assert_allclose(total, vec(speed_a, from_a) + vec(speed_b, from_b), atol=1e-9)


def test_conditions_reject_impossible_values_naming_the_key(tmp_path):
    with pytest.raises(ConfigError, match='pressure_pa'):
        Conditions(pressure_pa=1013.0)
    with pytest.raises(ConfigError, match='air_temp_c'):
        Conditions(air_temp_c=math.nan)
    path = tmp_path / 'day.yaml'
    path.write_text('air_temp_c: 12\naltitude_m: 2862\nwind_mps: 3\n')
    assert load_conditions(path) == Conditions(air_temp_c=12.0, altitude_m=2862.0, wind_mps=3.0)
    path.write_text('air_temp: 12\n')
    with pytest.raises(ConfigError, match=r'day.yaml: air_temp: unknown key'):
        load_conditions(path)


def test_thin_air_cools_the_duct_less():
    duct = load_vehicle('tt2018').battery.duct
    duct = dataclasses.replace(duct, enabled=True)
    sea, high = duct_conductance_wpk(duct, 40.0, 1.177), duct_conductance_wpk(duct, 40.0, 0.8)
    assert duct_conductance_wpk(duct, 40.0) == pytest.approx(sea, rel=1e-12)
    # turbulent Gnielinski: Nu ∝ Re^0.8 − 100, Re ∝ ρ
    re_sea = 40.0 * duct.speed_ratio * 2 * duct.width_m * duct.height_m
    re_sea /= (duct.width_m + duct.height_m) * 1.59e-5
    ratio = ((re_sea * 0.8 / 1.177) ** 0.8 - 100.0) / (re_sea**0.8 - 100.0)
    assert high / sea == pytest.approx(ratio, rel=1e-9)


@pytest.fixture(scope='module')
def drag_only_bike(tmp_path_factory):
    """tt2018 on tyres without rolling resistance: drag is the only resistance."""
    tt = load_vehicle('tt2018')
    folder = tmp_path_factory.mktemp('tyres')
    paths = []
    for axle, name in (('front', tt.tyres.front_set), ('rear', tt.tyres.rear_set)):
        coeffs = as_dict(load_tyre_coefficients(name))
        coeffs.update(q_sy1=0.0, q_sy2=0.0, q_sy3=0.0, q_sy4=0.0)
        path = folder / f'{axle}.yaml'
        path.write_text(yaml.safe_dump(coeffs))
        paths.append(str(path))
    tyres = dataclasses.replace(tt.tyres, front_set=paths[0], rear_set=paths[1])
    return dataclasses.replace(tt, tyres=tyres)


def _power_capped_terminal_speed(sim, track, conditions, power_w):
    """Terminal speed on a straight where the wheel power is capped at ``power_w``.

    At the terminal speed a power cap is a constant torque cap: the cap whose terminal
    wheel power (force × speed, force = drag there) is ``power_w`` is found by root finding.
    """

    def terminal(cap_nm):
        opts = LapOptions(
            mode='fast', torque_limit_nm=cap_nm, start_speed_mps=30.0, conditions=conditions
        )
        res = sim.simulate(track, opts)
        return float(res.v_mps[-1]), float(res.drive_force_n[-2])

    def excess(cap_nm):
        v, force = terminal(cap_nm)
        return force * v - power_w

    cap = optimize.brentq(excess, 5.0, 150.0, xtol=1e-6)
    return terminal(cap)[0]


def test_terminal_speed_under_a_power_cap_scales_as_density_to_the_minus_third(drag_only_bike):
    sim = LapSimulator(drag_only_bike)
    track = make_track(np.zeros(1601), 5.0, closed=False)  # flat, heading north
    cda = drag_only_bike.aero.cd_a_m2 + drag_only_bike.aero.winglet_cd_a_m2
    power_w = 25e3
    speeds = {}
    for altitude in (0.0, 3000.0):
        rho = ISA_TABLE[altitude][2]  # from the table, not the model
        speeds[altitude] = _power_capped_terminal_speed(
            sim, track, Conditions(altitude_m=altitude), power_w
        )
        assert speeds[altitude] == pytest.approx((2 * power_w / (rho * cda)) ** (1 / 3), rel=2e-3)
    ratio = (ISA_TABLE[3000.0][2] / ISA_TABLE[0.0][2]) ** (-1.0 / 3.0)
    assert speeds[3000.0] / speeds[0.0] == pytest.approx(ratio, rel=1e-3)


def test_no_conditions_leave_the_lap_unchanged_and_a_standard_day_is_close():
    tt, track = load_vehicle('tt2018'), load_track('isle_of_man_tt')
    sim = LapSimulator(tt)
    before = sim.simulate(track, LapOptions(mode='fast'))
    same = sim.simulate(track, LapOptions(mode='fast', conditions=Conditions()))
    assert same.lap_time_s == before.lap_time_s
    standard = sim.simulate(track, LapOptions(mode='fast', conditions=Conditions(altitude_m=0.0)))
    # ISA sea level: 1.225 kg/m³ (+2 % drag) and 15 °C for the pack
    assert standard.lap_time_s == pytest.approx(before.lap_time_s, rel=5e-3)
    assert standard.lap_time_s > before.lap_time_s
