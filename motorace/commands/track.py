"""``motorace track``: inspect the shipped courses or your own GPS file."""

from __future__ import annotations

import argparse
from typing import Any

from motorace.commands import render_default
from motorace.commands._args import integer, number
from motorace.commands._figures import pyplot, save_figure

NAME = 'track'
HELP = 'list courses and show a processed track (length, curvature, elevation, repairs)'

__all__ = ['HELP', 'NAME', 'add_arguments', 'add_track_arguments', 'run', 'track_from_args']


def add_track_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``--track`` options shared by ``track info`` and ``simulate``."""
    parser.add_argument(
        '--track',
        required=True,
        help='shipped name (isle_of_man_tt, pikes_peak, mugello, ...) or a .json/.csv/rosbag2',
    )
    parser.add_argument(
        '--step', type=number(ge=0.5, le=50.0), default=5.0, help='point spacing in m'
    )
    parser.add_argument('--topic', help='NavSatFix topic of a bag (default: the first)')
    parser.add_argument('--lap', type=integer(ge=0), default=0, help='which lap to cut from a bag')


def track_from_args(args: argparse.Namespace):
    """Load the track named by :func:`add_track_arguments` options."""
    from motorace.io.tracks import load_track
    from motorace.model.track import TrackOptions

    return load_track(
        args.track,
        TrackOptions(step_m=args.step, fine_step_m=min(1.0, args.step)),
        topic=args.topic,
        lap=args.lap,
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register ``track info`` and ``track list``."""
    sub = parser.add_subparsers(title='actions', metavar='<action>', required=True)
    info = sub.add_parser('info', help='process a course and summarise it')
    add_track_arguments(info)
    info.add_argument('--plot', metavar='PNG', help='write a map and curvature/elevation plot')
    info.set_defaults(_run=run, _render=render)
    listing = sub.add_parser('list', help='list the shipped courses')
    listing.set_defaults(_run=_list)


def _summary(track: Any) -> dict[str, Any]:
    import numpy as np

    dz = np.diff(track.elevation_m)
    kappa = np.abs(track.curvature_1pm)
    return {
        'name': track.name,
        'source': track.source,
        'closed': track.closed,
        'length_m': round(track.length_m, 1),
        'points': track.n_points,
        'step_m': round(float(track.ds_m[0]), 3),
        'centre_lat_deg': round(track.centre_lat_deg, 7),
        'centre_lon_deg': round(track.centre_lon_deg, 7),
        'has_elevation': track.has_elevation,
        'elevation_min_m': round(float(track.elevation_m.min()), 1),
        'elevation_max_m': round(float(track.elevation_m.max()), 1),
        'climb_m': round(float(dz[dz > 0].sum()), 1),
        'descent_m': round(float(np.abs(dz[dz < 0]).sum()), 1),
        'max_gradient': round(float(np.abs(track.gradient).max()), 4),
        'min_radius_m': round(float(1.0 / kappa.max()), 1) if kappa.max() > 0 else None,
        'gps_noise_m': round(track.gps_noise_m, 3),
        'smooth_window_m': round(track.smooth_window_m, 1),
        'curvature_cutoff_m': round(track.curvature_cutoff_m, 1),
        'repairs': list(track.repairs),
    }


def _plot(track: Any, path: str) -> None:
    plt = pyplot()
    fig, (ax_map, ax_k, ax_z) = plt.subplots(
        3, 1, figsize=(8, 11), gridspec_kw={'height_ratios': [3, 1, 1]}
    )
    ax_map.plot(track.east_m / 1e3, track.north_m / 1e3, lw=1.0)
    ax_map.plot(track.east_m[0] / 1e3, track.north_m[0] / 1e3, 'o', label='start')
    ax_map.set(xlabel='east [km]', ylabel='north [km]', title=f'{track.name}', aspect='equal')
    ax_map.legend()
    s_km = track.s_m / 1e3
    ax_k.plot(s_km, track.curvature_1pm, lw=0.6)
    ax_k.set(ylabel='curvature [1/m] (+ right)')
    ax_z.plot(s_km, track.elevation_m, lw=0.8)
    ax_z.set(xlabel='distance [km]', ylabel='elevation [m]')
    save_figure(fig, path)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Process the course and return its summary (and write the plot)."""
    track = track_from_args(args)
    result = _summary(track)
    if args.plot:
        _plot(track, args.plot)
        result['plot'] = args.plot
    return result


def render(result: dict[str, Any]) -> str:
    """Human summary of ``track info``: key figures, then one line per repair."""
    body = {k: v for k, v in result.items() if k != 'repairs'}
    lines = [render_default(body), 'repairs:']
    lines.extend(f'  - {rep}' for rep in result['repairs'] or ['none'])
    return '\n'.join(lines)


def _list(args: argparse.Namespace) -> dict[str, Any]:
    from motorace.io.tracks import available_tracks

    return {'tracks': available_tracks()}
