"""The serialised message of the bags package and the ROS 2 Jazzy typestore it decodes with.

A :class:`RawMessage` is one message as a bag holds it: topic, type, receive time [ns] and
CDR bytes; :class:`Cdr` is a message already serialised, written as it is.
"""

from __future__ import annotations

import operator
import struct
from functools import cache
from typing import Any, Literal, NamedTuple

from motorace.topics import (
    BATTERY_MEASURED,
    GPS_FIX,
    GPS_VEL,
    IMU_RAW,
    INPUTS,
    MOTOR_STATE,
    type_map,
)
from motorace.units import NS_PER_S

__all__ = [
    'BATTERY',
    'DATA',
    'FLOAT64',
    'IMU',
    'INPUT_TOPICS',
    'JOINT',
    'LOG_TIME',
    'NAVSATFIX',
    'NS_PER_S',
    'TWIST',
    'Cdr',
    'RawMessage',
    'Storage',
    'float64_cdr',
    'serialized',
    'stamp_ns',
    'typestore',
]

Storage = Literal['mcap', 'sqlite3']

IMU = IMU_RAW.msgtype
NAVSATFIX = GPS_FIX.msgtype
TWIST = GPS_VEL.msgtype
BATTERY = BATTERY_MEASURED.msgtype
JOINT = MOTOR_STATE.msgtype
FLOAT64 = 'std_msgs/msg/Float64'

INPUT_TOPICS: dict[str, str] = type_map(INPUTS)
"""The node suite's inputs as bags record them (:data:`motorace.topics.INPUTS`): topic ->
message type."""


@cache
def typestore() -> Any:
    """The ROS 2 Jazzy typestore of ``rosbags`` (built once)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


class RawMessage(NamedTuple):
    """One serialised message: topic, type, receive time [ns] and CDR bytes.

    An immutable named tuple rather than a dataclass: a replay makes one per message of
    the log (hundreds of thousands), and a tuple is built three times faster.
    """

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes

    def decode(self) -> Any:
        """Deserialise to the Jazzy ``rosbags`` message dataclass."""
        return typestore().deserialize_cdr(self.data, self.msgtype)


LOG_TIME = operator.itemgetter(2)  # RawMessage.log_time_ns
DATA = operator.itemgetter(3)  # RawMessage.data


class Cdr(NamedTuple):
    """A message already serialised (CDR bytes of ``msgtype``), written as it is."""

    msgtype: str
    data: bytes


_FLOAT64_CDR = struct.Struct('<4sd')


def float64_cdr(value: float) -> Cdr:
    """std_msgs/Float64 serialised directly (what :func:`float64_msg` serialises to)."""
    return Cdr(FLOAT64, _FLOAT64_CDR.pack(b'\x00\x01\x00\x00', value))


def serialized(topic: str, msg: Any, log_time_ns: int) -> RawMessage:
    """A ``rosbags`` message (or a :class:`Cdr`) as CDR for ``topic`` at ``log_time_ns``."""
    if isinstance(msg, Cdr):
        return RawMessage(topic, msg.msgtype, int(log_time_ns), msg.data)
    return RawMessage(
        topic,
        msg.__msgtype__,
        int(log_time_ns),
        bytes(typestore().serialize_cdr(msg, msg.__msgtype__)),
    )


def stamp_ns(msg: Any) -> int:
    """Header stamp of a stamped message as int ns."""
    stamp = msg.header.stamp
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)
