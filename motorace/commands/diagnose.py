"""``motorace diagnose``: where the model disagrees with a log, which cause, and the gain.

``motorace diagnose --log LOG --vehicle tt2018 [--track T] [--report DIR] [--extend Y]``
fits every candidate cause on the first part of the log and scores it on the rest
(:mod:`motorace.diagnosis.select`; a selected ``tyre_grip`` the log's speeds call the
rider's corner margin is named ``rider_corner_utilisation`` instead, and that rider goes
into the ``--extend`` file). ``--fit-rider`` (with ``--track``) also fits the
rider to the log's speeds (:mod:`motorace.diagnosis.rider`): ``rider`` in the result, the
rider's ``rider:`` section in the ``--extend`` file when the speeds call it significant
(a value at the far bound of its range is not written), ``rider_utilisation.png`` in the
report. ``--fit-vehicle OUT.yaml`` instead builds a vehicle file for an eMoto log from the
log itself (:mod:`motorace.diagnosis.emoto_vehicle`).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from motorace import atomic
from motorace.commands._args import number

NAME = 'diagnose'
HELP = 'residuals of the model against a log, candidate causes, held-out gain'

__all__ = ['HELP', 'NAME', 'add_arguments', 'render', 'run']

_REPORT = 'diagnosis.json'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``motorace diagnose``."""
    parser.add_argument('--log', required=True, help='rosbag2 (directory, .mcap or .db3)')
    parser.add_argument('--vehicle', default='tt2018', help='shipped name or YAML path')
    parser.add_argument('--track', help='course name or file: adds the lap-time comparison')
    parser.add_argument(
        '--fit-fraction', type=number(gt=0.0, lt=1.0), default=0.6, help='share used to fit'
    )
    parser.add_argument(
        '--split',
        choices=('time', 'blocks'),
        default='time',
        help='fit on the first part (time) or on the first part of every --block (blocks)',
    )
    parser.add_argument(
        '--block', type=number(gt=0.0, le=1e5), default=100.0, help='block length, s'
    )
    parser.add_argument(
        '--dt', type=number(gt=0.0, le=10.0), default=0.1, help='grid step of the log, s'
    )
    parser.add_argument('--causes', help='comma-separated candidate names (default: all)')
    parser.add_argument(
        '--min-gain', type=number(ge=0.0, le=100.0), default=10.0, help='held-out gain, %%'
    )
    parser.add_argument(
        '--resolve-gain',
        type=number(ge=0.0, le=100.0),
        default=50.0,
        help='held-out gain that sets the unresolved band of every candidate, %%',
    )
    parser.add_argument('--report', metavar='DIR', help='residual plots before/after + JSON')
    parser.add_argument('--extend', metavar='YAML', help='write the extended vehicle file')
    parser.add_argument(
        '--fit-rider',
        nargs='?',
        const='corner_utilisation,brake_utilisation,liftoff_s',
        metavar='PARAMS',
        help='fit the rider to the log speeds (needs --track): comma-separated rider '
        'parameters (default: corner_utilisation,brake_utilisation,liftoff_s; also '
        'slow_corner_utilisation, throttle_pickup_s, warmup_utilisation, fatigue_per_km)',
    )
    parser.add_argument(
        '--fit-vehicle',
        metavar='YAML',
        help='eMoto log: build a vehicle file from the log (first --fit-fraction) and stop',
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Diagnose the log (or fit an eMoto vehicle file with ``--fit-vehicle``)."""
    from motorace.diagnosis.log import load_log
    from motorace.errors import UsageError

    if args.fit_vehicle:
        from motorace.diagnosis.emoto_vehicle import fit_emoto_vehicle

        return fit_emoto_vehicle(args.log, args.fit_vehicle, fit_fraction=args.fit_fraction)

    from motorace.diagnosis.causes import CATALOGUE
    from motorace.diagnosis.select import DiagnoseOptions, diagnose
    from motorace.io.params import load_vehicle

    if args.fit_rider and not args.track:
        raise UsageError('--fit-rider needs --track (the course the speeds are compared on)')

    vehicle = load_vehicle(args.vehicle)
    causes = None
    if args.causes:
        names = [n.strip() for n in args.causes.split(',') if n.strip()]
        known = {c.name: c for c in CATALOGUE}
        bad = [n for n in names if n not in known]
        if bad:
            raise UsageError(f'--causes: unknown {", ".join(bad)} (known: {", ".join(known)})')
        causes = tuple(known[n] for n in names)
    log = load_log(args.log, dt_s=args.dt)
    track = None
    if args.track:
        from motorace.io.tracks import load_track

        track = load_track(args.track)
    options = DiagnoseOptions(
        fit_fraction=args.fit_fraction,
        split=args.split,
        block_s=args.block,
        causes=causes,
        min_gain_pct=args.min_gain,
        resolve_gain_pct=args.resolve_gain,
    )
    result = diagnose(vehicle, log, track=track, options=options)
    out: dict[str, Any] = {'log': str(args.log), 'vehicle': vehicle.name, 'damage': log.damage}
    out |= result.as_dict()
    if args.track:
        out['lap_time'] = _lap_time(vehicle, log, track)
    rider, written, selected = None, _checked_rider(result), result.selected
    if args.fit_rider:
        attribution = _fit_rider(args, vehicle, log, track)
        rider = attribution.rider
        out['rider'] = rider.as_dict() | {'attribution': attribution.as_dict()}
        selected = _rider_not_grip(out, selected, attribution)
        written = rider if attribution.verdict in ('rider', 'both') else None  # significant
    if args.extend:
        out['extended'] = _write_extended(vehicle, selected, Path(args.extend), written)
    if args.report:
        out['report'] = _report(vehicle, log, result, Path(args.report), out, rider)
    return out


def _checked_rider(result):
    """The corner utilisation the default diagnosis named instead of ``tyre_grip``, or None."""
    check = result.rider_check
    return check.rider if check is not None and check.verdict == 'rider' else None


def _rider_not_grip(out: dict[str, Any], selected: list, attribution) -> list:
    """``selected`` without a ``tyre_grip`` the speeds call the rider's (moved to dropped)."""
    if attribution.verdict != 'rider' or not any(c.cause == 'tyre_grip' for c in selected):
        return selected
    r = attribution.rmse_mps
    out['dropped'] = [
        *out.get('dropped', []),
        {
            'cause': 'tyre_grip',
            'parameters': next(
                d['parameters'] for d in out['diagnosis'] if d['cause'] == 'tyre_grip'
            ),
            'reason': "the corner speeds are the rider's: a corner margin predicts the held-out "
            f'speeds to {r["rider"]:.3g} m/s, a grip loss to {r["grip"]:.3g} m/s (a grip '
            'loss would limit the entries and exits too)',
        },
    ]
    out['diagnosis'] = [d for d in out['diagnosis'] if d['cause'] != 'tyre_grip']
    return [c for c in selected if c.cause != 'tyre_grip']


def _fit_rider(args: argparse.Namespace, vehicle, log, track):
    """Rider or grip, and the rider fitted on the fit part of the log (``--fit-rider``)."""
    from motorace.diagnosis.channels import Context
    from motorace.diagnosis.rider import FIT_RANGES, attribute_corners
    from motorace.diagnosis.select import fit_mask
    from motorace.errors import UsageError

    names = [n.strip() for n in args.fit_rider.split(',') if n.strip()]
    bad = [n for n in names if n not in FIT_RANGES]
    if bad or not names:
        raise UsageError(
            f'--fit-rider: unknown {", ".join(bad) or "(none)"} (known: {", ".join(FIT_RANGES)})'
        )
    fit = fit_mask(log.t_s, args.fit_fraction, args.split, args.block)
    return attribute_corners(Context(vehicle, log, track), fit, names)


def _lap_time(vehicle, log, track) -> dict[str, Any]:
    """Simulated lap time against the laps of the log (start-line crossings on the course)."""
    import numpy as np

    from motorace.diagnosis.channels import Context
    from motorace.model.lapsim import simulate_lap

    sim = simulate_lap(vehicle, track)
    out: dict[str, Any] = {'simulated_s': round(sim.lap_time_s, 2), 'measured_s': []}
    idx = Context(vehicle, log, track).track_index
    if idx is None:
        return out
    n = track.n_points
    crossings = np.flatnonzero((idx[:-1] > 0.9 * n) & (idx[1:] < 0.1 * n))
    laps = np.diff(log.t_s[crossings + 1])
    out['measured_s'] = [round(float(t), 2) for t in laps]
    if laps.size:
        best = float(laps.min())
        out['error_pct_vs_best'] = round(100.0 * (sim.lap_time_s / best - 1.0), 2)
    return out


def _write_extended(vehicle, selected, path: Path, rider=None) -> dict[str, Any]:
    """The vehicle with every representable selected cause (and the fitted rider) written."""
    import dataclasses

    import yaml

    from motorace.config import as_dict
    from motorace.diagnosis.causes import by_name

    extended, written, elsewhere = vehicle, {}, {}
    for fit in selected:
        cause = by_name(fit.cause)
        value = fit.parameters[fit.cause]
        new = cause.extend(extended, value)
        if new is None:
            elsewhere[fit.cause] = value
        else:
            extended, written[fit.cause] = new, value
    if rider is not None:  # the fitted rider, but for values at the far bound of their range
        kept = {k: v for k, v in rider.parameters.items() if not rider.at_bound[k]}
        warm = 'warmup_utilisation' in kept
        extras = {'warmup_distance_m': rider.rider.warmup_distance_m} if warm else {}
        new_rider = dataclasses.replace(extended.rider, **kept, **extras)
        extended = dataclasses.replace(extended, rider=new_rider)
        written.update({f'rider.{k}': round(v, 4) for k, v in kept.items()})
        elsewhere.update(
            {f'rider.{k}': 'at the bound of its range' for k in rider.parameters if k not in kept}
        )
    data = as_dict(extended)
    data['description'] = f'{vehicle.description}; extended by motorace diagnose: {written}'
    with atomic.open_atomic(path, 'w', encoding='utf-8') as fh:
        fh.write(f'# {vehicle.name} extended by motorace diagnose\n')
        yaml.safe_dump(data, fh, sort_keys=False, allow_unicode=True)
    return {'file': str(path), 'included': written, 'not_in_vehicle_file': elsewhere}


def _report(vehicle, log, result, folder: Path, out: dict[str, Any], rider=None) -> dict[str, Any]:
    """One PNG per channel (residual before and after, split marked) and the JSON.

    The folder is built in a hidden sibling and renamed when complete (atomic).
    """
    import json

    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from motorace.diagnosis.causes import nominal_effects
    from motorace.diagnosis.channels import CHANNELS, Context, predict

    ctx = Context(vehicle, log, result.track)
    before = predict(ctx, nominal_effects(vehicle))
    after = predict(ctx, result.effects)
    files = []
    lap = ctx.lap_position if result.track is not None else None
    with atomic.replacing(folder, directory=True, marker=_REPORT) as building:
        for name, pred in before.items():
            rows = 1 if lap is None else 2
            fig, axes = plt.subplots(rows, 1, figsize=(10, 3.5 * rows), squeeze=False)
            ax = axes[0, 0]
            for label, p in (('nominal', pred), ('extended', after[name])):
                m = p.mask
                ax.plot(log.t_s[m], p.residual[m], '.', ms=2, label=label)
                if lap is not None:
                    axes[1, 0].plot(lap[m], p.residual[m], '.', ms=2, label=label)
            ax.axvline(result.split_s, color='k', lw=1, ls='--', label='fit | held-out')
            ax.set_xlabel('time, s')
            ax.legend(loc='upper right')
            if lap is not None:
                axes[1, 0].set_xlabel('distance along the lap, m (all laps)')
            for a in axes[:, 0]:
                a.set_ylabel(f'{name} residual, {CHANNELS[name].unit}')
            fig.tight_layout()
            fig.savefig(building / f'residual_{name}.png', dpi=100)
            plt.close(fig)
            files.append(str(folder / f'residual_{name}.png'))
        if rider is not None:
            _utilisation_plot(ctx, rider, building / 'rider_utilisation.png')
            files.append(str(folder / 'rider_utilisation.png'))
        (building / _REPORT).write_text(json.dumps(out, indent=1), encoding='utf-8')
    return {'folder': str(folder), 'plots': files}


def _utilisation_plot(ctx, rider, path: Path) -> None:
    """Speed used against the envelope's speed along the lap, and their ratio."""
    import matplotlib.pyplot as plt

    from motorace.diagnosis.rider import utilisation_profile

    prof = utilisation_profile(ctx, rider.rider)
    s = prof['s_m']
    fig, axes = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True)
    ax = axes[0]
    ax.plot(s, prof['envelope_mps'] * 3.6, 'k-', lw=1, label='envelope (full-effort lap)')
    ax.plot(s, prof['rider_mps'] * 3.6, 'C1-', lw=1, label='fitted rider (lap simulation)')
    ax.plot(s, prof['used_mps'] * 3.6, 'C0.', ms=2, label='used (log, median of passes)')
    ax.set_ylabel('speed, km/h')
    ax.legend(loc='lower right')
    text = ', '.join(
        f'{k} {v:.3g}' + (' (at bound)' if rider.at_bound[k] else '')
        for k, v in rider.parameters.items()
    )
    ax.set_title(f'rider utilisation: {text}', fontsize=9)
    axes[1].plot(s, prof['used_mps'] / prof['envelope_mps'], 'C0.', ms=2)
    axes[1].axhline(1.0, color='k', lw=0.8)
    axes[1].set_ylabel('used / envelope speed')
    axes[1].set_xlabel('distance along the lap, m')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _rider_lines(rider: dict[str, Any] | None) -> list[str]:
    """The fitted rider: each parameter (flagged at the bound), and the held-out gain."""
    if not rider:
        return []
    values = ', '.join(
        f'{k} {v:.4g}'
        + (' (AT THE BOUND of its range: not a measurement)' if rider['at_bound'][k] else '')
        for k, v in rider['parameters'].items()
    )
    att = rider['attribution']
    r = att['heldout_speed_rmse_mps']
    return [
        f'rider (fitted on the log speeds): {values}; held-out speed rmse '
        f'{rider["rmse_before_mps"]:.3g} -> {rider["rmse_after_mps"]:.3g} m/s '
        f'({rider["gain_pct"]:+.1f} %)',
        f'corner speeds: {att["verdict"]} (held-out speed rmse: nominal {r["nominal"]:.3g}, '
        f'rider {r["rider"]:.3g}, grip {r["grip"]:.3g}, both {r["both"]:.3g} m/s; '
        f'tyre_grip {att["tyre_grip"]:.3g})',
    ]


def render(result: dict[str, Any]) -> str:
    """Text summary: baseline per channel, best candidates, the diagnosis."""
    if 'vehicle_file' in result:
        return f'wrote {result["vehicle_file"]}: ' + ', '.join(
            f'{k}={v}' for k, v in result.get('summary', {}).items()
        )
    lines = [f'DAMAGED: {result["damage"]} (intact part diagnosed)'] if result['damage'] else []
    lines.append('baseline (nominal model, whole log):')
    for name, s in result['baseline']['channels'].items():
        if s['rmse'] is not None:
            lines.append(f'  {name:22s} rmse {s["rmse"]:.4g}  bias {s["bias"]:+.4g}')
    lines.append('candidates (fitted before the split, scored after):')
    for c in result['candidates'][:6]:
        flag = '*' if c['significant'] else ' '
        band = c.get('unresolved')
        lines.append(
            f' {flag}{c["cause"]:22s} {c["parameters"]}  {c["channel"]} '
            f'{c["rmse_before"]:.4g} -> {c["rmse_after"]:.4g} ({c["gain_pct"]:+.1f} %)'
            + (f'  unresolved {band[0]:.4g}..{band[1]:.4g}' if band else '')
        )
    if result['diagnosis']:
        lines.append(
            'diagnosis: '
            + '; '.join(
                f'{d["cause"]} {d["parameters"]} ({d["gain_pct"]:+.1f} %'
                + (
                    ', at the bound of its range: the effect is probably outside it)'
                    if d.get('at_bound')
                    else ')'
                )
                for d in result['diagnosis']
            )
        )
    else:
        lines.append('diagnosis: no significant cause')
    for d in result.get('dropped', []):
        lines.append(f'dropped {d["cause"]} {d["parameters"]}: {d["reason"]}')
    lines.extend(_check_lines(result.get('rider_check')))
    lines.extend(_unexplained_lines(result.get('unexplained', [])))
    lines.extend(_rider_lines(result.get('rider')))
    return '\n'.join(lines)


def _check_lines(check: dict[str, Any] | None) -> list[str]:
    """A selected ``tyre_grip`` against the rider's corner margin, on the held-out speeds."""
    if not check:
        return []
    r = check['heldout_speed_rmse_mps']
    return [
        f'tyre_grip against the rider: {check["verdict"]} (held-out speed rmse: nominal '
        f'{r["nominal"]:.3g}, corner utilisation {check["corner_utilisation"]:.3g} '
        f'{r["rider"]:.3g}, tyre_grip {check["tyre_grip"]:.3g} {r["grip"]:.3g} m/s)'
    ]


def _unexplained_lines(entries: list[dict[str, Any]]) -> list[str]:
    """The channels left well above their noise floor, what they correlate with, what fits."""
    lines = []
    for u in entries:
        where = u['where']
        lap = where.get('worst_lap_span_m')
        lines.append(
            f'unexplained {u["channel"]}: held-out rmse {u["heldout_rmse"]:.4g} {u["unit"]} '
            f'= {u["ratio_to_noise"]:.1f} x noise; worst span {where.get("worst_span_s")} s'
            + (f', lap {lap} m' if lap else '')
        )
        corr = list(u['correlations'].items())[:3]
        if corr:
            lines.append('  correlates with ' + ', '.join(f'{k} {v:+.2f}' for k, v in corr))
        if u.get('best_cause'):
            lines.append(f'  {u["best_cause"]["text"]}')
        ext = u.get('extension')
        if ext:
            flag = 'significant' if ext['significant'] else 'not significant'
            lines.append(f'  {ext["name"]}: held-out gain {ext["gain_pct"]:+.1f} % ({flag})')
    return lines
