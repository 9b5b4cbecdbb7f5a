"""The course of a bag from its GPS fixes, and ``motorace run``'s choice of course."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from motorace.commands.run import DEFAULT_TRACK, _course
from motorace.io.bags import navsatfix_msg, write_bag
from motorace.io.track_match import NEAR_M, bag_fixes, match_course, share_on_track
from motorace.io.tracks import load_track, read_json_trace, resolve_track
from motorace.model.track import EARTH_RADIUS_M

M_PER_DEG = EARTH_RADIUS_M * np.pi / 180.0


def _ride(track: str, n: int = 400, noise_m: float = 4.0, seed: int = 3):
    """Fixes along a shipped course's points (interpolated), with GPS noise."""
    trace = read_json_trace(resolve_track(track))
    k = np.linspace(0.0, trace.lat_deg.size - 1.0, n)
    lat = np.interp(k, np.arange(trace.lat_deg.size), trace.lat_deg)
    lon = np.interp(k, np.arange(trace.lon_deg.size), trace.lon_deg)
    rng = np.random.default_rng(seed)
    lat = lat + rng.normal(0.0, noise_m / M_PER_DEG, n)
    lon = lon + rng.normal(0.0, noise_m / M_PER_DEG, n) / np.cos(np.radians(lat))
    return lat, lon


def _bag(path, lat, lon, status=0):
    items = [
        ('/gps/fix', navsatfix_msg(int(1e9 + k * 1e8), latitude_deg=a, longitude_deg=b,
                                   status=status), int(1e9 + k * 1e8))
        for k, (a, b) in enumerate(zip(lat, lon, strict=True))
    ]  # fmt: skip
    write_bag(path, items)
    return path


@pytest.mark.parametrize('track', ['jerez', 'assen', 'isle_of_man_tt'])
def test_fixes_on_a_course_name_it(track):
    lat, lon = _ride(track)
    match = match_course(lat, lon)
    assert match is not None
    assert match.track == track
    assert match.share > 0.95
    assert match.fixes == lat.size


def test_fixes_off_every_course_name_none():
    lat, lon = _ride('jerez')
    assert match_course(lat + 0.01, lon) is None  # 1.1 km north of the circuit
    assert match_course(np.full(50, 10.0), np.full(50, 10.0)) is None  # nowhere near


def test_share_on_a_processed_track_counts_fixes_within_near_m():
    track = load_track('jerez')
    lat, lon = _ride('jerez', noise_m=0.0)
    assert share_on_track(track, lat, lon) > 0.98
    shifted = lat + (NEAR_M + 40.0) / M_PER_DEG  # 70 m north: at most the crossing parts
    assert share_on_track(track, shifted, lon) < 0.5
    assert share_on_track(load_track('assen'), lat, lon) == 0.0


def _args(bag, track=None):
    return argparse.Namespace(bag=str(bag) if bag else None, track=track)


def test_run_takes_the_course_from_the_bag(tmp_path, capsys):
    bag = _bag(tmp_path / 'ride.mcap', *_ride('assen', n=120))
    lat, _ = bag_fixes(bag)
    assert lat.size == 120
    assert _course(_args(bag)) == ('assen', 'bag')
    assert 'course assen (from the bag: 100% of 120 GPS fixes)' in capsys.readouterr().err


def test_run_warns_when_the_track_is_not_the_bags(tmp_path, capsys):
    bag = _bag(tmp_path / 'ride.mcap', *_ride('assen', n=120))
    assert _course(_args(bag, 'jerez')) == ('jerez', 'given')
    err = capsys.readouterr().err
    assert err.count('\n') == 1
    assert 'warning: --track jerez: 0% of the bag' in err
    assert 'lie on assen (100%' in err
    assert _course(_args(bag, 'assen')) == ('assen', 'given')
    assert capsys.readouterr().err == ''


def test_run_says_which_default_when_the_bag_knows_no_course(tmp_path, capsys):
    lat, lon = _ride('jerez', n=60)
    off = _bag(tmp_path / 'off.mcap', lat + 0.05, lon)
    assert _course(_args(off)) == (DEFAULT_TRACK, 'default')
    assert f'course {DEFAULT_TRACK} (the default' in capsys.readouterr().err
    nofix = _bag(tmp_path / 'nofix.mcap', lat, lon, status=-1)
    assert _course(_args(nofix)) == (DEFAULT_TRACK, 'default')
    err = capsys.readouterr().err
    assert 'valid fixes' in err
    assert 'set --track' in err
    assert _course(_args(None)) == (DEFAULT_TRACK, 'default')
    assert _course(_args(None, 'mugello')) == ('mugello', 'given')
