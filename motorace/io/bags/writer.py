"""Writing a rosbag2 atomically, message by message or in bulk (MCAP: straight into chunks)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from motorace.errors import BagError
from motorace.io.bags import compat
from motorace.io.bags.core import RawMessage, Storage, serialized, typestore
from motorace.io.bags.reader import storage_files

__all__ = ['BagWriter', 'write_bag']


class BagWriter:
    """Write a rosbag2: ``X.mcap`` / ``X.db3`` single file, or a directory.

    Parameters
    ----------
    path
        Target. A ``.mcap`` or ``.db3`` suffix writes one self-describing storage file;
        any other path is a rosbag2 directory using ``storage``.
    storage
        Storage plugin for a directory target.
    overwrite
        Replace an existing target (only once the new bag is complete).

    The bag is written into a hidden temporary sibling (:mod:`motorace.atomic`) and renamed
    over ``path`` by :meth:`close`, after it is flushed to disk. Leaving the ``with`` block
    by an exception (Ctrl-C included), or :meth:`abort`, discards it: ``path`` then either
    does not exist or still holds what it held before, never a partial bag.
    """

    def __init__(
        self, path: str | Path, *, storage: Storage = 'mcap', overwrite: bool = False
    ) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        from motorace.atomic import replacing

        self.path = Path(path)
        suffix = self.path.suffix
        self._single = suffix in ('.mcap', '.db3')
        if self._single:
            storage = 'mcap' if suffix == '.mcap' else 'sqlite3'
        if self.path.exists() and not overwrite:
            raise BagError(f'{self.path}: exists already (not overwriting; use --force)')
        self._writer: Any = None
        self._target = replacing(
            self.path, directory=not self._single, overwrite=overwrite, marker='metadata.yaml'
        )
        self._built = self._target.__enter__()
        self._dir = self._built.parent / '.bag'  # rosbags writes a new directory
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        try:
            self._writer = Writer(self._dir, version=9, storage_plugin=plugin)
            self._writer.open()
        except BaseException as exc:
            self._discard(exc)
            raise
        self._conns: dict[str, Any] = {}
        self._ids: dict[tuple[str, str], int] = {}  # (topic, type) -> connection id
        self._mcap = compat.mcap_chunks(self._writer)
        self.count = 0

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def connection(self, topic: str, msgtype: str) -> Any:
        """The connection of ``topic``, added on first use."""
        conn = self._conns.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=typestore())
            self._conns[topic] = conn
        elif conn.msgtype != msgtype:
            raise BagError(f'{self.path}: topic {topic} is {conn.msgtype}, not {msgtype}')
        return conn

    def write(self, topic: str, msg: Any, log_time_ns: int) -> None:
        """Serialise and write one ``rosbags`` message at receive time ``log_time_ns``."""
        self.write_many([serialized(topic, msg, log_time_ns)])

    def write_raw(self, raw: RawMessage) -> None:
        """Copy one serialised message unchanged."""
        self.write_many([raw])

    def write_many(self, raws: Iterable[RawMessage]) -> None:
        """Copy serialised messages unchanged, in the given order.

        MCAP storage takes the records straight into the ``rosbags`` MCAP writer's open chunk
        (the bytes its own per-message ``write`` produces, a test checks it:
        :class:`~motorace.io.bags.compat.McapChunks`), which makes a bulk copy several times
        faster; sqlite3 storage, or a ``rosbags`` without those internals, writes message by
        message.
        """
        if self._mcap is None:
            for raw in raws:
                self._writer.write(
                    self.connection(raw.topic, raw.msgtype), raw.log_time_ns, raw.data
                )
                self.count += 1
            return
        raws = list(raws)
        done = 0
        while done < len(raws):  # one pass per chunk the messages fill
            start, done = done, self._mcap.fill(raws, done, self._ids)
            self.count += done - start
            if done < len(raws) and (raws[done].topic, raws[done].msgtype) not in self._ids:
                raw = raws[done]  # its schema and channel records go into the chunk first
                self._ids[raw.topic, raw.msgtype] = self.connection(raw.topic, raw.msgtype).id

    def close(self) -> None:
        """Finish the bag (index, summary, metadata), flush it and put it under ``path``."""
        if self._writer is None:
            return
        try:
            self._writer.close()
            self._writer = None
            if self._single:
                storage_files(self._dir)[0].rename(self._built)
            else:
                self._built.rmdir()
                self._dir.rename(self._built)
        except BaseException as exc:
            self._discard(exc)
            raise
        self._target.__exit__(None, None, None)

    def abort(self) -> None:
        """Discard the bag being written: ``path`` is left as it was."""
        if self._writer is not None:
            self._discard(_AbortedError())

    def _discard(self, exc: BaseException) -> None:
        writer, self._writer = self._writer, None
        if writer is not None:
            with contextlib.suppress(Exception):
                writer.close()
        self._target.__exit__(type(exc), exc, exc.__traceback__)


class _AbortedError(Exception):
    """Why a bag was discarded by :meth:`BagWriter.abort`."""


def write_bag(
    path: str | Path,
    items: Iterable[tuple[str, Any, int]],
    *,
    storage: Storage = 'mcap',
    overwrite: bool = False,
) -> dict[str, int]:
    """Write ``(topic, msg, log_time_ns)`` items in receive-time order; counts per topic."""
    counts: dict[str, int] = {}
    with BagWriter(path, storage=storage, overwrite=overwrite) as writer:
        for topic, msg, log_time in sorted(items, key=lambda item: item[2]):
            writer.write(topic, msg, log_time)
            counts[topic] = counts.get(topic, 0) + 1
    return counts
