"""The re-plan as measured (motorace.strategy.learned, ReplanPolicy): known answers and physics.

The loop tests ride the true bike (hidden effects) piecewise under the policy's plans on
Assen with the hot bike of test_strategy (half the parallel cells, from 35 °C, limit 43 °C:
the limit binds within one lap); between check points the true pack state (RC current,
hysteresis) is carried exactly, as the EKF hands it to the planner.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from motorace.errors import ModelError
from motorace.model.effects import apply_effects
from motorace.strategy.laps import LapRunner, MidLapState
from motorace.strategy.learned import (
    Learned,
    Margins,
    Race,
    Span,
    energy_factor,
    heat_factor,
    lap_soc_floor,
    learned_from,
    measured_vehicle,
    pack_state_of,
    rest_constraints,
    soc_margin,
    temperature_sigma,
)
from motorace.strategy.live import ReplanPolicy
from motorace.strategy.replan import replan
from motorace.strategy.strategies import PlanSettings, make_plan

T_MAX, T0 = 43.0, 35.0


def _span(p: float, m: float, **kw: float) -> Span:
    return Span(predicted_rise_c=p, measured_rise_c=m, predicted_drop=0, measured_drop=0, **kw)


def test_heat_factor_is_the_posterior_of_a_linear_fit():
    # precision 1/0.05² + 20²/0.5² = 2000; mean (400 + 20·22/0.25) / 2000 = 1.08
    k, s = heat_factor((_span(20.0, 22.0),), 1.0, noise_c=0.5, prior_std=0.05)
    assert k == pytest.approx(1.08)
    assert s == pytest.approx(1 / math.sqrt(2000.0))
    assert heat_factor((), 1.3) == (1.0, 0.05)  # nothing measured: the prior
    # a span planned with ρ 1.25 predicted 25 K; at ρ 1 now the model says 20 K
    k2, _ = heat_factor((_span(25.0, 22.0, rho=1.25),), 1.0, noise_c=0.5, prior_std=0.05)
    assert k2 == pytest.approx(1.08)
    # ... and one planned with κ 1.1 predicted 22 K for a model rise of 20 K
    k3, _ = heat_factor((_span(22.0, 22.0, heat=1.1),), 1.0, noise_c=0.5, prior_std=0.05)
    assert k3 == pytest.approx(1.08)
    assert heat_factor((_span(1.0, 100.0),), 1.0, prior_std=10.0)[0] == 2.0  # clipped


def test_energy_factor_fits_the_soc_drop():
    spans = (Span(predicted_rise_c=0, measured_rise_c=0, predicted_drop=0.1, measured_drop=0.11),)
    e, s = energy_factor(spans, noise=0.002, prior_std=0.05)
    precision = 400.0 + 0.01 / 4e-6
    assert e == pytest.approx((400.0 + 0.011 / 4e-6) / precision)
    assert s == pytest.approx(precision**-0.5)


def test_lap_soc_floor_shares_the_budget_over_the_laps_left():
    race = Race(laps=3, reserve_soc=0.05)
    assert lap_soc_floor(race, 2, 0.95, 1.0) == pytest.approx(0.95 - 0.9 / 3)
    assert lap_soc_floor(race, 2, 0.95, 0.5) == pytest.approx(0.95 - 0.9 * 0.5 / 2.5)
    assert lap_soc_floor(race, 0, 0.40, 0.3) == pytest.approx(0.05)  # the last lap: the reserve
    assert lap_soc_floor(race, 0, 0.40, 0.3, 0.01) == pytest.approx(0.06)
    assert lap_soc_floor(race, 0, 0.03, 1.0) == pytest.approx(0.03)  # below it: use nothing
    with pytest.raises(ModelError):
        Race(laps=0)


def test_margins_from_the_covariances_and_best_effort():
    learned = Learned(resistance_factor=1.25, resistance_factor_std=0.025, cell_temp_std_c=0.3)
    assert temperature_sigma(learned, 0.0, 40.0) == pytest.approx(math.hypot(0.3, 0.8))
    assert temperature_sigma(learned, 0.015, 40.0) == pytest.approx(math.hypot(0.3, 1.0))
    now = MidLapState(distance_m=100.0, speed_mps=40.0, soc=0.5, cell_temp_c=60.0)
    cons = rest_constraints(73.0, 0.3, now, (0.5, 0.01), Margins(), drop_scale=1.25)
    assert cons.max_cell_temp_c == pytest.approx(72.5)
    assert cons.min_soc == pytest.approx(0.5 - 0.19 / 1.25)
    assert cons.energy_kwh is None
    hot = dataclasses.replace(now, cell_temp_c=73.4)  # over already: not hotter than now + 0.2
    best = rest_constraints(73.0, 0.3, hot, (0.5, 0.0), Margins())
    assert best.max_cell_temp_c == pytest.approx(73.6)
    assert rest_constraints(None, 0.6, now, (0.5, 0.0), Margins()).min_soc == 0.5


def test_the_energy_triggers_band_lies_inside_the_soc_margin():
    """Known answers: k σ 0.002 (the σ floor), band 0.001 (half of it, under the 0.003
    tolerance), the target 0.003 over the floor; a plan left running ends ≥ k σ over it.
    Issue 21: target 0.002 over the reserve and a 0.003 band ended a race 0.0006 under it."""
    assert soc_margin(Margins(), 0.0) == pytest.approx((0.003, 0.001))
    assert soc_margin(Margins(), 0.01) == pytest.approx((0.013, 0.003))  # band capped
    assert soc_margin(Margins(k_sigma=2.0), 0.004) == pytest.approx((0.011, 0.003))
    for k, std, tol in itertools.product((0.5, 1.0, 2.0), (0.0, 0.001, 0.02), (0.001, 0.01)):
        m = Margins(k_sigma=k, soc_tolerance=tol)
        margin, band = soc_margin(m, std)
        assert 0.0 < band <= tol
        assert margin - band == pytest.approx(k * max(std, m.min_soc_std))


def test_estimate_fields_are_gated():
    good = {'resistance_factor': 1.2, 'resistance_factor_std': 0.01, 'soc_std': 0.01,
            'cell_temp_std_c': 0.2, 'rc_current_a': 12.0, 'hysteresis': -1.5}  # fmt: skip
    assert learned_from(good) == Learned(
        resistance_factor=1.2, resistance_factor_std=0.01, soc_std=0.01, cell_temp_std_c=0.2
    )
    assert pack_state_of(good) == (12.0, -1.0)
    for bad in ({'resistance_factor': math.nan}, {'resistance_factor': 9.0}, {'soc_std': -1}):
        assert learned_from({**good, **bad}) is None
    assert learned_from({}) is None
    assert pack_state_of({'rc_current_a': math.inf}) == (0.0, 0.0)


@pytest.fixture(scope='module')
def vehicle():
    from motorace.io.params import load_vehicle

    return load_vehicle('tt2018')


@pytest.fixture(scope='module')
def hot(vehicle):
    return dataclasses.replace(
        vehicle, battery=dataclasses.replace(vehicle.battery, cells_parallel=2)
    )


@pytest.fixture(scope='module')
def assen():
    from motorace.io.tracks import load_track

    return load_track('assen')


@pytest.fixture(scope='module')
def plan(hot, assen):
    settings = PlanSettings(max_cell_temp_c=T_MAX, initial_cell_temp_c=T0, track_key='assen')
    return make_plan(hot, assen, 'combined', settings)


def test_measured_vehicle_is_the_effect_and_the_runner_swaps_only_the_pack(vehicle, assen):
    true = apply_effects(vehicle, {'battery_resistance': 1.25}).vehicle
    assert measured_vehicle(vehicle, 1.25).battery == true.battery
    warm = measured_vehicle(vehicle, 1.0, heat=1.25)
    assert warm.battery.cell_cp_jpkgk == pytest.approx(vehicle.battery.cell_cp_jpkgk / 1.25)
    fresh = LapRunner(true, assen).simulate()
    swapped = LapRunner(vehicle, assen).with_battery(true).simulate()
    assert swapped.max_cell_temp_c == pytest.approx(fresh.max_cell_temp_c, abs=1e-9)
    assert swapped.final_soc == pytest.approx(fresh.final_soc, abs=1e-12)
    nominal = LapRunner(vehicle, assen).simulate()
    assert swapped.max_cell_temp_c > nominal.max_cell_temp_c + 0.5  # more ohmic heat


def _true_state(runner, lap, i, start: MidLapState) -> MidLapState:
    """The true pack state at point ``i`` of a rest-of-lap run from ``start``."""
    dt = np.append(np.diff(lap.t_s)[:i], 0.0)
    sim = runner.sim.pack.simulate(
        start.pack_state(), lap.pack_current_a[: i + 1], dt_s=dt, speed_mps=lap.v_mps[: i + 1]
    )
    return MidLapState(
        distance_m=float(lap.s_m[i] + start.distance_m),
        speed_mps=float(lap.v_mps[i]),
        soc=float(lap.soc[i]),
        cell_temp_c=float(lap.t_cell_c[i]),
        rc_current_a=float(sim.i_rc[i, 0]),
        hysteresis=float(np.clip(sim.h[i], -1.0, 1.0)),
    )


def test_a_restart_with_the_ekf_pack_state_continues_the_lap(plan):
    """RC current and hysteresis carried: the rest of the lap heats as the whole lap did."""
    r, runner = plan.result, plan.runner
    start = MidLapState(distance_m=0.0, speed_mps=float(r.v_mps[0]), soc=1.0, cell_temp_c=T0)
    first = runner.simulate(plan.limits, state=start)
    i = int(np.searchsorted(first.s_m, 2500.0))
    state = _true_state(runner, first, i, start)
    rest = runner.simulate(plan.limits, state=state)
    assert rest.t_cell_c[-1] == pytest.approx(r.t_cell_c[-1], abs=0.02)
    rested = dataclasses.replace(state, rc_current_a=0.0, hysteresis=0.0)
    assert runner.simulate(plan.limits, state=rested).t_cell_c[-1] < r.t_cell_c[-1] - 0.05


def _ride(plan, effects, policy, learned, step_m=400.0):
    """The true bike ridden under the policy's plans, checked every ``step_m``."""
    true = apply_effects(plan.runner.vehicle, effects).vehicle
    runner = plan.runner.with_battery(true)
    policy.learn(learned)
    r = plan.result
    state = MidLapState(distance_m=0.0, speed_mps=float(r.v_mps[0]), soc=1.0, cell_temp_c=T0)
    active, t, peak, length = policy.replan(0.0, state), 0.0, T0, runner.track.length_m
    while True:
        lap = runner.simulate(active.limits, state=state)
        end = min(state.distance_m + step_m, length)
        i = min(int(np.searchsorted(lap.s_m + state.distance_m, end - 1e-6)), lap.s_m.size - 1)
        peak, t = max(peak, float(lap.t_cell_c[: i + 1].max())), t + float(lap.t_s[i])
        if i == lap.s_m.size - 1:
            return t, peak, float(lap.soc[i])
        state = _true_state(runner, lap, i, state)
        active = policy.step(t, 0.0, state) or active


@pytest.mark.parametrize('rho', [1.3])
def test_the_loop_keeps_the_limit_on_a_pack_that_heats_faster(plan, hot, assen, rho):
    """ρ 1.3 known to the planner: under the limit, and as fast as the oracle plan (made with
    the true pack) within 1 % (k σ margins included); the nominal re-plan (the vehicle file,
    its own drift triggers) ends at the limit 1.8 % slower than the oracle (115.3 s)."""
    effects = {'battery_resistance': rho}
    learned = Learned(resistance_factor=rho, resistance_factor_std=0.01, cell_temp_std_c=0.2)
    t, peak, _ = _ride(plan, effects, ReplanPolicy(base=plan, min_interval_s=0.0), learned)
    oracle = make_plan(apply_effects(hot, effects).vehicle, assen, 'combined', plan.settings)
    assert peak <= T_MAX
    assert t <= oracle.result.lap_time_s * 1.01
    nominal = ReplanPolicy(base=plan, min_interval_s=0.0, margins=None)
    t_nominal, _, _ = _ride(plan, effects, nominal, learned)
    assert t_nominal > t + 1.0


def _on_plan(r, distance_m: float) -> tuple[int, MidLapState]:
    """The plan's own point at ``distance_m`` (its index) as a live state."""
    i = int(np.searchsorted(r.s_m, distance_m))
    return i, MidLapState(
        distance_m=float(r.s_m[i]), speed_mps=float(r.v_mps[i]), soc=float(r.soc[i]),
        cell_temp_c=float(r.t_cell_c[i]),
    )  # fmt: skip


def test_outlook_replans_when_the_resistance_moves_and_best_effort_is_not_parked(plan):
    r = plan.result
    i, on_plan = _on_plan(r, 2000.0)
    policy = ReplanPolicy(base=plan, min_interval_s=0.0)
    policy.replan(0.0, on_plan)
    assert not policy.due(1.0, 0.0, on_plan)
    policy.learn(Learned(resistance_factor=1.3, resistance_factor_std=0.01))
    assert policy.due(2.0, 0.0, on_plan)
    assert policy.reason == 'resistance'
    hotter = policy.replan(2.0, on_plan)
    assert hotter.result.max_cell_temp_c <= T_MAX + 0.05
    assert policy.factors[0] == 1.3
    # over the limit already: the slowest plan that still rides (the lower bound, no power
    # on the straights ahead, coasts the 2.5 km left in 1500 s and stays at 43.5 °C)
    over = dataclasses.replace(on_plan, cell_temp_c=T_MAX + 0.5)
    best = policy.replan(3.0, over)
    rest = r.lap_time_s - r.t_s[i]
    assert best.result.max_cell_temp_c <= T_MAX + 1.5  # full deployment: 47.2 °C
    assert rest < best.result.lap_time_s < 1.5 * rest
    nominal = replan(plan, over)  # the nominal re-plan: nothing meets 43 °C
    assert not nominal.feasible


def test_the_energy_outlook_replans_before_the_reserve_margin_is_eaten(plan):
    """A one-lap race, reserve at the plan's end SOC: the re-plan ends ≥ reserve + 0.003
    (k σ + band); an outlook ending under reserve + k σ re-plans, one above it does not."""
    r = plan.result
    _, on_plan = _on_plan(r, 2000.0)
    reserve = float(r.final_soc)
    policy = ReplanPolicy(base=plan, min_interval_s=0.0, race=Race(laps=1, reserve_soc=reserve))
    end = policy.replan(0.0, on_plan).result.final_soc
    margin, _band = soc_margin(policy.margins, 0.0)
    assert margin == pytest.approx(0.003)
    assert reserve + margin - 1e-9 <= end <= reserve + margin + plan.settings.tol
    for delta, due in ((-1e-4, True), (1e-4, False)):
        # the same place with less charge: the outlook ends at reserve + k σ + delta
        low = dataclasses.replace(on_plan, soc=on_plan.soc - (end - reserve - 0.002 - delta))
        assert policy.due(100.0, 0.0, low) is due
        assert policy.reason == ('energy outlook' if due else '')


def test_live_limit_is_the_controllers_and_republished_when_it_moves(plan, hot):
    """``LiveLimit`` (planner node and in-process loop): the controller's limit, once per key."""
    from motorace.model.powertrain import peak_torque_nm
    from motorace.strategy.live import REPUBLISH_NM, LiveLimit

    peak = peak_torque_nm(hot)
    live = LiveLimit(hot, peak)
    assert live.at(100.0, 30.0) is None  # no plan yet
    live.plan(plan.limits)
    for s in np.linspace(-10.0, plan.limits.lap_length_m + 10.0, 300):
        for v in (-1.0, 20.0, 90.0):  # at rest, under and over the segments' speed limits
            live.current = None  # give it whatever the last one was
            want = min(plan.limits.controller_torque_nm(hot, float(s), max(v, 0.0)), peak)
            assert live.at(float(s), v) == pytest.approx(want, abs=1e-9)
    live.at(500.0, 20.0)
    assert live.at(500.0, 20.0) is None  # unchanged: not republished
    live.plan(plan.limits)  # a new plan: republished at once
    assert live.at(500.0, 20.0) == pytest.approx(live.current)
    moved = [live.at(float(s), 20.0) for s in np.linspace(0.0, plan.limits.lap_length_m, 500)]
    given = [x for x in moved if x is not None]
    assert all(abs(b - a) >= REPUBLISH_NM for a, b in itertools.pairwise(given))
