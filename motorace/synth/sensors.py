"""Synthetic sensor streams of the virtual bike, with the imperfections of real ones.

From a :class:`~motorace.synth.trajectory.Trajectory` (or anything with its ``sample``),
:class:`SensorSynth` produces the input topics of the node suite as serialised messages
(:class:`~motorace.io.bags.RawMessage`, Jazzy CDR), ready for a bag or a publisher:

- ``/imu/data_raw`` (``imu_link``, ``imu.rate_hz``, 400 Hz by default): the specific force of
  the IMU point ``f + α × r + ω × (ω × r)`` (``r`` the true lever arm, CoG → IMU in
  ``base_link``) and the body rate, rotated into ``imu_link`` by the mounting attitude
  (``v_imu = R_mountᵀ v_base``), plus white noise (``gyro_noise_radps``,
  ``accel_noise_mps2``), a constant bias drawn at start and a random-walk bias drift
  (gyro: ``gyro_bias_walk_radps2``; accelerometer: :attr:`SensorNoise.accel_bias_walk`).
- ``/gps/fix`` and ``/gps/vel`` (``gps.rate_hz``, 10 Hz): measured at ``t`` and stamped at
  ``t + latency_s`` (the receiver's output time, as the roll filter expects), position
  noise ``position_noise_m`` per axis, velocity noise ``speed_noise_mps`` per horizontal
  axis, and dropouts (Poisson, ``gps_dropouts_per_min``, exponential length).
- ``/battery/measured`` (50 Hz): pack voltage, current (BatteryState sign: negative while
  discharging), mean cell temperature, every series cell's voltage (a fixed per-cell spread
  plus noise) and ``cell_temp_sensors`` thermistors (fixed offsets plus noise).
- ``/motor/state`` (50 Hz, JointState ``motor``: velocity rad/s, effort N·m) and
  ``/motor/temperature`` (10 Hz, sensor_msgs/Temperature, winding).

Every logged channel reads through the sensor calibration (``gain × true + offset``,
:class:`~motorace.model.calibration.SensorCalibration`; default: perfect sensors) before
its noise is added. Receive (log) time is the stamp plus ``receive_delay_s``. One generator
draws every random number, so a seed fixes the streams; calls over consecutive intervals
continue the biases.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorace.config import param
from motorace.frames import rotation_rpy
from motorace.io import bags
from motorace.io.bags import RawMessage
from motorace.model.calibration import SensorCalibration
from motorace.model.sensors import SensorParams
from motorace.synth.trajectory import TruthSample, enu_to_latlon
from motorace.topics import (
    BATTERY_MEASURED,
    GPS_FIX,
    GPS_VEL,
    IMU_RAW,
    MOTOR_STATE,
    MOTOR_TEMPERATURE,
    SYNTH,
    type_map,
)
from motorace.units import NS_PER_S

__all__ = [
    'TEMPERATURE',
    'TOPICS',
    'Sampler',
    'SensorNoise',
    'SensorSynth',
    'merge_streams',
    'temperature_msg',
]

TEMPERATURE = MOTOR_TEMPERATURE.msgtype
TOPICS: dict[str, str] = type_map(SYNTH)
"""Topics the virtual bike publishes (:data:`motorace.topics.SYNTH`): topic -> type."""

Array = NDArray[np.float64]


class Sampler(Protocol):
    """Anything that gives the true states at given times (a Trajectory or a chain of them)."""

    def sample(self, t_s: Array) -> TruthSample:
        """True states at ``t_s``."""


@dataclass(frozen=True, kw_only=True)
class SensorNoise:
    """Imperfections beyond :class:`~motorace.model.sensors.SensorParams` (1σ values)."""

    gyro_bias_radps: float = param('initial gyro bias per axis (drawn once)', default=0.005, ge=0)
    accel_bias_mps2: float = param('initial accel bias per axis (drawn once)', default=0.05, ge=0)
    accel_bias_walk: float = param('accel bias random walk (m/s² per √s)', default=1e-3, ge=0)
    gps_dropouts_per_min: float = param('mean GPS dropouts per minute', default=0.5, ge=0)
    gps_dropout_mean_s: float = param('mean GPS dropout length', default=2.0, gt=0)
    battery_rate_hz: float = param('BMS message rate', default=50.0, gt=0)
    motor_rate_hz: float = param('motor controller message rate', default=50.0, gt=0)
    motor_temp_rate_hz: float = param('winding temperature message rate', default=10.0, gt=0)
    voltage_noise_v: float = param('pack voltage noise', default=0.5, ge=0)
    current_noise_a: float = param('pack current noise', default=1.0, ge=0)
    cell_voltage_noise_v: float = param('cell voltage noise', default=0.002, ge=0)
    cell_voltage_spread_v: float = param('fixed cell-to-cell voltage offset', default=0.003, ge=0)
    cell_temp_sensors: int = param('cell thermistors', default=8, ge=1, le=64)
    cell_temp_spread_c: float = param('fixed thermistor offset', default=0.5, ge=0)
    temperature_noise_c: float = param('temperature noise', default=0.2, ge=0)
    motor_speed_noise_radps: float = param('motor speed noise', default=1.0, ge=0)
    motor_torque_noise_nm: float = param('motor torque noise', default=2.0, ge=0)
    receive_delay_s: float = param('log time minus header stamp', default=0.001, ge=0)


def temperature_msg(stamp: int, *, temperature_c: float, variance: float, frame_id: str) -> Any:
    """sensor_msgs/Temperature."""
    t = bags.typestore().types
    return t[TEMPERATURE](
        header=t['std_msgs/msg/Header'](
            stamp=t['builtin_interfaces/msg/Time'](
                sec=int(stamp // NS_PER_S), nanosec=int(stamp % NS_PER_S)
            ),
            frame_id=frame_id,
        ),
        temperature=float(temperature_c),
        variance=float(variance),
    )


def _times(t0: float, t1: float, rate_hz: float) -> Array:
    """Sample instants ``k / rate`` in ``[t0, t1)``."""
    k0 = math.ceil(t0 * rate_hz - 1e-9)
    k1 = math.ceil(t1 * rate_hz - 1e-9)
    return np.arange(k0, k1) / rate_hz


def _ns(t: Array) -> NDArray[np.int64]:
    return np.round(np.asarray(t) * NS_PER_S).astype(np.int64)


Stream = tuple[NDArray[np.int64], list[bytes]]


def merge_streams(streams: dict[str, Stream]) -> list[RawMessage]:
    """One receive-time-ordered list of messages from per-topic ``(log_time_ns, payloads)``."""
    topics, times, payloads = [], [], []
    for topic, (log_ns, data) in streams.items():
        topics.extend([topic] * len(data))
        times.append(log_ns)
        payloads.extend(data)
    if not payloads:
        return []
    all_ns = np.concatenate(times)
    order = np.argsort(all_ns, kind='stable')
    return [RawMessage(topics[i], TOPICS[topics[i]], int(all_ns[i]), payloads[i]) for i in order]


class SensorSynth:
    """Seeded sensor synthesis; state (biases, RNG, dropouts) carries across calls.

    Parameters
    ----------
    sensors
        The true sensor setup (lever arm, mounting, rates, noise, latency).
    noise
        Further imperfections (:class:`SensorNoise`).
    cells_series, capacity_ah
        Pack layout for the cell-voltage array and BatteryState capacity.
    origin_deg
        Latitude and longitude of the local east/north origin (the track centre).
    seed
        Seeds the one random generator.
    calibration
        Gains and offsets of the logged channels (default: perfect sensors).
    """

    def __init__(
        self,
        sensors: SensorParams,
        noise: SensorNoise | None = None,
        *,
        cells_series: int,
        capacity_ah: float,
        origin_deg: tuple[float, float],
        seed: int = 0,
        calibration: SensorCalibration | None = None,
    ) -> None:
        self.sensors = sensors
        self.calibration = calibration or SensorCalibration()
        self.origin_deg = origin_deg
        self.noise = noise or SensorNoise()
        self.rng = np.random.default_rng(seed)
        n = self.noise
        self.r = np.asarray(sensors.imu.lever_arm_m, dtype=float)
        self.R_mount = rotation_rpy(*sensors.imu.mount_rpy_rad)
        self.gyro_bias = self.rng.normal(0.0, n.gyro_bias_radps, 3)
        self.accel_bias = self.rng.normal(0.0, n.accel_bias_mps2, 3)
        self.initial_gyro_bias = self.gyro_bias.copy()
        self.initial_accel_bias = self.accel_bias.copy()
        self.cell_offset_v = self.rng.normal(0.0, n.cell_voltage_spread_v, cells_series)
        self.thermistor_offset_c = self.rng.normal(0.0, n.cell_temp_spread_c, n.cell_temp_sensors)
        self.capacity_ah = capacity_ah
        self._dropouts: list[tuple[float, float]] = []
        self._dropouts_until = 0.0

    # ------------------------------------------------------------------ streams
    def streams(self, truth: Sampler, t0_s: float, t1_s: float) -> dict[str, Stream]:
        """Per-topic ``(log_time_ns, CDR payloads)`` of messages stamped in ``[t0_s, t1_s)``."""
        n = self.noise
        out = {
            IMU_RAW.path: self._imu(truth, t0_s, t1_s),
            **self._gps(truth, t0_s, t1_s),
            BATTERY_MEASURED.path: self._sampled(
                truth, t0_s, t1_s, n.battery_rate_hz, self._battery
            ),
            MOTOR_STATE.path: self._sampled(truth, t0_s, t1_s, n.motor_rate_hz, self._motor),
            MOTOR_TEMPERATURE.path: self._sampled(
                truth, t0_s, t1_s, n.motor_temp_rate_hz, self._winding
            ),
        }
        return out

    def messages(self, truth: Sampler, t0_s: float, t1_s: float) -> list[RawMessage]:
        """The messages stamped in ``[t0_s, t1_s)``, in receive-time order."""
        return merge_streams(self.streams(truth, t0_s, t1_s))

    def _log_ns(self, stamp_ns: NDArray[np.int64]) -> NDArray[np.int64]:
        return stamp_ns + round(self.noise.receive_delay_s * NS_PER_S)

    def _walk(self, bias: Array, n: int, dt: float, sigma: float) -> tuple[Array, Array]:
        """Bias at each of ``n`` samples (random walk σ √dt per step) and the bias after."""
        steps = self.rng.normal(0.0, sigma * math.sqrt(dt), (n, 3))
        path = bias + np.cumsum(steps, axis=0)
        return (np.vstack([bias, path[:-1]]) if n else np.empty((0, 3))), (path[-1] if n else bias)

    def imu_arrays(self, truth: Sampler, t0_s: float, t1_s: float) -> tuple[Array, Array, Array]:
        """IMU sample times, gyro and accelerometer (``imu_link``) for ``[t0_s, t1_s)``."""
        imu = self.sensors.imu
        t = _times(t0_s, t1_s, imu.rate_hz)
        if t.size == 0:
            return t, np.empty((0, 3)), np.empty((0, 3))
        s = truth.sample(t)
        w, alpha = s.gyro_radps, s.angular_accel_radps2
        f = s.specific_force_mps2 + np.cross(alpha, self.r) + np.cross(w, np.cross(w, self.r))
        dt = 1.0 / imu.rate_hz
        b_g, self.gyro_bias = self._walk(self.gyro_bias, t.size, dt, imu.gyro_bias_walk_radps2)
        b_a, self.accel_bias = self._walk(self.accel_bias, t.size, dt, self.noise.accel_bias_walk)
        gyro = w @ self.R_mount + b_g + self.rng.normal(0.0, imu.gyro_noise_radps, w.shape)
        accel = f @ self.R_mount
        accel[:, 1] *= self.calibration.imu_ay_gain
        accel += b_a + self.rng.normal(0.0, imu.accel_noise_mps2, f.shape)
        return t, gyro, accel

    def _imu(self, truth: Sampler, t0_s: float, t1_s: float) -> Stream:
        t, gyro, accel = self.imu_arrays(truth, t0_s, t1_s)
        stamps = _ns(t)
        return self._log_ns(stamps), bags.imu_payloads(stamps, gyro, accel, 'imu_link')

    def _dropped(self, t1_s: float, t: Array) -> NDArray[np.bool_]:
        """Mask of GPS measurement times inside a dropout (drawn as time advances)."""
        n = self.noise
        rate = n.gps_dropouts_per_min / 60.0
        while rate > 0.0 and self._dropouts_until < t1_s:
            start = self._dropouts_until + self.rng.exponential(1.0 / rate)
            length = self.rng.exponential(n.gps_dropout_mean_s)
            self._dropouts.append((start, start + length))
            self._dropouts_until = start + length
        if t.size:  # past dropouts no longer matter
            self._dropouts = [(a, b) for a, b in self._dropouts if b > t[0]]
        mask = np.zeros(t.size, dtype=bool)
        for a, b in self._dropouts:
            mask |= (t >= a) & (t < b)
        return mask

    def _gps(self, truth: Sampler, t0_s: float, t1_s: float) -> dict[str, Stream]:
        gps = self.sensors.gps
        lat_s = gps.latency_s
        t_meas = _times(t0_s - lat_s, t1_s - lat_s, gps.rate_hz)
        t_meas = t_meas[~self._dropped(t1_s, t_meas)]
        s = truth.sample(t_meas)
        k = t_meas.size
        east = s.east_m + self.rng.normal(0.0, gps.position_noise_m, k)
        north = s.north_m + self.rng.normal(0.0, gps.position_noise_m, k)
        up = s.up_m + self.rng.normal(0.0, 2.0 * gps.position_noise_m, k)
        vel = self.calibration.gps_speed_gain * s.vel_enu_mps + np.column_stack(
            [self.rng.normal(0.0, gps.speed_noise_mps, (k, 2)), np.zeros(k)]
        )
        lat, lon = enu_to_latlon(east, north, *self.origin_deg)
        stamps = _ns(t_meas + lat_s)
        var = gps.position_noise_m**2
        store = bags.typestore()
        fixes, vels = [], []
        for i, stamp in enumerate(stamps.tolist()):
            fix = bags.navsatfix_msg(
                stamp,
                latitude_deg=lat[i],
                longitude_deg=lon[i],
                altitude_m=up[i],
                position_covariance=(var, 0, 0, 0, var, 0, 0, 0, 4 * var),
                covariance_type=2,
            )
            fixes.append(bytes(store.serialize_cdr(fix, bags.NAVSATFIX)))
            tw = bags.twist_msg(stamp, linear_m_s=vel[i])
            vels.append(bytes(store.serialize_cdr(tw, bags.TWIST)))
        log = self._log_ns(stamps)
        return {GPS_FIX.path: (log, fixes), GPS_VEL.path: (log, vels)}

    def _sampled(
        self,
        truth: Sampler,
        t0_s: float,
        t1_s: float,
        rate_hz: float,
        build: Callable[[NDArray[np.int64], TruthSample], list[bytes]],
    ) -> Stream:
        t = _times(t0_s, t1_s, rate_hz)
        stamps = _ns(t)
        return self._log_ns(stamps), (build(stamps, truth.sample(t)) if t.size else [])

    def _battery(self, stamps: NDArray[np.int64], s: TruthSample) -> list[bytes]:
        n, k = self.noise, stamps.size
        cal = self.calibration
        curr = cal.current(s.pack_current_a) + self.rng.normal(0.0, n.current_noise_a, k)
        cells = (
            s.cell_voltage_v[:, None]
            + self.cell_offset_v[None, :]
            + self.rng.normal(0.0, n.cell_voltage_noise_v, (k, self.cell_offset_v.size))
        )
        t_cell = s.t_cell_c + cal.temperature_offset_c
        therm = (
            t_cell[:, None]
            + self.thermistor_offset_c[None, :]
            + self.rng.normal(0.0, n.temperature_noise_c, (k, self.thermistor_offset_c.size))
        )
        fields = {
            'voltage': cal.voltage(s.pack_voltage_v) + self.rng.normal(0.0, n.voltage_noise_v, k),
            'current': -curr,
            'temperature': t_cell + self.rng.normal(0.0, n.temperature_noise_c, k),
            'status': np.where(curr > 0.0, 2, np.where(curr < 0.0, 1, 0)),
            'cell_voltage': cells,
            'cell_temperature': therm,
        }
        return _battery_template(cells.shape[1], therm.shape[1], self.capacity_ah).fill(
            stamps, fields
        )

    def _motor(self, stamps: NDArray[np.int64], s: TruthSample) -> list[bytes]:
        n, k, cal = self.noise, stamps.size, self.calibration
        speed = cal.motor_speed_gain * s.motor_speed_radps
        torque = cal.torque_gain * s.motor_torque_nm
        fields = {
            'velocity': speed + self.rng.normal(0.0, n.motor_speed_noise_radps, k),
            'effort': torque + self.rng.normal(0.0, n.motor_torque_noise_nm, k),
        }
        return _joint_template().fill(stamps, fields)

    def _winding(self, stamps: NDArray[np.int64], s: TruthSample) -> list[bytes]:
        sigma = self.noise.temperature_noise_c
        temp = s.winding_c + self.rng.normal(0.0, sigma, stamps.size)
        return _temperature_template(sigma**2).fill(stamps, {'temperature': temp})


@dataclass(frozen=True)
class _Template:
    """CDR bytes of one message and where its numeric fields sit, to fill many at once.

    ``fields`` maps a name to ``(byte offset, dtype, count)``; the stamp is at bytes 4–12
    (after the CDR header) of every stamped message.
    """

    data: bytes
    fields: dict[str, tuple[int, str, int]]

    def fill(self, stamps: NDArray[np.int64], values: Mapping[str, ArrayLike]) -> list[bytes]:
        """Payloads with these stamps and field values (one row per message)."""
        n = stamps.size
        blob = np.tile(np.frombuffer(self.data, dtype=np.uint8), (n, 1))
        blob[:, 4:8] = (stamps // NS_PER_S).astype('<i4').view(np.uint8).reshape(n, 4)
        blob[:, 8:12] = (stamps % NS_PER_S).astype('<u4').view(np.uint8).reshape(n, 4)
        for name, value in values.items():
            offset, dtype, count = self.fields[name]
            raw = np.ascontiguousarray(np.asarray(value).reshape(n, count), dtype=dtype)
            blob[:, offset : offset + raw.itemsize * count] = raw.view(np.uint8).reshape(n, -1)
        return [row.tobytes() for row in blob]


def _template(msg: Any, sentinels: dict[str, tuple[float, str, int]]) -> _Template:
    """Locate each field by its unique sentinel value in the serialised ``msg``."""
    data = bytes(bags.typestore().serialize_cdr(msg, msg.__msgtype__))
    fields = {}
    for name, (value, dtype, count) in sentinels.items():
        pattern = np.asarray(value, dtype=dtype).tobytes()
        pos = data.find(pattern)
        if pos < 0 or data.find(pattern, pos + 1) >= 0:
            raise AssertionError(f'template field {name} not uniquely located')
        fields[name] = (pos, dtype, count)
    return _Template(data, fields)


@functools.cache
def _battery_template(n_cells: int, n_therm: int, capacity_ah: float) -> _Template:
    """BatteryState: the status byte follows ``percentage`` (float32) in the CDR layout."""
    msg = bags.battery_msg(
        0,
        voltage_v=901.0,
        current_a=-902.0,
        temperature_c=903.0,
        percentage=904.0,
        capacity_ah=capacity_ah,
        cell_voltage_v=1000.0 + np.arange(n_cells),
        cell_temperature_c=3000.0 + np.arange(n_therm),
    )
    t = _template(
        msg,
        {
            'voltage': (901.0, '<f4', 1),
            'current': (-902.0, '<f4', 1),
            'temperature': (903.0, '<f4', 1),
            'percentage': (904.0, '<f4', 1),
            'cell_voltage': (1000.0, '<f4', n_cells),
            'cell_temperature': (3000.0, '<f4', n_therm),
        },
    )
    pct = t.fields['percentage'][0]
    data = bytearray(t.data)
    data[pct : pct + 4] = np.float32(np.nan).tobytes()
    return _Template(bytes(data), {**t.fields, 'status': (pct + 4, 'u1', 1)})


@functools.cache
def _joint_template() -> _Template:
    msg = bags.joint_state_msg(0, velocity=[901.0], effort=[902.0])
    return _template(msg, {'velocity': (901.0, '<f8', 1), 'effort': (902.0, '<f8', 1)})


@functools.cache
def _temperature_template(variance: float) -> _Template:
    msg = temperature_msg(0, temperature_c=901.0, variance=variance, frame_id='motor')
    return _template(msg, {'temperature': (901.0, '<f8', 1)})
