"""rosbag2 read and write (MCAP and sqlite3) with the ROS 2 Jazzy typestore of ``rosbags``.

No rclpy: messages are the ``rosbags`` dataclasses of the Jazzy typestore, serialised as
CDR. A bag is a rosbag2 directory (``metadata.yaml`` + storage files) or a single storage
file (``X.mcap`` or ``X.db3``, which carry their own metadata). Times are int ns; every
message keeps its **receive time** (the bag's log time, ``log_time_ns``) and, for stamped
types, its **header stamp** (``stamp_ns``).

Damaged files: a bag that the indexed reader cannot open (truncated MCAP without summary
or footer, truncated sqlite3) is read record by record up to the damage; a record that
fails mid-stream stops the read there (a damaged chunk of a sound indexed MCAP loses only
its rest: the chunks after it are read from the index). :attr:`BagReader.damage` then
names the file and the problem, and every intact message before it is still delivered. A
file with nothing readable raises :class:`~motorace.errors.BagError` naming the file.

Bulk paths (what a replay at ``--rate 0`` needs): an indexed MCAP file whose chunks follow
in time is read chunk by chunk with its records parsed directly; :meth:`BagWriter.write_many`
puts records straight into the ``rosbags`` MCAP writer's chunks (its very bytes); messages
that share a CDR layout (from the typestore) are decoded from their bytes at once, and
:class:`CdrEncoder` serialises derived messages by template.

The input topics of the node suite (issue 9) have typed, vectorised readers returning
frozen dataclasses of numpy arrays (:func:`read_series`), and message builders for
importers (:func:`imu_msg`, :func:`navsatfix_msg`, ...).

Modules, bottom up: ``core`` (the serialised message, the typestore), ``mcap`` (MCAP
record layouts), ``compat`` (the ``rosbags`` internals the fast paths use, behind one
feature check), ``index`` (chunk-by-chunk read), ``recovery`` (damaged files), ``reader``,
``writer``, ``messages`` (builders), ``cdr`` (layouts, decoding by layout, the encoder),
``derived`` (the node suite's derived layouts) and ``series`` (typed columns). This package
re-exports their public names.
"""

from motorace.io.bags.cdr import CdrEncoder
from motorace.io.bags.core import (
    BATTERY,
    IMU,
    INPUT_TOPICS,
    JOINT,
    NAVSATFIX,
    TWIST,
    Cdr,
    RawMessage,
    Storage,
    float64_cdr,
    serialized,
    stamp_ns,
    typestore,
)
from motorace.io.bags.derived import cog_cdr, labelled_cdr, odometry_cdr, state_cdr
from motorace.io.bags.messages import (
    battery_msg,
    float64_msg,
    imu_msg,
    imu_payloads,
    joint_state_msg,
    labelled_array_msg,
    navsatfix_msg,
    twist_msg,
)
from motorace.io.bags.reader import BagReader, timing_stats
from motorace.io.bags.series import (
    BatterySeries,
    GpsFixSeries,
    GpsVelSeries,
    ImuSeries,
    JointSeries,
    Series,
    decode_series,
    read_series,
)
from motorace.io.bags.writer import BagWriter, write_bag

__all__ = [
    'BATTERY',
    'IMU',
    'INPUT_TOPICS',
    'JOINT',
    'NAVSATFIX',
    'TWIST',
    'BagReader',
    'BagWriter',
    'BatterySeries',
    'Cdr',
    'CdrEncoder',
    'GpsFixSeries',
    'GpsVelSeries',
    'ImuSeries',
    'JointSeries',
    'RawMessage',
    'Series',
    'Storage',
    'battery_msg',
    'cog_cdr',
    'decode_series',
    'float64_cdr',
    'float64_msg',
    'imu_msg',
    'imu_payloads',
    'joint_state_msg',
    'labelled_array_msg',
    'labelled_cdr',
    'navsatfix_msg',
    'odometry_cdr',
    'read_series',
    'serialized',
    'stamp_ns',
    'state_cdr',
    'timing_stats',
    'twist_msg',
    'typestore',
    'write_bag',
]
