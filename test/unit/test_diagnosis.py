"""Diagnosis: residual framework, cause fit and held-out selection on virtual-bike logs.

The hidden-effect tests draw an effect and its magnitude with a seed, ride the virtual bike
of ``motorace synth`` with it (:func:`motorace.synth.hidden.synth_log`, the same ride
and sensor synthesis) and give :func:`~motorace.diagnosis.select.diagnose` only the log.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from motorace.diagnosis.causes import CATALOGUE, by_name, invisible_effects
from motorace.diagnosis.channels import Prediction
from motorace.diagnosis.log import on_grid
from motorace.diagnosis.select import (
    DiagnoseOptions,
    channel_stats,
    correlation_length,
    diagnose,
    fit_mask,
)
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.effects import EFFECTS
from motorace.synth.hidden import (
    RIDES,
    Ride,
    resolvable,
    resolvable_share,
    ride_of,
    synth_log,
    unresolved_bands,
)

# the rider effects (kind 'rider', issue 23) are fitted by diagnosis.rider, not causes
_MACHINE_EFFECTS = [
    n for n in EFFECTS if n not in invisible_effects() and EFFECTS[n].kind != 'rider'
]


@pytest.fixture(scope='module')
def tt():
    return load_vehicle('tt2018')


@pytest.fixture(scope='module')
def assen():
    return load_track('assen')


def _diagnose(vehicle, track, effects, seed, *, laps=2, imu_hz=20.0, **kw):
    log = synth_log(vehicle, track, effects, laps=laps, seed=seed, imu_rate_hz=imu_hz)
    return diagnose(vehicle, log, track=track, options=DiagnoseOptions(**kw))


def test_on_grid_interpolates_sparse_and_never_bridges_a_gap():
    t = np.array([0.0, 1.0, 2.0, 3.0, 10.0, 11.0])
    out = on_grid(t, 2.0 * t, np.array([0.5, 2.5, 6.0, 10.5, 12.0]))
    assert out[:2] == pytest.approx([1.0, 5.0])
    assert np.isnan(out[2])
    assert np.isnan(out[4])
    assert out[3] == pytest.approx(21.0)


def test_on_grid_averages_dense_white_noise():
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 100.0, 0.01)
    grid = np.arange(0.0, 100.0, 0.1)
    out = on_grid(t, 3.0 + rng.normal(0.0, 1.0, t.size), grid)
    assert np.nanmean(out) == pytest.approx(3.0, abs=0.05)
    assert np.nanstd(out) == pytest.approx(1.0 / np.sqrt(10.0), rel=0.1)  # 10 samples a cell


def test_correlation_length_white_vs_smooth():
    rng = np.random.default_rng(0)
    white = rng.normal(size=4000)
    smooth = np.convolve(white, np.ones(50) / 50, mode='same')
    assert correlation_length(white) <= 2.0
    assert 40.0 <= correlation_length(smooth) <= 120.0


def test_fit_mask_time_and_blocks():
    t = np.arange(0.0, 300.0, 1.0)
    assert fit_mask(t, 0.6, 'time', 100.0).sum() == 180
    blocks = fit_mask(t, 0.6, 'blocks', 100.0)
    assert blocks.sum() == 180
    assert blocks[0]
    assert not blocks[60]
    assert blocks[100]


def test_channel_stats_place_the_residual_in_time_and_along_the_lap():
    t = np.arange(0.0, 300.0, 0.1)
    lap = np.mod(50.0 * t, 1000.0)  # 20 s laps of 1 km
    rng = np.random.default_rng(2)
    measured = rng.normal(0.0, 0.1, t.size) + np.where((lap > 620) & (lap < 660), 2.0, 0.0)
    measured[t > 270.0] += 5.0  # the last tenth is off too
    stats = channel_stats(
        Prediction(measured=measured, predicted=np.zeros(t.size)), t, lap_m=lap,
        lap_length_m=1000.0,
    )  # fmt: skip
    assert stats['worst_span_s'] == pytest.approx([269.9, 299.9])
    assert stats['worst_lap_span_m'] == [600.0, 650.0]
    assert len(stats['rmse_by_lap_twentieth']) == 20
    assert stats['bias'] == pytest.approx(np.mean(measured))


def test_catalogue_is_the_synth_effect_catalogue(tt):
    assert [c.name for c in CATALOGUE] == _MACHINE_EFFECTS
    for c in CATALOGUE:
        e = EFFECTS[c.name]
        assert (c.unit, c.low, c.high) == (e.unit, e.low, e.high)
        assert c.nominal_value(tt) == pytest.approx(e.nominal)


def test_extend_writes_the_cause_into_the_vehicle(tt):
    extended = by_name('battery_resistance').extend(tt, 1.5)
    assert extended.battery.r0_coeffs[0] == pytest.approx(1.5 * tt.battery.r0_coeffs[0])
    assert extended.battery.r1_coeffs[3] == pytest.approx(1.5 * tt.battery.r1_coeffs[3])
    wheel = by_name('rolling_radius').extend(tt, 1.02).tyres
    assert wheel.front_rolling_radius_m == pytest.approx(1.02 * tt.tyres.front_rolling_radius_m)
    assert by_name('gps_latency_s').extend(tt, 0.3) is None


def test_null_log_baseline_at_noise_and_nothing_reported(tt, assen):
    result = _diagnose(tt, assen, {}, seed=11)
    assert result.selected == []
    base = result.baseline
    assert base['pack_voltage']['rmse'] < 0.5  # 0.5 V noise at 50 Hz, averaged to 10 Hz
    assert base['cell_temperature']['rmse'] < 0.3
    assert base['acceleration']['rmse'] < 0.3
    assert abs(base['pack_voltage']['bias']) < 0.2


def test_two_effects_both_diagnosed(tt, assen):
    result = _diagnose(tt, assen, {'battery_resistance': 1.4, 'gps_latency_s': 0.6}, seed=5)
    fitted = {c.cause: c.parameters[c.cause] for c in result.selected}
    assert fitted['battery_resistance'] == pytest.approx(1.4, rel=0.05)
    assert fitted['gps_latency_s'] == pytest.approx(0.6, abs=0.03)


@pytest.mark.slow
def test_cli_on_a_synth_bag_json_report_extend(tt, tmp_path):
    bag, ext = tmp_path / 'log.mcap', tmp_path / 'ext.yaml'
    cli = [sys.executable, '-m', 'motorace']
    subprocess.run(
        [*cli, 'synth', '--track', 'assen', '--laps', '2', '--seed', '4', '--out', str(bag),
         '--effect', 'battery_resistance=1.5'],
        check=True, capture_output=True,
    )  # fmt: skip
    done = subprocess.run(
        [*cli, '--json', 'diagnose', '--log', str(bag), '--vehicle', 'tt2018', '--track',
         'assen', '--report', str(tmp_path / 'rep'), '--extend', str(ext)],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    out = json.loads(done.stdout)
    first = out['diagnosis'][0]
    assert first['cause'] == 'battery_resistance'
    assert first['parameters']['battery_resistance'] == pytest.approx(1.5, rel=0.05)
    assert first['gain_pct'] > 80.0
    assert out['candidates'][0]['cause'] == 'battery_resistance'
    assert {'rmse', 'bias'} <= set(out['baseline']['channels']['pack_voltage'])
    assert (tmp_path / 'rep' / 'residual_pack_voltage.png').stat().st_size > 1000
    ratio = load_vehicle(ext).battery.r0_coeffs[0] / tt.battery.r0_coeffs[0]
    assert ratio == pytest.approx(first['parameters']['battery_resistance'], rel=1e-4)


def test_cli_unknown_cause_is_a_usage_error(tmp_path):
    done = subprocess.run(
        [sys.executable, '-m', 'motorace', 'diagnose', '--log', str(tmp_path / 'x.mcap'),
         '--causes', 'gremlins'],
        capture_output=True, text=True,
    )  # fmt: skip
    assert done.returncode == 2
    assert 'gremlins' in done.stderr
    assert 'Traceback' not in done.stderr


_DRAW_GAIN_PCT = 65.0  # draws give >= 65 % gain by the band; the acceptance asks 50 %
# Share of the documented range outside that band (README: measured on the seed-1000 null
# rides); the rest is below what the channel's floor lets any model resolve. The floors:
# rider pace (apexes), IMU noise and lean dynamics, acceleration noise on short straights,
# a winding that passes only ~110 °C in 19 minutes.
_MIN_SHARE = {'tyre_grip': 0.25, 'imu_lever_arm_m': 0.3, 'road_gradient': 0.45,
              'motor_derate_c': 0.65}  # fmt: skip


def _draw(name: str, rng: np.random.Generator, ride: Ride) -> float:
    """A magnitude uniform over the documented range the ride can resolve."""
    pieces = resolvable(name, unresolved_bands(ride, _DRAW_GAIN_PCT)[name])
    lengths = np.array([b - a for a, b in pieces])
    a, b = pieces[int(rng.choice(len(pieces), p=lengths / lengths.sum()))]
    return float(rng.uniform(a, b))


def _diagnose_on(ride: Ride, effects, seed: int):
    vehicle, track = load_vehicle('tt2018'), load_track(ride.track)
    log = synth_log(
        vehicle, track, effects, laps=ride.laps, seed=seed, imu_rate_hz=ride.imu_rate_hz
    )
    return diagnose(vehicle, log, track=track, options=DiagnoseOptions(split=ride.split))


_SEEDS = 5


@pytest.mark.acceptance
@pytest.mark.slow
@pytest.mark.parametrize('name', _MACHINE_EFFECTS)
def test_hidden_effect_named_recovered_gain(tt, name):
    """Named first, recovered within 20 %, held-out gain >= 50 %, in >= 90 % of 5 seeds.

    A sensor effect is never blamed on a physical cause (none selected) in >= 90 %.

    Magnitudes are uniform over the documented range minus the band the diagnosis itself
    reports as unresolvable on a null log of the same ride (its share: ``_MIN_SHARE``).
    """
    ride = ride_of([name])
    width = EFFECTS[name].high - EFFECTS[name].low
    assert resolvable_share(name, ride, _DRAW_GAIN_PCT) >= _MIN_SHARE.get(name, 0.8)
    rng = np.random.default_rng(list(EFFECTS).index(name))
    named = recovered = gained = clean = 0
    for seed in range(_SEEDS):
        value = _draw(name, rng, ride)
        result = _diagnose_on(ride, {name: value}, seed)
        first = result.candidates[0]
        own = next(c for c in result.candidates if c.cause == name)
        named += first.cause == name and first.significant
        recovered += own.parameters[name] == pytest.approx(value, rel=0.2, abs=0.05 * width)
        gained += own.gain_pct >= 50.0
        clean += EFFECTS[name].kind == 'physical' or all(
            c.kind == 'sensor' for c in result.selected
        )
    assert named >= 0.9 * _SEEDS
    assert clean >= 0.9 * _SEEDS
    assert recovered >= 0.9 * _SEEDS
    assert gained >= 0.9 * _SEEDS


@pytest.mark.slow
def test_unresolvable_magnitudes_name_no_other_cause():
    """Inside its band an effect may go unnamed, but nothing else is blamed for it."""
    for seed, name in enumerate(('battery_resistance', 'aero_drag', 'gps_latency_s')):
        lo, hi = unresolved_bands(Ride(), _DRAW_GAIN_PCT)[name]
        nominal = EFFECTS[name].nominal
        value = nominal + 0.5 * ((hi if hi > nominal else lo) - nominal)
        selected = {c.cause for c in _diagnose_on(Ride(), {name: value}, seed).selected}
        assert selected <= {name}


@pytest.mark.acceptance
@pytest.mark.slow
def test_null_logs_report_nothing():
    """10 seeds of 2 laps of Assen and 2 of every longer test ride: nothing in >= 90 %."""
    rides = [(Ride(), seed) for seed in range(100, 110)]
    rides += [(ride, seed) for ride in set(RIDES.values()) for seed in (110, 111)]
    reported = [ride for ride, seed in rides if _diagnose_on(ride, {}, seed).selected]
    assert len(reported) <= 0.1 * len(rides), reported


@pytest.mark.acceptance
@pytest.mark.slow
def test_two_hidden_effects_over_seeds():
    rng = np.random.default_rng(3)
    pairs = [('battery_resistance', 'aero_drag'), ('gps_latency_s', 'battery_hysteresis'),
             ('rolling_radius', 'battery_entropic_heat'), ('headwind_mps', 'battery_resistance'),
             ('imu_lever_arm_m', 'gps_latency_s'), ('tyre_grip', 'battery_resistance'),
             ('road_gradient', 'gps_latency_s'), ('aero_drag', 'battery_hysteresis'),
             ('motor_derate_c', 'battery_resistance'),
             ('headwind_mps', 'rolling_radius')]  # fmt: skip
    both = 0
    for seed, pair in enumerate(pairs):
        ride = ride_of(pair)
        effects = {n: _draw(n, rng, ride) for n in pair}
        result = _diagnose_on(ride, effects, seed)
        both += set(pair) <= {c.cause for c in result.selected}
    assert both >= 0.8 * len(pairs)


@pytest.mark.xfail(
    strict=True,
    reason='open (issue 22): 2 of 5 pairs found jointly (0.8 asked). Resistance 1.65 + '
    'hysteresis 0.056: named resistance + current offset -3.6 A (both chains read the '
    'current: the offset takes the hysteresis heat); drag 0.966 + headwind 3.9 m/s: the wind '
    'alone; gps latency + rolling radius 1.0076: latency + aero drag 1.04 (the radius moves '
    'the drive force the acceleration channel reads)',
)
@pytest.mark.slow
def test_two_effects_on_one_channel():
    """Causes sharing a channel: both named, also where neither alone explains the rest."""
    rng = np.random.default_rng(5)
    pairs = [('battery_resistance', 'battery_hysteresis'), ('aero_drag', 'road_gradient'),
             ('aero_drag', 'headwind_mps'), ('battery_resistance', 'battery_entropic_heat'),
             ('gps_latency_s', 'rolling_radius')]  # fmt: skip
    both = 0
    for seed, pair in enumerate(pairs, start=20):
        ride = ride_of(pair)
        effects = {n: _draw(n, rng, ride) for n in pair}
        both += set(pair) <= {c.cause for c in _diagnose_on(ride, effects, seed).selected}
    assert both >= 0.8 * len(pairs)


@pytest.mark.slow
def test_masking_pair_found_jointly():
    """More drag and a wind that is a tailwind on the held-out lap: each alone fails there."""
    effects = {'aero_drag': 1.045, 'headwind_mps': 1.681}
    result = _diagnose_on(Ride(), effects, 27)
    singles = {c.cause: c for c in result.candidates}
    assert singles['aero_drag'].gain_pct < 0
    assert singles['headwind_mps'].gain_pct < 0
    fitted = {c.cause: c.parameters[c.cause] for c in result.selected}
    assert fitted['aero_drag'] == pytest.approx(1.045, abs=0.02)
    assert fitted['headwind_mps'] == pytest.approx(1.681, rel=0.2)
