"""Track path from a GPS trace: projection, smoothing, arc lengths, curvature (thesis 6.2).

Pipeline (:func:`process_track`): repair the raw points (NaNs, repeated closing point,
duplicates, placeholder zero elevation; every repair is reported), azimuthal equidistant
projection about the course centre, uniform resampling at a fine step (a cubic spline
through clean points, so that sparse centre-line points give curves and not chords;
linear through noisy ones), Savitzky–Golay smoothing of the plane path, heavy Gaussian
smoothing of the elevation, segment lengths as the mean of the two 3-point circular arcs
through each segment (6.1–6.7), resampling to the output step, signed curvature from
2-D 3-point arcs low-passed with a zero-phase Butterworth filter, gradient from the
smoothed elevation.

The plane frame is east/north (``east_m``, ``north_m``) with ``elevation_m`` up, as on a
map. Curvature follows the thesis' SAE axes: **positive for a right-hand turn** (y right,
z down), so ``a_y = v² κ`` has the sign of the SAE lateral acceleration. ``gradient`` is
dz/ds = sin θ, positive uphill, so ``F_hill = m g gradient`` (6.11).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from motorace.errors import TrackError

__all__ = [
    'EARTH_RADIUS_M',
    'GpsTrace',
    'Track',
    'TrackOptions',
    'arc_segment_lengths',
    'azimuthal_equidistant',
    'cut_lap',
    'estimate_noise',
    'process_track',
    'signed_curvature',
]

EARTH_RADIUS_M = 6_371_008.8  # IUGG mean radius
_CLOSE_TOL_M = 1.0  # a last point this close to the first is a repeated closing point


@dataclass(frozen=True, kw_only=True, eq=False)
class GpsTrace:
    """Raw course points as read from a file (degrees, metres; ``None``: no elevation)."""

    name: str
    source: str
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    elevation_m: np.ndarray | None = None
    repairs: tuple[str, ...] = ()  # what the reader already dropped or fixed


@dataclass(frozen=True, kw_only=True)
class TrackOptions:
    """Path-processing settings (lengths in metres along the path).

    Parameters
    ----------
    step_m
        Output point spacing (the lap simulator's spatial step).
    fine_step_m
        Spacing of the intermediate uniform resampling that the smoothing runs on.
    smooth_window_m
        Savitzky–Golay window (3rd order) of the plane path.
    curvature_cutoff_m
        Butterworth cut-off wavelength of the curvature filter (4th order, zero phase).
    elevation_window_m
        Width (4σ) of the Gaussian low-pass of the elevation before the gradient: file
        elevations are often quantised and stepwise (0 = no smoothing).
    closed
        ``True`` lap circuit, ``False`` open course (hill climb), ``None`` decide from the
        distance between the first and the last point.
    gps_noise_m
        Position noise σ of the points; ``None`` estimates it from the points' offsets
        from their neighbours' chords. Noisy traces get wider windows:
        ``max(smooth_window_m, 100 σ)`` and ``max(curvature_cutoff_m, 80 σ)``.
    """

    step_m: float = 5.0
    fine_step_m: float = 1.0
    smooth_window_m: float = 40.0
    curvature_cutoff_m: float = 30.0
    elevation_window_m: float = 400.0
    closed: bool | None = None
    gps_noise_m: float | None = None

    def __post_init__(self) -> None:
        for name in ('step_m', 'fine_step_m', 'smooth_window_m', 'curvature_cutoff_m'):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0.0:
                raise TrackError(f'track options: {name} must be > 0, got {value!r}')
        if not np.isfinite(self.elevation_window_m) or self.elevation_window_m < 0.0:
            raise TrackError(
                f'track options: elevation_window_m must be >= 0, got {self.elevation_window_m!r}'
            )
        if self.gps_noise_m is not None and not 0.0 <= self.gps_noise_m < 100.0:
            raise TrackError(
                f'track options: gps_noise_m must be in [0, 100), got {self.gps_noise_m!r}'
            )
        if self.fine_step_m > self.step_m:
            raise TrackError('track options: fine_step_m must not exceed step_m')


@dataclass(frozen=True, kw_only=True, eq=False)
class Track:
    """A processed course: uniform points along the smoothed path.

    For a closed course the arrays hold ``n`` points and the last segment wraps from
    point ``n-1`` back to point 0 (``length_m = s_m[-1] + ds_m[-1]``); for an open
    course ``ds_m`` has ``n-1`` entries and ``length_m = s_m[-1]``.
    """

    name: str
    source: str
    closed: bool
    s_m: np.ndarray
    ds_m: np.ndarray
    east_m: np.ndarray
    north_m: np.ndarray
    elevation_m: np.ndarray
    curvature_1pm: np.ndarray
    gradient: np.ndarray
    length_m: float
    centre_lat_deg: float
    centre_lon_deg: float
    has_elevation: bool
    gps_noise_m: float
    smooth_window_m: float
    curvature_cutoff_m: float
    repairs: tuple[str, ...] = field(default=())

    @property
    def n_points(self) -> int:
        """Number of path points."""
        return int(self.s_m.size)

    def segment_lengths(self) -> np.ndarray:
        """Length of the step leaving each point (``n`` values; last is 0 when open)."""
        return self.ds_m if self.closed else np.append(self.ds_m, 0.0)


def azimuthal_equidistant(
    lat_deg: np.ndarray, lon_deg: np.ndarray, lat0_deg: float, lon0_deg: float
) -> tuple[np.ndarray, np.ndarray]:
    """East/north metres of points in the azimuthal equidistant projection about (lat0, lon0).

    Spherical Earth (radius :data:`EARTH_RADIUS_M`): distance and bearing from the centre
    are true (thesis 6.2.1).
    """
    phi = np.radians(lat_deg)
    lam = np.radians(lon_deg) - np.radians(lon0_deg)
    phi0 = np.radians(lat0_deg)
    cos_c = np.sin(phi0) * np.sin(phi) + np.cos(phi0) * np.cos(phi) * np.cos(lam)
    c = np.arccos(np.clip(cos_c, -1.0, 1.0))
    k = EARTH_RADIUS_M / np.sinc(c / np.pi)  # R c / sin c, -> R at the centre
    east = k * np.cos(phi) * np.sin(lam)
    north = k * (np.cos(phi0) * np.sin(phi) - np.sin(phi0) * np.cos(phi) * np.cos(lam))
    return east, north


def _angle(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Angle between rows of 3-vectors (robust atan2 form)."""
    cross = np.linalg.norm(np.cross(u, v), axis=1)
    return np.arctan2(cross, np.einsum('ij,ij->i', u, v))


def arc_segment_lengths(points: np.ndarray, *, closed: bool) -> np.ndarray:
    """Segment lengths as the mean of the two 3-point circular arcs through each (6.1–6.7).

    The arc from P_{i−1} to P_i on the circle through P_{i−1}, P_i, P_{i+1} subtends twice
    the triangle's angle γ at P_{i+1} (inscribed angle), so its length is
    chord · γ / sin γ; this equals the thesis' rotation to the circle plane and centre
    (6.1–6.6) with 2 r asin form (6.7), and stays exact for collinear points.

    Parameters
    ----------
    points
        ``(n, 2)`` or ``(n, 3)`` coordinates in metres (3-D gives 3-D arcs).
    closed
        Whether the path wraps from the last point to the first.

    Returns
    -------
    numpy.ndarray
        ``n`` lengths (closed, the last wraps) or ``n − 1`` (open).
    """
    pts = np.asarray(points, dtype=float)
    if pts.shape[0] < 3:
        raise TrackError(f'a path needs at least 3 points, got {pts.shape[0]}')
    if pts.shape[1] == 2:
        pts = np.column_stack([pts, np.zeros(pts.shape[0])])
    nxt = np.roll(pts, -1, axis=0)
    chord = np.linalg.norm(nxt - pts, axis=1)
    # triangle (P_{i-1}, P_i, P_{i+1}) centred on point i, angles at its far vertices
    prev = np.roll(pts, 1, axis=0)
    gamma_next = _angle(prev - nxt, pts - nxt)  # angle at P_{i+1}: arc of segment (i-1, i)
    alpha_prev = _angle(pts - prev, nxt - prev)  # angle at P_{i-1}: arc of segment (i, i+1)
    arc_back = np.linalg.norm(pts - prev, axis=1) / np.sinc(gamma_next / np.pi)
    arc_fwd = chord / np.sinc(alpha_prev / np.pi)
    # segment i (P_i -> P_{i+1}) gets arc_fwd from triangle i and arc_back from triangle i+1
    seg = 0.5 * (arc_fwd + np.roll(arc_back, -1))
    if closed:
        return seg
    seg = seg[:-1]
    seg[0] = arc_back[1]  # first and last segments have only one arc
    seg[-1] = arc_fwd[-2]
    return seg


def signed_curvature(east_m: np.ndarray, north_m: np.ndarray, *, closed: bool) -> np.ndarray:
    """Signed curvature 1/r of the 3-point circle at each point, positive turning right.

    κ = 2 (a × b) / (|a| |b| |c|) with a, b the edges into and out of the point and c the
    chord; the sign of the cross product gives the side (thesis 6.2.3), negated so that
    a clockwise (right-hand, SAE y right) turn is positive. Open-course end points copy
    their neighbour.
    """
    pts = np.column_stack([east_m, north_m]).astype(float)
    if pts.shape[0] < 3:
        raise TrackError(f'a path needs at least 3 points, got {pts.shape[0]}')
    a = pts - np.roll(pts, 1, axis=0)
    b = np.roll(pts, -1, axis=0) - pts
    c = a + b
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    denom = np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1) * np.linalg.norm(c, axis=1)
    if np.any(denom <= 0.0):
        raise TrackError('path has repeated points; cannot compute curvature')
    kappa = -2.0 * cross / denom
    if not closed:
        kappa[0], kappa[-1] = kappa[1], kappa[-2]
    return kappa


def estimate_noise(east_m: np.ndarray, north_m: np.ndarray) -> float:
    """Robust position-noise σ of a point sequence.

    Each point's signed offset from its neighbours' chord holds the path's sagitta plus
    noise; the sagitta varies smoothly, so the offset minus the mean of the neighbouring
    offsets is noise only, with standard deviation √4.375 σ for independent noise σ per
    axis. The median absolute value / 0.6745 makes it insensitive to corners and gaps.
    """
    pts = np.column_stack([east_m, north_m])
    chord = pts[2:] - pts[:-2]
    off = pts[1:-1] - pts[:-2]
    length = np.linalg.norm(chord, axis=1)
    ok = length > 0.0
    sagitta = (chord[ok, 0] * off[ok, 1] - chord[ok, 1] * off[ok, 0]) / length[ok]
    if sagitta.size < 3:
        return 0.0
    resid = sagitta[1:-1] - 0.5 * (sagitta[:-2] + sagitta[2:])
    return float(np.median(np.abs(resid)) / (0.6745 * np.sqrt(4.375)))


def _savgol(values: np.ndarray, window_m: float, step_m: float, order: int, closed: bool):
    """Savitzky–Golay smoothing with a window given in metres (odd points, > order)."""
    n_win = round(window_m / step_m) | 1
    n_win = max(n_win, order + 2 | 1)
    if n_win >= values.size:
        n_win = (values.size - 1) | 1 if closed else max(order + 2 | 1, (values.size - 2) | 1)
        if n_win >= values.size:
            return values.copy()
    from scipy.signal import savgol_filter  # scipy.signal is slow to import: on first use

    return savgol_filter(values, n_win, order, mode='wrap' if closed else 'interp')


def _lowpass(values: np.ndarray, cutoff_m: float, step_m: float, closed: bool) -> np.ndarray:
    """Zero-phase 4th-order Butterworth low-pass with a cut-off wavelength in metres."""
    wn = 2.0 * step_m / cutoff_m  # cut-off frequency / Nyquist frequency
    if wn >= 1.0:
        return values.copy()
    from scipy.signal import butter, sosfiltfilt

    sos = butter(4, wn, output='sos')
    if not closed:
        return sosfiltfilt(sos, values)
    pad = min(values.size, int(np.ceil(10.0 * cutoff_m / step_m)))
    wrapped = np.concatenate([values[-pad:], values, values[:pad]])
    return sosfiltfilt(sos, wrapped)[pad : pad + values.size]


def _cumulative(ds: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(ds)])


def _resample(s_known: np.ndarray, values: np.ndarray, s_new: np.ndarray) -> np.ndarray:
    return np.interp(s_new, s_known, values)


def _repair(
    trace: GpsTrace, closed: bool | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, bool, list[str]]:
    """Drop bad points and fix known faults; returns lat, lon, elev, closed, repairs."""
    repairs: list[str] = list(trace.repairs)
    lat = np.asarray(trace.lat_deg, dtype=float)
    lon = np.asarray(trace.lon_deg, dtype=float)
    if lat.shape != lon.shape or lat.ndim != 1:
        raise TrackError(f'{trace.source}: latitude and longitude must be equal-length lists')
    elev = None if trace.elevation_m is None else np.asarray(trace.elevation_m, dtype=float)
    if elev is not None and elev.shape != lat.shape:
        raise TrackError(f'{trace.source}: elevation has {elev.size} values for {lat.size} points')
    good = np.isfinite(lat) & np.isfinite(lon)
    if np.any(np.abs(lat[good]) > 90.0) or np.any(np.abs(lon[good]) > 180.0):
        raise TrackError(f'{trace.source}: latitude/longitude out of range (degrees expected)')
    if not good.all():
        repairs.append(f'dropped {int((~good).sum())} points without a finite position')
        lat, lon = lat[good], lon[good]
        elev = None if elev is None else elev[good]
    east, north = azimuthal_equidistant(lat, lon, lat[0], lon[0])
    # consecutive repeats (a logger faster than its GPS), then a closing point = the first
    keep = np.concatenate([[True], np.hypot(np.diff(east), np.diff(north)) >= 1e-3])
    repeats = int((~keep).sum())
    if repeats:
        why = ': the logger repeats its fixes, e.g. a 1 Hz GPS logged at 10 Hz'
        repairs.append(
            f'dropped {repeats} repeated consecutive points (zero-length segments)'
            + (why if repeats >= 0.3 * lat.size else '')
        )
    last = int(np.flatnonzero(keep)[-1])
    if last > 0 and np.hypot(east[last] - east[0], north[last] - north[0]) < _CLOSE_TOL_M:
        keep[last] = False
        repairs.append('dropped the repeated closing point (last point = first point)')
        if closed is None:
            closed = True
    lat, lon, east, north = lat[keep], lon[keep], east[keep], north[keep]
    elev = None if elev is None else elev[keep]
    if lat.size < 4:
        raise TrackError(
            f'{trace.source}: a course needs at least 4 points, got {lat.size} distinct'
        )
    step = np.hypot(np.diff(east), np.diff(north))
    if closed is None:
        gap_end = np.hypot(east[-1] - east[0], north[-1] - north[0])
        closed = bool(gap_end <= max(50.0, 3.0 * float(np.median(step))))
    seg = np.append(step, np.hypot(east[-1] - east[0], north[-1] - north[0])) if closed else step
    big = seg > 100.0
    if big.any():
        repairs.append(
            f'{int(big.sum())} gaps over 100 m between points (largest {seg.max():.0f} m) '
            'interpolated across: curvature there is not measured'
        )
    elev = _repair_elevation(elev, repairs)
    return lat, lon, elev, bool(closed), repairs


def _repair_elevation(elev: np.ndarray | None, repairs: list[str]) -> np.ndarray | None:
    """NaN and placeholder-zero elevations replaced from neighbours; all-zero means none."""
    if elev is None:
        repairs.append('no elevation in the file: course taken as flat')
        return None
    bad = ~np.isfinite(elev)
    if bad.all() or np.all(elev[~bad] == 0.0):
        repairs.append('no elevation (all values zero or missing): course taken as flat')
        return None
    level = float(np.median(elev[~bad]))
    # a zero far from the course's level, with non-zero neighbours, is a placeholder
    zero = (elev == 0.0) & (abs(level) > 20.0)
    if zero.any():
        repairs.append(
            f'replaced {int(zero.sum())} placeholder zero elevations (course level '
            f'{level:.0f} m) with their neighbours'
        )
    if bad.any():
        repairs.append(f'filled {int(bad.sum())} missing elevations from their neighbours')
    bad |= zero
    if bad.any():
        idx = np.arange(elev.size)
        elev = elev.copy()
        elev[bad] = np.interp(idx[bad], idx[~bad], elev[~bad])
    steps = np.abs(np.diff(elev))
    if np.count_nonzero(steps) and np.count_nonzero(steps) < 0.5 * steps.size:
        repairs.append(
            f'stepwise elevation ({np.count_nonzero(steps)} changes in {steps.size} segments, '
            f'largest {steps.max():.0f} m): smoothed before the gradient'
        )
    return elev


def process_track(trace: GpsTrace, options: TrackOptions | None = None) -> Track:
    """Turn a raw GPS course into a smooth, uniformly sampled :class:`Track` (thesis 6.2).

    Raises
    ------
    TrackError
        If the trace is too short, has out-of-range coordinates or degenerates.
    """
    opts = options or TrackOptions()
    lat, lon, elev, closed, repairs = _repair(trace, opts.closed)
    lat0 = 0.5 * (lat.min() + lat.max())
    lon0 = 0.5 * (lon.min() + lon.max())
    east, north = azimuthal_equidistant(lat, lon, lat0, lon0)
    noise = estimate_noise(east, north) if opts.gps_noise_m is None else opts.gps_noise_m
    window = max(opts.smooth_window_m, 100.0 * noise)
    cutoff = max(opts.curvature_cutoff_m, 80.0 * noise)
    noisy = window > opts.smooth_window_m
    if noisy:
        repairs.append(
            f'GPS noise σ ≈ {noise:.2f} m: smoothing window {window:.0f} m, curvature '
            f'cut-off {cutoff:.0f} m'
        )
    fine = _fine_path(trace, (east, north, elev), closed, opts, window if noisy else None)
    s_out, length, (east_o, north_o, z_o) = _uniform(fine, closed, opts.step_m)
    n_out = len(s_out) if closed else len(s_out) - 1
    h_out = length / n_out
    kappa = _lowpass(signed_curvature(east_o, north_o, closed=closed), cutoff, h_out, closed)
    if closed:
        grad = (np.roll(z_o, -1) - np.roll(z_o, 1)) / (2.0 * h_out)
    else:
        grad = np.gradient(z_o, h_out)
    return Track(
        name=trace.name,
        source=trace.source,
        closed=closed,
        s_m=s_out,
        ds_m=np.full(n_out, h_out),  # closed: n_out points, open: n_out + 1
        east_m=east_o,
        north_m=north_o,
        elevation_m=z_o,
        curvature_1pm=kappa,
        gradient=np.clip(grad, -0.99, 0.99),
        length_m=length,
        centre_lat_deg=float(lat0),
        centre_lon_deg=float(lon0),
        has_elevation=elev is not None,
        gps_noise_m=noise,
        smooth_window_m=window,
        curvature_cutoff_m=cutoff,
        repairs=tuple(repairs),
    )


def _fine_path(
    trace: GpsTrace,
    points: tuple[np.ndarray, np.ndarray, np.ndarray | None],
    closed: bool,
    opts: TrackOptions,
    noisy_window_m: float | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """East, north, elevation on a uniform fine chord grid, smoothed (Savitzky-Golay).

    ``noisy_window_m``: the smoothing window of a noisy trace (linear resampling, the
    smoothing does the rest), None for clean, sparse centre-line points (a cubic spline).
    """
    east, north, elev = points
    pts = np.column_stack([east, north])
    elev_raw = elev
    if closed:
        pts = np.vstack([pts, pts[:1]])
        elev_raw = None if elev is None else np.append(elev, elev[0])
    chord_s = _cumulative(np.linalg.norm(np.diff(pts, axis=0), axis=1))
    raw_len = float(chord_s[-1])
    if raw_len < 10.0 * opts.step_m:
        raise TrackError(f'{trace.source}: course is only {raw_len:.1f} m long')
    # uniform fine resampling (drop the duplicate end point of a loop)
    n_fine = max(round(raw_len / opts.fine_step_m), 8)
    s_fine = np.linspace(0.0, raw_len, n_fine + 1)
    h_fine = raw_len / n_fine
    if closed:
        s_fine = s_fine[:-1]
    if noisy_window_m is not None:
        fine = np.column_stack([_resample(chord_s, pts[:, k], s_fine) for k in range(2)])
    else:
        from scipy.interpolate import CubicSpline

        bc = 'periodic' if closed else 'not-a-knot'
        fine = CubicSpline(chord_s, pts, bc_type=bc)(s_fine)
    window = opts.smooth_window_m if noisy_window_m is None else noisy_window_m
    fine_e = _savgol(fine[:, 0], window, h_fine, 3, closed)
    fine_n = _savgol(fine[:, 1], window, h_fine, 3, closed)
    if elev_raw is None:
        return fine_e, fine_n, np.zeros_like(s_fine)
    fine_z = _resample(chord_s, elev_raw, s_fine)
    if opts.elevation_window_m > 0.0:
        from scipy.ndimage import gaussian_filter1d

        sigma = 0.25 * opts.elevation_window_m / h_fine
        fine_z = gaussian_filter1d(fine_z, sigma, mode='wrap' if closed else 'nearest')
    return fine_e, fine_n, fine_z


def _uniform(
    fine: tuple[np.ndarray, np.ndarray, np.ndarray], closed: bool, step_m: float
) -> tuple[np.ndarray, float, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The fine path on a uniform arc-length grid of spacing <= ``step_m``: s, length."""
    seg = arc_segment_lengths(np.column_stack(fine), closed=closed)
    s_arc = _cumulative(seg)
    length = float(s_arc[-1])
    n_out = max(int(np.ceil(length / step_m - 1e-9)), 8)  # spacing <= step_m
    s_out = np.linspace(0.0, length, n_out + 1)
    if closed:
        s_out = s_out[:-1]
        fine = tuple(np.append(c, c[0]) for c in fine)  # type: ignore[assignment]
    east, north, z = (_resample(s_arc, c, s_out) for c in fine)
    return s_out, length, (east, north, z)


def cut_lap(
    lat_deg: np.ndarray,
    lon_deg: np.ndarray,
    *,
    lap: int = 0,
    gate_m: float = 25.0,
    min_lap_m: float = 500.0,
) -> slice:
    """Index slice of one lap in a multi-lap GPS session.

    A lap starts at the first point and ends where the trace comes back within
    ``gate_m`` of it after having been at least ``min_lap_m`` away; lap ``k`` is the
    ``k``-th such loop. Raises :class:`TrackError` if the session has no such lap.
    """
    east, north = azimuthal_equidistant(
        np.asarray(lat_deg, float), np.asarray(lon_deg, float), lat_deg[0], lon_deg[0]
    )
    dist = np.hypot(east, north)
    starts = [0]
    i, n = 0, dist.size
    while i < n:
        away = np.flatnonzero(dist[i:] > min_lap_m)
        if away.size == 0:
            break
        j = i + int(away[0])
        back = np.flatnonzero(dist[j:] < gate_m)
        if back.size == 0:
            break
        k = j + int(back[0])
        # the closest point to the start within this pass of the gate
        leave = np.flatnonzero(dist[k:] >= gate_m)
        end = k + (int(leave[0]) if leave.size else n - k)
        k = k + int(np.argmin(dist[k:end]))
        starts.append(k)
        i = k
    if lap >= len(starts) - 1:
        raise TrackError(
            f'GPS session has {len(starts) - 1} complete laps (gate {gate_m:g} m around the '
            f'first point); lap {lap} not found'
        )
    return slice(starts[lap], starts[lap + 1] + 1)
