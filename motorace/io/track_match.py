"""Which course a bag was ridden on, from its GPS fixes (``motorace run --bag``).

A bag records no course name, but its ``NavSatFix`` fixes lie on one: :func:`match_course`
compares up to :data:`MAX_FIXES` valid fixes, spread over the session, with the centre line
of every shipped course (the raw points of ``motorace/data/tracks``, segment by segment) and
names the course on which at least :data:`MIN_SHARE` of them lie within :data:`NEAR_M`.
:func:`share_on_track` gives the same share for one given course, to warn when an explicit
``--track`` is not the bag's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motorace.io.tracks import available_tracks, read_bag_trace, read_json_trace, resolve_track
from motorace.model.track import Track, azimuthal_equidistant

__all__ = ['MAX_FIXES', 'MIN_SHARE', 'NEAR_M', 'CourseMatch', 'match_course', 'share_on_track']

#: A fix within this distance of a course's centre line is on it [m] (width, GPS noise).
NEAR_M = 30.0
#: Share of the fixes that must lie on a course for the bag to be of that course.
MIN_SHARE = 0.8
#: Fixes compared, evenly spread over the session.
MAX_FIXES = 300
_MAX_PATH_POINTS = 2000  # of a processed track, for memory (fixes × points)
_FAR_M = 20_000.0  # a course whose points are all this far from the fixes is not compared


@dataclass(frozen=True)
class CourseMatch:
    """The shipped course a bag's fixes lie on, and how many of them do."""

    track: str
    share: float
    fixes: int


def bag_fixes(bag: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Up to :data:`MAX_FIXES` valid fixes ``(lat_deg, lon_deg)`` of the bag's first fix topic.

    Raises :class:`~motorace.errors.BagError` when the bag has no fix topic or too few fixes.
    """
    trace = read_bag_trace(Path(bag), lap=None)
    pick = np.unique(np.linspace(0, trace.lat_deg.size - 1, MAX_FIXES).round().astype(int))
    return trace.lat_deg[pick], trace.lon_deg[pick]


def _distance_to_path(
    path_e: np.ndarray, path_n: np.ndarray, fix_e: np.ndarray, fix_n: np.ndarray
) -> np.ndarray:
    """Distance of each fix to the polyline through the path points (closed) [m]."""
    a = np.column_stack([path_e, path_n])
    b = np.roll(a, -1, axis=0)
    p = np.column_stack([fix_e, fix_n])[:, None, :]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    nearest = a + t[..., None] * ab
    return np.sqrt(((p - nearest) ** 2).sum(-1)).min(axis=1)


def _share(path_e: np.ndarray, path_n: np.ndarray, fix_e: np.ndarray, fix_n: np.ndarray) -> float:
    return float(np.mean(_distance_to_path(path_e, path_n, fix_e, fix_n) <= NEAR_M))


def match_course(lat_deg: np.ndarray, lon_deg: np.ndarray) -> CourseMatch | None:
    """The shipped course with the most fixes on it, if at least :data:`MIN_SHARE` are."""
    lat0, lon0 = float(np.mean(lat_deg)), float(np.mean(lon_deg))
    fix_e, fix_n = azimuthal_equidistant(lat_deg, lon_deg, lat0, lon0)
    best: CourseMatch | None = None
    for name in available_tracks():
        trace = read_json_trace(resolve_track(name))
        east, north = azimuthal_equidistant(trace.lat_deg, trace.lon_deg, lat0, lon0)
        if np.hypot(east, north).min() > _FAR_M:
            continue
        share = _share(east, north, fix_e, fix_n)
        if share >= MIN_SHARE and (best is None or share > best.share):
            best = CourseMatch(track=name, share=share, fixes=int(lat_deg.size))
    return best


def share_on_track(track: Track, lat_deg: np.ndarray, lon_deg: np.ndarray) -> float:
    """Share of the fixes within :data:`NEAR_M` of the processed ``track``'s centre line."""
    fix_e, fix_n = azimuthal_equidistant(
        lat_deg, lon_deg, track.centre_lat_deg, track.centre_lon_deg
    )
    step = -(-track.east_m.size // _MAX_PATH_POINTS)  # the path is piecewise linear anyway
    return _share(track.east_m[::step], track.north_m[::step], fix_e, fix_n)
