"""The replay report: ``summary.json``, the stages' PNGs (drawn in parallel) and ``index.html``."""

from __future__ import annotations

import html
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from motorace import interrupts
from motorace.replay.windows import Stage
from motorace.replay.worker import RemoteStage, can_fork

__all__ = ['plain', 'write_report']


_DRAWING: list = []  # the stages and directory a drawing process draws from (forked copy)


def _draw(i: int) -> list[str]:
    stages, directory = _DRAWING[0]
    return stages[i].figures(directory)


def _figures(stages: Sequence[Stage], directory: Path, parallel: bool) -> list[list[str]]:
    """Each stage's PNGs, drawn by forked processes (one per core) when ``parallel``."""
    import multiprocessing

    mine = [i for i, s in enumerate(stages) if not isinstance(s, RemoteStage)]
    names: dict[int, list[str]] = {}
    if parallel and len(mine) > 1 and can_fork():
        import matplotlib

        matplotlib.use('Agg')
        import matplotlib.pyplot  # loaded once, before the fork

        _DRAWING[:] = [(stages, directory)]
        try:
            cores = len(os.sched_getaffinity(0))
            fork = multiprocessing.get_context('fork')
            with interrupts.forking():
                pool = fork.Pool(min(cores, len(mine)), initializer=interrupts.worker_start)
            with pool:
                names = dict(zip(mine, pool.map(_draw, mine, chunksize=1), strict=True))
        finally:
            _DRAWING.clear()
    return [names[i] if i in names else s.figures(directory) for i, s in enumerate(stages)]


def write_report(
    directory: str | Path,
    summary: dict[str, Any],
    stages: Sequence[Stage],
    *,
    parallel: bool = True,
    shown_as: str | Path | None = None,
) -> Path:
    """Write ``summary.json``, the stages' PNGs and ``index.html`` into ``directory``.

    With ``parallel`` the figures are drawn by one forked process per core. ``shown_as`` is
    the report's final directory when ``directory`` is the temporary it is built in (what
    the summary names); :func:`replay` builds it so, atomically.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    images = [name for names in _figures(stages, directory, parallel) for name in names]
    summary['report'] = {'directory': str(shown_as or directory), 'images': images}
    (directory / 'summary.json').write_text(json.dumps(plain(summary), indent=2))
    esc = html.escape
    damage = summary.get('damage')
    body = [
        '<!DOCTYPE html>',
        '<html lang="en"><head><meta charset="utf-8">',
        f'<title>motorace replay: {esc(Path(summary["log"]).name)}</title>',
        '<style>body{font-family:sans-serif;margin:2em}img{max-width:100%}'
        'td,th{padding:2px 8px;text-align:right}pre{background:#f4f4f4;padding:1em}'
        '.damage{background:#fdd;padding:1em}</style></head><body>',
        f'<h1>Replay of {esc(summary["log"])}</h1>',
        f'<p>{summary["messages_read"]} messages, {summary["duration_s"]:.1f} s of log.</p>',
    ]
    if damage:
        body.append(f'<p class="damage">Damaged bag, intact part replayed: {esc(damage)}</p>')
    body.append(
        '<h2>Input topics</h2><table><tr><th>topic</th><th>count</th><th>rate Hz</th>'
        '<th>gaps</th><th>NaN/invalid</th><th>stamp backwards</th></tr>'
    )
    for topic, s in summary.get('inputs', {}).items():
        if isinstance(s, dict):
            body.append(
                f'<tr><td>{esc(topic)}</td><td>{s["count"]}</td><td>{s.get("rate_hz")}</td>'
                f'<td>{s.get("gaps", 0)}</td><td>{s["nan_or_invalid"]}</td>'
                f'<td>{s["stamp_backwards"]}</td></tr>'
            )
    body.append('</table>')
    for name in images:
        body.append(
            f'<h2>{esc(name[:-4].replace("_", " "))}</h2><img src="{esc(name)}" alt="{esc(name)}">'
        )
    body.append('<h2>summary.json</h2><pre>')
    body.append(esc(json.dumps(plain(summary), indent=2)))
    body.append('</pre></body></html>')
    index = directory / 'index.html'
    index.write_text('\n'.join(body), encoding='utf-8')
    return index


def plain(value: Any) -> Any:
    """JSON-safe copy: numpy scalars to Python, NaN/inf to null."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
