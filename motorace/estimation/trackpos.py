"""Position along the course: map-matched GPS, wheel/GPS speed fusion, lap-line crossings.

The course is a polyline ``(s, east, north)`` in a local ENU plane (metres), as produced by
:class:`motorace.model.track.Track` (``s_m``, ``east_m``, ``north_m``): see
:meth:`CoursePath.from_track`. The filter state is ``x = [s, v, a, k]``: arc length
(unwrapped: it keeps growing lap after lap), speed and acceleration along the path (Singer
model: the acceleration decays with ``accel_time_s`` and is driven by white jerk), and the
wheel-speed scale factor k (rolling-radius error and slip: wheel speed = k v).

- GPS position: the fix is projected onto the path near the predicted position (a window
  of ±(5σ + 50 m) in s, so adjacent parts of a twisty course are not confused; a global
  search re-acquires after repeated rejections). Fixes farther than ``max_offset_m`` from
  the path are rejected. The fix was taken ``latency_s`` ago, so it is compared with
  ``s − v L + a L²/2``.
- GPS speed: compared with ``v − a L``; wheel speed: ``k v``.
- Laps: the lap line is at ``s_line_m``; a crossing is the time the unwrapped s passes
  ``n L + s_line`` (interpolated within the step), counted forward only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from motorace.errors import TrackError
from motorace.estimation.kalman import Gaussian, UpdateInfo, ekf_update
from motorace.model.sensors import GpsParams

__all__ = [
    'UNKNOWN_SPEED_STD_MPS',
    'CoursePath',
    'Projection',
    'TrackPosOptions',
    'TrackPosState',
    'TrackPosition',
    'TrackReplay',
]

S, V, A, K = range(4)


class _HasPath(Protocol):
    @property
    def s_m(self) -> np.ndarray: ...
    @property
    def east_m(self) -> np.ndarray: ...
    @property
    def north_m(self) -> np.ndarray: ...
    @property
    def closed(self) -> bool: ...
    @property
    def length_m(self) -> float: ...


@dataclass(frozen=True, kw_only=True)
class Projection:
    """Nearest point on the path: arc length and signed lateral offset (left +)."""

    s_m: float
    offset_m: float


class CoursePath:
    """A polyline course with cumulative arc length and fast nearest-point queries.

    Parameters
    ----------
    s_m, east_m, north_m
        Vertices; ``s_m`` strictly increasing from 0.
    closed
        A lap circuit: the last vertex connects back to the first.
    length_m
        Lap length (closed) or course length; default from the vertices.
    """

    def __init__(
        self,
        s_m: ArrayLike,
        east_m: ArrayLike,
        north_m: ArrayLike,
        *,
        closed: bool,
        length_m: float | None = None,
    ) -> None:
        s = np.asarray(s_m, dtype=float)
        e = np.asarray(east_m, dtype=float)
        n = np.asarray(north_m, dtype=float)
        if not (s.ndim == 1 and s.shape == e.shape == n.shape and s.size >= 2):
            raise TrackError('course path: s, east, north must be 1-D arrays of equal length')
        if not np.all(np.isfinite(s) & np.isfinite(e) & np.isfinite(n)) or np.any(np.diff(s) <= 0):
            raise TrackError('course path: s must be finite and strictly increasing')
        if closed:
            gap = math.hypot(e[0] - e[-1], n[0] - n[-1])
            length = s[-1] + gap if length_m is None else float(length_m)
            e, n, s = np.append(e, e[0]), np.append(n, n[0]), np.append(s, length)
        else:
            length = s[-1] if length_m is None else float(length_m)
        self.closed = closed
        self.length_m = float(length)
        self.s_m, self.east_m, self.north_m = s, e, n
        d = np.stack([np.diff(e), np.diff(n)], axis=1)
        self._seg_len = np.hypot(d[:, 0], d[:, 1])
        self._dir = d / np.maximum(self._seg_len, 1e-12)[:, None]
        self._ds = np.diff(s)
        self._tree = cKDTree(np.stack([e[:-1], n[:-1]], axis=1))
        self._mid = 0.5 * (s[:-1] + s[1:])
        self._ds_max = float(self._ds.max())

    @classmethod
    def from_track(cls, track: _HasPath) -> CoursePath:
        """From a :class:`motorace.model.track.Track` (or anything with the same fields)."""
        return cls(
            track.s_m, track.east_m, track.north_m, closed=track.closed, length_m=track.length_m
        )

    def position(self, s_m: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """East/north at arc length(s) (wrapped for a closed course)."""
        s = self.wrap(s_m)
        return np.interp(s, self.s_m, self.east_m), np.interp(s, self.s_m, self.north_m)

    def wrap(self, s_m: ArrayLike) -> np.ndarray:
        """Arc length into [0, L) for a closed course (unchanged when open)."""
        s = np.asarray(s_m, dtype=float)
        return np.mod(s, self.length_m) if self.closed else s

    def _project_segments(self, seg: np.ndarray, east: float, north: float) -> Projection:
        pe, pn = east - self.east_m[seg], north - self.north_m[seg]
        along = np.clip(pe * self._dir[seg, 0] + pn * self._dir[seg, 1], 0.0, self._seg_len[seg])
        qe = self.east_m[seg] + along * self._dir[seg, 0]
        qn = self.north_m[seg] + along * self._dir[seg, 1]
        dist2 = (east - qe) ** 2 + (north - qn) ** 2
        j = int(np.argmin(dist2))
        k = seg[j]
        cross = self._dir[k, 0] * (north - qn[j]) - self._dir[k, 1] * (east - qe[j])
        frac = along[j] / max(self._seg_len[k], 1e-12)
        return Projection(
            s_m=float(self.s_m[k] + frac * self._ds[k]),
            offset_m=float(math.copysign(math.sqrt(dist2[j]), cross)),
        )

    def project(
        self, east: float, north: float, near_s_m: float | None = None, window_m: float = 100.0
    ) -> Projection:
        """Nearest point of the path, globally or within ``near_s_m ± window_m``."""
        if near_s_m is None:
            n_seg = self._seg_len.size
            _, idx = self._tree.query([east, north], k=min(8, n_seg))
            seg = np.unique(np.concatenate([np.atleast_1d(idx) - 1, np.atleast_1d(idx)]))
            seg = np.mod(seg, n_seg) if self.closed else np.clip(seg, 0, n_seg - 1)
            return self._project_segments(np.unique(seg), east, north)
        near = float(self.wrap(near_s_m))
        # candidates by bisection (1 m of margin), then the exact test on them only
        reach = window_m + self._ds_max + 1.0
        shifts = (-self.length_m, 0.0, self.length_m) if self.closed else (0.0,)
        ends = np.searchsorted(self._mid, [(near + d - reach, near + d + reach) for d in shifts])
        cand = np.unique(np.concatenate([np.arange(i, j) for i, j in ends]))
        gap = self._mid[cand] - near
        if self.closed:
            gap = (gap + 0.5 * self.length_m) % self.length_m - 0.5 * self.length_m
        seg = cand[np.abs(gap) <= window_m + self._ds[cand]]
        if seg.size == 0:
            return self.project(east, north)
        return self._project_segments(seg, east, north)


UNKNOWN_SPEED_STD_MPS = 40.0
"""Speed prior of a filter started before any speed: 0 ± 40 m/s (a race bike's range)."""


@dataclass(frozen=True, kw_only=True)
class TrackPosOptions:
    """Tuning of the track-position filter (1σ values).

    Parameters
    ----------
    jerk_noise_mps3
        White jerk (√PSD) driving the acceleration state.
    accel_time_s
        Correlation time of the acceleration (it decays to 0 without measurements).
    wheel_noise_mps
        Wheel-speed noise.
    wheel_scale_walk
        Per-√s random walk of the wheel-speed scale factor (slip, radius change).
    max_offset_m
        Fixes farther from the path are rejected as off-track.
    s_line_m
        Arc length of the lap line.
    reacquire_after
        Consecutive rejected fixes before a global map-matching search.
    gate_prob
        Chi-square probability of the validation gates.
    """

    jerk_noise_mps3: float = 10.0
    accel_time_s: float = 3.0
    wheel_noise_mps: float = 0.2
    wheel_scale_walk: float = 1e-3
    max_offset_m: float = 30.0
    s_line_m: float = 0.0
    reacquire_after: int = 5
    gate_prob: float = 0.9999


@dataclass(frozen=True, kw_only=True)
class TrackPosState:
    """Filter state plus lap bookkeeping (crossing times so far) and rejection count."""

    t_s: float
    filt: Gaussian
    laps: tuple[float, ...] = ()
    n_rejected: int = 0

    @property
    def s_m(self) -> float:
        """Unwrapped arc length."""
        return float(self.filt.x[S])


@dataclass(frozen=True, kw_only=True)
class TrackReplay:
    """Replay output at the requested times: state mean, 1σ and the lap-line crossings."""

    t_s: np.ndarray
    x: np.ndarray
    std: np.ndarray
    crossings_s: np.ndarray
    gps_status: tuple[str, ...]


class TrackPosition:
    """Kalman filter for arc length, speed, acceleration and wheel-speed scale on a path.

    Parameters
    ----------
    path
        The course.
    gps
        GPS rate, latency and noise.
    options
        Filter tuning.
    """

    def __init__(
        self, path: CoursePath, gps: GpsParams, options: TrackPosOptions | None = None
    ) -> None:
        self.path = path
        self.gps = gps
        self.opt = options or TrackPosOptions()

    def initial(
        self, t_s: float, east: float, north: float, speed_mps: float | None
    ) -> TrackPosState:
        """From a first fix (global map matching) and speed; a = 0 ± 5 m/s², k = 1 ± 0.05.

        The speed is ± 2 m/s when given (a GPS speed); ``None`` (no speed message yet, a
        logger without one) starts at 0 ± :data:`UNKNOWN_SPEED_STD_MPS`, so the next fixes
        set it: a confident 0 m/s at racing speed would gate every fix that follows.
        """
        proj = self.path.project(east, north)
        if abs(proj.offset_m) > self.opt.max_offset_m:
            raise TrackError(
                f'first GPS fix is {abs(proj.offset_m):.0f} m from the course '
                f'(limit {self.opt.max_offset_m:.0f} m): wrong track or local frame?'
            )
        known = speed_mps is not None and math.isfinite(speed_mps)
        v0 = float(speed_mps) if known and speed_mps is not None else 0.0
        s0 = proj.s_m + v0 * self.gps.latency_s
        x = np.array([s0, v0, 0.0, 1.0])
        v_std = 2.0 if known else UNKNOWN_SPEED_STD_MPS
        P = np.diag([self.gps.position_noise_m**2 * 2, v_std**2, 5.0**2, 0.05**2])
        return TrackPosState(t_s=t_s, filt=Gaussian(x=x, P=P))

    def predict(self, state: TrackPosState, dt_s: float) -> TrackPosState:
        """Advance by ``dt_s`` (constant acceleration, white jerk); counts lap crossings."""
        if dt_s <= 0.0:
            return state
        x, P = state.filt.x, state.filt.P
        F = np.eye(4)
        F[S, V], F[S, A], F[V, A] = dt_s, 0.5 * dt_s**2, dt_s
        F[A, A] = math.exp(-dt_s / self.opt.accel_time_s)  # Singer: acceleration decays
        q = self.opt.jerk_noise_mps3**2  # continuous white jerk
        d = dt_s
        Q = np.zeros((4, 4))
        Q[:3, :3] = q * np.array(
            [
                [d**5 / 20, d**4 / 8, d**3 / 6],
                [d**4 / 8, d**3 / 3, d**2 / 2],
                [d**3 / 6, d**2 / 2, d],
            ]
        )
        Q[K, K] = self.opt.wheel_scale_walk**2 * dt_s
        x_new = F @ x
        x_new[V] = max(x_new[V], 0.0)
        P = F @ P @ F.T + Q
        filt = Gaussian(x=x_new, P=0.5 * (P + P.T))
        laps = state.laps
        L, line = self.path.length_m, self.opt.s_line_m
        if self.path.closed and x_new[S] > x[S]:
            n_before = math.floor((x[S] - line) / L)
            n_after = math.floor((x_new[S] - line) / L)
            step = x_new[S] - x[S]  # every crossing at once: a long gap crosses many
            crossings = range(n_before + 1, n_after + 1)
            laps = (*laps, *(state.t_s + (n * L + line - x[S]) / step * dt_s for n in crossings))
        return replace(state, t_s=state.t_s + dt_s, filt=filt, laps=laps)

    def _update(
        self, state: TrackPosState, z: float, z_pred: float, H: np.ndarray, std: float
    ) -> tuple[TrackPosState, UpdateInfo]:
        filt, info = ekf_update(
            state.filt, np.array([z]), np.array([z_pred]), H, np.array([[std**2]]),
            gate_prob=self.opt.gate_prob,
        )  # fmt: skip
        return replace(state, filt=filt), info

    def update_gps_position(
        self, state: TrackPosState, east: float, north: float
    ) -> tuple[TrackPosState, UpdateInfo]:
        """A fix delivered now (taken ``latency_s`` ago), map-matched near the prediction."""
        x, P = state.filt.x, state.filt.P
        lat = self.gps.latency_s
        s_then = x[S] - x[V] * lat + 0.5 * x[A] * lat**2
        if not (math.isfinite(east) and math.isfinite(north)):
            return state, UpdateInfo(status='nan', innovation=np.array([math.nan]), nis=math.nan)
        lost = state.n_rejected >= self.opt.reacquire_after
        window = 5.0 * math.sqrt(P[S, S]) + 50.0
        proj = self.path.project(east, north, None if lost else s_then, window)
        if abs(proj.offset_m) > self.opt.max_offset_m:
            info = UpdateInfo(status='gated', innovation=np.array([proj.offset_m]), nis=math.inf)
            return replace(state, n_rejected=state.n_rejected + 1), info
        # innovation on the unwrapped s: the nearest lap copy of the matched s
        y = proj.s_m - s_then
        if self.path.closed:
            y = (y + 0.5 * self.path.length_m) % self.path.length_m - 0.5 * self.path.length_m
        H = np.array([[1.0, -lat, 0.5 * lat**2, 0.0]])
        prior = state.filt
        if lost:  # re-acquisition: trust the global match
            prior = Gaussian(x=x, P=P + np.diag([y * y, 0.0, 0.0, 0.0]))
        filt, info = ekf_update(
            prior, np.array([y]), np.zeros(1), H, np.array([[self.gps.position_noise_m**2]]),
            gate_prob=None if lost else self.opt.gate_prob,
        )  # fmt: skip
        n_rej = state.n_rejected + 1 if info.status == 'gated' else 0
        return replace(state, filt=filt, n_rejected=n_rej), info

    def update_gps_speed(
        self, state: TrackPosState, speed_mps: float
    ) -> tuple[TrackPosState, UpdateInfo]:
        """GPS ground speed delivered now, taken ``latency_s`` ago."""
        lat = self.gps.latency_s
        x = state.filt.x
        H = np.array([[0.0, 1.0, -lat, 0.0]])
        return self._update(state, speed_mps, x[V] - x[A] * lat, H, self.gps.speed_noise_mps)

    def update_wheel_speed(
        self, state: TrackPosState, wheel_speed_mps: float
    ) -> tuple[TrackPosState, UpdateInfo]:
        """Wheel (or motor) speed times nominal rolling radius; model ``k v``."""
        x = state.filt.x
        H = np.array([[0.0, x[K], 0.0, x[V]]])
        return self._update(state, wheel_speed_mps, x[K] * x[V], H, self.opt.wheel_noise_mps)

    def replay(
        self,
        t_out: ArrayLike,
        gps_t: ArrayLike,
        gps_east: ArrayLike,
        gps_north: ArrayLike,
        gps_speed: ArrayLike,
        wheel_t: ArrayLike | None = None,
        wheel_speed: ArrayLike | None = None,
    ) -> TrackReplay:
        """Process GPS (arrival times) and wheel-speed samples in time order.

        Starts at the first finite GPS fix on the course; outputs the state at each of
        ``t_out`` (NaN before the start).
        """
        gt, ge, gn, gv = (
            np.asarray(a, dtype=float) for a in (gps_t, gps_east, gps_north, gps_speed)
        )
        wt = np.asarray([] if wheel_t is None else wheel_t, dtype=float)
        wv = np.asarray([] if wheel_speed is None else wheel_speed, dtype=float)
        state, j0 = None, -1
        for k in np.flatnonzero(np.isfinite(ge) & np.isfinite(gn) & np.isfinite(gv)):
            if abs(self.path.project(ge[k], gn[k]).offset_m) <= self.opt.max_offset_m:
                state, j0 = self.initial(gt[k], ge[k], gn[k], gv[k]), int(k)
                break
        if state is None:
            raise TrackError('track position: no GPS fix on the course to start from')
        events = [(t, 0, j) for j, t in enumerate(gt) if j > j0]
        events += [(t, 1, j) for j, t in enumerate(wt) if t > gt[j0]]
        events += [(t, 2, j) for j, t in enumerate(np.asarray(t_out, dtype=float))]
        events.sort()
        t_o = np.asarray(t_out, dtype=float)
        xs, stds, status = np.full((t_o.size, 4), np.nan), np.full((t_o.size, 4), np.nan), []
        for t, kind, j in events:
            if t >= state.t_s:
                state = self.predict(state, t - state.t_s)
            if kind == 0:
                state, info = self.update_gps_position(state, ge[j], gn[j])
                status.append(info.status)
                if math.isfinite(gv[j]):
                    state, _ = self.update_gps_speed(state, gv[j])
            elif kind == 1 and math.isfinite(wv[j]):
                state, _ = self.update_wheel_speed(state, wv[j])
            elif kind == 2 and t >= gt[j0]:
                xs[j], stds[j] = state.filt.x, state.filt.std()
        return TrackReplay(
            t_s=t_o, x=xs, std=stds, crossings_s=np.array(state.laps), gps_status=tuple(status)
        )
