"""Issue 19, outputs: an input is never touched, bad outputs are one line and exit 2."""

from __future__ import annotations

import argparse
import contextlib
import errno
import hashlib
from pathlib import Path

import pytest
from session_synth import synthetic_session

from motorace import atomic
from motorace.cli import main
from motorace.commands import rehearse
from motorace.io import bags


@pytest.fixture(scope='module')
def log(tmp_path_factory) -> Path:
    """Twelve seconds of the input topics."""
    path = tmp_path_factory.mktemp('log') / 'in.mcap'
    with bags.BagWriter(path) as writer:
        writer.write_many(synthetic_session(12.0, imu_hz=100.0))
    return path


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith('motorace: error: ')
    return err[0]


def _visible(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


def test_replay_refuses_to_write_over_its_input(log, capsys):
    before = _sha(log)
    assert main(['replay', str(log), '--out', str(log), '--force', '--no-progress']) == 2
    assert 'is the input' in _one_line(capsys)
    assert _sha(log) == before
    report = log.parent  # a report directory holding the input would replace it
    assert main(['replay', str(log), '--report', str(report), '--no-progress']) == 2
    assert 'contains the input' in _one_line(capsys)
    assert _sha(log) == before
    assert _visible(log.parent) == ['in.mcap']


def test_every_writing_command_refuses_its_input_as_output(log, capsys):
    before = _sha(log)
    for argv in (
        ['log', 'import', str(log), '--format', 'emoto', '--out', str(log), '--force'],
        ['diagnose', '--log', str(log), '--report', str(log)],
        ['diagnose', '--log', str(log), '--extend', str(log.parent)],
    ):
        assert main(argv) == 2, argv
        line = _one_line(capsys)
        assert 'the input' in line, line
    assert _sha(log) == before


def test_import_of_the_wrong_format_writes_nothing(log, tmp_path, capsys):
    out = tmp_path / 'x.mcap'
    assert main(['log', 'import', str(log), '--format', 'emoto', '--out', str(out)]) == 2
    line = _one_line(capsys)
    assert str(log) in line
    assert 'eMoto record' in line
    csv = tmp_path / 'laps.csv'
    csv.write_text('\n'.join(['x'] * 9 + ['Time (s),a', '0.0,1', '0.1,2']) + '\n')
    argv = ['log', 'import', str(csv), '--format', 'csv', '--map', 'racechrono', '--out', str(out)]
    assert main(argv) == 2
    assert str(csv) in _one_line(capsys)
    assert _visible(tmp_path) == ['laps.csv']


def test_replay_of_an_empty_bag_or_one_without_input_topics_exits_2(tmp_path, capsys):
    empty, other = tmp_path / 'empty.mcap', tmp_path / 'other.mcap'
    bags.write_bag(empty, [])
    bags.write_bag(other, [('/other', bags.float64_msg(1.0), 1_000_000_000)])
    out = tmp_path / 'out.mcap'
    assert main(['replay', str(empty), '--out', str(out), '--no-progress']) == 2
    assert 'empty bag' in _one_line(capsys)
    assert main(['replay', str(other), '--report', str(tmp_path / 'r'), '--no-progress']) == 2
    line = _one_line(capsys)
    assert '/imu/data_raw' in line
    assert '/other' in line
    assert _visible(tmp_path) == ['empty.mcap', 'other.mcap']


@pytest.mark.parametrize(
    'argv',
    [
        ['synth', '--track', 'assen', '--out', '{bad}/s.mcap'],
        ['replay', '{log}', '--out', '{bad}/r.mcap', '--no-progress'],
        ['replay', '{log}', '--report', '{bad}/report', '--no-progress'],
        ['log', 'import', '{log}', '--format', 'emoto', '--out', '{bad}/i.mcap'],
        ['simulate', '--vehicle', 'tt2018', '--track', 'assen', '--plot', '{bad}/lap.png'],
        [
            'sweep',
            '--vehicle',
            'tt2018',
            '--track',
            'assen',
            '--vary',
            'mass_kg=300,320',
            '--out',
            '{bad}/s.csv',
            '--no-cache',
        ],
    ],
)
def test_unwritable_outputs_are_one_line_before_any_work(argv, log, tmp_path, capsys):
    not_a_dir = tmp_path / 'file'
    not_a_dir.write_text('')
    argv = [a.format(bad=not_a_dir, log=log) for a in argv]
    assert main(argv) == 2
    assert f'{not_a_dir} is not a directory' in _one_line(capsys)


def test_a_read_only_directory_is_refused_up_front(log, tmp_path, monkeypatch, capsys):
    read_only = tmp_path / 'ro'
    read_only.mkdir()
    monkeypatch.setattr(atomic.os, 'access', lambda path, mode: Path(path) != read_only)
    assert main(['replay', str(log), '--out', str(read_only / 'r.mcap'), '--no-progress']) == 2
    assert 'permission denied' in _one_line(capsys)


def test_a_write_failing_at_the_end_is_one_line_and_leaves_nothing(
    log, tmp_path, monkeypatch, capsys
):
    def denied(built, target, work):
        raise PermissionError(errno.EACCES, 'Permission denied', str(target))

    monkeypatch.setattr(atomic, '_commit', denied)
    out, report = tmp_path / 'r.mcap', tmp_path / 'report'
    argv = ['replay', str(log), '--out', str(out), '--report', str(report), '--no-progress']
    assert main(argv) == 2
    assert f'{out}: cannot write (Permission denied)' in _one_line(capsys)
    assert _visible(tmp_path) == []


def test_oserrors_on_named_files_are_one_line_internal_ones_are_not(monkeypatch, capsys):
    def denied(self, path):
        raise PermissionError(errno.EACCES, 'Permission denied', str(path))

    monkeypatch.setattr(bags.BagReader, '__init__', denied)
    assert main(['log', 'info', 'x.mcap']) == 2
    assert _one_line(capsys) == 'motorace: error: x.mcap: Permission denied'

    def bug(self, path):
        raise OSError(errno.EBADF, 'Bad file descriptor')

    monkeypatch.setattr(bags.BagReader, '__init__', bug)
    with pytest.raises(OSError, match='Bad file descriptor'):
        main(['log', 'info', 'x.mcap'])


def test_an_interrupted_replay_leaves_no_output(log, tmp_path, monkeypatch, capsys):
    from motorace.replay import engine

    windows = engine.iter_windows

    def interrupted(reader, window_ns):
        for k, window in enumerate(windows(reader, window_ns)):
            if k == 5:
                raise KeyboardInterrupt
            yield window

    monkeypatch.setattr(engine, 'iter_windows', interrupted)
    out, report = tmp_path / 'r.mcap', tmp_path / 'report'
    argv = ['replay', str(log), '--out', str(out), '--report', str(report), '--no-progress']
    assert main(argv) == 130
    assert capsys.readouterr().err.strip() == 'motorace: interrupted'
    assert _visible(tmp_path) == []


def _rehearse_args(**given) -> argparse.Namespace:
    return argparse.Namespace(**({'out': None, 'report': None} | given))


def test_rehearse_writes_only_where_asked_or_into_a_new_run_directory(
    tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    work = tmp_path / 'work'
    with contextlib.ExitStack() as stack:
        args = rehearse._outputs(_rehearse_args(), work, stack)
        run_dir = args.out.parent
        assert run_dir.name.startswith('rehearsal_')
        assert (args.out.name, args.report) == ('rehearsal.mcap', run_dir / 'report')
        assert args.bag == args.out
        assert f'writing {args.out}' in capsys.readouterr().err
        assert _visible(tmp_path) == [run_dir.name]
    assert _visible(tmp_path) == []  # nothing was written into it: removed again
    with contextlib.ExitStack() as stack:
        args = rehearse._outputs(_rehearse_args(report='rep'), work, stack)
        assert (args.out, args.report, args.bag) == (None, 'rep', work / 'rehearsal.mcap')
        args = rehearse._outputs(_rehearse_args(out='a.mcap'), work, stack)
        assert (args.out, args.report, args.bag) == ('a.mcap', None, Path('a.mcap'))
    assert _visible(tmp_path) == []


def test_an_interrupt_wrapped_by_python_is_still_an_interrupt(monkeypatch, capsys):
    def wrapped(self, path):  # as Python 3.11 wraps one raised in a class's __set_name__
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise RuntimeError('Error calling __set_name__') from exc

    monkeypatch.setattr(bags.BagReader, '__init__', wrapped)
    assert main(['log', 'info', 'x.mcap']) == 130
    assert capsys.readouterr().err.strip() == 'motorace: interrupted'


def test_diagnose_reads_a_truncated_bag_as_damaged(log, tmp_path):
    from motorace.diagnosis.log import load_log

    cut = tmp_path / 'cut.mcap'
    data = log.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    assert load_log(log).damage is None
    damaged = load_log(cut)
    assert 'truncated' in damaged.damage
    assert damaged.window(0, 10).damage == damaged.damage
    assert 0 < damaged.t_s[-1] < load_log(log).t_s[-1]
