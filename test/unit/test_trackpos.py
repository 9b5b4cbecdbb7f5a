"""Track position: map matching, speed fusion and lap crossings on a synthetic course."""

import dataclasses
import math

import numpy as np
import pytest
from estimation_synth import gps_fixes, tt_like_lap

from motorace.errors import TrackError
from motorace.estimation.trackpos import CoursePath, TrackPosition
from motorace.io.tracks import load_track
from motorace.model.sensors import GpsParams

LAPS = 3
GPS = GpsParams(rate_hz=5.0, latency_s=0.25, position_noise_m=3.0, speed_noise_mps=0.1)


@pytest.fixture(scope='module')
def lap():
    return tt_like_lap(seed=1)


@pytest.fixture(scope='module')
def path(lap):
    s = np.arange(0.0, lap.length, 5.0)  # the 5 m step of motorace.model.track
    east = np.interp(s, lap.path_s, lap.path_east)
    north = np.interp(s, lap.path_s, lap.path_north)
    return CoursePath(s, east, north, closed=True)


@pytest.fixture(scope='module')
def sensors(lap):
    rng = np.random.default_rng(5)
    fixes = gps_fixes(lap, rng, rate_hz=5.0, latency_s=0.25, pos_noise=3.0, laps=LAPS)
    period = _period(lap)
    wheel_t = np.arange(0.0, LAPS * period, 0.02)
    true_v = np.interp(wheel_t % period, lap.t, lap.speed)
    wheel_v = 1.02 * true_v + rng.normal(0.0, 0.2, wheel_t.size)  # 2 % radius error
    return fixes, wheel_t, wheel_v


def _period(lap):
    return lap.t[-1] + (lap.t[1] - lap.t[0])


def _s_error(lap, path, out):
    period = _period(lap)
    truth = np.interp(out.t_s % period, lap.t, lap.s) + lap.length * np.floor(out.t_s / period)
    err = out.x[:, 0] - truth
    return (err + path.length_m / 2) % path.length_m - path.length_m / 2


def _run(path, sensors, fixes=None, wheel=True, gps=GPS):
    f, wt, wv = sensors
    f = f if fixes is None else fixes
    t_out = np.arange(1.0, f.t[-1], 0.1)
    tp = TrackPosition(path, gps)
    if wheel:
        return tp.replay(t_out, f.t, f.east, f.north, f.speed, wt, wv)
    return tp.replay(t_out, f.t, f.east, f.north, f.speed)


@pytest.fixture(scope='module')
def nominal(path, sensors):
    return _run(path, sensors)


def _rms(x):
    return float(np.sqrt(np.mean(x**2)))


def test_arc_length_error_below_5_m_with_3_m_gps_noise(lap, path, nominal):
    assert _rms(_s_error(lap, path, nominal)) < 5.0


def _crossings(lap, out):
    """True and found crossings, leaving out the last second (the data end at a line)."""
    end = out.t_s[-1] - 1.0
    expected = _period(lap) * np.arange(1, LAPS + 1)
    return expected[expected < end], out.crossings_s[out.crossings_s < end]


def test_all_lap_crossings_found(lap, nominal):
    expected, found = _crossings(lap, nominal)
    assert expected.size == LAPS - 1
    assert found.size == expected.size
    np.testing.assert_allclose(found, expected, atol=0.05)


def test_speed_and_wheel_scale(lap, nominal):
    true_v = np.interp(nominal.t_s % _period(lap), lap.t, lap.speed)
    assert _rms(nominal.x[:, 1] - true_v) < 0.3
    assert nominal.x[-1, 3] == pytest.approx(1.02, abs=0.005)


def test_gps_only_still_meets_the_target(lap, path, sensors):
    out = _run(path, sensors, wheel=False)
    assert _rms(_s_error(lap, path, out)) < 5.0


def test_latency_matters(lap, path, sensors, nominal):
    ignored = dataclasses.replace(GPS, latency_s=0.0)  # fixes really are 0.25 s old
    out = _run(path, sensors, gps=ignored)
    assert _rms(_s_error(lap, path, out)) > 3 * _rms(_s_error(lap, path, nominal))


def test_survives_dropout_outliers_and_nan(lap, path, sensors):
    fixes = sensors[0]
    keep = (fixes.t < 150.0) | (fixes.t > 160.0)  # 10 s without GPS
    east, north = fixes.east.copy(), fixes.north.copy()
    east[::37] += 150.0  # jumps far off the course
    north[7::41] += 25.0  # plausible but wrong: gated by the innovation
    east[11::53] = np.nan
    bad = dataclasses.replace(fixes, t=fixes.t[keep], east=east[keep], north=north[keep])
    out = _run(path, sensors, fixes=dataclasses.replace(bad, speed=fixes.speed[keep]))
    assert _rms(_s_error(lap, path, out)) < 5.0
    assert out.gps_status.count('gated') >= np.sum(keep[::37])
    assert 'nan' in out.gps_status
    expected, found = _crossings(lap, out)
    np.testing.assert_allclose(found, expected, atol=0.1)


def test_reacquires_after_confident_drift(lap, path, sensors):
    fixes, wheel_t, wheel_v = sensors
    keep = (fixes.t < 100.0) | (fixes.t > 160.0)  # a minute without GPS ...
    lost = dataclasses.replace(
        fixes, t=fixes.t[keep], east=fixes.east[keep], north=fixes.north[keep],
        speed=fixes.speed[keep],
    )  # fmt: skip
    gap = (wheel_t > 100.0) & (wheel_t < 160.0)
    slipping = np.where(gap, 1.1 * wheel_v, wheel_v)  # ... while the wheel reads 10 % high
    out = _run(path, (lost, wheel_t, slipping), fixes=lost)
    err = _s_error(lap, path, out)
    assert abs(err[np.searchsorted(out.t_s, 159.9)]) > 150.0  # drifted beyond the window
    assert out.gps_status.count('gated') >= 5  # rejected, then re-acquired globally
    assert _rms(err[out.t_s > 175.0]) < 5.0


@pytest.mark.parametrize('mid_s', [20.0, 95.0])
def test_a_start_without_any_speed_locks_on_within_a_second(lap, path, sensors, mid_s):
    """Started mid-lap from a fix before any speed message (the bike at racing speed).

    Was: 0 ± 2 m/s, so the next fixes were gated while the estimate stood still, tens of
    metres behind (the DDS pipeline on a loaded machine: no /gps/vel before the first fix).
    """
    fixes = sensors[0]
    k = int(np.searchsorted(fixes.t, mid_s))
    tp = TrackPosition(path, GPS)
    state = tp.initial(fixes.t[k], fixes.east[k], fixes.north[k], None)
    for j in range(k + 1, k + 1 + int(2 * GPS.rate_hz)):  # two seconds of fixes alone
        state = tp.predict(state, fixes.t[j] - state.t_s)
        state, _ = tp.update_gps_position(state, fixes.east[j], fixes.north[j])
        period = _period(lap)
        true_s = np.interp(state.t_s % period, lap.t, lap.s)
        true_v = np.interp(state.t_s % period, lap.t, lap.speed)
        err = (state.filt.x[0] - true_s + path.length_m / 2) % path.length_m - path.length_m / 2
        if fixes.t[j] - fixes.t[k] >= 1.0:
            assert abs(err) < 6.0  # 3 m GPS noise at 5 Hz
    assert state.filt.x[1] == pytest.approx(true_v, abs=10.0)  # from 3 m positions alone
    assert true_v > 20.0  # it was moving


def test_projection_known_answers():
    # a 100 m × 100 m square, anticlockwise from the origin
    e = np.array([0.0, 100.0, 100.0, 0.0])
    n = np.array([0.0, 0.0, 100.0, 100.0])
    sq = CoursePath([0.0, 100.0, 200.0, 300.0], e, n, closed=True)
    assert sq.length_m == pytest.approx(400.0)
    p = sq.project(50.0, 3.0)  # inside the square: left of the first edge
    assert p.s_m == pytest.approx(50.0)
    assert p.offset_m == pytest.approx(3.0)
    p = sq.project(-2.0, 50.0)  # outside, on the closing edge (right of travel)
    assert p.s_m == pytest.approx(350.0)
    assert p.offset_m == pytest.approx(-2.0)
    assert sq.project(50.0, 3.0, near_s_m=390.0, window_m=80.0).s_m == pytest.approx(50.0)
    east, north = sq.position([150.0, 450.0])
    np.testing.assert_allclose(east, [100.0, 50.0])
    np.testing.assert_allclose(north, [50.0, 0.0])


def test_from_track_and_bad_inputs(lap):
    @dataclasses.dataclass
    class FakeTrack:  # the fields of motorace.model.track.Track that are used
        s_m: np.ndarray
        east_m: np.ndarray
        north_m: np.ndarray
        closed: bool
        length_m: float

    theta = np.linspace(0, 2 * math.pi, 629)[:-1]
    r = 100.0
    track = FakeTrack(r * theta, r * np.cos(theta), r * np.sin(theta), True, 2 * math.pi * r)
    circle = CoursePath.from_track(track)
    assert circle.project(0.0, 90.0).s_m == pytest.approx(r * math.pi / 2, abs=0.1)
    with pytest.raises(TrackError, match='strictly increasing'):
        CoursePath([0.0, 0.0, 1.0], [0, 1, 2], [0, 0, 0], closed=False)
    tp = TrackPosition(circle, GPS)
    with pytest.raises(TrackError, match='from the course'):
        tp.initial(0.0, 500.0, 500.0, 10.0)


def test_track_prediction_counts_every_crossing_of_a_long_gap():
    track = load_track('jerez')
    path = CoursePath.from_track(track)
    tp = TrackPosition(path, GpsParams())
    state = tp.initial(0.0, float(track.east_m[0]), float(track.north_m[0]), 30.0)
    s0 = state.filt.x[0]
    out = tp.predict(state, 10_000.0)  # 300 km: 68 laps of Jerez
    n = math.floor((s0 + 300_000.0) / path.length_m)
    assert len(out.laps) == n
    want = [(k * path.length_m - s0) / 30.0 for k in range(1, n + 1)]
    assert np.allclose(out.laps, want, rtol=1e-9)
