"""The ``rosbags`` internals of the bags package, pinned to the version of constraints.txt.

``motorace.io.bags.compat`` reaches past ``rosbags``' public API for two fast paths (bulk
MCAP writes into its writer's chunks, chunk decompression). Without those internals the bags
code falls back to the public API, slower but the same; these tests make a change of
``rosbags`` fail loudly here rather than silently slow (or, worse, differ) elsewhere.
"""

import re
from importlib.metadata import version
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer
from session_synth import synthetic_session

from motorace.io import bags
from motorace.io.bags import compat

CONSTRAINTS = Path(__file__).parents[2] / 'constraints.txt'


def _pinned() -> str:
    found = re.search(r'^rosbags==(\S+)', CONSTRAINTS.read_text(), re.MULTILINE)
    assert found, f'{CONSTRAINTS} pins no rosbags version'
    return found.group(1)


def test_the_installed_rosbags_is_the_pinned_one():
    installed, pinned = version('rosbags'), _pinned()
    assert installed == pinned, (
        f'rosbags {installed} is installed but constraints.txt pins {pinned}: '
        'motorace/io/bags/compat.py relies on rosbags internals; run this file and '
        'test_bags.py against the new version, then update the pin'
    )


def test_rosbags_has_the_internals_the_fast_paths_use(tmp_path):
    writer = Writer(tmp_path / 'probe', version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    try:
        gone = compat.missing(writer)
        assert gone == [], (
            f'rosbags {version("rosbags")} lacks what motorace.io.bags.compat relies on: '
            f'{", ".join(gone)} (bulk MCAP writes and the indexed read now fall back to '
            'the public rosbags API: adapt compat.py to the new version)'
        )
        assert compat.mcap_chunks(writer) is not None
    finally:
        writer.close()


def test_the_bulk_path_is_taken_for_mcap_and_not_for_sqlite3(tmp_path):
    with bags.BagWriter(tmp_path / 'x.mcap') as writer:
        assert writer._mcap is not None
    with bags.BagWriter(tmp_path / 'x.db3') as writer:
        assert writer._mcap is None


def test_without_the_internals_the_public_paths_write_and_read_the_same_bag(tmp_path, monkeypatch):
    raws = list(synthetic_session(8.0, seed=5))
    (tmp_path / 'fast').mkdir()
    (tmp_path / 'public').mkdir()
    with bags.BagWriter(tmp_path / 'fast' / 'x.mcap') as writer:
        writer.write_many(raws)
    monkeypatch.setattr(compat, '_internals', lambda: (None, ('rosbags.gone',)))
    assert compat.missing() == ['rosbags.gone']
    with bags.BagWriter(tmp_path / 'public' / 'x.mcap') as writer:
        assert writer._mcap is None
        writer.write_many(raws)
    fast = (tmp_path / 'fast' / 'x.mcap').read_bytes()
    assert len(fast) > 2**20  # more than one chunk
    assert (tmp_path / 'public' / 'x.mcap').read_bytes() == fast
    with bags.BagReader(tmp_path / 'public' / 'x.mcap') as reader:
        assert reader._index is None  # rosbags' own reader
        assert reader.damage is None
        assert list(reader.raw_messages()) == raws
