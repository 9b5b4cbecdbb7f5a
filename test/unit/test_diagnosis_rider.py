"""The rider as measured: hidden rider effects fitted back from virtual-bike logs."""

import dataclasses

import numpy as np
import pytest

from motorace.diagnosis.channels import Context
from motorace.diagnosis.rider import (
    FIT_RANGES,
    attribute_corners,
    fit_rider,
    lap_positions,
    utilisation_profile,
)
from motorace.diagnosis.select import DiagnoseOptions, diagnose, fit_mask
from motorace.errors import DataError
from motorace.io.params import load_vehicle
from motorace.io.tracks import load_track
from motorace.model.effects import EFFECTS
from motorace.model.rider import RiderParams
from motorace.synth.hidden import synth_log
from motorace.synth.session import Rider, corner_fractions, split_seed


@pytest.fixture(scope='module')
def tt():
    return load_vehicle('tt2018')


@pytest.fixture(scope='module')
def assen():
    return load_track('assen')


def _fit(tt, track, effects, seed, laps, names, split='time'):
    log = synth_log(tt, track, effects, laps=laps, seed=seed, imu_rate_hz=20.0)
    ctx = Context(tt, log, track)
    return fit_rider(ctx, fit_mask(log.t_s, 0.6, split, 20.0), names), ctx


def test_ranges_are_the_synth_rider_effects():
    assert [f'rider_{n}' for n in FIT_RANGES] == [n for n in EFFECTS if n.startswith('rider_')]


def test_hidden_gentle_braking_is_fitted_back(tt, assen):
    """One lap of Assen, brake utilisation 0.7: recovered within 5 %, held-out gain > 50 %."""
    fit, ctx = _fit(tt, assen, {'rider_brake_utilisation': 0.7}, 3, 1, ['brake_utilisation'])
    assert fit.parameters['brake_utilisation'] == pytest.approx(0.7, rel=0.05)
    assert fit.gain_pct > 50.0
    assert fit.at_bound == {'brake_utilisation': False}
    lap, point = lap_positions(ctx)
    assert lap.max() == 0
    assert point.max() > 0.95 * assen.n_points
    prof = utilisation_profile(ctx, fit.rider)
    used = prof['used_mps'] / prof['envelope_mps']
    assert np.nanmax(used) < 1.05
    assert np.nanmin(used) < 0.9  # the braking zones
    assert np.all(prof['rider_mps'] <= prof['envelope_mps'] + 1e-9)


def test_far_bound_is_flagged_not_measured(tt, assen):
    """A real rider beyond the range (braking at 45 %): the fit ends at 0.6 and says so."""
    beyond = dataclasses.replace(tt, rider=RiderParams(brake_utilisation=0.45))
    log = synth_log(beyond, assen, laps=1, seed=5, imu_rate_hz=20.0)
    ctx = Context(tt, log, assen)
    fit = fit_rider(ctx, fit_mask(log.t_s, 0.6, 'time', 100.0), ['brake_utilisation'])
    assert fit.parameters['brake_utilisation'] == pytest.approx(0.6, abs=1e-3)
    assert fit.at_bound == {'brake_utilisation': True}
    with pytest.raises(DataError, match='unknown parameter'):
        fit_rider(ctx, np.ones(log.t_s.size, bool), ['brake'])


def _attribute(tt, track, effects, seed, laps=1):
    log = synth_log(tt, track, effects, laps=laps, seed=seed, imu_rate_hz=20.0)
    ctx = Context(tt, log, track)
    return attribute_corners(ctx, fit_mask(log.t_s, 0.6, 'time', 100.0), ['corner_utilisation'])


@pytest.mark.slow
@pytest.mark.parametrize(
    ('effects', 'verdict'),
    [({'rider_corner_utilisation': 0.86}, 'rider'), ({'tyre_grip': 0.86}, 'grip')],
)
def test_rider_or_grip_by_the_speed_profile(tt, assen, effects, verdict):
    """A corner margin leaves the entries and exits fast; a grip loss limits them too."""
    att = _attribute(tt, assen, effects, 6)
    assert att.verdict == verdict
    r = att.rmse_mps
    other = 'grip' if verdict == 'rider' else 'rider'
    assert r[verdict] < 0.9 * r[other]
    if verdict == 'grip':
        assert att.grip == pytest.approx(0.86, abs=0.03)
    else:
        assert att.rider.parameters['corner_utilisation'] == pytest.approx(0.86, abs=0.03)


@pytest.mark.acceptance
@pytest.mark.slow
@pytest.mark.parametrize(
    ('effect_names', 'verdict', 'track'),
    [
        (('rider_corner_utilisation',), 'rider', 'jerez'),
        (('tyre_grip',), 'grip', 'mugello'),
        (('rider_corner_utilisation', 'tyre_grip'), 'both', 'sachsenring'),
    ],
)
def test_rider_never_grip_grip_still_grip(tt, effect_names, verdict, track):
    """5 seeds, magnitudes 0.82-0.92: the verdict is right in >= 90 % (both: >= 80 %)."""
    course = load_track(track)
    rng = np.random.default_rng(7)
    right = 0
    for seed in range(5):
        effects = {n: float(rng.uniform(0.82, 0.92)) for n in effect_names}
        att = _attribute(tt, course, effects, 100 + seed, laps=2)
        print(effects, att.as_dict())
        right += att.verdict == verdict
    assert right >= (4 if verdict == 'both' else 5)


@pytest.mark.acceptance
@pytest.mark.slow
@pytest.mark.parametrize(
    ('effect', 'named'),
    [('rider_corner_utilisation', 'rider_corner_utilisation'), ('tyre_grip', 'tyre_grip')],
)
def test_default_diagnosis_rider_is_named_rider_grip_is_named_grip(tt, effect, named):
    """Without --fit-rider, 5 seeds on tracks the check was not tuned to, 0.83-0.91.

    A rider's corner margin is never named ``tyre_grip`` and a grip loss is (>= 90 %).
    """
    tracks = ('silverstone_gp', 'phillip_island', 'assen', 'silverstone_gp', 'phillip_island')
    values = (0.83, 0.91, 0.87, 0.85, 0.89)
    right = 0
    for k, (track, value) in enumerate(zip(tracks, values, strict=True)):
        course = load_track(track)
        log = synth_log(tt, course, {effect: value}, laps=2, seed=300 + k, imu_rate_hz=20.0)
        result = diagnose(tt, log, track=course, options=DiagnoseOptions(explain=False))
        causes = [c['cause'] for c in result.as_dict()['diagnosis']]
        print(effect, track, value, causes, result.as_dict()['rider_check'])
        right += named in causes and (effect == 'tyre_grip' or 'tyre_grip' not in causes)
    assert right >= 5


@pytest.mark.acceptance
@pytest.mark.slow
@pytest.mark.parametrize(
    ('name', 'track', 'laps'),
    [
        ('rider_corner_utilisation', 'jerez', 2),
        ('rider_brake_utilisation', 'mugello', 2),
        ('rider_liftoff_s', 'jerez', 2),
        ('rider_throttle_pickup_s', 'sachsenring', 2),
        ('rider_warmup_utilisation', 'assen', 3),
        ('rider_fatigue_per_km', 'assen', 4),
    ],
)
def test_hidden_rider_effect_recovered_with_gain(tt, name, track, laps):
    """5 seeds, magnitudes across the range outside ~nominal: within 20 %, gain >= 50 %.

    Warm-up and fatigue change over the session: fitted on the first 60 % of every 20 s
    block (``split='blocks'``), so that the held-out part sees them too.
    """
    e = EFFECTS[name]
    course = load_track(track)
    field = name.removeprefix('rider_')
    names = ['corner_utilisation', field] if field != 'corner_utilisation' else [field]
    rng = np.random.default_rng(23)
    near, far = (e.high, e.low) if e.nominal == e.high else (e.low, e.high)
    ok = 0
    for seed in range(5):
        value = float(near + (far - near) * rng.uniform(0.35, 0.95))
        split = 'blocks' if field in ('warmup_utilisation', 'fatigue_per_km') else 'time'
        fit, _ = _fit(tt, course, {name: value}, seed, laps, names, split)
        print(name, round(value, 4), fit.as_dict())
        width = e.high - e.low
        ok += (
            fit.parameters[field] == pytest.approx(value, rel=0.2, abs=0.05 * width)
            and fit.gain_pct >= 50.0
        )
    assert ok >= 5


def _ridden_utilisation(track, utilisation, seed, laps=1):
    """The corner utilisation a ``motorace synth --seed`` log's laps show: ``u f²``.

    The virtual rider takes each lap at a fraction ``f`` of the corner speed limit of the
    rider ``u`` (:func:`~motorace.synth.session.corner_fractions`, ``f_lap ~ N(0.99, 0.02)``
    and the local noise, from the rider's seed of ``seed``); a corner's lateral
    acceleration goes as ``v²``, so a lap at ``f`` uses ``u f²`` of a_y,max.
    """
    rider_seed, _ = split_seed(seed)
    step = float(np.median(track.ds_m))
    f = corner_fractions(Rider(), track.n_points, laps, step, rider_seed)
    return utilisation * float(np.mean(f * f))


@pytest.mark.slow
def test_cli_fit_rider_json_extend_report(tmp_path, capsys, assen):
    """A hidden corner margin: the rider in the JSON and the extended file, not tyre_grip."""
    import json

    import yaml

    from motorace.cli import main

    bag = tmp_path / 'x.mcap'
    synth = ['synth', '--track', 'assen', '--laps', '1', '--seed', '12', '--out', str(bag)]
    assert main([*synth, '--effect', 'rider_corner_utilisation=0.86']) == 0
    capsys.readouterr()
    ext, rep = tmp_path / 'ext.yaml', tmp_path / 'rep'
    argv = ['--json', 'diagnose', '--log', str(bag), '--track', 'assen', '--fit-rider']
    assert main([*argv, '--extend', str(ext), '--report', str(rep)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['rider']['attribution']['verdict'] == 'rider'
    assert 'tyre_grip' not in [d['cause'] for d in out['diagnosis']]
    # the default selection's own check already named the rider, not the grip
    check = out['rider_check']
    assert check['verdict'] == 'rider'
    r = check['heldout_speed_rmse_mps']
    assert r['rider'] < 0.9 * r['grip'] < 0.9 * r['nominal']
    # seed 12 rides its lap at f = 0.964 of the 0.86 rider's corner speeds: 0.86 f² = 0.799
    ridden = _ridden_utilisation(assen, 0.86, 12)
    assert check['corner_utilisation'] == pytest.approx(ridden, abs=0.03)
    named = {d['cause']: d for d in out['diagnosis']}
    assert named['rider_corner_utilisation']['kind'] == 'rider'
    assert 'tyre_grip' in [d['cause'] for d in out['dropped']]
    u = out['rider']['parameters']['corner_utilisation']
    assert u == pytest.approx(ridden, rel=0.1)  # 1 lap, three parameters: within 10 %
    written = yaml.safe_load(ext.read_text())
    assert written['rider']['corner_utilisation'] == pytest.approx(u, abs=1e-4)
    assert written['tyres']['lambda_mu_y_front'] == 0.9  # the file's grip, untouched
    assert (rep / 'rider_utilisation.png').stat().st_size > 10_000


def test_rider_check_names_the_rider_in_the_diagnosis_json_and_text():
    """A check that calls a selected grip loss the rider's: named, flagged, rendered."""
    from motorace.commands.diagnose import render
    from motorace.diagnosis.rider import GripCheck, RiderFit
    from motorace.diagnosis.select import Diagnosis

    fit = RiderFit(
        rider=RiderParams(corner_utilisation=0.86), parameters={'corner_utilisation': 0.86},
        at_bound={'corner_utilisation': False}, rmse_before_mps=1.6, rmse_after_mps=0.4,
        gain_pct=75.0, laps=2,
    )  # fmt: skip
    rmse = {'nominal': 1.6, 'rider': 0.4, 'grip': 0.8}
    check = GripCheck(verdict='rider', grip=0.87, rider=fit, rmse_mps=rmse)
    result = Diagnosis(baseline={}, candidates=[], selected=[], effects={}, rider_check=check)
    out = result.as_dict()
    assert out['diagnosis'] == [
        {'cause': 'rider_corner_utilisation', 'kind': 'rider', 'gain_pct': 75.0,
         'parameters': {'rider_corner_utilisation': 0.86}, 'at_bound': False}
    ]  # fmt: skip
    assert out['rider_check']['heldout_speed_rmse_mps'] == rmse
    assert 'to 0.4 m/s, a grip loss to 0.8 m/s' in check.reason()
    text = render({'damage': None, 'baseline': {'channels': {}}, 'candidates': [], **out})
    assert 'diagnosis: rider_corner_utilisation' in text
    assert 'tyre_grip against the rider: rider' in text
    grip = dataclasses.replace(check, verdict='grip')
    assert Diagnosis(baseline={}, candidates=[], selected=[], effects={},
                     rider_check=grip).as_dict()['diagnosis'] == []  # fmt: skip
