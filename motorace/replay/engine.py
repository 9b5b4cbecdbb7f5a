"""The replay's run loop: every window of a bag through every stage; output bag, summary."""

from __future__ import annotations

import contextlib
import itertools
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from motorace import atomic
from motorace.errors import BagError, UsageError
from motorace.io import bags
from motorace.replay.report import plain, write_report
from motorace.replay.stages import Bus, lap_table, make_stages
from motorace.replay.windows import (
    Decoder,
    Emit,
    Emitted,
    Stage,
    collect,
    finish_stage,
    iter_windows,
    processor,
)
from motorace.replay.worker import Remote, RemoteStage
from motorace.topics import GPS_FIX
from motorace.units import NS_PER_S

__all__ = ['ReplayOptions', 'replay']


def _progress(total: int, enabled: bool) -> Any:
    from tqdm import tqdm

    class Bar(tqdm):
        monitor_interval = 0  # no monitor thread: a thread would stop the forks of the replay

    return Bar(
        total=total,
        unit='msg',
        unit_scale=True,
        desc='replay',
        disable=not enabled or not sys.stderr.isatty(),
        leave=False,
    )


@dataclass(frozen=True, kw_only=True)
class ReplayOptions:
    """What a replay writes and how it runs (:func:`replay`, :func:`~.live.replay_live`).

    Attributes
    ----------
    out
        Output bag with the input messages and the derived topics (``None``: none).
    report
        Report directory (``index.html``, PNGs, ``summary.json``; ``None``: none).
    stages
        Stage instances; default :func:`make_stages` without a setup.
    window_s
        Log-time window handed to the stages at once.
    overwrite
        Replace an existing ``out`` (never the input: refused).
    progress
        A progress bar on a terminal.
    context
        Extra entries for the summary (vehicle, track, ...).
    parallel
        On a machine with two or more cores, run the telemetry stage in a second process
        (:class:`Remote`) and draw the report with one process per core; the bag, summary
        and report are the same either way.
    """

    out: str | Path | None = None
    report: str | Path | None = None
    stages: Sequence[Stage] | None = None
    window_s: float = 1.0
    overwrite: bool = False
    progress: bool = True
    context: Mapping[str, Any] = field(default_factory=dict)
    parallel: bool = True


@dataclass
class _Run:
    """The state of one replay: stages, decoder, output writer, fork worker, counts."""

    stages: list[Stage]
    decoder: Decoder
    writer: bags.BagWriter | None
    remote: Remote | None
    derived: dict[str, int] = field(default_factory=dict)
    read: int = 0

    def step(self, start: int | None, call: Callable[[Stage, Emit], None]) -> None:
        """One window (or the finish) through every stage; write its derived messages."""
        emitted: list[Emitted] = [[] for _ in self.stages]
        got = None
        for i, stage in enumerate(self.stages):
            if self.remote is not None and i in self.remote.remote:
                got = self.remote.step(start) if got is None else got
                emitted[i] = got[i]
            else:
                call(stage, collect(emitted[i]))
        for topic, _, _ in itertools.chain(*emitted):
            self.derived[topic] = self.derived.get(topic, 0) + 1
        pending = sorted(itertools.chain(*emitted), key=lambda e: e[2])
        if self.writer is not None:
            self.writer.write_many(bags.serialized(*e) for e in pending)

    def run(self, reader: bags.BagReader, window_ns: int, progress: bool) -> None:
        """Every window in log order, then the finish; the output bag closed (or aborted)."""
        try:
            bar = _progress(reader.message_count, progress)
            for start, raw, batch in iter_windows(reader, window_ns):
                if self.writer is not None:  # the inputs first, then the derived topics
                    self.writer.write_many(batch)
                self.step(start, processor(self.decoder.window(start, raw)))
                self.read += len(batch)
                bar.update(len(batch))
            self.step(None, finish_stage)
            bar.close()
            if self.remote is not None:
                self.remote.results()
            if self.writer is not None:
                self.writer.close()
        except BaseException:
            if self.writer is not None:
                self.writer.abort()
            if self.remote is not None:
                self.remote.close()
            raise

    def shown(self) -> list[Any]:
        """The stages as the summary and report see them (remote ones by proxy)."""
        shown: list[Any] = list(self.stages)
        if self.remote is not None:
            for i in self.remote.remote:
                shown[i] = RemoteStage(self.stages[i], i, self.remote)
        return shown


def replay(log: str | Path, options: ReplayOptions = ReplayOptions()) -> dict[str, Any]:
    """Run the stages of ``options`` over a bag; write its output bag and report; summary.

    ``log`` is a rosbag2 (directory, ``.mcap`` or ``.db3``) and may be damaged.
    """
    o = options
    if o.window_s <= 0:
        raise UsageError(f'window must be > 0 s, got {o.window_s}')
    stage_list = list(o.stages) if o.stages is not None else make_stages()
    window_ns = round(o.window_s * NS_PER_S)
    decoder = Decoder({t for s in stage_list for t in s.topics}, window_ns)
    with bags.BagReader(log) as reader, contextlib.ExitStack() as outputs:
        _require_messages(reader, decoder.wanted)
        building = None
        if o.report is not None:  # built in a hidden sibling, renamed when complete
            replacing = atomic.replacing(o.report, directory=True, marker='index.html')
            building = outputs.enter_context(replacing)
        bus = Bus()
        for stage in stage_list:
            if hasattr(stage, 'start'):
                stage.start(dict(reader.topics), bus)
        remote = Remote.split(stage_list, Path(log), window_ns, building) if o.parallel else None
        writer = bags.BagWriter(o.out, overwrite=o.overwrite) if o.out is not None else None
        run = _Run(stage_list, decoder, writer, remote)
        run.run(reader, window_ns, o.progress)
        try:
            summary = _summary(log, o, reader, run)
            if building is not None:
                write_report(
                    building, summary, run.shown(), parallel=o.parallel, shown_as=o.report
                )
        finally:
            if remote is not None:
                remote.close()
    return summary


def _summary(
    log: str | Path, options: ReplayOptions, reader: bags.BagReader, run: _Run
) -> dict[str, Any]:
    """The replay's summary: counts, damage, every stage's section, laps and verdict."""
    n, decoder = run.read, run.decoder
    summary: dict[str, Any] = {
        'log': str(log),
        'context': dict(options.context),
        'messages_read': n,
        'duration_s': (reader.end_ns - reader.start_ns) / NS_PER_S if n else 0.0,
        'damage': reader.damage,
        'bad_messages': {
            'undecodable': decoder.undecodable,
            'wrong_type': decoder.wrong_type,
        },
        'unknown_topics': sorted(decoder.unknown),
        'derived_topics': run.derived,
        'out': str(options.out) if options.out is not None else None,
    }
    for stage in run.shown():
        summary[stage.name] = stage.summary()
    summary['laps'] = lap_table(run.stages)  # from the bus records: the same in both
    inputs = summary.get('inputs', {})
    summary['bad_messages'] |= {
        'nan_or_invalid': {
            t: s['nan_or_invalid'] for t, s in inputs.items() if isinstance(s, dict)
        },
        'gps_dropouts': inputs.get(GPS_FIX.path, {}).get('dropouts', 0),
    }
    summary |= _verdict(summary)
    return plain(summary)


def _verdict(summary: dict[str, Any]) -> dict[str, Any]:
    """``track_matched``, ``valid``/``violations`` and ``warnings`` of a replay summary.

    Not valid (CLI exit 3): GPS fixes were read but the course matched none of them (every fix
    rejected: a wrong ``--track``). Warnings: laps with input gaps (not ``complete``), and a
    course that rejected more than half of the fixes.
    """
    warnings = [
        f'lap {row["lap"]}: {g["topic"]} gap of {g["duration_s"]:.1f} s from {g["start_s"]:.1f} s '
        'of log time: its figures miss that stretch (complete: false)'
        for row in summary.get('laps', [])
        for g in row.get('gaps', [])
    ]
    tel = summary.get('telemetry') or {}
    fixes = (summary.get('inputs') or {}).get(GPS_FIX.path, {}).get('count', 0)
    rejected = (tel.get('errors') or {}).get('TrackError', 0)
    track = (summary.get('context') or {}).get('track')
    course = f'--track {track}' if track else 'the course'
    violations = []
    if tel.get('source') == 'computed' and fixes and rejected and not tel['progress_messages']:
        violations.append(
            f'{course} matched none of the {fixes} GPS fixes ({rejected} rejected): is it '
            'the course of this log? No lap, energy or plan figures'
        )
    elif fixes and rejected > 0.5 * fixes:
        warnings.append(f'{course}: {rejected} of {fixes} GPS fixes rejected')
    return {
        'track_matched': not violations,
        'valid': not violations,
        'violations': violations,
        'warnings': warnings,
    }


def _require_messages(reader: bags.BagReader, topics: Iterable[str]) -> None:
    """Refuse a bag with nothing to replay: no message, or none of the stages' topics."""
    if not reader.message_count:
        raise BagError(f'{reader.path}: empty bag (no messages): nothing to replay')
    wanted = sorted(set(topics))
    if wanted and not any(reader.counts.get(t) for t in wanted):
        have = ', '.join(sorted(t for t, n in reader.counts.items() if n)) or 'none'
        raise BagError(
            f'{reader.path}: none of the replayed topics ({", ".join(wanted)}) has a message '
            f'(the bag has: {have})'
        )
