"""``motorace log``: import logger files into rosbag2, export a bag as tables, describe one."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

from motorace.commands import render_default
from motorace.units import NS_PER_S

if TYPE_CHECKING:  # the importers load on demand (start-up time of the CLI)
    from motorace.io.canlog import CanImport
    from motorace.io.csvlog import CsvImport
    from motorace.io.emoto import EmotoImport

NAME = 'log'
HELP = 'import data-logger files into rosbag2 (MCAP/sqlite3) and describe bags'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register ``log import``, ``log export`` and ``log info``."""
    sub = parser.add_subparsers(title='actions', metavar='<action>', required=True)
    imp = sub.add_parser('import', help='convert a logger file to a rosbag2 of the input topics')
    imp.add_argument('file', help='logger file (eMoto .txt, CSV export, CAN .log/.asc/.blf)')
    imp.add_argument(
        '--format', required=True, choices=('emoto', 'csv', 'can'), help='input format'
    )
    imp.add_argument(
        '--map',
        help='--format csv: column mapping (racechrono, aim or a YAML path); '
        '--format can: CAN mapping (emoto or a YAML path, see README "Bring your own bike")',
    )
    imp.add_argument('--dbc', help="--format can: the DBC file (default: the mapping's dbc:)")
    imp.add_argument('--out', required=True, help='target: X.mcap, X.db3 or a bag directory')
    imp.add_argument('--force', action='store_true', help='overwrite an existing target')
    imp.set_defaults(_run=_import, _render=_render_import)
    exp = sub.add_parser('export', help='one table per topic of a bag: Parquet or CSV files')
    exp.add_argument('log', help='rosbag2 directory, .mcap or .db3')
    exp.add_argument('--to', required=True, choices=('parquet', 'csv'), help='table format')
    exp.add_argument('dir', help='output directory (one file per topic and tables.json)')
    exp.add_argument('--force', action='store_true', help='replace an earlier export')
    exp.set_defaults(_run=_export, _render=render_default)
    info = sub.add_parser('info', help='topics, types, counts, rates, duration and gaps of a bag')
    info.add_argument('log', help='rosbag2 directory, .mcap or .db3')
    info.set_defaults(_run=_info, _render=_render_info)


def _import(args: argparse.Namespace) -> dict[str, Any]:
    from motorace.errors import UsageError

    if args.dbc and args.format != 'can':
        raise UsageError('--dbc is only for --format can')
    result: EmotoImport | CanImport | CsvImport
    extra: dict[str, Any]
    if args.format == 'emoto':
        if args.map:
            raise UsageError('--map is only for --format csv and can')
        from motorace.io.emoto import import_emoto

        result, counts = import_emoto(args.file, args.out, overwrite=args.force)
        extra = {'rejected_values': result.rejected_values, 'reordered_lines': result.reordered}
    elif args.format == 'can':
        if not args.map:
            raise UsageError('--format can needs --map (emoto or a mapping YAML path)')
        from motorace.io.canlog import import_can

        result, counts = import_can(
            args.file, args.map, args.out, dbc=args.dbc, overwrite=args.force
        )
        extra = {
            'frames': result.frames,
            'rejected_frames': result.rejected_frames,
            'rejected_values': result.rejected_values,
            'reordered_frames': result.reordered,
        }
    else:
        if not args.map:
            raise UsageError('--format csv needs --map (racechrono, aim or a YAML path)')
        from motorace.io.csvlog import import_csv

        result, counts = import_csv(args.file, args.map, args.out, overwrite=args.force)
        extra = {}
    return {
        'source': result.source,
        'out': args.out,
        'duration_s': result.duration_s,
        'kept': result.kept,
        'rejected': result.rejected,
        'rejected_total': sum(result.rejected.values()),
        **extra,
        'written': counts,
    }


def _render_import(result: dict[str, Any]) -> str:
    return render_default(result)


def _export(args: argparse.Namespace) -> dict[str, Any]:
    from motorace.atomic import check_outputs
    from motorace.io.tables import export_tables

    check_outputs({'dir': args.dir}, [args.log])
    index = export_tables(args.log, args.dir, args.to, overwrite=args.force)
    tables = {t: {'file': v['file'], 'rows': v['rows']} for t, v in index['tables'].items()}
    return {'bag': args.log, 'out': args.dir, 'format': args.to, 'tables': tables}


def _info(args: argparse.Namespace) -> dict[str, Any]:
    import numpy as np

    from motorace.io.bags import BagReader, timing_stats

    with BagReader(args.log) as reader:
        times: dict[str, list[int]] = {t: [] for t in reader.topics}
        for raw in reader.raw_messages():
            times[raw.topic].append(raw.log_time_ns)
        topics = {
            topic: {'type': reader.topics[topic]} | timing_stats(np.array(t, dtype=np.int64))
            for topic, t in sorted(times.items())
        }
        start, end = reader.start_ns, reader.end_ns
        return {
            'path': str(reader.path),
            'storage': reader.kind,
            'messages': sum(len(t) for t in times.values()),
            'start_s': start / NS_PER_S,
            'end_s': end / NS_PER_S,
            'duration_s': (end - start) / NS_PER_S,
            'damage': reader.damage,
            'topics': topics,
        }


def _render_info(result: dict[str, Any]) -> str:
    lines = [
        f'Files:      {result["path"]} ({result["storage"]})',
        f'Duration:   {result["duration_s"]:.3f} s',
        f'Start/end:  {result["start_s"]:.3f} s / {result["end_s"]:.3f} s',
        f'Messages:   {result["messages"]}',
    ]
    if result['damage']:
        lines.append(f'DAMAGED:    {result["damage"]} (intact part shown)')
    lines.append('Topics:')
    width = max((len(t) for t in result['topics']), default=0)
    for topic, s in result['topics'].items():
        rate = f'{s["rate_hz"]:9.2f} Hz' if s.get('rate_hz') else '        - Hz'
        gaps = f'gaps {s["gaps"]} (longest {s["longest_gap_s"]:.2f} s)' if s.get('gaps') else ''
        lines.append(f'  {topic:<{width}}  {s["type"]:<32} {s["count"]:>8}  {rate}  {gaps}')
    return '\n'.join(lines)
