"""``./scripts/bench [pattern] [--record]``: run the benchmarks and print one table.

Each figure is printed next to its previous value from ``bench/results.json`` (the figures
of the last ``--record`` run, kept in the repository with the machine load they were
measured at) and the change, so a regression is visible in every run. ``--record`` writes
this run's figures into that file (atomically; the figures of benchmarks not run stay).
"""

from __future__ import annotations

import importlib
import json
import math
import os
import pkgutil
import sys
import time
from pathlib import Path

import bench

RESULTS = Path(__file__).with_name('results.json')


def _previous() -> dict[str, dict]:
    try:
        return json.loads(RESULTS.read_text(encoding='utf-8'))['figures']
    except (OSError, ValueError, KeyError):
        return {}


def _change(value: float, before: float | None) -> str:
    if before is None or not math.isfinite(before) or before == 0:
        return ''
    return f'{100.0 * (value - before) / abs(before):+.0f} %'


def _record(rows: list[bench.Figure]) -> None:
    figures = _previous() | {
        r.name: {'value': r.value, 'unit': r.unit, 'load_1min': os.getloadavg()[0]} for r in rows
    }
    data = {'recorded': time.strftime('%Y-%m-%d'), 'figures': figures}
    tmp = RESULTS.with_name(f'.{RESULTS.name}.{os.getpid()}')
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + '\n', encoding='utf-8')
    tmp.replace(RESULTS)


def main(argv: list[str]) -> int:
    record = '--record' in argv
    words = [a for a in argv if a != '--record']
    pattern = words[0] if words else ''
    rows: list[bench.Figure] = []
    for info in sorted(pkgutil.iter_modules(bench.__path__), key=lambda m: m.name):
        if not info.name.startswith('bench_') or pattern not in info.name:
            continue
        module = importlib.import_module(f'bench.{info.name}')
        rows.extend(module.run())
    before = _previous()
    width = max((len(r.name) for r in rows), default=4)
    print(f'{"name":<{width}}  {"figure":>12}  {"previous":>12}  {"change":>7}  {"unit":<8}  goal')
    for r in rows:
        prev = before.get(r.name, {}).get('value')
        shown = f'{prev:>12.4g}' if isinstance(prev, (int, float)) else f'{"—":>12}'
        change = _change(r.value, prev if isinstance(prev, (int, float)) else None)
        print(f'{r.name:<{width}}  {r.value:>12.4g}  {shown}  {change:>7}  {r.unit:<8}  {r.goal}')
    print(f'load average (1 min) at the end: {os.getloadavg()[0]:.1f}')
    if record:
        _record(rows)
        print(f'recorded in {RESULTS}')
    return 0


raise SystemExit(main(sys.argv[1:]))
