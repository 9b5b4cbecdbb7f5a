"""Plots of a sweep: lap time curves over each varied parameter, a map over two."""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np

from motorace import atomic
from motorace.errors import UsageError
from motorace.sweep.grid import Axis
from motorace.sweep.study import SweepTable

__all__ = ['plot_sweep']

_MAX_LINES = 12
_LABELS = {
    'lap_time_s': 'lap time [s]',
    'energy_kwh': 'energy [kWh]',
    'max_cell_temp_c': 'peak cell temperature [°C]',
}


def _numeric(axis: Axis) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in axis.values)


def _grid(table: SweepTable, metric: str) -> np.ndarray:
    """The metric on the full grid, shape = axis lengths (NaN where a point failed)."""
    shape = tuple(len(a.values) for a in table.study.axes)
    values = [r[metric] if r['status'] == 'ok' else None for r in table.rows]
    return np.array([math.nan if v is None else float(v) for v in values]).reshape(shape)


def _curves(ax: Any, table: SweepTable, grid: np.ndarray, k: int, metric: str) -> None:
    """``metric`` against axis ``k``, one line per combination of the other axes."""
    axes = table.study.axes
    axis = axes[k]
    x = list(axis.values) if _numeric(axis) else list(range(len(axis.values)))
    others = [i for i in range(len(axes)) if i != k]
    combos = list(itertools.product(*(range(len(axes[i].values)) for i in others)))
    for combo in combos[:_MAX_LINES]:
        index: list[Any] = [slice(None)] * len(axes)
        for i, j in zip(others, combo, strict=True):
            index[i] = j
        label = ', '.join(
            f'{axes[i].name}={axes[i].values[j]}' for i, j in zip(others, combo, strict=True)
        )
        ax.plot(x, grid[tuple(index)], marker='o', ms=3, lw=1.0, label=label or None)
    if not _numeric(axis):
        ax.set_xticks(x, [str(v) for v in axis.values])
    ax.set_xlabel(axis.name)
    ax.set_ylabel(_LABELS[metric])
    ax.grid(alpha=0.3)
    if others and len(combos) > 1:
        more = f' (first {_MAX_LINES} of {len(combos)})' if len(combos) > _MAX_LINES else ''
        ax.legend(fontsize=7, title=f'lines{more}', title_fontsize=7)


def _map(ax: Any, fig: Any, table: SweepTable, grid: np.ndarray) -> None:
    """Lap time over the two axes, one cell per point, values written in small grids."""
    a0, a1 = table.study.axes
    image = ax.imshow(np.ma.masked_invalid(grid), origin='lower', aspect='auto', cmap='viridis_r')
    ax.set_xticks(range(len(a1.values)), [str(v) for v in a1.values], rotation=45)
    ax.set_yticks(range(len(a0.values)), [str(v) for v in a0.values])
    ax.set(xlabel=a1.name, ylabel=a0.name, title='lap time [s]')
    fig.colorbar(image, ax=ax)
    if grid.size <= 144:
        for (i, j), value in np.ndenumerate(grid):
            text = 'error' if math.isnan(value) else f'{value:.2f}'
            dark = math.isnan(value) or image.norm(value) > 0.5  # viridis_r: high is dark
            ax.text(j, i, text, ha='center', va='center', fontsize=7, color='w' if dark else 'k')


def plot_sweep(table: SweepTable, path: str | Path) -> None:
    """Write the sweep plot (PNG).

    One varied parameter: lap time, energy and peak cell temperature against it. Two: the
    lap time map and the lap time curves against each. More: lap time curves against each.

    Raises
    ------
    UsageError
        No parameter takes two or more values.
    """
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    axes = table.study.axes
    if not any(len(a.values) > 1 for a in axes):
        raise UsageError('--plot needs a --vary with at least two values')
    lap = _grid(table, 'lap_time_s')
    if len(axes) == 1:
        fig, panels = plt.subplots(1, 3, figsize=(15, 4.5))
        for ax, metric in zip(panels, _LABELS, strict=True):
            _curves(ax, table, _grid(table, metric), 0, metric)
    else:
        n = len(axes) + (len(axes) == 2)
        fig, panels = plt.subplots(1, n, figsize=(5 * n, 4.5))
        if len(axes) == 2:
            _map(panels[0], fig, table, lap)
        for k in range(len(axes)):
            _curves(panels[n - len(axes) + k], table, lap, k, 'lap_time_s')
    s = table.study
    fig.suptitle(
        f'{s.vehicle} on {s.track}, strategy {s.options.strategy} ({s.options.mode}): '
        f'{len(table.rows)} points, {table.errors} errors'
    )
    fig.tight_layout()
    atomic.savefig(fig, path, dpi=110)
    plt.close(fig)
