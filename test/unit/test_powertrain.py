"""Drive map: thesis figures (§10), drive limits, regen, slip, energy balance, fast map."""

import dataclasses
import math

import numpy as np
import pytest

from motorace.errors import ModelError
from motorace.io.params import load_vehicle
from motorace.model.battery import Pack
from motorace.model.powertrain import build_drive_map

V_TOP = 10500.0 / 60.0 * 2.0 * math.pi * 18.0 / 83.0 * 0.347  # road speed at 10,500 rpm


@pytest.fixture(scope='module')
def tt():
    return load_vehicle('tt2018')


@pytest.fixture(scope='module')
def drive(tt):
    return build_drive_map(tt)


def _peak_wheel_power_w(drive, v_dc):
    v = np.linspace(20.0, V_TOP - 0.1, 400)
    return float(np.max(drive.wheel_force_max(v, v_dc, demand_map=False) * v))


def test_build_is_cached_and_nominal_voltage(tt, drive):
    assert build_drive_map(tt) is drive
    assert drive.v_dc_nominal_v == pytest.approx(3.85 * 171)


def test_peak_torque_and_max_speed(drive):
    t = drive.max_torque_nm(np.array([1.0, 20.0, 40.0]), 633.0)
    assert np.all((t >= 250.0) & (t <= 262.0))  # thesis 257 N·m
    point = drive.operating_point(1000.0, 257.0, 633.0)
    assert not bool(point.saturated)
    assert float(point.i_s_a) == pytest.approx(610.0, abs=10.0)  # drive current limit
    assert drive.motor_speed_rpm(V_TOP) == pytest.approx(10500.0)
    np.testing.assert_allclose(drive.max_torque_nm([V_TOP, V_TOP + 2.0], 633.0), 0.0, atol=1e-6)


def test_unconstrained_envelope_exceeds_200_kw_at_top_speed(drive):
    point = drive.operating_point(10499.0, 1e4, 633.0)
    assert float(point.torque_nm * point.speed_rpm * math.pi / 30.0) > 200e3


def test_peak_wheel_power_with_drive_limits(drive):
    assert 160e3 <= _peak_wheel_power_w(drive, 633.0) <= 180e3  # thesis ≈ 170 kW


def test_six_volt_dc_link_error_changes_peak_power_by_about_one_percent(drive):
    change = 1.0 - _peak_wheel_power_w(drive, 627.0) / _peak_wheel_power_w(drive, 633.0)
    assert 0.005 <= change <= 0.015


def test_knee_unloaded_and_at_the_loaded_launch_voltage(tt, drive):
    knee = drive.knee_rpm(633.0)
    assert 5800.0 <= knee <= 8000.0
    pack = Pack.from_vehicle(tt)
    cell_ocv = 633.0 / 171
    r_cell = float(pack.parameters(40.0, cell_ocv)[0])
    r_pack = 171 * r_cell / 4 + tt.battery.r_dc_ohm
    loaded_knee, v_bus = drive.loaded_knee_rpm(633.0, r_pack)
    assert 540.0 < v_bus < 620.0
    assert 5800.0 <= loaded_knee < knee  # thesis: "just over 6000 rpm"
    # the bus voltage is consistent with the DC power drawn at the knee
    v_road = loaded_knee / drive.motor_speed_rpm(1.0)
    t = drive.max_torque_nm(v_road, v_bus, demand_map=False)
    p = float(drive.operating_point(loaded_knee, t, v_bus).dc_power_w)
    assert 633.0 - r_pack * p / v_bus == pytest.approx(v_bus, rel=1e-3)


def test_drive_dc_limits_hold(tt, drive):
    v = np.linspace(1.0, V_TOP - 0.5, 60)
    for v_dc in (560.0, 633.0, 700.0):
        f = drive.wheel_force_max(v, v_dc, demand_map=False)
        p = drive.battery_power(v, f, v_dc)
        limit = min(tt.inverter.dc_power_limit_w, tt.inverter.dc_current_limit_a * v_dc)
        assert np.all(p <= limit * (1 + 1e-6))
        assert np.max(p) > 0.99 * limit  # and they are what caps the power


def test_energy_balance_of_an_operating_point(drive):
    rng = np.random.default_rng(7)
    rpm = rng.uniform(100.0, 10500.0, 500)
    torque = rng.uniform(-50.0, 257.0, 500)
    p = drive.operating_point(rpm, torque, 600.0, 80.0)
    shaft_w = p.shaft_torque_nm * rpm * math.pi / 30.0
    losses_w = p.copper_loss_w + p.iron_loss_w + p.inverter_loss_w + p.mechanical_loss_w
    np.testing.assert_allclose(p.dc_power_w, shaft_w + losses_w, rtol=1e-9, atol=1e-6)
    assert np.all(losses_w > 0.0)
    met = ~p.saturated
    np.testing.assert_allclose(p.torque_nm[met], torque[met], rtol=1e-6, atol=1e-6)


def test_efficiency_map_peak(drive):
    rpm, torque = np.meshgrid(np.linspace(500.0, 10500.0, 41), np.linspace(10.0, 257.0, 40))
    p = drive.operating_point(rpm.ravel(), torque.ravel(), 633.0)
    assert 0.93 <= float(np.max(p.efficiency)) <= 0.97


def test_sic_drive_uses_less_battery_power_at_part_load(tt):
    sic = dataclasses.replace(tt, inverter=dataclasses.replace(tt.inverter, device='sic'))
    v, f = np.array([20.0, 40.0, 60.0]), np.array([300.0, 500.0, 800.0])
    p_igbt = build_drive_map(tt).battery_power(v, f)
    p_sic = build_drive_map(sic).battery_power(v, f)
    assert np.all(p_sic < p_igbt)


def test_regions_mtpv_only_above_the_knee(drive):
    rpm = np.linspace(0.0, 20000.0, 81)
    p = drive.operating_point(rpm, 1e4, 633.0)
    knee = drive.knee_rpm(633.0)
    names = p.region_names
    assert set(names) == {'MTPA', 'FW', 'MTPV'}
    assert np.all(rpm[names == 'MTPV'] > knee)
    assert np.all(rpm[names == 'FW'] > knee * 0.999)
    assert np.all(p.v_s_v <= p.v_lim_v * (1 + 1e-9))
    assert np.all(p.i_s_a <= 610.0 * (1 + 1e-9))


def test_regen_is_a_fifth_of_forward_torque(drive):
    v = np.array([15.0, 40.0, 70.0])
    fwd = drive.max_torque_nm(v, 633.0)
    np.testing.assert_allclose(drive.min_torque_nm(v, 633.0), -0.2 * fwd, rtol=1e-6)
    f_min = drive.wheel_force_min(v, 633.0)
    assert np.all(f_min < 0.0)
    p = drive.battery_power(v, f_min, 633.0)
    assert np.all(p < 0.0)  # charging
    assert np.all(-p < -f_min * v)  # less comes back than the wheel gives


def test_battery_power_exceeds_wheel_power_when_driving(drive):
    v = np.linspace(5.0, 75.0, 30)
    f = 0.6 * drive.wheel_force_max(v)
    p = drive.battery_power(v, f)
    assert np.all(p > f * v)
    assert np.all(np.diff(drive.battery_power(40.0, np.linspace(-500.0, 3000.0, 20))) > 0.0)


def test_slip_raises_motor_speed(drive):
    rpm0 = drive.motor_speed_rpm(40.0)
    assert drive.motor_speed_rpm(40.0, slip=0.1) == pytest.approx(1.1 * rpm0)
    # in field weakening a slipping tyre means less force at the same road speed
    assert drive.wheel_force_max(60.0, 633.0, slip=0.1) < drive.wheel_force_max(60.0, 633.0)


def test_torque_limit_input(drive):
    v = np.array([10.0, 30.0, 50.0])
    f = drive.wheel_force_max(v, torque_limit_nm=120.0)
    np.testing.assert_allclose(f, drive.wheel_force_from_torque(v, 120.0), rtol=1e-6)
    np.testing.assert_allclose(drive.torque_for_wheel_force(v, f), 120.0, rtol=1e-9)
    np.testing.assert_allclose(drive.fast.wheel_force_max(v, torque_limit_nm=120.0), f, rtol=1e-9)


def test_fast_map_within_one_percent_of_full_solver(drive):
    rng = np.random.default_rng(3)
    v = rng.uniform(0.0, V_TOP - 0.01, 300)
    t_full = drive.max_torque_nm(v)
    f_fast = drive.fast.wheel_force_max(v)
    t_fast = drive.torque_for_wheel_force(v, f_fast)
    assert np.max(np.abs(t_fast - t_full)) <= 0.01 * 257.0
    big = t_full > 50.0
    assert np.max(np.abs(t_fast[big] / t_full[big] - 1.0)) <= 0.01
    frac = rng.uniform(-1.0, 1.0, 300)
    t = np.where(frac >= 0, frac * t_full, -frac * drive.min_torque_nm(v))
    f = drive.wheel_force_from_torque(v, t)
    p_full = drive.battery_power(v, f)
    p_fast = drive.fast.battery_power(v, f)
    assert np.max(np.abs(p_fast - p_full)) <= 0.01 * np.max(np.abs(p_full))


def test_pikes_peak_turns_scaled_motor(drive):
    pp = build_drive_map(load_vehicle('pphic2019'))
    assert pp.knee_rpm(633.0) < 0.9 * drive.knee_rpm(633.0)
    t_pp = float(pp.operating_point(1000.0, 1e4, 633.0).torque_nm)
    # same ampere-turns, about the same torque (saturation is read at the lower current)
    assert t_pp == pytest.approx(float(drive.operating_point(1000.0, 1e4).torque_nm), rel=0.03)


def test_bad_inputs_raise_model_error(drive):
    with pytest.raises(ModelError, match='road speed'):
        drive.wheel_force_max(-1.0)
    with pytest.raises(ModelError, match='DC-link voltage'):
        drive.wheel_force_max(10.0, 900.0)
    with pytest.raises(ModelError, match='beyond the motor envelope'):
        drive.battery_power(60.0, 5000.0, 633.0)
    with pytest.raises(ModelError, match='envelope'):
        drive.fast.battery_power(60.0, 5000.0)


def test_loaded_fast_map_stands_at_the_sources_bus_voltage(tt, drive):
    """Each row of a loaded-voltage map: V = (E + √(E² − 4RP)) / 2 at its envelope power."""
    from motorace.model.lapsim import fast_map, fast_map_source
    from motorace.model.powertrain import FastMap, Source

    src = fast_map_source(tt)
    pack = Pack.from_vehicle(tt)
    r0, r1 = pack.parameters(25.0, 3.85)[:2]
    assert src.v_open_v == pytest.approx(3.85 * 171)
    assert src.r_source_ohm == pytest.approx(171 * float(r0 + r1) / 4 + 0.03, rel=1e-12)
    assert Source(600.0, 0.5).bus_voltage_v(100e3) == pytest.approx(500.0)  # 500 V · 200 A
    fast = fast_map(tt)
    power = drive.battery_power(fast.v_mps, drive.wheel_force_max(fast.v_mps, fast.v_dc_v),
                                fast.v_dc_v)  # fmt: skip
    e, r = src.v_open_v, src.r_source_ohm
    np.testing.assert_allclose(fast.v_dc_v, 0.5 * (e + np.sqrt(e * e - 4 * r * power)), rtol=1e-4)
    assert e - 10.0 < fast.v_dc_v[0] < e  # at a standstill only the copper loss is drawn
    # at full power the drop is at most R times the drive's DC current limit
    assert e - r * tt.inverter.dc_current_limit_a - 1e-6 <= fast.v_dc_v.min() < e - 50.0
    nominal = FastMap(drive)
    np.testing.assert_allclose(nominal.v_dc_v, drive.v_dc_nominal_v)
    v = np.linspace(0.0, 70.0, 141)
    loaded, unloaded = fast.wheel_force_max(v), nominal.wheel_force_max(v)
    assert np.all(loaded <= unloaded * (1.0 + 1e-9))  # never more force at the lower bus


@pytest.mark.parametrize('turns', [205, 220])
def test_more_turns_run_on_in_mtpv_past_the_current_limit_ellipse(tt, turns):
    """ψ/Ld inside the current limit: at speed the limit circle leaves the voltage ellipse.

    Then the maximum torque is interior (MTPV), not at the current limit (infeasible there):
    the envelope falls smoothly with speed instead of failing (``--vary turns=205``: "beyond
    the voltage limit from 9073 rpm" at the full-mode table's lowest bus, 395 V).
    """
    from motorace.model.motor import flux_linkage_wb, inductances_h

    motor = dataclasses.replace(tt.motor, turns=turns)
    i_max = motor.current_limit_a
    assert flux_linkage_wb(motor, i_max) / inductances_h(motor, i_max)[0] < i_max
    drive = build_drive_map(dataclasses.replace(tt, motor=motor))
    v = np.linspace(50.0, V_TOP - 0.1, 120)
    t_max = drive.max_torque_nm(v, 395.0, demand_map=False)
    assert np.all(t_max > 80.0)
    assert np.all(np.diff(t_max) < 0.0)
    assert np.max(-np.diff(t_max)) < 1.5
    point = drive.operating_point(drive.motor_speed_rpm(v[-1]), 1000.0, 395.0)
    assert str(point.region_names) == 'MTPV'
    assert float(point.i_s_a) < i_max
    assert float(point.torque_nm) >= t_max[-1]  # the DC power limit cuts it further
    # known answer: the interior maximum of the torque along the current trajectory
    from motorace.model.motor import stator_resistance_ohm, trajectory, voltage_limit_v

    omega_e = float(drive.motor_speed_rad_s(v[-1])) * motor.pole_pairs
    i = np.linspace(1.0, i_max, 4000)
    r_s = stator_resistance_ohm(motor, 40.0)
    brute = trajectory(motor, i, omega_e, voltage_limit_v(motor, 395.0), r_s).torque_nm.max()
    assert float(point.torque_nm) == pytest.approx(brute, rel=1e-4)


def test_turns_sweep_runs_without_errors(tmp_path, capsys):
    """``sweep --vary turns=150:220:…`` on tt2018 (Assen for time): every point computes."""
    import csv

    from motorace.cli import main

    out = tmp_path / 'turns.csv'
    argv = ['sweep', '--vehicle', 'tt2018', '--track', 'assen', '--vary', 'turns=150,185,205,220',
            '--workers', '1', '--no-cache', '--out', str(out)]  # fmt: skip
    assert main(argv) == 0
    rows = list(csv.DictReader(out.open()))
    assert [r['status'] for r in rows] == ['ok'] * 4
    assert all(100.0 < float(r['lap_time_s']) < 130.0 for r in rows)
