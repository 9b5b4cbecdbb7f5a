"""Load GPS courses: shipped names, zaggy-format JSON, CSV or a rosbag2 ``NavSatFix`` topic.

``load_track('isle_of_man_tt')`` reads ``motorace/data/tracks/isle_of_man_tt.json`` (from
github.com/zaggyai/track_data, MIT, see the LICENSE and README there); a path ending in
``.json`` reads a file of the same format, ``.csv`` a table with latitude, longitude and
(optional) altitude columns, and a rosbag2 directory / ``.mcap`` / ``.db3`` the first
``sensor_msgs/msg/NavSatFix`` topic (or ``topic``, read with :mod:`motorace.io.bags`), cut
to one lap. Processed tracks are
cached per (file, modification time, options).
"""

from __future__ import annotations

import csv
import functools
import json
from pathlib import Path

import numpy as np

from motorace.errors import BagError, TrackError
from motorace.model.track import GpsTrace, Track, TrackOptions, cut_lap, process_track
from motorace.resources import data_dir

__all__ = [
    'available_tracks',
    'load_track',
    'read_bag_trace',
    'read_csv_trace',
    'read_json_trace',
    'resolve_track',
]

_LAT_NAMES = ('lat', 'latitude', 'lat_deg')
_LON_NAMES = ('lon', 'lng', 'long', 'longitude', 'lon_deg')
_ALT_NAMES = ('alt', 'altitude', 'elev', 'elevation', 'alt_m', 'elevation_m', 'height')
_BAG_SUFFIXES = ('.mcap', '.db3')
NAVSATFIX = 'sensor_msgs/msg/NavSatFix'


def _tracks_dir() -> Path:
    return data_dir() / 'tracks'


def available_tracks() -> list[str]:
    """Names of the shipped courses (``isle_of_man_tt``, ``pikes_peak``, circuits)."""
    return sorted(p.stem for p in _tracks_dir().glob('*.json'))


def resolve_track(name_or_path: str | Path) -> Path:
    """Path of a shipped course name or of a user's track file / bag."""
    text = str(name_or_path)
    path = Path(text)
    if path.exists():
        return path
    if '/' in text or path.suffix:
        raise TrackError(f'{text}: track file not found')
    shipped = _tracks_dir() / f'{text}.json'
    if not shipped.is_file():
        names = ', '.join(available_tracks())
        raise TrackError(f'{text}: unknown track name (available: {names})')
    return shipped


def read_json_trace(path: Path) -> GpsTrace:
    """A zaggy-format course: ``pts`` of ``{lat, lon, elev}`` in 1e-7 degrees and mm."""
    try:
        data = json.loads(path.read_text(encoding='utf-8'))
        pts = data['pts']
        lat = np.array([p['lat'] for p in pts], dtype=float) * 1e-7
        lon = np.array([p['lon'] for p in pts], dtype=float) * 1e-7
        has_elev = all('elev' in p for p in pts)
        elev = np.array([p['elev'] for p in pts], dtype=float) * 1e-3 if has_elev else None
    except OSError as exc:
        raise TrackError(f'{path}: cannot read: {exc.strerror or exc}') from exc
    except json.JSONDecodeError as exc:
        raise TrackError(f'{path}: invalid JSON: {exc}') from exc
    except (KeyError, TypeError, ValueError) as exc:
        raise TrackError(f'{path}: expected {{"pts": [{{"lat", "lon", "elev"}}, ...]}}') from exc
    name = str(data.get('name', path.stem)) if isinstance(data, dict) else path.stem
    return GpsTrace(name=name, source=str(path), lat_deg=lat, lon_deg=lon, elevation_m=elev)


def _column(header: list[str], names: tuple[str, ...], path: Path, required: bool) -> int | None:
    lowered = [h.strip().lower() for h in header]
    for name in names:
        if name in lowered:
            return lowered.index(name)
    if required:
        raise TrackError(f'{path}: no {names[0]!r} column (header: {", ".join(header)})')
    return None


def read_csv_trace(path: Path) -> GpsTrace:
    """A CSV with a header naming latitude, longitude and optionally altitude columns."""
    try:
        with path.open(newline='', encoding='utf-8') as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise TrackError(f'{path}: cannot read: {exc.strerror or exc}') from exc
    if len(rows) < 2:
        raise TrackError(f'{path}: needs a header and data rows')
    header, body = rows[0], [r for r in rows[1:] if r]
    cols = [
        _column(header, _LAT_NAMES, path, True),
        _column(header, _LON_NAMES, path, True),
        _column(header, _ALT_NAMES, path, False),
    ]
    values = []
    for line, row in enumerate(body, start=2):
        try:
            values.append([float(row[c]) if c is not None else np.nan for c in cols])
        except (ValueError, IndexError) as exc:
            raise TrackError(f'{path}: line {line}: not a number in {row!r}') from exc
    table = np.array(values)
    elev = table[:, 2] if cols[2] is not None else None
    return GpsTrace(
        name=path.stem,
        source=str(path),
        lat_deg=table[:, 0],
        lon_deg=table[:, 1],
        elevation_m=elev,
    )


def read_bag_trace(path: Path, *, topic: str | None = None, lap: int | None = 0) -> GpsTrace:
    """Fixes of a ``NavSatFix`` topic in a rosbag2, cut to lap ``lap`` (``None``: all).

    Read with :class:`motorace.io.bags.BagReader` (a damaged bag gives its intact part).
    Fixes that are not valid (no fix, ``status < 0``, or non-finite) are dropped; a NaN
    altitude throughout means the trace has no elevation.
    """
    from motorace.io.bags import BagReader, GpsFixSeries, read_series

    with BagReader(path) as reader:
        fixes = sorted(t for t, kind in reader.topics.items() if kind == NAVSATFIX)
        if topic is not None:
            fixes = [t for t in fixes if t == topic]
        if not fixes:
            found = ', '.join(f'{t} ({k})' for t, k in sorted(reader.topics.items()))
            want = topic or f'any {NAVSATFIX} topic'
            raise BagError(f'{path}: no {want} (topics: {found or "none"})')
        name = fixes[0]
        series = read_series(reader, name)
    if not isinstance(series, GpsFixSeries):
        raise BagError(f'{path}: topic {name} did not read as {NAVSATFIX} fixes')
    ok = series.valid & np.isfinite(series.latitude_deg) & np.isfinite(series.longitude_deg)
    if ok.sum() < 4:
        raise BagError(f'{path}: topic {name} has only {int(ok.sum())} valid fixes')
    lat, lon = series.latitude_deg[ok], series.longitude_deg[ok]
    alt = series.altitude_m[ok]
    repairs = []
    if not ok.all():
        repairs.append(f'dropped {int((~ok).sum())} of {ok.size} fixes without a valid fix')
    if reader.damage:
        repairs.append(f'damaged bag, read up to the damage: {reader.damage}')
    if lap is not None:
        cut = cut_lap(lat, lon, lap=lap)
        lat, lon, alt = lat[cut], lon[cut], alt[cut]
        repairs.append(f'lap {lap}: fixes {cut.start}–{cut.stop - 1} of the session')
    elev = None if np.all(np.isnan(alt)) else alt
    return GpsTrace(
        name=f'{path.stem}:{name}',
        source=f'{path}:{name}',
        lat_deg=lat,
        lon_deg=lon,
        elevation_m=elev,
        repairs=tuple(repairs),
    )


def _read_trace(path: Path, topic: str | None, lap: int | None) -> GpsTrace:
    if path.is_dir() or path.suffix in _BAG_SUFFIXES:
        return read_bag_trace(path, topic=topic, lap=lap)
    if path.suffix.lower() == '.json':
        return read_json_trace(path)
    if path.suffix.lower() == '.csv':
        return read_csv_trace(path)
    raise TrackError(f'{path}: unknown track format (use .json, .csv or a rosbag2)')


@functools.lru_cache(maxsize=32)
def _load_cached(
    path: Path, mtime_ns: int, options: TrackOptions, topic: str | None, lap: int | None
) -> Track:
    del mtime_ns  # part of the cache key only
    trace = _read_trace(path, topic, lap)
    return process_track(trace, options)


def load_track(
    name_or_path: str | Path,
    options: TrackOptions | None = None,
    *,
    topic: str | None = None,
    lap: int | None = 0,
) -> Track:
    """Load and process a course by shipped name or file (cached).

    Parameters
    ----------
    name_or_path
        ``isle_of_man_tt``, ``pikes_peak``, ``mugello``, ... or a ``.json``/``.csv`` file or
        a rosbag2 (directory, ``.mcap`` or ``.db3``).
    options
        Path-processing settings (default :class:`TrackOptions`).
    topic, lap
        For bags: the ``NavSatFix`` topic (default: the first) and which lap to cut.
    """
    path = resolve_track(name_or_path).resolve()
    return _load_cached(path, path.stat().st_mtime_ns, options or TrackOptions(), topic, lap)
