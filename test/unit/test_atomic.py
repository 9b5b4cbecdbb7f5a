"""Atomic outputs (motorace.atomic) and the atomic bag writer: old or new, never partial."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motorace import atomic
from motorace.errors import BagError, OutputError
from motorace.io import bags


def _leftovers(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if p.name.endswith(atomic.PARTIAL_SUFFIX))


class BoomError(Exception):
    pass


def _fail_writing(target: Path) -> None:
    with atomic.open_atomic(target) as fh:
        fh.write('new, half')
        raise BoomError


def _fail_building(report: Path) -> None:
    with atomic.replacing(report, directory=True, marker='index.html') as building:
        (building / 'index.html').write_text('two')
        raise BoomError


def _interrupted_bag(target: Path) -> None:
    with bags.BagWriter(target, overwrite=True) as writer:
        writer.write_many([_raw(k) for k in range(50)])
        raise KeyboardInterrupt


def test_write_text_replaces_only_when_complete(tmp_path):
    target = tmp_path / 'a.csv'
    atomic.write_text(target, 'old\n')
    with pytest.raises(BoomError):
        _fail_writing(target)
    assert target.read_text() == 'old\n'
    assert _leftovers(tmp_path) == []
    atomic.write_text(target, 'new\n')
    assert target.read_text() == 'new\n'


@settings(max_examples=40, deadline=None)
@given(
    chunks=st.lists(st.binary(max_size=64), max_size=8),
    fail_at=st.integers(min_value=0, max_value=9),
    old=st.one_of(st.none(), st.binary(max_size=32)),
)
def test_an_output_is_the_old_or_the_whole_new_content(tmp_path_factory, chunks, fail_at, old):
    """Property: whatever chunk the writer fails at, the target holds old or all of new."""
    directory = tmp_path_factory.mktemp('p')
    target = directory / 'out.bin'
    if old is not None:
        target.write_bytes(old)
    try:
        with atomic.open_atomic(target, 'wb') as fh:
            for k, chunk in enumerate(chunks):
                if k == fail_at:
                    raise BoomError
                fh.write(chunk)
    except BoomError:
        assert (target.read_bytes() if target.exists() else None) == old
    else:
        assert target.read_bytes() == b''.join(chunks)
    assert _leftovers(directory) == []


def test_a_directory_output_is_renamed_in_whole(tmp_path):
    report = tmp_path / 'report'
    with atomic.replacing(report, directory=True, marker='index.html') as building:
        (building / 'index.html').write_text('one')
        assert not report.exists()  # nothing under the name while it is built
    assert (report / 'index.html').read_text() == 'one'
    with pytest.raises(BoomError):
        _fail_building(report)
    assert (report / 'index.html').read_text() == 'one'
    with atomic.replacing(report, directory=True, marker='index.html') as building:
        (building / 'index.html').write_text('three')
    assert sorted(p.name for p in report.iterdir()) == ['index.html']
    assert (report / 'index.html').read_text() == 'three'
    assert _leftovers(tmp_path) == []


def test_an_unrelated_directory_is_never_replaced(tmp_path):
    mine = tmp_path / 'notes'
    mine.mkdir()
    (mine / 'todo.txt').write_text('keep me')
    with (
        pytest.raises(OutputError, match='not an earlier output'),
        atomic.replacing(mine, directory=True, marker='index.html'),
    ):
        pass
    with pytest.raises(OutputError, match='is a directory'), atomic.replacing(mine):
        pass
    assert (mine / 'todo.txt').read_text() == 'keep me'


def test_write_errors_name_the_output(tmp_path, monkeypatch):
    def full(*args, **kwargs):
        raise OSError(28, 'No space left on device')

    monkeypatch.setattr(os, 'fsync', full)
    with pytest.raises(OutputError, match=r'out\.json: cannot write \(No space left on device\)'):
        atomic.write_text(tmp_path / 'out.json', '{}')
    assert list(tmp_path.iterdir()) == []


def test_check_outputs_refuses_inputs_and_unwritable_places(tmp_path):
    log = tmp_path / 'log.mcap'
    log.write_bytes(b'x')
    with pytest.raises(OutputError, match=r'--out .*log\.mcap: is the input'):
        atomic.check_outputs({'--out': log}, [log])
    (tmp_path / 'link.mcap').symlink_to(log)
    with pytest.raises(OutputError, match='is the input'):
        atomic.check_outputs({'--out': tmp_path / 'link.mcap'}, [log])
    with pytest.raises(OutputError, match='contains the input'):
        atomic.check_outputs({'--report': tmp_path}, [log])
    with pytest.raises(OutputError, match='is inside the input'):
        atomic.check_outputs({'--out': tmp_path / 'bag' / 'x.db3'}, [tmp_path / 'bag'])
    with pytest.raises(OutputError, match='is not a directory'):
        atomic.check_outputs({'--plot': log / 'x.png'})
    with pytest.raises(OutputError, match='exists already'):
        atomic.check_outputs({'--out': log}, overwrite=False)
    (tmp_path / 'lap.csv').mkdir()
    with pytest.raises(OutputError, match=r'lap\.csv: is a directory'):
        atomic.check_outputs({'--out': tmp_path / 'lap.csv'})
    with pytest.raises(OutputError, match=r'--truth .*the output of --out'):
        atomic.check_outputs({'--out': tmp_path / 'a.mcap', '--truth': tmp_path / 'a.mcap'})
    atomic.check_outputs({'--out': tmp_path / 'new' / 'deeper' / 'a.mcap', '--plot': None})


def test_check_outputs_refuses_a_read_only_directory(tmp_path, monkeypatch):
    monkeypatch.setattr(os, 'access', lambda path, mode: Path(path) != tmp_path)
    with pytest.raises(OutputError, match='permission denied'):
        atomic.check_outputs({'--out': tmp_path / 'a.csv'})


def _raw(k: int) -> bags.RawMessage:
    return bags.serialized('/x', bags.float64_msg(float(k)), (k + 1) * 1_000_000)


@pytest.mark.parametrize('name', ['b.mcap', 'b.db3', 'bagdir'])
def test_bag_writer_interrupted_keeps_the_old_bag(tmp_path, name):
    target = tmp_path / name
    with bags.BagWriter(target, storage='sqlite3' if name == 'bagdir' else 'mcap') as writer:
        writer.write_many([_raw(k) for k in range(3)])
    with pytest.raises(KeyboardInterrupt):
        _interrupted_bag(target)
    with bags.BagReader(target) as reader:
        assert reader.damage is None
        assert reader.counts == {'/x': 3}
    assert _leftovers(tmp_path) == []
    with bags.BagWriter(target, overwrite=True) as writer:
        writer.write_many([_raw(k) for k in range(5)])
    with bags.BagReader(target) as reader:
        assert reader.counts == {'/x': 5}


def test_bag_writer_abort_leaves_nothing(tmp_path):
    writer = bags.BagWriter(tmp_path / 'a.mcap')
    writer.write_many([_raw(k) for k in range(4)])
    assert [p.name for p in tmp_path.iterdir() if not p.name.startswith('.')] == []
    writer.abort()
    assert list(tmp_path.iterdir()) == []
    (tmp_path / 'b.mcap').write_bytes(b'')
    with pytest.raises(BagError, match='exists already'):
        bags.BagWriter(tmp_path / 'b.mcap')


def test_a_killed_writers_temporary_goes_with_the_next_write(tmp_path):
    gone = subprocess.Popen(['true'])
    gone.wait()  # reaped: its pid names no process (until reused, then it is kept)
    stale = tmp_path / f'.out.json.{gone.pid}.x1{atomic.PARTIAL_SUFFIX}'
    live = tmp_path / f'.out.json.{os.getpid()}.x2{atomic.PARTIAL_SUFFIX}'  # a writer at work
    other = tmp_path / f'.other.json.{gone.pid}.x3{atomic.PARTIAL_SUFFIX}'  # another output's
    for d in (stale, live, other):
        d.mkdir()
        (d / 'out.json').write_text('{"trunc')
    atomic.write_text(tmp_path / 'out.json', '{}')
    assert (tmp_path / 'out.json').read_text() == '{}'
    assert not stale.exists()
    assert live.exists()
    assert other.exists()
