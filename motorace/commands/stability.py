"""``motorace stability``: Sharp (1971) capsize, weave and wobble modes versus speed."""

from __future__ import annotations

import argparse
from typing import Any

from motorace.commands._args import integer, number
from motorace.commands._figures import pyplot, save_figure

NAME = 'stability'
HELP = 'linear stability modes (capsize, weave, wobble) of the Sharp 1971 model vs speed'
_SUMMARY_POINTS = 691  # key speeds are found on this grid (0.1 m/s over 1-70 m/s)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``motorace stability``."""
    parser.add_argument(
        '--vehicle', required=True, help='stability set name (tt2018, sharp1971) or YAML path'
    )
    parser.add_argument(
        '--min-speed', type=number(gt=0.0, le=150.0), default=1.0, help='lowest speed, m/s'
    )
    parser.add_argument(
        '--max-speed', type=number(gt=0.0, le=150.0), default=70.0, help='highest speed, m/s'
    )
    parser.add_argument(
        '--points', type=integer(ge=5, le=10000), default=70, help='number of speeds'
    )
    parser.add_argument(
        '--front-end', help='replace the front frame with that of another set (Fig. 3.14)'
    )
    parser.add_argument('--reference', help='another set to overlay dotted on the plot')
    parser.add_argument('--plot', help='write a root-locus / damping PNG here')


def load_set(name: str, option: str = '--vehicle'):
    """Load ``params/stability/<name>.yaml`` (or a path) as a StabilitySet; returns (path, set).

    An unknown name is a UsageError listing the shipped sets.
    """
    from motorace.config import available, load_params, resolve
    from motorace.errors import UsageError
    from motorace.model.stability import StabilitySet

    names = available('stability')
    if name not in names and not name.endswith(('.yaml', '.yml')) and '/' not in name:
        raise UsageError(f'{option} {name}: no stability set (shipped: {", ".join(names)})')
    return str(resolve('stability', name)), load_params(StabilitySet, 'stability', name)


def _modes(args: argparse.Namespace, name: str, front_end: str | None = None):
    import numpy as np

    from motorace.model import stability as st

    path, machine = load_set(name)
    params = machine.sharp71
    if front_end:
        params = st.swap_front_end(params, load_set(front_end, '--front-end')[1].sharp71)
    lin = st.linearise(st.from_sharp71(params))
    speeds = np.linspace(args.min_speed, args.max_speed, args.points)
    fine = np.linspace(args.min_speed, args.max_speed, _SUMMARY_POINTS)
    table = st.mode_table(lin, np.union1d(speeds, fine))
    return path, params, lin, table, table.subset(speeds)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Eigenvalues per speed, the named modes and their key speeds."""
    from motorace.errors import UsageError
    from motorace.model import stability as st

    if args.min_speed >= args.max_speed:
        raise UsageError(f'--min-speed {args.min_speed:g} must be below --max-speed')
    path, params, lin, fine, table = _modes(args, args.vehicle, args.front_end)
    result: dict[str, Any] = {
        'file': path,
        'front_end': args.front_end,
        'static_front_load_n': {
            'model': round(lin.front_load_n, 1),
            'file': None if args.front_end else -params.z_f_n,  # Z_f is the file machine's
        },
        'speeds_mps': [round(float(u), 4) for u in table.speeds_mps],
        'modes': {
            name: {
                'real_per_s': [round(float(v), 5) for v in table.modes[name].real],
                'frequency_hz': [round(float(v), 5) for v in table.frequency_hz(name)],
                'damping_ratio': [round(float(v), 5) for v in table.damping_ratio(name)],
            }
            for name in st.MODE_NAMES
        },
        'summary': st.summary(fine),
    }
    if args.plot:
        reference = _modes(args, args.reference)[3] if args.reference else None
        _plot(fine, reference, args, args.plot)
        result['plot'] = args.plot
    return result


def _plot(table, reference, args: argparse.Namespace, path: str) -> None:
    import numpy as np

    from motorace.model.stability import MODE_NAMES

    plt = pyplot()
    fig, (ax_locus, ax_re) = plt.subplots(1, 2, figsize=(11, 4.5))
    colours = dict(zip(MODE_NAMES, ('tab:blue', 'tab:orange', 'tab:green'), strict=True))
    for tab, style, label in ((table, '-', args.vehicle), (reference, ':', args.reference)):
        if tab is None:
            continue
        for name in MODE_NAMES:
            lam = tab.modes[name]
            ax_locus.plot(lam.real, lam.imag / (2 * np.pi), style, color=colours[name])
            ax_re.plot(
                tab.speeds_mps, lam.real, style, color=colours[name], label=f'{label} {name}'
            )
    ax_locus.axvline(0.0, color='k', lw=0.5)
    ax_locus.set(xlabel='Re λ (1/s)', ylabel='frequency (Hz)', title='root locus')
    ax_re.axhline(0.0, color='k', lw=0.5)
    ax_re.set(xlabel='speed (m/s)', ylabel='Re λ (1/s)', title='damping vs speed')
    ax_re.legend(fontsize=7)
    save_figure(fig, path, dpi=120)


def render(result: dict[str, Any]) -> str:
    """A table of the three modes at about ten speeds, then the key speeds."""
    speeds = result['speeds_mps']
    step = max(1, len(speeds) // 10)
    lines = [
        f'# {result["file"]}',
        'speed m/s | ' + ' | '.join(f'{m}: Re 1/s, f Hz' for m in result['modes']),
    ]
    for k in range(0, len(speeds), step):
        cells = [
            f'{mode["real_per_s"][k]:+8.3f} {mode["frequency_hz"][k]:6.2f}'
            for mode in result['modes'].values()
        ]
        lines.append(f'{speeds[k]:9.2f} | ' + ' | '.join(cells))
    for name, info in result['summary'].items():
        lines.append(f'{name}: {info}')
    return '\n'.join(lines)
