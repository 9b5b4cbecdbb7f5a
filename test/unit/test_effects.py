"""Hidden-effect catalogue: each effect changes exactly what it names, in its unit."""

import dataclasses
import math

import numpy as np
import pytest

from motorace.errors import ConfigError, UsageError
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.effects import (
    EFFECTS,
    MotorThermal,
    RealBike,
    apply_effects,
    describe_effects,
    motor_torque_cap_nm,
    parse_effects,
    reference_gradient,
    wind_from_deg,
    winding_temperature_c,
)
from motorace.model.lapsim import LapSimulator
from motorace.synth.session import RideSpec, ride

ISSUE_NAMES = (
    'tyre_grip',
    'aero_drag',
    'headwind_mps',
    'battery_resistance',
    'series_resistance_ohm',
    'battery_hysteresis',
    'battery_entropic_heat',
    'motor_derate_c',
    'rolling_radius',
    'road_gradient',
    'imu_lever_arm_m',
    'gps_latency_s',
)
RIDER_NAMES = tuple(  # issue 23: the rider, after the sensor calibrations
    f'rider_{n}'
    for n in (
        'corner_utilisation',
        'slow_corner_utilisation',
        'brake_utilisation',
        'liftoff_s',
        'throttle_pickup_s',
        'warmup_utilisation',
        'fatigue_per_km',
    )
)


@pytest.fixture(scope='module')
def vehicle():
    return load_vehicle('tt2018')


@pytest.fixture(scope='module')
def assen():
    return load_track('assen')


def test_catalogue_has_every_issue_effect_with_unit_and_range():
    from motorace.model.calibration import SENSOR_RANGES

    assert tuple(EFFECTS) == ISSUE_NAMES + tuple(SENSOR_RANGES) + RIDER_NAMES
    for row in describe_effects():
        assert row['unit']
        assert row['doc']
        assert row['low'] < row['high']
        e = EFFECTS[row['name']]
        assert e.check(e.nominal) == e.nominal
        assert e.check(e.low) == e.low
        assert e.check(e.high) == e.high
    assert EFFECTS['battery_hysteresis'].nominal == 0.03  # the issue's nominal M1


def test_no_effect_is_the_vehicle_file(vehicle):
    bike = apply_effects(vehicle, {})
    assert bike.vehicle == vehicle
    assert bike.sensors == bike.params_sensors
    assert bike.headwind_mps == 0.0
    assert bike.gradient_scale == 0.0
    assert math.isinf(bike.motor_derate_c)


def test_nominal_values_change_nothing(vehicle):
    bike = apply_effects(vehicle, {e.name: e.nominal for e in EFFECTS.values()})
    assert bike.vehicle == vehicle
    assert bike.sensors == bike.params_sensors
    assert bike.cell_table == RealBike.nominal(vehicle).cell_table


def test_unknown_and_out_of_range_values_are_user_errors(vehicle):
    with pytest.raises(UsageError, match="did you mean 'tyre_grip'"):
        apply_effects(vehicle, {'tyre_grp': 0.9})
    with pytest.raises(ConfigError, match=r'--effect: aero_drag: 2.0 is out of the documented'):
        apply_effects(vehicle, {'aero_drag': 2.0})
    with pytest.raises(ConfigError):
        apply_effects(vehicle, {'tyre_grip': float('nan')})
    assert parse_effects(['tyre_grip=0.9', ' headwind_mps=4']) == {
        'tyre_grip': 0.9,
        'headwind_mps': 4.0,
    }
    for bad in (['tyre_grip'], ['tyre_grip=x'], ['=1'], ['tyre_grip=0.9', 'tyre_grip=1.0']):
        with pytest.raises(UsageError):
            parse_effects(bad)


def test_vehicle_scales(vehicle):
    bike = apply_effects(vehicle, {'tyre_grip': 0.9, 'aero_drag': 1.2, 'rolling_radius': 1.02})
    t, a = bike.vehicle.tyres, bike.vehicle.aero
    assert t.lambda_mu_y_front == pytest.approx(0.9 * vehicle.tyres.lambda_mu_y_front)
    assert t.lambda_mu_y_rear == pytest.approx(0.9 * vehicle.tyres.lambda_mu_y_rear)
    assert t.lambda_mu_x_rear == vehicle.tyres.lambda_mu_x_rear
    assert a.cd_a_m2 == pytest.approx(1.2 * vehicle.aero.cd_a_m2)
    assert t.rear_rolling_radius_m == pytest.approx(1.02 * vehicle.tyres.rear_rolling_radius_m)
    # the motor turns slower for the same road speed on a larger wheel
    rpm = LapSimulator(bike.vehicle).drive.motor_speed_rpm(np.array([50.0]))
    rpm0 = LapSimulator(vehicle).drive.motor_speed_rpm(np.array([50.0]))
    assert rpm[0] == pytest.approx(rpm0[0] / 1.02, rel=1e-6)


def test_lower_grip_lowers_corner_speeds(vehicle, assen):
    base = ride(apply_effects(vehicle, {}), assen, RideSpec(seed=3))
    slick = ride(apply_effects(vehicle, {'tyre_grip': 0.85}), assen, RideSpec(seed=3))
    assert slick.result.lap_time_s > base.result.lap_time_s + 1.0
    corners = np.abs(assen.curvature_1pm) > 0.01
    v0, v1 = base.result.v_mps[:-1][corners], slick.result.v_mps[:-1][corners]
    # v ∝ √μ at the lateral limit: about √0.85 = 0.92 at the apexes
    assert np.median(v1 / v0) == pytest.approx(math.sqrt(0.85), abs=0.03)


def test_battery_resistance_scales_r0_r1_and_heats_more(vehicle):
    k = 1.5
    bike = apply_effects(vehicle, {'battery_resistance': k})
    pack0, pack1 = RealBike.nominal(vehicle).pack(), bike.pack()
    t, ocv = np.array([10.0, 25.0, 45.0]), np.array([3.5, 3.8, 4.1])
    r0 = pack0.parameters(t, ocv)
    r1 = pack1.parameters(t, ocv)
    np.testing.assert_allclose(r1[0], k * r0[0], rtol=1e-12)  # R0
    np.testing.assert_allclose(r1[1], k * r0[1], rtol=1e-12)  # R1
    np.testing.assert_allclose(r1[2], r0[2], rtol=1e-12)  # τ1 unchanged
    state = pack0.initial_state(soc=0.9, t_cell_c=25.0)
    current = np.full(600, 200.0)
    s0 = pack0.simulate(state, current, dt_s=0.5)
    s1 = pack1.simulate(state, current, dt_s=0.5)
    assert s1.voltage_v[-1] < s0.voltage_v[-1] - 5.0  # more sag
    rise0, rise1 = s0.final.t_cell_c - 25.0, s1.final.t_cell_c - 25.0
    assert rise1 > 1.3 * rise0  # ohmic heat scales with the resistance


def test_entropic_and_hysteresis(vehicle):
    bike = apply_effects(vehicle, {'battery_entropic_heat': 2.0, 'battery_hysteresis': 0.06})
    assert bike.vehicle.battery.hysteresis_m1_v == 0.06
    p0, p1 = RealBike.nominal(vehicle).pack(), bike.pack()
    soc = np.linspace(0.1, 0.9, 5)
    np.testing.assert_allclose(p1.docv_dt(soc), 2.0 * p0.docv_dt(soc))
    state = p0.initial_state(soc=0.5)
    s0 = p0.simulate(state, np.full(100, 100.0), dt_s=1.0)
    s1 = p1.simulate(state, np.full(100, 100.0), dt_s=1.0)
    per_kelvin0 = s0.entropic_heat_w / (s0.t_cell_c + 273.15)  # −i dOCV/dT, T-free
    per_kelvin1 = s1.entropic_heat_w / (s1.t_cell_c + 273.15)
    np.testing.assert_allclose(per_kelvin1, 2.0 * per_kelvin0, rtol=1e-6)


def test_reference_gradient_closes_the_lap(assen):
    g = reference_gradient(assen)
    assert 0.02 < np.abs(g).max() < 0.04
    assert abs(np.sum(g * assen.ds_m)) < 1e-6 * assen.length_m  # elevation returns
    bike = dataclasses.replace(RealBike.nominal(load_vehicle('tt2018')), gradient_scale=1.5)
    course = bike.course(assen)
    np.testing.assert_allclose(course.gradient - assen.gradient, 1.5 * g)
    closing = course.elevation_m[-1] + course.gradient[-1] * course.ds_m[-1]
    assert closing == pytest.approx(course.elevation_m[0], abs=0.5)


def test_headwind_is_against_the_bike_at_the_start(vehicle, assen):
    bearing = math.radians(wind_from_deg(assen))
    de, dn = assen.east_m[1] - assen.east_m[-1], assen.north_m[1] - assen.north_m[-1]
    assert math.cos(math.atan2(de, dn) - bearing) == pytest.approx(1.0)
    calm = ride(apply_effects(vehicle, {}), assen, RideSpec(seed=1))
    windy = ride(apply_effects(vehicle, {'headwind_mps': 10.0}), assen, RideSpec(seed=1))
    assert windy.result.energy_kwh != calm.result.energy_kwh
    opts = apply_effects(vehicle, {'headwind_mps': 10.0}).lap_options(assen)
    assert opts['wind_mps'] == 10.0


def test_sensor_effects_leave_the_params(vehicle):
    bike = apply_effects(vehicle, {'imu_lever_arm_m': 0.1, 'gps_latency_s': 0.6})
    x, y, z = bike.params_sensors.imu.lever_arm_m
    assert bike.sensors.imu.lever_arm_m == pytest.approx((x, y, z + 0.1))
    assert bike.sensors.gps.latency_s == 0.6
    assert bike.params_sensors.gps.latency_s == EFFECTS['gps_latency_s'].nominal


def test_winding_temperature_known_answer(vehicle):
    th = MotorThermal()
    m = vehicle.motor
    torque = 150.0
    kt = 1.5 * m.pole_pairs * m.psi_e_poly_wb[-1]
    heat = 1.5 * m.stator_resistance_ohm * (torque / kt) ** 2
    t = np.arange(0.0, 1200.0, 0.5)
    temp = winding_temperature_c(vehicle, th, np.full(t.size, torque), 0.5)
    tau = th.heat_capacity_jpk / th.conductance_wpk
    expect = th.coolant_c + heat / th.conductance_wpk * (1.0 - np.exp(-t / tau))
    np.testing.assert_allclose(temp, expect, rtol=1e-9)


def test_derate_cap_law(vehicle):
    bike = dataclasses.replace(RealBike.nominal(vehicle), motor_derate_c=100.0)
    peak = max(vehicle.motor.demand_torque_nm)
    cap = motor_torque_cap_nm(vehicle, bike, np.array([90.0, 100.0, 115.0, 130.0, 200.0]))
    assert np.isinf(cap[:2]).all()
    assert cap[2] == pytest.approx(0.5 * peak)
    assert cap[3] == pytest.approx(0.2 * peak)
    assert cap[4] == pytest.approx(0.2 * peak)


def test_motor_derate_slows_the_hot_laps(vehicle, assen):
    base = ride(apply_effects(vehicle, {}), assen, RideSpec(laps=4, seed=2))
    hot = ride(apply_effects(vehicle, {'motor_derate_c': 80.0}), assen, RideSpec(laps=4, seed=2))
    over = base.winding_c > 80.0
    assert over.any()
    assert not (base.winding_c[:100] > 80.0).any()
    # torque capped where the winding is hot; laps before the threshold are unchanged
    assert base.result.lap_times_s[0] == pytest.approx(hot.result.lap_times_s[0], abs=0.05)
    assert hot.result.lap_times_s[3] > base.result.lap_times_s[3] + 0.3
    assert hot.winding_c.max() < base.winding_c.max()
    peak = max(vehicle.motor.demand_torque_nm)
    frac = np.clip(1.0 - (hot.winding_c - 80.0) / MotorThermal().derate_band_k, 0.2, 1.0)
    assert np.all(hot.result.motor_torque_nm[:-1] <= frac[:-1] * peak * 1.1 + 1.0)


def test_rider_effects_change_the_rider_only(vehicle, assen):
    effects = {'rider_brake_utilisation': 0.7, 'rider_warmup_utilisation': 0.9}
    bike = apply_effects(vehicle, effects)
    machine = dataclasses.replace(bike.vehicle, rider=vehicle.rider)
    assert machine == vehicle
    rider = bike.vehicle.rider
    assert (rider.brake_utilisation, rider.warmup_utilisation) == (0.7, 0.9)
    assert rider.warmup_distance_m == 3000.0  # the thesis' Pikes Peak warm-up distance
    assert EFFECTS['rider_liftoff_s'].kind == 'rider'
    slow = ride(bike, assen, RideSpec(seed=3)).result.lap_time_s
    nominal = ride(RealBike.nominal(vehicle), assen, RideSpec(seed=3)).result.lap_time_s
    assert slow > nominal + 1.0
