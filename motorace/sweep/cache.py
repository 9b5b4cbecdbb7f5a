"""Per-point result cache: one JSON file per point, keyed by a content hash.

The key of a point is the SHA-256 of the full validated-input description (every vehicle
parameter after the overrides, the run options, the processed course) and of
:func:`code_version`, so a changed model, parameter table or course never reuses a stale
result, and an interrupted study continues where it stopped. Files are written atomically
(temporary file + rename): a killed run leaves whole files or none.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

import motorace
from motorace.errors import DataError
from motorace.resources import params_dir

__all__ = ['PointCache', 'code_version', 'default_cache_dir', 'digest']

#: Parts of the package whose code decides a point's numbers.
_CODE_PARTS = (
    'config.py',
    'errors.py',
    'resources.py',
    'model',
    'strategy',
    'io',
    'estimation',
    'sweep',
)
#: Parameter tables a vehicle file refers to by name.
_TABLE_DIRS = ('cells', 'tyres')


def _plain(obj: Any) -> Any:
    """JSON-able form: dataclasses as mappings, arrays as dtype/shape/SHA-256."""
    if isinstance(obj, np.ndarray):
        data = np.ascontiguousarray(obj)
        return {
            '__array__': str(data.dtype),
            'shape': list(data.shape),
            'sha256': hashlib.sha256(data.tobytes()).hexdigest(),
        }
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def digest(obj: Any) -> str:
    """SHA-256 (hex) of the canonical JSON of ``obj`` (floats by ``repr``: exact)."""
    text = json.dumps(_plain(obj), sort_keys=True, separators=(',', ':'), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _hash_files(h: Any, root: Path, pattern: str) -> None:
    for path in sorted(root.rglob(pattern)):
        h.update(path.relative_to(root).as_posix().encode() + b'\0')
        h.update(path.read_bytes())


def code_version() -> str:
    """Version and SHA-256 of the model code and parameter tables (``0.1.0+1a2b3c4d5e6f``).

    Read from disk on each call (a few ms): a study takes it once for all its keys.
    """
    package = Path(motorace.__file__).parent
    h = hashlib.sha256()
    for part in _CODE_PARTS:
        path = package / part
        if path.is_dir():
            _hash_files(h, path, '*.py')
        elif path.is_file():
            h.update(part.encode() + b'\0' + path.read_bytes())
    for table in _TABLE_DIRS:
        if (params_dir() / table).is_dir():
            _hash_files(h, params_dir() / table, '*.yaml')
    return f'{motorace.__version__}+{h.hexdigest()[:12]}'


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/motorace/sweep`` (default ``~/.cache/motorace/sweep``)."""
    base = os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache'
    return Path(base) / 'motorace' / 'sweep'


class PointCache:
    """Result records under ``root/<key[:2]>/<key>.json``.

    Parameters
    ----------
    root
        Cache directory (created on the first write).
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def path(self, key: str) -> Path:
        """File of one key."""
        return self.root / key[:2] / f'{key}.json'

    def get(self, key: str) -> dict[str, Any] | None:
        """The record of ``key``, or ``None`` when absent or unreadable (then recomputed)."""
        try:
            record = json.loads(self.path(key).read_text(encoding='utf-8'))
        except (OSError, ValueError):
            return None
        return record if isinstance(record, dict) and record.get('key') == key else None

    def put(self, key: str, record: dict[str, Any]) -> None:
        """Store ``record`` (JSON-able) for ``key`` atomically."""
        path = self.path(key)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix='.tmp-', suffix='.part')
        except OSError as exc:
            raise DataError(
                f'{path}: cannot write the sweep cache: {exc.strerror or exc}'
            ) from exc
        try:
            with os.fdopen(fd, 'w', encoding='utf-8') as fh:
                json.dump({**record, 'key': key}, fh, allow_nan=True)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    def __len__(self) -> int:
        """Stored records (a write killed before its rename leaves only a ``.part`` file)."""
        return sum(1 for _ in self.root.glob('??/[!.]*.json')) if self.root.is_dir() else 0
