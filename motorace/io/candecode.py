"""The one decoding path from CAN frames to the input topics (logs, the eMoto text, live).

:class:`CanDecoder` takes :class:`Frame` s in time order (a log's, or a bus's as they
arrive) and gives ``(topic, msg, t_ns)`` samples built with the message builders of
:mod:`motorace.io.bags`, through a :class:`~motorace.io.canmap.CanMapping`. Per frame:

1. an error frame is counted ``bus_error``, a remote frame ``remote_frame``; an id the
   DBC lacks ``unknown_id``; a payload
   whose length is not the DBC's ``wrong_dlc``; one cantools cannot decode ``malformed``;
2. every signal must lie in its DBC ``[min|max]`` (``out_of_range``, the frame is dropped);
3. the mapping's check set may reject the frame or set glitch values to NaN
   (:mod:`motorace.io.canchecks`);
4. the frame is *usable*: its values are held, and each topic it triggers (``trigger:``) gets
   one sample stamped with the frame's time.

**Assembly rule** (one logical sample over several CAN ids): a field from another id is
``hold`` (that id's last usable frame received before, NaN before the first) or
``nearest`` (that id's usable frame nearest to the trigger within ± ``window_s``, the same
controller cycle; a tie goes to the earlier frame; NaN if none). A sample with a
``nearest`` field waits until a frame later than its time + window has arrived (or
:meth:`CanDecoder.flush`), so a log and a live bus give the same samples in the same
per-topic order. Nothing is ever raised for a bad frame: it is counted (:attr:`rejected`
by ``(reason, message or id)``); :attr:`last_reason` and :attr:`last_error` say why.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, NamedTuple

from motorace.io import bags
from motorace.io.canchecks import CHECKS, Check
from motorace.io.canmap import CanMapping, FieldMap, MessageSpec, TopicMap

__all__ = ['CanDecoder', 'Frame', 'Sample', 'build_message', 'decode_frames']

Sample = tuple[str, Any, int]
"""``(topic root name, rosbags message, t_ns)``."""


class Frame(NamedTuple):
    """One CAN frame: receive time [ns], identifier, payload; an error or remote frame."""

    t_ns: int
    can_id: int
    data: bytes
    extended: bool = False
    error: bool = False
    remote: bool = False


def _temperature_msg(t_ns: int, temperature_c: float) -> Any:
    types = bags.typestore().types
    stamp = types['builtin_interfaces/msg/Time'](
        sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000)
    )
    return types['sensor_msgs/msg/Temperature'](
        header=types['std_msgs/msg/Header'](stamp=stamp, frame_id='motor'),
        temperature=float(temperature_c),
        variance=0.0,
    )


def _joint(t_ns: int, values: Mapping[str, Any]) -> Any:
    one = {
        k: [float(values[k])] if k in values else [] for k in ('position', 'velocity', 'effort')
    }
    return bags.joint_state_msg(
        t_ns, position=one['position'], velocity=one['velocity'], effort=one['effort']
    )


_BUILDERS: Mapping[str, Callable[[int, Mapping[str, Any]], Any]] = {
    'sensor_msgs/msg/BatteryState': lambda t, v: bags.battery_msg(t, **v),
    'sensor_msgs/msg/JointState': _joint,
    'sensor_msgs/msg/Imu': lambda t, v: bags.imu_msg(t, **v),
    'sensor_msgs/msg/Temperature': lambda t, v: _temperature_msg(t, **v),
    'sensor_msgs/msg/NavSatFix': lambda t, v: bags.navsatfix_msg(t, **v),
    'geometry_msgs/msg/TwistStamped': lambda t, v: bags.twist_msg(t, **v),
}


def build_message(topic: TopicMap, t_ns: int, values: Mapping[str, Any]) -> Any:
    """The message of ``topic`` at ``t_ns`` from its field values (builders of io.bags)."""
    build = _BUILDERS.get(topic.msgtype)
    if build is None:  # a labelled Float64MultiArray: the fields in mapping order
        return bags.labelled_array_msg(list(values), [float(v) for v in values.values()])
    return build(t_ns, values)


def _reduce(field: FieldMap, values: Sequence[float]) -> Any:
    if field.reduce == 'list':
        return values
    finite = [x for x in values if math.isfinite(x)]
    if not finite:
        return math.nan
    if field.reduce == 'max':
        return max(finite)
    if field.reduce == 'min':
        return min(finite)
    if field.reduce == 'mean':
        return math.fsum(finite) / len(finite)
    return values[0]


def _convert(field: FieldMap, value: Any) -> float:
    x = float(value)
    if field.multiply != 1.0 or field.divide != 1.0:
        x = x * field.multiply / field.divide
    return x * field.scale if field.scale != 1.0 else x


class _Pending(NamedTuple):
    t_ns: int
    topic: TopicMap
    values: dict[str, Any]


class CanDecoder:
    """Streaming frame decoder and sample assembler (module docstring).

    Attributes
    ----------
    kept
        Usable frames per message name.
    rejected
        Unusable frames per ``(reason, message name or hex id)``.
    rejected_values
        Values set to NaN inside usable frames, per reason (the check set's).
    """

    def __init__(self, mapping: CanMapping, check: Check | None = None) -> None:
        self.mapping = mapping
        self.check = check or (CHECKS[mapping.checks] if mapping.checks else None)
        self.kept: Counter[str] = Counter()
        self.rejected: Counter[tuple[str, str]] = Counter()
        self.rejected_values: Counter[str] = Counter()
        self.last_error = ''
        self.last_reason = ''
        self._held: dict[str, Mapping[str, Any]] = {}
        self._triggers: dict[str, list[TopicMap]] = {}
        for topic in mapping.topics:
            for name in topic.on:
                self._triggers.setdefault(name, []).append(topic)
        self._nearest = {
            m for t in mapping.topics for f in t.fields if f.nearest for m, _ in (f.sources)
        }
        self._history: dict[str, deque[tuple[int, Mapping[str, Any]]]] = {
            m: deque() for m in self._nearest
        }
        self._pending: deque[_Pending] = deque()
        self._latest_ns: int | None = None

    def _reject(self, reason: str, where: str, detail: str) -> None:
        self.rejected[(reason, where)] += 1
        self.last_reason = reason
        self.last_error = f'{where}: {detail}'

    def _values(self, spec: MessageSpec, frame: Frame) -> Mapping[str, Any] | None:
        """The frame's gated, checked physical values, or None (counted) if unusable."""
        if len(frame.data) != spec.length:
            self._reject(
                'wrong_dlc', spec.name, f'{len(frame.data)} bytes, the DBC says {spec.length}'
            )
            return None
        try:
            raw = spec.decode_raw(frame.data)
        except Exception as exc:  # cantools' DecodeError and friends: a bad payload
            self._reject('malformed', spec.name, f'cannot decode: {exc}')
            return None
        values = {}
        for sig in spec.signals:
            v = sig.physical(raw[sig.name])
            if not sig.lo <= v <= sig.hi:
                self._reject(
                    'out_of_range',
                    spec.name,
                    f'{sig.name} {v:.6g} {sig.unit} outside [{sig.lo:.6g}, {sig.hi:.6g}]',
                )
                return None
            values[sig.name] = v
        if self.check is None:
            return values
        verdict = self.check(spec.name, bytes(frame.data), values)
        if verdict.reject:
            self._reject(verdict.reject, spec.name, verdict.reject)
            return None
        self.rejected_values.update(verdict.nan)
        return values if verdict.values is None else verdict.values

    def feed(self, frame: Frame) -> list[Sample]:
        """Decode one frame; the samples it completes (possibly none)."""
        out = self._due(frame.t_ns)
        self._latest_ns = frame.t_ns
        if frame.error:
            self._reject('bus_error', 'bus', 'error frame')
            return out
        spec = self.mapping.messages.get((frame.can_id, frame.extended))
        if frame.remote:
            self._reject('remote_frame', spec.name if spec else f'0x{frame.can_id:03X}', 'no data')
            return out
        if spec is None:
            self._reject('unknown_id', f'0x{frame.can_id:03X}', 'id not in the DBC')
            return out
        values = self._values(spec, frame)
        if values is None:
            return out
        self.kept[spec.name] += 1
        self._held[spec.name] = values
        if spec.name in self._history:
            history = self._history[spec.name]
            history.append((frame.t_ns, values))
            while history and history[0][0] < frame.t_ns - 2 * self.mapping.window_ns:
                history.popleft()
        for topic in self._triggers.get(spec.name, ()):
            out.extend(self._sample(topic, frame.t_ns))
        return out

    def _field(self, field: FieldMap, t_ns: int) -> Any:
        values = []
        for message, signal in field.sources:
            held = (
                self._nearest_values(message, t_ns) if field.nearest else self._held.get(message)
            )
            values.append(_convert(field, held[signal]) if held is not None else math.nan)
        return _reduce(field, values)

    def _nearest_values(self, message: str, t_ns: int) -> Mapping[str, Any] | None:
        """The usable frame of ``message`` nearest ``t_ns`` within the window (ties: earlier)."""
        before = after = None
        for t, values in self._history[message]:
            if t < t_ns:
                before = (t, values)
            elif after is None:
                after = (t, values)
        best = before
        if after is not None and (before is None or after[0] - t_ns < t_ns - before[0]):
            best = after
        if best is None or abs(best[0] - t_ns) > self.mapping.window_ns:
            return None
        return best[1]

    def _sample(self, topic: TopicMap, t_ns: int) -> list[Sample]:
        values = {f.name: self._field(f, t_ns) for f in topic.fields if not f.nearest}
        if any(f.nearest for f in topic.fields):
            self._pending.append(_Pending(t_ns, topic, values))
            return []
        return [(topic.path, build_message(topic, t_ns, values), t_ns)]

    def _complete(self, pending: _Pending) -> Sample:
        values = dict(pending.values)
        for field in pending.topic.fields:
            if field.nearest:
                values[field.name] = self._field(field, pending.t_ns)
        ordered = {f.name: values[f.name] for f in pending.topic.fields}
        msg = build_message(pending.topic, pending.t_ns, ordered)
        return (pending.topic.path, msg, pending.t_ns)

    def _due(self, now_ns: int | None) -> list[Sample]:
        """Pending samples whose window has closed by ``now_ns`` (None: all of them)."""
        out = []
        while self._pending and (
            now_ns is None or now_ns > self._pending[0].t_ns + self.mapping.window_ns
        ):
            out.append(self._complete(self._pending.popleft()))
        return out

    def flush(self, now_ns: int | None = None) -> list[Sample]:
        """Samples still waiting: those due by ``now_ns`` (a live bus gone quiet), or all."""
        return self._due(now_ns)

    @property
    def rejected_total(self) -> int:
        """Unusable frames so far."""
        return sum(self.rejected.values())

    def rejected_by_reason(self) -> dict[str, int]:
        """Unusable frames per reason (every message and id together)."""
        out: Counter[str] = Counter()
        for (reason, _), n in self.rejected.items():
            out[reason] += n
        return dict(sorted(out.items()))


def decode_frames(mapping: CanMapping, frames: Iterable[Frame]) -> tuple[list[Sample], CanDecoder]:
    """Every sample of ``frames`` (in time order) and the decoder with its counts."""
    decoder = CanDecoder(mapping)
    out: list[Sample] = []
    for frame in frames:
        out.extend(decoder.feed(frame))
    out.extend(decoder.flush())
    return out, decoder
