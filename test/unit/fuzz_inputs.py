"""Shared pieces of the fuzz tests (cores here, nodes in test/integration/test_fuzz_nodes.py).

``MOTORACE_FUZZ_EXAMPLES`` sets the hypothesis examples per test (default :data:`DEFAULT`,
well under a minute in total); each example is a burst of up to :data:`BURST` generated
inputs (``MOTORACE_FUZZ_BURST``, the node tests allow 3× as many; at least
``MOTORACE_FUZZ_MIN_BURST``) followed by a good stream that must recover within
:data:`RECOVER` samples. The
generated inputs are counted per node and topic in :data:`COUNTS` and, with
``MOTORACE_FUZZ_REPORT=<path>``, written there as JSON at the end of the session with the
outcomes per node (callback exceptions, non-finite publishes, withheld outputs; for the
acceptance figure: >= 10,000 per topic per node, ``./scripts/bench fuzz``).
``MOTORACE_FUZZ_SHRINK=0`` skips hypothesis' shrinking (a long run reports its first failure
at once instead of minimising a 150-message burst).
"""

from __future__ import annotations

import json
import math
import os
from collections import Counter
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, Phase, settings
from hypothesis import strategies as st

from motorace.model.track import Track

DEFAULT = 10
BURST = int(os.environ.get('MOTORACE_FUZZ_BURST', 12))
"""Longest burst of generated inputs per example (``MOTORACE_FUZZ_BURST``)."""
MIN_BURST = int(os.environ.get('MOTORACE_FUZZ_MIN_BURST', 1))
"""Shortest burst (``MOTORACE_FUZZ_MIN_BURST``: long bursts for the acceptance count)."""
RECOVER = 60
"""Good samples per input after which every output must be published again."""
EXAMPLES = int(os.environ.get('MOTORACE_FUZZ_EXAMPLES', DEFAULT))
SHRINK = os.environ.get('MOTORACE_FUZZ_SHRINK', '1') != '0'
COUNTS: Counter[str] = Counter()
"""Generated inputs per ``'node topic'``."""
OUTCOMES: Counter[str] = Counter()
"""``'node crashes'``, ``'node nonfinite'`` (published), ``'node withheld'`` (by the node)."""
EARTH_R_M = 6371008.8

FUZZ = settings(
    max_examples=EXAMPLES,
    derandomize=True,
    deadline=None,
    database=None,
    phases=tuple(p for p in Phase if SHRINK or p is not Phase.shrink),
    suppress_health_check=[
        HealthCheck.too_slow,
        HealthCheck.function_scoped_fixture,
        HealthCheck.data_too_large,
        HealthCheck.large_base_example,
    ],
)

_SPECIAL = [math.nan, math.inf, -math.inf, 1e30, -1e30, 0.0, -1.0, 1e-300, 1e300, -5e5, 5e5]


def value(lo: float, hi: float) -> st.SearchStrategy[float]:
    """A plausible float in [lo, hi] half the time, else garbage (NaN, inf, 1e30, any)."""
    return st.one_of(
        st.floats(lo, hi),
        st.floats(lo, hi),
        st.sampled_from(_SPECIAL),
        st.floats(allow_nan=True, allow_infinity=True),
    )


def stamp_offset_ns() -> st.SearchStrategy[int]:
    """Offset from the good clock: jitter, late, back to zero (:func:`stamp`), far future."""
    return st.one_of(
        st.integers(-(10**8), 10**8),
        st.sampled_from([0, -(10**9), -(10**12), 10**12, 10**15]),
    )


def stamp(good_ns: int, offset: int) -> int:
    """The good clock plus ``offset``, clipped to [0, ROS ``int32`` seconds]: a large
    negative offset is a zero stamp, a large positive one the far future."""
    return int(min(max(good_ns + offset, 0), (2**31 - 1) * 10**9))


def count(node: str, topic: str, n: int = 1) -> None:
    """Count ``n`` generated inputs of ``topic`` fed to ``node``."""
    COUNTS[f'{node} {topic}'] += n


def outcome(node: str, what: str, n: int = 1) -> None:
    """Count ``n`` outcomes ``what`` of ``node`` (``crashes``, ``nonfinite``, ``withheld``)."""
    OUTCOMES[f'{node} {what}'] += n


def write_report() -> None:
    """Add :data:`COUNTS` (``messages``) and :data:`OUTCOMES` (``outcomes``) to the JSON
    file ``MOTORACE_FUZZ_REPORT`` (if set: each test module adds its own)."""
    path = os.environ.get('MOTORACE_FUZZ_REPORT')
    if path and COUNTS:
        out = Path(path)
        report = json.loads(out.read_text()) if out.exists() else {}
        for key, counts in (('messages', COUNTS), ('outcomes', OUTCOMES)):
            report[key] = dict(sorted((report.get(key, {}) | counts).items()))
        out.write_text(json.dumps(report, indent=1))


class Ride:
    """A good input stream: 30 m/s along a course, level, IMU at ``imu_hz``."""

    def __init__(self, track: Track, imu_hz: float, t0_ns: int = 10**12) -> None:
        self.track = track
        self.dt_ns = round(1e9 / imu_hz)
        self.t_ns = t0_ns
        self.k = 0

    def advance(self) -> int:
        """Next IMU tick [ns]."""
        self.t_ns += self.dt_ns
        self.k += 1
        return self.t_ns

    def skip(self, ns: int) -> None:
        """Jump the good clock forward (past a burst's stamps)."""
        self.t_ns += max(int(ns), 0)

    def east_north(self) -> tuple[float, float]:
        """Where the bike is on the course now (ENU of the track)."""
        s = (30.0 * self.t_ns * 1e-9) % self.track.length_m
        tr = self.track
        return float(np.interp(s, tr.s_m, tr.east_m)), float(np.interp(s, tr.s_m, tr.north_m))

    def lat_lon(self) -> tuple[float, float]:
        """The same as latitude/longitude (local inverse projection, metres accurate)."""
        east, north = self.east_north()
        lat0 = self.track.centre_lat_deg
        lat = lat0 + math.degrees(north / EARTH_R_M)
        lon = self.track.centre_lon_deg + math.degrees(
            east / (EARTH_R_M * math.cos(math.radians(lat0)))
        )
        return lat, lon

    def velocity(self) -> np.ndarray:
        """ENU velocity along the course [m/s]."""
        s = (30.0 * self.t_ns * 1e-9) % self.track.length_m
        tr = self.track
        k = min(int(np.searchsorted(tr.s_m, s)), tr.n_points - 1)
        j = (k + 1) % tr.n_points
        d = np.array([tr.east_m[j] - tr.east_m[k], tr.north_m[j] - tr.north_m[k], 0.0])
        return 30.0 * d / max(float(np.linalg.norm(d)), 1e-9)
