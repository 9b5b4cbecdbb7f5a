"""``motorace campaign``: closed-loop races on bikes with hidden effects, scored (issue 21).

N in-process closed-loop rehearsals (:mod:`motorace.closedloop.campaign`: effects drawn
within their documented ranges, seeds, start states per ``--setting``) on the sweep
executors (local process pool or Dask); per run the limit violations (peak cell − limit,
SOC short of the reserve, unfinished), the lap-time regret against the oracle plan made with
the true vehicle, and the re-plans. Writes the table (``--out``, JSON) and a plot of the
overshoot and regret per effect (``--plot``), atomically.
"""

from __future__ import annotations

import argparse
import json
import os
from typing import Any

from motorace.commands._args import integer

NAME = 'campaign'
HELP = 'robustness campaign: closed-loop races with hidden effects, violations and regret'

__all__ = ['HELP', 'NAME', 'add_arguments', 'parse_setting', 'render', 'run']


def parse_setting(text: str) -> Any:
    """``TRACK[:LAPS[:SOC[:CELL_C]]]`` as a :class:`~motorace.closedloop.campaign.Setting`."""
    from motorace.closedloop.campaign import Setting

    parts = text.split(':')
    try:
        laps = int(parts[1]) if len(parts) > 1 else 1
        soc = float(parts[2]) if len(parts) > 2 else 1.0
        temp = float(parts[3]) if len(parts) > 3 else 25.0
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r}: not TRACK[:LAPS[:SOC[:CELL_C]]]') from None
    if len(parts) > 4 or laps < 1 or not 0.0 < soc <= 1.0 or not -20.0 <= temp <= 70.0:
        raise argparse.ArgumentTypeError(f'{text!r}: laps >= 1, SOC in (0, 1], cell -20…70 °C')
    return Setting(track=parts[0], laps=laps, initial_soc=soc, initial_cell_temp_c=temp)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register ``motorace campaign``."""
    parser.add_argument('--runs', type=integer(ge=1, le=10000), default=30, help='races')
    parser.add_argument(
        '--setting',
        action='append',
        type=parse_setting,
        metavar='TRACK[:LAPS[:SOC[:CELL_C]]]',
        help='course and start (repeat; default assen:2:0.15, energy-bound; jerez:1:1:64, hot)',
    )
    parser.add_argument('--seed', type=integer(ge=0), default=0, help='campaign seed')
    parser.add_argument('--workers', type=integer(ge=1, le=256), help='local processes')
    parser.add_argument('--scheduler', metavar='ADDRESS', help='Dask scheduler, tcp://HOST:8786')
    parser.add_argument('--out', help='table of every run (JSON)')
    parser.add_argument(
        '--cache',
        metavar='DIR',
        help='each race written here as it finishes; the same campaign again resumes',
    )
    parser.add_argument('--plot', help='overshoot and regret per effect (PNG)')


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Draw the races, ride them on the executor, score, write the table and plot."""
    from motorace import atomic
    from motorace.closedloop.campaign import draw_runs, evaluate_run, prepare, run_key, summarize
    from motorace.sweep.cache import PointCache
    from motorace.sweep.executors import DaskExecutor, LocalExecutor, run_points

    atomic.check_outputs({'--out': args.out, '--plot': args.plot})
    settings = args.setting or [parse_setting('assen:2:0.15'), parse_setting('jerez:1:1:64')]
    runs = draw_runs(args.runs, settings, seed=args.seed)
    executor: Any = (
        DaskExecutor(args.scheduler)
        if args.scheduler
        else LocalExecutor(args.workers or os.cpu_count() or 1)
    )
    cache = PointCache(args.cache) if args.cache else None
    todo = [r for r in runs if cache is None or cache.get(run_key(r)) is None]
    if isinstance(executor, LocalExecutor) and todo:  # forked workers inherit the plans
        prepare(todo)
    try:
        outcomes = run_points(
            runs, evaluate_run, executor=executor, desc='races', cache=cache, key=run_key
        )
    finally:
        if isinstance(executor, DaskExecutor):
            executor.close()
    rows = [o.value for o in outcomes if o.ok]
    errors = [f'{r.label} seed {r.seed}: {o.error}' for r, o in zip(runs, outcomes, strict=True)
              if not o.ok]  # fmt: skip
    result = {**summarize(rows), 'errors': errors, 'rows': rows, 'executor': repr(executor)}
    if args.out:
        atomic.write_text(args.out, json.dumps(result, indent=1, default=float) + '\n')
        result['out'] = args.out
    if args.plot and rows:
        _plot(rows, args.plot)
        result['plot'] = args.plot
    return result


def _plot(rows: list[dict[str, Any]], path: str) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from motorace import atomic

    labels = sorted({name for r in rows for name in r['label'].split('+')})
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True)
    for k, name in enumerate(labels):
        group = [r for r in rows if name in r['label'].split('+')]
        a.scatter([r['overshoot_c'] for r in group], [k] * len(group), alpha=0.7)
        b.scatter([100 * r['regret'] for r in group], [k] * len(group), alpha=0.7)
    a.axvline(0.5, color='r', ls='--', label='0.5 K over the limit')
    b.axvline(1.0, color='orange', ls='--', label='1 % (median goal)')
    b.axvline(3.0, color='r', ls='--', label='3 % (worst)')
    a.set_yticks(range(len(labels)), labels)
    a.set_xlabel('peak cell − limit [K]')
    b.set_xlabel('regret against the oracle plan [% of race time]')
    for ax in (a, b):
        ax.grid(alpha=0.3)
        ax.legend(loc='lower right', fontsize=8)
    fig.tight_layout()
    atomic.savefig(fig, path, dpi=110)
    plt.close(fig)


def render(result: dict[str, Any]) -> str:
    """Per-effect table and the verdict."""
    head = f'{"effect":24s} runs  unfin  short  ≤0.5K  worst K  median %  worst %  re-plans'
    lines = [head]
    for name, s in [*result['by_effect'].items(), ('all', result['all'])]:
        lines.append(
            f'{name:24s} {s["runs"]:4d} {s["unfinished"]:6d} {s["short_of_energy"]:6d} '
            f'{100 * s["overshoot_ok_share"]:5.0f}% {s["worst_overshoot_c"]:8.2f} '
            f'{100 * s["median_regret"]:9.2f} {100 * s["worst_regret"]:8.2f} '
            f'{s["replans_median"]:9.1f}'
        )
    lines.append(f'accepted (issue 21): {"yes" if result["accepted"] else "NO"}')
    lines += [f'error: {e}' for e in result['errors']]
    return '\n'.join(lines)
