"""A whole study: grid points, per-point cache, executor, result table (CSV or Parquet)."""

from __future__ import annotations

import csv
import dataclasses
import importlib.util
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from motorace.atomic import open_atomic
from motorace.config import as_dict
from motorace.errors import UsageError
from motorace.sweep.cache import PointCache, code_version, digest
from motorace.sweep.evaluate import METRICS, SweepContext, evaluate_point
from motorace.sweep.executors import Executor, LocalExecutor, run_points
from motorace.sweep.grid import Point, Study, expand

__all__ = ['RESULT_COLUMNS', 'SweepTable', 'prepare', 'run_study', 'table_format', 'write_table']

#: Columns after the varied parameters.
RESULT_COLUMNS = ('status', *METRICS, 'runtime_s', 'cpu_s', 'cached', 'error', 'key')


@dataclass(frozen=True, kw_only=True, eq=False)
class SweepTable:
    """One row per grid point (``point``, every varied parameter, :data:`RESULT_COLUMNS`)."""

    study: Study
    context: SweepContext
    columns: tuple[str, ...]
    rows: tuple[dict[str, Any], ...]
    computed: int
    cached: int
    errors: int
    wall_s: float
    executor: str

    def column(self, name: str) -> list[Any]:
        """One column, in point order."""
        return [r[name] for r in self.rows]

    def best(self) -> dict[str, Any] | None:
        """The fastest point without error (feasible ones first)."""
        ok = [r for r in self.rows if r['status'] == 'ok']
        feasible = [r for r in ok if r['feasible'] is not False] or ok
        return min(feasible, key=lambda r: r['lap_time_s']) if feasible else None

    def summary(self) -> dict[str, Any]:
        """Counts, throughput, the best point and every row (the ``sweep --json`` object)."""
        return {
            'vehicle': self.study.vehicle,
            'track': self.study.track,
            'strategy': self.study.options.strategy,
            'mode': self.study.options.mode,
            'executor': self.executor,
            'axes': {a.name: list(a.values) for a in self.study.axes},
            'points': len(self.rows),
            'computed': self.computed,
            'cached': self.cached,
            'errors': self.errors,
            'wall_s': round(self.wall_s, 3),
            'points_per_s': round(self.computed / self.wall_s, 3) if self.wall_s > 0 else None,
            'code_version': self.context.code_version,
            'best': self.best(),
            'columns': list(self.columns),
            'rows': list(self.rows),
        }


def prepare(study: Study) -> tuple[SweepContext, list[Point], Callable[[Point], str]]:
    """Load the base vehicle and the course, expand the grid and build the cache key.

    The key of a point hashes its full vehicle mapping after the overrides, its complete
    run options, the processed course (not its file path) and :func:`code_version`.
    """
    from motorace.config import resolve
    from motorace.io.params import load_vehicle
    from motorace.io.tracks import load_track
    from motorace.model.track import TrackOptions

    vehicle = load_vehicle(study.vehicle)
    track = load_track(
        study.track, TrackOptions(step_m=study.step_m, fine_step_m=min(1.0, study.step_m))
    )
    context = SweepContext(
        vehicle_data=as_dict(vehicle),
        vehicle_source=str(resolve('vehicles', study.vehicle)),
        track=track,
        track_key=Path(study.track).stem,
        options=study.options,
        code_version=code_version(),
    )
    points = expand(study.axes, study.fixed)
    course = digest(dataclasses.replace(track, source=''))
    run_base = dataclasses.asdict(study.options)

    def key(point: Point) -> str:
        vehicle_data, run_data = context.inputs(point)
        return digest(
            {
                'vehicle': vehicle_data,
                'run': {**run_base, **run_data},
                'track': course,
                'code': context.code_version,
            }
        )

    return context, points, key


def run_study(
    study: Study,
    *,
    executor: Executor | None = None,
    cache: PointCache | None = None,
    progress: bool = False,
) -> SweepTable:
    """Run every point of ``study`` (cached ones are read back) and tabulate them.

    A point whose vehicle or options are invalid, or whose plan fails, is an error row with
    the message; the others complete.
    """
    if not study.axes:
        raise UsageError('nothing to sweep: give at least one --vary (or a study file)')
    executor = executor or LocalExecutor(1)
    context, points, key = prepare(study)
    keys = [key(p) for p in points]
    start = time.perf_counter()
    outcomes = run_points(
        points,
        evaluate_point,
        context=context,
        executor=executor,
        cache=cache,
        key=lambda p: keys[p.index],
        progress=progress,
        desc='sweep',
    )
    wall = time.perf_counter() - start
    rows = []
    for point, outcome in zip(points, outcomes, strict=True):
        values = point.as_dict()
        row: dict[str, Any] = {'point': point.index}
        row.update({a.name: values[a.key] for a in study.axes})
        row['status'] = 'ok' if outcome.ok else 'error'
        row.update({m: (outcome.value or {}).get(m) for m in METRICS})
        row['runtime_s'] = outcome.runtime_s
        row['cpu_s'] = outcome.cpu_s
        row['cached'] = outcome.cached
        row['error'] = outcome.error
        row['key'] = keys[point.index]
        rows.append(row)
    return SweepTable(
        study=study,
        context=context,
        columns=('point', *(a.name for a in study.axes), *RESULT_COLUMNS),
        rows=tuple(rows),
        computed=sum(not o.cached for o in outcomes),
        cached=sum(o.cached for o in outcomes),
        errors=sum(not o.ok for o in outcomes),
        wall_s=wall,
        executor=repr(executor),
    )


def _cell(value: Any) -> str:
    if value is None:
        return ''
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    return str(value)


def table_format(path: str | Path) -> str:
    """``'csv'`` or ``'parquet'`` from the file name (checked before a study runs).

    Raises
    ------
    UsageError
        Another suffix, or Parquet without pyarrow installed.
    """
    suffix = Path(path).suffix.lower()
    if suffix not in ('.csv', '.parquet'):
        raise UsageError(f'--out {path}: use a .csv or .parquet file name')
    if suffix == '.parquet' and importlib.util.find_spec('pyarrow') is None:
        raise UsageError(f'--out {path}: Parquet needs pyarrow (not installed); use .csv')
    return suffix[1:]


def write_table(table: SweepTable, path: str | Path) -> None:
    """Write the table as ``.csv`` (floats exact, by ``repr``) or ``.parquet`` (pyarrow).

    Raises
    ------
    UsageError
        See :func:`table_format`.
    DataError
        The file cannot be written.
    """
    path = Path(path)
    if table_format(path) == 'parquet':
        import pyarrow as pa
        import pyarrow.parquet as pq

        with open_atomic(path, 'wb') as fh:
            pq.write_table(pa.Table.from_pylist(list(table.rows)), fh)
        return
    with open_atomic(path, 'w', newline='', encoding='utf-8') as fh:
        writer = csv.writer(fh)
        writer.writerow(table.columns)
        for row in table.rows:
            writer.writerow([_cell(row[c]) for c in table.columns])
