import dataclasses

import numpy as np
import pytest
from battery_synth import cell_pack, tt_battery, tt_cycle

from motorace.errors import ModelError
from motorace.model.battery import MODELS, Pack, PackState, load_cell_table, ltv_filter


@pytest.fixture(scope='module')
def pack():
    params = tt_battery()
    return Pack(params=params, table=load_cell_table(params.cell_table))


def test_thesis_cell_maps_at_25c_3v8(pack):
    r0, r1, tau1, _, _ = pack.parameters(25.0, 3.8)
    assert float(r0) == pytest.approx(4.2e-3, rel=0.02)
    assert float(r1) == pytest.approx(1.9e-3, rel=0.02)
    assert float(tau1) == pytest.approx(17.0, rel=0.03)


def test_pack_size_and_energy(pack):
    # 171S4P 10 Ah: 25.3 kWh and 633 V nominal in the thesis; the Ecker2015 curve is 2 % richer
    assert pack.capacity_wh == pytest.approx(25.3e3, rel=0.03)
    assert pack.nominal_voltage_v == pytest.approx(633.0, rel=0.03)
    assert float(pack.energy_wh(0.5)) == pytest.approx(pack.capacity_wh / 2)


def test_ltv_filter_matches_loop_over_many_decades():
    rng = np.random.default_rng(3)
    a = np.exp(-rng.uniform(0.0, 2.0, 5000))
    a[100] = 0.0
    u = rng.normal(size=5000)
    ref = [1.5]
    for ak, uk in zip(a, u, strict=True):
        ref.append(ak * ref[-1] + uk)
    np.testing.assert_allclose(ltv_filter(a, u, 1.5), ref, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize('model', MODELS)
def test_simulate_equals_repeated_step(pack, model):
    p = dataclasses.replace(pack, model=model)
    _t, power, speed = tt_cycle(seed=1, duration_s=60.0, dt_s=0.1)
    current = power / 640.0
    state = p.initial_state(soc=0.9, t_cell_c=30.0, h=-0.5)
    sim = p.simulate(state, current, dt_s=0.1, t_air_c=20.0, speed_mps=speed)
    s = state
    volts = []
    for k in range(current.size):
        s, v = p.step(s, current[k], 0.1, 20.0, speed[k])
        volts.append(v)
    np.testing.assert_allclose(sim.voltage_v, volts, atol=1e-6)
    np.testing.assert_allclose(sim.final.as_vector(), s.as_vector(), atol=1e-7)


def test_ripple_heat_of_an_averaged_current_matches_the_fine_current(pack):
    """A 0/2I square wave held at 10 ms heats like its 0.1 s mean I with ⟨i²⟩ = 2 I²."""
    fine = np.tile(np.repeat([0.0, 400.0], 5), 600)  # 60 s, 10 ms samples
    coarse = fine.reshape(-1, 10)
    state = pack.initial_state(soc=0.8, t_cell_c=25.0)
    ref = pack.simulate(state, fine, dt_s=0.01, t_air_c=25.0)
    mean = coarse.mean(axis=1)
    ms = (coarse**2).mean(axis=1)
    plain = pack.simulate(state, mean, dt_s=0.1, t_air_c=25.0)
    ripple = pack.simulate(state, mean, dt_s=0.1, t_air_c=25.0, current_ms_a2=ms)
    rise = ref.final.t_cell_c - 25.0
    assert ripple.final.t_cell_c - 25.0 == pytest.approx(rise, rel=0.02)
    assert plain.final.t_cell_c - 25.0 < 0.7 * rise  # the mean alone misses the ripple heat
    assert ripple.final.soc == pytest.approx(ref.final.soc, abs=1e-9)  # same charge


def test_thermal_guess_gives_the_same_solution_in_fewer_iterations(pack):
    _t, power, speed = tt_cycle(seed=2, duration_s=300.0, dt_s=0.1)
    state = pack.initial_state(soc=0.9, t_cell_c=30.0)
    first = pack.simulate(state, power / 640.0, dt_s=0.1, t_air_c=20.0, speed_mps=speed)
    near = power / 640.0 * 1.01  # the next round of a lap/battery fixed point
    cold = pack.simulate(state, near, dt_s=0.1, t_air_c=20.0, speed_mps=speed)
    warm = pack.simulate(
        state, near, dt_s=0.1, t_air_c=20.0, speed_mps=speed, t_cell_guess_c=first.t_cell_c
    )
    np.testing.assert_allclose(warm.t_cell_c, cold.t_cell_c, atol=1e-4)
    np.testing.assert_allclose(warm.voltage_v, cold.voltage_v, atol=1e-3)
    assert warm.iterations < cold.iterations


def test_prescribed_temperature_is_the_electrical_solution_at_it(pack):
    """A run's own cell temperatures, prescribed, give its voltage in one round."""
    _t, power, speed = tt_cycle(seed=3, duration_s=120.0, dt_s=0.1)
    state = pack.initial_state(soc=0.9, t_cell_c=30.0)
    free = pack.simulate(state, power / 640.0, dt_s=0.1, t_air_c=20.0, speed_mps=speed)
    held = pack.simulate(
        state, power / 640.0, dt_s=0.1, t_air_c=20.0, speed_mps=speed, t_cell_c=free.t_cell_c
    )
    np.testing.assert_allclose(held.voltage_v, free.voltage_v, atol=1e-3)
    np.testing.assert_array_equal(held.t_cell_c, free.t_cell_c)
    assert held.iterations == 1 < free.iterations
    hot = pack.simulate(state, power / 640.0, dt_s=0.1, t_cell_c=free.t_cell_c + 20.0)
    assert np.mean(hot.voltage_v) > np.mean(free.voltage_v)  # R0 falls with temperature


def test_rested_state_for_a_loaded_voltage_reads_the_ocv_through_r0(pack):
    state = pack.initial_state(soc=0.7, t_cell_c=30.0)
    loaded = pack.terminal_voltage(state, 250.0)
    assert pack.rested_state_for(loaded, 250.0, 30.0).soc == pytest.approx(0.7, abs=1e-5)
    naive = float(pack.soc_from_ocv(loaded / pack.params.cells_series))
    assert naive < 0.7 - 0.03  # the loaded voltage read as an OCV: several % low
    assert pack.rested_state_for(1e4, 0.0).soc == 1.0
    assert pack.rested_state_for(1.0, 0.0).soc == 0.0


def test_pulse_response_is_r0_step_then_rc_exponential():
    p = cell_pack('RC-1', hysteresis=False, entropic=False)
    state = p.initial_state(soc=0.6, t_cell_c=25.0)
    ocv = float(p.ocv(0.6))
    r0, r1, tau1, _, _ = (float(x) for x in p.parameters(25.0, ocv))
    dt = 0.01
    n = int(5 * tau1 / dt)
    sim = p.simulate(state, np.full(n, 50.0), dt_s=dt, t_air_c=25.0)
    # ignore the small SOC and self-heating drift: compare the drop against the RC law
    drop = sim.ocv_v - sim.cell_voltage_v
    k = int(tau1 / dt)
    assert drop[0] == pytest.approx(50.0 * r0, rel=1e-9)
    assert drop[k] == pytest.approx(50.0 * (r0 + r1 * (1 - np.exp(-1.0))), rel=0.03)


def test_hysteresis_drifts_to_minus_one_after_gamma_inverse_of_soc():
    p = cell_pack('RC-1')
    # 1/γ = 10 % SOC of one-way throughput is 63 % of the swing (5.23)
    n = 360
    sim = p.simulate(p.initial_state(soc=0.8, h=0.0), np.full(n, 10.0), dt_s=1.0)
    assert sim.final.h == pytest.approx(-(1 - np.exp(-1.0)), rel=1e-6)
    rested = p.initial_state(soc=0.8, h=-1.0)
    assert p.terminal_voltage(rested, 0.0) == pytest.approx(float(p.ocv(0.8)) - 0.03)


def test_energy_bookkeeping_terminal_energy_equals_stored_minus_losses(pack):
    _t, power, _ = tt_cycle(seed=2, duration_s=600.0, dt_s=0.01)
    current = np.concatenate((power / 640.0, np.zeros(300_00)))  # then 300 s rest
    p = dataclasses.replace(pack, model='RC-2')
    sim = p.simulate(p.initial_state(soc=0.95, h=0.3), current, dt_s=0.01, t_air_c=20.0)
    dt = 0.01
    terminal_j = np.sum(sim.voltage_v * current) * dt
    stored_j = (sim.soc[0] - sim.final.soc) * p.capacity_wh * 3600.0
    i = current / p.params.cells_parallel
    r0, r1, _, r2, _ = p.parameters(sim.t_cell_c, sim.ocv_v)
    v_hyst = p.params.hysteresis_m1_v * sim.h
    cell_loss_w = i**2 * r0 + sim.i_rc[:, 0] ** 2 * r1 + sim.i_rc[:, 1] ** 2 * r2 - i * v_hyst
    loss_j = (np.sum(cell_loss_w) * p.n_cells + np.sum(current**2) * p.params.r_dc_ohm) * dt
    assert terminal_j == pytest.approx(stored_j - loss_j, rel=0.005)
    assert loss_j > 0.02 * terminal_j  # the check has teeth: losses are a few percent


def test_current_for_power_solves_the_quadratic(pack):
    state = pack.initial_state(soc=0.7, t_cell_c=40.0)
    for power in (120e3, -20e3):
        current = pack.current_for_power(state, power)
        assert pack.terminal_voltage(state, current) * current == pytest.approx(power, rel=1e-9)
    pmax = pack.max_power_w(state)
    with pytest.raises(ModelError, match='not deliverable'):
        pack.current_for_power(state, 1.01 * pmax)
    i_max = pack.current_for_power(state, 1.01 * pmax, strict=False)
    assert pack.terminal_voltage(state, i_max) * i_max == pytest.approx(pmax, rel=1e-9)


def test_jacobians_match_transition_structure(pack):
    x = PackState(soc=0.6, i_rc=(20.0, 0.0), h=-0.4, t_cell_c=45.0).as_vector()
    f_jac, h_jac = pack.jacobians(x, 200.0, 0.1, 20.0)
    _r0, r1, tau1, _, _ = pack.parameters(45.0, float(pack.ocv(0.6)))
    assert f_jac[1, 1] == pytest.approx(np.exp(-0.1 / float(tau1)), rel=1e-4)
    assert h_jac[1] == pytest.approx(-pack.params.cells_series * float(r1), rel=1e-4)
    assert h_jac[3] == pytest.approx(pack.params.cells_series * pack.params.hysteresis_m1_v)
    assert f_jac[0, 0] == pytest.approx(1.0, abs=1e-3)


def test_unknown_model_and_bad_time_base(pack):
    with pytest.raises(ModelError, match='unknown battery model'):
        dataclasses.replace(pack, model='RC-9')
    with pytest.raises(ModelError, match='exactly one'):
        pack.simulate(pack.initial_state(), np.zeros(3))
