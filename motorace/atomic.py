"""Atomic outputs: nothing appears under an output's name until it is complete.

Every output file or directory is written into a hidden temporary sibling
(``.<name>.<pid>.<random>.partial/<name>``: same directory, so the rename stays on one
file system, and a name no command takes for a finished output), flushed to disk
(``fsync``) and renamed over the target only when the writing succeeded. An exception,
Ctrl-C included, removes the temporary and leaves an existing target as it was; a process
killed outright (``kill -9``) leaves at most the hidden temporary, which the next write of
the same output removes (its writer's pid is gone). Missing parent directories are
created.

:func:`check_outputs` refuses, before any work is done, an output that cannot be written
(no writable directory, an existing file without ``--force``) or that is, is inside, or
contains an input. Write failures become :class:`~motorace.errors.OutputError` naming the
output. Only the standard library: any layer may use it.
"""

from __future__ import annotations

import contextlib
import glob
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import IO, Any

from motorace.errors import OutputError

__all__ = [
    'PARTIAL_SUFFIX',
    'check_outputs',
    'open_atomic',
    'replacing',
    'savefig',
    'write_bytes',
    'write_text',
]

PARTIAL_SUFFIX = '.partial'
"""Suffix of the hidden temporary directory an output is written in."""

PathLike = str | os.PathLike[str]
_FILE_SUFFIXES = frozenset(
    ('.csv', '.json', '.yaml', '.yml', '.png', '.mcap', '.db3', '.parquet', '.html', '.txt')
)


def _resolved(path: PathLike) -> Path:
    return Path(os.path.abspath(os.path.expanduser(path))).resolve()


def _overlap(a: Path, b: Path) -> str | None:
    """How ``a`` overlaps ``b`` (``is``, ``is inside``, ``contains``), or None."""
    if a == b:
        return 'is'
    if b in a.parents:
        return 'is inside'
    if a in b.parents:
        return 'contains'
    with contextlib.suppress(OSError):
        if os.path.samefile(a, b):
            return 'is'
    return None


def _unwritable(path: Path) -> str | None:
    """Why ``path`` cannot be created: its nearest existing ancestor is no writable directory."""
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        return f'{parent} is not a directory'
    if not os.access(parent, os.W_OK | os.X_OK):
        return f'cannot write into {parent} (permission denied)'
    return None


def check_outputs(
    outputs: Mapping[str, PathLike | None],
    inputs: Iterable[PathLike | None] = (),
    *,
    overwrite: bool = True,
) -> None:
    """Refuse unwritable outputs, and outputs that are (inside, or contain) an input.

    Parameters
    ----------
    outputs
        Option name (``--out``) -> path; ``None`` entries are skipped.
    inputs
        Files or directories the command reads (``None`` skipped).
    overwrite
        An existing output may be replaced (``--force``).

    Raises
    ------
    OutputError
        Naming the option and path.
    """
    given = {label: Path(p) for label, p in outputs.items() if p is not None and str(p)}
    sources = [_resolved(p) for p in inputs if p is not None and str(p)]
    seen: dict[Path, str] = {}
    for label, path in given.items():
        target = _resolved(path)
        for source in sources:
            if how := _overlap(target, source):
                raise OutputError(
                    f'{label} {path}: {how} the input {source} (an input is never overwritten)'
                )
        for other, other_label in seen.items():
            if how := _overlap(target, other):
                raise OutputError(f'{label} {path}: {how} the output of {other_label}')
        seen[target] = label
        if target.exists() and not overwrite:
            raise OutputError(f'{label} {path}: exists already (use --force)')
        if target.is_dir() and target.suffix.lower() in _FILE_SUFFIXES:
            raise OutputError(f'{label} {path}: is a directory (a file is written there)')
        if reason := _unwritable(target):
            raise OutputError(f'{label} {path}: {reason}')


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _sync_tree(path: Path) -> None:
    """Flush a file, or every file and directory of a tree, to disk."""
    if path.is_dir():
        for root, _, files in os.walk(path):
            for name in files:
                _fsync(Path(root, name))
            _fsync(Path(root))
    else:
        _fsync(path)


def _replaceable(target: Path, directory: bool, marker: str | None) -> None:
    """Refuse to replace something other than an output of the same kind."""
    if not target.exists() and not target.is_symlink():
        return
    if not directory:
        if target.is_dir():
            raise OutputError(f'{target}: is a directory (not replacing it)')
        return
    if not target.is_dir():
        raise OutputError(f'{target}: exists and is not a directory (not replacing it)')
    entries = list(target.iterdir())
    if not entries:
        return
    flat = all(e.is_file() and not e.is_symlink() for e in entries)
    if not flat or marker is None or not (target / marker).is_file():
        raise OutputError(
            f'{target}: is a directory that is not an earlier output of this command '
            f'(no {marker or "marker file"}, or subdirectories); not replacing it'
        )


def _commit(built: Path, target: Path, work: Path) -> None:
    """Put ``built`` (inside the temporary ``work``) under ``target``'s name."""
    if built.is_dir() and target.is_dir():  # a directory cannot be renamed over another
        target.rename(work / '.replaced')
    os.replace(built, target)
    _fsync(target.parent)


def _remove_stale(target: Path) -> None:
    """Remove the temporaries of ``target`` left by writers that are gone (``kill -9``)."""
    for old in target.parent.glob(f'.{glob.escape(target.name)}.*{PARTIAL_SUFFIX}'):
        pid = old.name[len(target.name) + 2 :].split('.', 1)[0]
        if pid.isdigit() and not _alive(int(pid)):
            shutil.rmtree(old, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


@contextlib.contextmanager
def replacing(
    target: PathLike,
    *,
    directory: bool = False,
    overwrite: bool = True,
    marker: str | None = None,
) -> Iterator[Path]:
    """Yield a temporary path to build ``target`` at; put it in place on success only.

    The yielded path has the target's name (suffix included) inside a fresh hidden
    directory next to the target; it does not exist yet unless ``directory`` (then it is an
    empty directory). On leaving the block normally it is flushed and renamed over
    ``target``; on an exception it is removed and ``target`` left alone.

    Parameters
    ----------
    overwrite
        Replace an existing ``target`` (else :class:`OutputError` at once).
    marker
        For a ``directory`` output: an existing non-empty directory is only replaced when it
        is flat and holds this file (an earlier output), never an arbitrary directory.
    """
    target = Path(target)
    if not overwrite and (target.exists() or target.is_symlink()):
        raise OutputError(f'{target}: exists already (use --force)')
    _replaceable(target, directory, marker)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        _remove_stale(target)
        work = Path(tempfile.mkdtemp(prefix=f'.{target.name}.{os.getpid()}.',
                                     suffix=PARTIAL_SUFFIX, dir=target.parent))  # fmt: skip
    except OSError as exc:
        raise _write_error(target, exc) from exc
    built = work / target.name
    try:
        try:
            if directory:
                built.mkdir()
            yield built
        except OSError as exc:  # the block's own: only those on the temporary are ours
            if str(exc.filename or '').startswith(str(work)):
                raise _write_error(target, exc) from exc
            raise
        if not built.exists():
            raise OutputError(f'{target}: nothing was written')
        _replaceable(target, directory, marker)  # it may have appeared meanwhile
        try:
            _sync_tree(built)
            _commit(built, target, work)
        except OSError as exc:
            raise _write_error(target, exc) from exc
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _write_error(target: Path, exc: OSError) -> OutputError:
    return OutputError(f'{target}: cannot write ({exc.strerror or exc})')


@contextlib.contextmanager
def _writing(target: PathLike) -> Iterator[Path]:
    """:func:`replacing` for a block that only writes: any ``OSError`` is the output's."""
    with replacing(target) as path:
        try:
            yield path
        except OSError as exc:
            raise _write_error(Path(target), exc) from exc


@contextlib.contextmanager
def open_atomic(target: PathLike, mode: str = 'w', **options: Any) -> Iterator[IO[Any]]:
    """``open(target, mode)`` for writing, atomically (see :func:`replacing`).

    The block should only write: any ``OSError`` in it is reported as the output's.
    """
    with _writing(target) as path, path.open(mode, **options) as fh:
        yield fh


def write_text(target: PathLike, text: str, encoding: str = 'utf-8') -> None:
    """``Path.write_text``, atomically."""
    with open_atomic(target, 'w', encoding=encoding) as fh:
        fh.write(text)


def write_bytes(target: PathLike, data: bytes) -> None:
    """``Path.write_bytes``, atomically."""
    with open_atomic(target, 'wb') as fh:
        fh.write(data)


def savefig(fig: Any, target: PathLike, **options: Any) -> None:
    """``fig.savefig(target, **options)`` of a Matplotlib figure, atomically."""
    with _writing(target) as path:
        fig.savefig(path, **options)
