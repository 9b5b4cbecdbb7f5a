"""Lap simulator: known answers on synthetic courses, invariants, battery coupling."""

import math

import numpy as np
import pytest
from scipy import integrate, optimize

from motorace.errors import DataError, ModelError
from motorace.io.params import load_vehicle
from motorace.model.atmosphere import Conditions
from motorace.model.chassis import aero_forces, effective_mass, normal_loads
from motorace.model.ggv import ay_limit, build_ggv
from motorace.model.lapsim import (
    LIMIT_LABELS,
    LapOptions,
    LapSimulator,
    hold_torque_nm,
    lateral_speed_limit,
)
from motorace.model.powertrain import build_drive_map
from motorace.model.track import Track
from motorace.model.tyre import tyres_of


def make_track(kappa, step_m, *, closed, gradient=0.0, name='synthetic'):
    """A Track from a curvature profile (heading integrated for the map)."""
    kappa = np.asarray(kappa, dtype=float)
    n = kappa.size
    ds = np.full(n if closed else n - 1, float(step_m))
    s = np.arange(n) * step_m
    heading = np.cumsum(kappa) * step_m
    east = np.cumsum(step_m * np.sin(heading))
    north = np.cumsum(step_m * np.cos(heading))
    return Track(
        name=name,
        source=name,
        closed=closed,
        s_m=s,
        ds_m=ds,
        east_m=east,
        north_m=north,
        elevation_m=np.cumsum(np.broadcast_to(gradient, (n,))) * step_m,
        curvature_1pm=kappa,
        gradient=np.broadcast_to(np.asarray(gradient, float), (n,)).copy(),
        length_m=float(ds.sum()),
        centre_lat_deg=0.0,
        centre_lon_deg=0.0,
        has_elevation=False,
        gps_noise_m=0.0,
        smooth_window_m=40.0,
        curvature_cutoff_m=30.0,
    )


@pytest.fixture(scope='module')
def tt():
    return load_vehicle('tt2018')


@pytest.fixture(scope='module')
def sim(tt):
    return LapSimulator(tt)


def resistance_n(vehicle, v):
    """Drag + rolling resistance at zero longitudinal force, from the model modules."""
    front, rear = tyres_of(vehicle.tyres)
    fz_f, fz_r = normal_loads(vehicle, v, 0.0, 0.0)
    return (
        aero_forces(vehicle.aero, v).drag_n
        + front.rolling_resistance(v, fz_f)
        + rear.rolling_resistance(v, fz_r)
    )


def test_constant_radius_circle_runs_at_the_lateral_limit(tt, sim):
    radius = 80.0
    n = round(2 * math.pi * radius / 2.0)
    track = make_track(np.full(n, 1.0 / radius), 2 * math.pi * radius / n, closed=True)
    res = sim.simulate(track)
    v_expected = optimize.brentq(lambda v: v * v / radius - ay_limit(tt, v)[0], 1.0, 80.0)
    np.testing.assert_allclose(res.v_mps, v_expected, rtol=1e-4)
    assert set(res.limit) == {'lateral'}
    assert res.lap_time_s == pytest.approx(2 * math.pi * radius / v_expected, rel=1e-4)
    np.testing.assert_allclose(res.roll_rad, np.arctan(v_expected**2 / radius / 9.81), rtol=1e-3)
    assert res.battery_power_w.min() > 0.0  # holding speed against drag costs power


@pytest.mark.parametrize(
    ('gradient', 'headwind_mps'), [(0.0, 0.0), (0.03, 0.0), (-0.02, 0.0), (0.0, 8.0)]
)
def test_torque_cap_on_a_straight_gives_the_terminal_speed(tt, sim, gradient, headwind_mps):
    """Drive force = drag (air speed) + rolling resistance + m g sin θ at the terminal speed."""
    cap = 40.0
    drive = build_drive_map(tt)
    k_air = 0.5 * tt.aero.air_density_kgpm3 * tt.aero.cd_a_m2
    weight = tt.chassis.mass_kg * tt.chassis.gravity_mps2

    def balance(v):
        wind_change = k_air * ((v + headwind_mps) ** 2 - v**2)
        hill = weight * gradient
        return drive.wheel_force_from_torque(v, cap) - resistance_n(tt, v) - wind_change - hill

    v_term = optimize.brentq(balance, 5.0, 80.0)
    t_max_at_terminal = np.interp(v_term, drive.fast.v_mps, drive.fast.t_max_nm)
    assert cap < t_max_at_terminal  # the cap, not the motor, binds
    track = make_track(np.zeros(4001), 5.0, closed=False, gradient=gradient)
    options = LapOptions(
        torque_limit_nm=cap,
        start_speed_mps=v_term * 0.5,
        conditions=Conditions(wind_mps=headwind_mps),
    )
    # the synthetic course heads north: wind from 0° is a headwind
    res = sim.simulate(track, options)
    assert res.v_mps[-1] == pytest.approx(v_term, rel=2e-3)
    assert res.v_mps.max() <= v_term * 1.002
    assert (res.limit[100:-1] == 'torque_limit').all()
    np.testing.assert_allclose(res.motor_torque_nm[100:-1], cap, rtol=2e-3)


def test_straight_without_limits_matches_an_ode_of_the_traction_phase(tt, sim):
    length = 3000.0
    ggv = build_ggv(tt)
    fast = build_drive_map(tt).fast
    m, m_eq = tt.chassis.mass_kg, float(effective_mass(tt))

    def accel(v):
        drive = min(float(fast.wheel_force_max(v)), m * float(ggv.ax_max(v, 0.0)))
        return (drive - float(resistance_n(tt, v))) / m_eq

    def rhs(t, y):
        return [y[1], accel(max(y[1], 0.0))]

    def reach(t, y):
        return y[0] - length

    reach.terminal = True
    ode = integrate.solve_ivp(rhs, (0.0, 200.0), [0.0, 0.0], events=reach, rtol=1e-9, atol=1e-9)
    t_ode = float(ode.t_events[0][0])
    v_ode = float(ode.y_events[0][0][1])
    track = make_track(np.zeros(int(length / 2.0) + 1), 2.0, closed=False)
    res = sim.simulate(track)  # open course: standing start
    assert res.lap_time_s == pytest.approx(t_ode, rel=0.005)
    assert res.v_mps[-1] == pytest.approx(v_ode, rel=0.005)
    assert {'tyre', 'wheelie', 'motor'} >= set(res.limit[:-1])


def test_braking_into_a_hairpin_respects_the_tyre_limit(tt, sim):
    kappa = np.zeros(1201)
    kappa[800:830] = 1 / 15.0  # hairpin after 4 km of straight
    res = sim.simulate(make_track(kappa, 5.0, closed=False))
    ggv = build_ggv(tt)
    brake = res.limit == 'braking'
    assert brake.sum() > 10
    v = res.v_mps[brake]
    floor = ggv.ax_min(v, res.ay_mps2[brake]) - resistance_n(tt, v) / tt.chassis.mass_kg
    assert np.all(res.ax_mps2[brake] >= floor * 1.01 - 0.05)
    assert res.v_mps[800:830].max() == pytest.approx(
        math.sqrt(ay_limit(tt, 20.0)[0][()] * 15), rel=0.02
    )
    assert res.battery_power_w[brake].max() < 0.0  # regen while braking


def test_lateral_speed_limit_inverts_ay_max(tt):
    ggv = build_ggv(tt)
    kappa = np.array([0.0, 1e-4, 1 / 200.0, 1 / 20.0, -1 / 20.0])
    v = lateral_speed_limit(ggv, kappa, 80.0)
    assert v[0] == 80.0
    np.testing.assert_allclose(v[2:] ** 2 * np.abs(kappa[2:]), ggv.ay_max(v[2:]), rtol=1e-3)


def test_planner_limits_are_honoured_and_change_energy(sim):
    kappa = np.zeros(2001)
    kappa[1000:1040] = 1 / 40.0
    track = make_track(kappa, 5.0, closed=True)
    free = sim.simulate(track)
    caps = np.full(track.n_points, np.inf)
    caps[1040:1540] = 100.0  # the exit of the only corner
    capped = sim.simulate(track, LapOptions(torque_limit_nm=caps))
    limited = sim.simulate(track, LapOptions(speed_limit_mps=50.0))
    assert capped.lap_time_s > free.lap_time_s
    assert capped.energy_kwh < free.energy_kwh
    assert capped.motor_torque_nm[1040:1539].max() <= 100.0 + 1e-6
    assert free.motor_torque_nm[1040:1539].max() > 200.0
    assert limited.v_mps.max() <= 50.0 + 1e-9
    assert 'speed_limit' in set(limited.limit)
    assert limited.energy_kwh < free.energy_kwh
    with pytest.raises(DataError, match='torque_limit_nm: 7 values'):
        sim.simulate(track, LapOptions(torque_limit_nm=np.ones(7)))


def test_flying_start_is_periodic_and_battery_carries_across_laps(sim):
    kappa = np.zeros(1600)
    kappa[200:260] = 1 / 30.0
    kappa[900:980] = -1 / 60.0
    track = make_track(kappa, 5.0, closed=True)
    res = sim.simulate(track, LapOptions(laps=2))
    one = sim.simulate(track)
    assert len(res.lap_times_s) == 2
    assert sum(res.lap_times_s) == pytest.approx(res.lap_time_s, rel=1e-12)
    np.testing.assert_allclose(res.lap_times_s, one.lap_time_s, rtol=1e-4)
    assert res.v_mps[0] == pytest.approx(res.v_mps[-1], rel=1e-3)
    n = track.n_points
    assert res.soc[n] < res.soc[0]
    standing = sim.simulate(track, LapOptions(start_speed_mps=0.0))
    assert standing.lap_time_s > res.lap_times_s[0] + 1.0
    again = sim.simulate(track, LapOptions(initial_state=res.final_state))
    assert again.soc[0] == pytest.approx(res.final_soc)


def test_enforced_limits_apply_the_penalty(sim):
    track = make_track(np.zeros(2001), 5.0, closed=True)
    hot = LapOptions(initial_cell_temp_c=72.9, laps=3)
    free = sim.simulate(track, hot)
    assert free.over_temperature_at_m is not None
    assert free.penalty_at_m is None
    pen = sim.simulate(track, LapOptions(initial_cell_temp_c=72.9, laps=3, enforce_limits=True))
    assert pen.penalty_at_m == pytest.approx(free.over_temperature_at_m)
    after = pen.s_m >= pen.penalty_at_m
    assert np.all(pen.battery_power_w[after] == 0.0)
    assert pen.v_mps[after].min() >= 5.0 - 1e-9
    assert pen.lap_time_s > free.lap_time_s
    assert set(pen.limit[after][:-1]) == {'coast'}


def test_result_is_consistent_and_saves(sim, tmp_path):
    kappa = np.zeros(1000)
    kappa[300:340] = 1 / 25.0
    res = sim.simulate(make_track(kappa, 5.0, closed=True))
    dt = np.diff(res.t_s)
    np.testing.assert_allclose(dt, 2 * 5.0 / (res.v_mps[1:] + res.v_mps[:-1]))
    energy = np.sum(res.battery_power_w[:-1] * dt) / 3.6e6
    assert res.energy_kwh == pytest.approx(energy, rel=1e-9)
    np.testing.assert_allclose(
        res.battery_power_w, res.pack_voltage_v * res.pack_current_a, rtol=1e-3, atol=50.0
    )
    assert set(res.limit) <= set(LIMIT_LABELS)
    path = tmp_path / 'lap.csv'
    res.to_csv(path)
    header, *rows = path.read_text().splitlines()
    assert header.split(',')[:4] == ['s_m', 't_s', 'lap', 'v_mps']
    assert len(rows) == res.s_m.size
    res.to_json(tmp_path / 'lap.json')
    assert (tmp_path / 'lap.json').stat().st_size > 1000


def test_open_course_rejects_several_laps(sim):
    track = make_track(np.zeros(100), 5.0, closed=False)
    with pytest.raises(ModelError, match='open course'):
        sim.simulate(track, LapOptions(laps=2))
    with pytest.raises(ModelError, match="'fast' or 'full'"):
        LapOptions(mode='exact')


@pytest.mark.parametrize(('v_target', 'gradient'), [(35.0, 0.0), (55.0, 0.0), (45.0, 0.02)])
def test_hold_torque_turns_a_speed_limit_into_a_torque_limit(tt, sim, v_target, gradient):
    """Capped at hold_torque_nm(v), the bike on a long straight settles at v (terminal speed)."""
    cap = float(hold_torque_nm(tt, v_target, gradient))
    track = make_track(np.zeros(6001), 5.0, closed=False, gradient=gradient)
    res = sim.simulate(track, LapOptions(torque_limit_nm=cap, start_speed_mps=0.5 * v_target))
    assert res.v_mps[-1] == pytest.approx(v_target, rel=5e-3)
    assert hold_torque_nm(tt, 20.0) < hold_torque_nm(tt, 40.0) < hold_torque_nm(tt, 60.0)
    assert hold_torque_nm(tt, 20.0, -0.2) == 0.0  # steep downhill: coast


def test_rear_slip_is_the_mf_inverse_of_the_drive_force(tt):
    """Known answers: κ from (4.1) at Fx/Fz; small forces κ = Fx / C_Fκ; the peak at the limit."""
    from motorace.model.ggv import rear_slip

    _, rear = tyres_of(tt.tyres)
    v = np.full(4, 30.0)
    fz_r = normal_loads(tt, v, 0.0, np.array([300.0, 1500.0, 3000.0, 0.0]))[1]
    mu = rear.mu_x(fz_r) * fz_r
    fx = np.array([0.01, 0.5, 0.95, 0.0]) * mu
    fx[3] = -0.3 * mu[3]  # regen on the rear
    kappa = rear_slip(tt, v, 0.0, 0.0, fx)
    fz_used = normal_loads(tt, v, 0.0, fx)[1]
    np.testing.assert_allclose(rear.fx0(kappa, fz_used), fx, rtol=1e-6)
    stiffness = float(rear.fx0(1e-7, fz_used[0])) / 1e-7  # C_Fκ = B C D
    assert kappa[0] == pytest.approx(fx[0] / stiffness, rel=2e-3)
    assert 0.0 < kappa[0] < kappa[1] < kappa[2] < float(rear.kappa_peak(fz_used[2]))
    assert kappa[3] < 0.0
    # on the friction ellipse (lean φ, Fy = Fz tan φ) the longitudinal force left is smaller
    lean = rear_slip(tt, v[:1], 5.0, 0.5, fx[1:2])
    assert lean[0] > kappa[1]


def test_motor_speed_carries_the_rear_slip(sim, tt):
    """Motor speed = v (1 + κ) N2 / (N1 R_rw); at traction-limited exits κ is near its peak."""
    from motorace.io.tracks import load_track

    res = sim.simulate(load_track('assen'), LapOptions(mode='fast'))
    np.testing.assert_allclose(
        res.motor_speed_rpm, sim.drive.motor_speed_rpm(res.v_mps, res.rear_slip), rtol=1e-12
    )
    tyre = res.limit == 'tyre'
    assert tyre.any()
    assert np.median(res.rear_slip[tyre]) > 0.03  # traction-limited: well up the MF curve
    assert 0.06 < res.rear_slip.max() < 0.12  # thesis: up to 1000 rpm at exits
    upright = (np.abs(res.ay_mps2) < 1.0) & (np.abs(res.drive_force_n) > 10.0)
    assert np.all(res.rear_slip[upright] * res.drive_force_n[upright] >= 0.0)
    assert np.all(res.rear_slip[res.drive_force_n <= 0.0] == 0.0)  # regen, brakes: none
