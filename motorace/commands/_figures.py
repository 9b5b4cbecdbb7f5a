"""Matplotlib for the commands' ``--plot`` files: the headless backend and one way to save.

``plt = pyplot()`` in a command's plotting function (Matplotlib is imported on first use, so
commands without ``--plot`` never pay for it); ``save_figure(fig, path)`` lays the figure
out, writes it atomically (:func:`motorace.atomic.savefig`) and closes it, also when the
write fails.
"""

from __future__ import annotations

from typing import Any

from motorace import atomic

__all__ = ['FIGURE_DPI', 'pyplot', 'save_figure']

FIGURE_DPI = 110
"""Resolution of the commands' figures (dots per inch) unless a command asks for more."""


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the headless Agg backend."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: atomic.PathLike, *, dpi: int = FIGURE_DPI) -> None:
    """Tight layout, write ``fig`` to ``path`` atomically, close it (also on failure)."""
    try:
        fig.tight_layout()
        atomic.savefig(fig, path, dpi=dpi)
    finally:
        pyplot().close(fig)
