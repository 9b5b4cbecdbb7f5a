"""``battery_estimator``: pack SOC, temperature and available power from the pack logger.

Subscribes: ``/battery/measured`` ``sensor_msgs/BatteryState`` (SENSOR QoS: pack voltage,
current with the BatteryState sign, negative while discharging, temperature or cell
temperatures) and ``/vehicle/odom`` (STATE QoS: road speed for the duct cooling).

Each measurement runs one predict (the previous current held over the interval; a gap longer
than ``dropout_after_s`` is a current dropout) and the voltage and temperature updates of
:class:`motorace.estimation.battery_ekf.BatteryEKF` on the vehicle's RC-1 + hysteresis +
thermal pack. The filter starts at the SOC the first voltage implies at its current (the OCV
read through the R0 drop; ``initial_soc`` < 0) or at ``initial_soc``, ± ``initial_soc_std``.

Publishes ``/battery/state`` ``sensor_msgs/BatteryState`` (STATE QoS) per measurement,
stamped with it: ``percentage`` = SOC estimate on 0–1, ``voltage`` and ``current`` as
measured (BatteryState sign), ``temperature`` = estimated cell temperature [°C],
``charge``/``capacity`` [Ah]; and ``/battery/estimate`` ``std_msgs/Float64MultiArray``
(STATE QoS, labelled: ``soc``, ``soc_std``, ``cell_temp_c``, ``cell_temp_std_c``,
``resistance_factor`` ρ and ``resistance_factor_std``, the cells' ``rc_current_a`` and
``hysteresis``, ``stamp_s``), what the planner re-plans the bike as measured with, at most
``estimate_rate_hz`` (sim time). ``/diagnostics`` carries the SOC and temperature covariance,
energy remaining ± 1σ [Wh] and the available discharge/regen power [W] over
``power_horizon_s`` under the voltage and temperature limits.

Robustness (:mod:`motorace.estimation.live`): measurements outside the vehicle's gates
(pack voltage, current, temperature; :mod:`motorace.estimation.gates`) are rejected and
counted (WARN); an EKF state that goes non-finite or impossible re-initialises from the next
measurement's voltage, its output is not published and the beat says so (ERROR).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import BatteryState

from motorace.errors import ConfigError
from motorace.estimation.battery_ekf import SOC, TEMP
from motorace.estimation.live import ESTIMATE_FIELDS, ESTIMATE_PERIOD_S, BatteryCore
from motorace.io.params import load_vehicle
from motorace.nodes._msgs import battery_in, battery_state_msg, labelled_msg, stamp_ns
from motorace.nodes._runtime import (
    Health,
    NodeStatus,
    declare,
    declare_conditions,
    declare_positive,
    spin_node,
)
from motorace.nodes.qos import publisher, subscription
from motorace.topics import BATTERY_ESTIMATE, BATTERY_MEASURED, BATTERY_STATE, VEHICLE_ODOM

__all__ = ['BatteryEstimator', 'create_node', 'main']

_IN, _ODOM = BATTERY_MEASURED.path, VEHICLE_ODOM.path


class BatteryEstimator(Node):
    """Battery EKF driven by ``/battery/measured``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('battery_estimator', **kwargs)
        vehicle = load_vehicle(declare(self, 'vehicle', 'tt2018', 'vehicle name or YAML path'))
        self.air_c = declare_conditions(self).ambient_c
        self.soc0 = declare(
            self, 'initial_soc', -1.0, 'start SOC (< 0: the first voltage at its current)'
        )
        self.soc0_std = declare_positive(self, 'initial_soc_std', 0.2, 'start SOC 1σ')
        self.horizon_s = declare_positive(
            self, 'power_horizon_s', 10.0, 'horizon of the available power [s]'
        )
        self.dropout_s = declare_positive(
            self, 'dropout_after_s', 0.5, 'longer gaps are a current dropout [s]'
        )
        self.estimate_period_ns = round(
            1e9
            / declare_positive(
                self,
                'estimate_rate_hz',
                1.0 / ESTIMATE_PERIOD_S,
                'rate of the estimate topic [Hz]',
            )
        )
        self.last_estimate_ns = -(2**62)
        rate = declare_positive(self, 'diagnostics_rate_hz', 1.0, 'heartbeat on /diagnostics')
        stale = declare_positive(self, 'stale_after_s', 2.0, 'input silence that is STALE [s]')
        if self.soc0 > 1.0:
            raise ConfigError('battery_estimator', 'initial_soc', f'{self.soc0} is above 1')
        self.core = BatteryCore(
            vehicle,
            air_temp_c=self.air_c,
            initial_soc=self.soc0,
            initial_soc_std=self.soc0_std,
            dropout_after_s=self.dropout_s,
        )
        self.pub = publisher(self, BATTERY_STATE)
        self.pub_estimate = publisher(self, BATTERY_ESTIMATE)
        self.health = Health(self, (_IN,), self._status, rate_hz=rate, stale_after_s=stale)
        self.health.watch('battery', self.core.faults)
        subscription(self, BATTERY_MEASURED, self.health.guard(_IN, self.on_measured))
        subscription(self, VEHICLE_ODOM, self.health.guard(_ODOM, self.on_odom))

    def on_odom(self, msg: Odometry) -> None:
        """Road speed for the cooling model (gated)."""
        speed = self.core.gates.road_speed_mps.check(msg.twist.twist.linear.x)
        if self.health.accept(_ODOM, stamp_ns(msg.header.stamp)):
            self.core.speed_mps = max(speed, 0.0)

    def on_measured(self, msg: BatteryState) -> None:
        """Predict to this measurement, update with its voltage and temperature, publish.

        The estimation is :class:`motorace.estimation.live.BatteryCore`, as in the replay.
        """
        r = battery_in(msg)
        if not self.health.accept(_IN, r.t_ns):
            return
        out = self.core.measured(r.t_ns, r.voltage_v, r.current_a, r.temperature_c)
        if out is None:  # the EKF re-initialises from the next measurement (ERROR beat)
            return
        self.health.publish(
            self.pub,
            BATTERY_STATE.path,
            battery_state_msg(
                r.t_ns,
                soc=out['soc'],
                voltage_v=r.voltage_v,
                current_a=r.current_a,
                temperature_c=out['cell_temp_c'],
                capacity_ah=self.core.capacity_ah,
            ),
        )
        if r.t_ns - self.last_estimate_ns >= self.estimate_period_ns:
            self.last_estimate_ns = r.t_ns
            fields = {k: out[k] for k in ESTIMATE_FIELDS}
            msg = labelled_msg({**fields, 'stamp_s': r.t_ns * 1e-9})
            self.health.publish(self.pub_estimate, BATTERY_ESTIMATE.path, msg)

    def _status(self) -> NodeStatus:
        est, ekf = self.core.est, self.core.ekf
        if est is None:
            return 'WARN', 'waiting for the first pack measurement', {}
        x, P = est.filt.x, est.filt.P
        energy, energy_std = ekf.energy_remaining_wh(est)
        power = ekf.available_power(est, self.horizon_s, self.air_c)
        values = {
            'soc': min(max(float(x[SOC]), 0.0), 1.0),
            'soc_state': float(x[SOC]),
            'soc_var': float(P[SOC, SOC]),
            'cell_temp_c': float(x[TEMP]),
            'cell_temp_var_c2': float(P[TEMP, TEMP]),
            'soc_temp_cov_c': float(P[SOC, TEMP]),
            'energy_remaining_wh': energy,
            'energy_remaining_std_wh': energy_std,
            'available_discharge_w': power.discharge_w,
            'available_regen_w': power.regen_w,
            'power_horizon_s': self.horizon_s,
            'resistance_factor': float(x[-1]),
            **{f'voltage_update.{k}': n for k, n in sorted(self.core.voltage_status.items())},
        }
        if est.n_gated >= ekf.opt.max_gated:
            return 'ERROR', 'pack voltage disagrees with the model (SOC re-acquiring)', values
        return 'OK', f'SOC {100 * values["soc"]:.1f} ± {100 * est.soc_std:.1f} %', values


def create_node() -> Node:
    """The node, for ``main`` and for ``motorace run --single-process``."""
    return BatteryEstimator()


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run motorace battery_estimator``."""
    return spin_node(create_node, args)
