"""``deployment_planner``: per-straight motor torque limits, re-planned live.

At start-up it publishes the plan persisted in ``plan_file`` (if any: a limits YAML of
:mod:`motorace.strategy.limits`, replaced atomically after every plan: temporary sibling,
fsync, rename), so a restarted planner republishes the current plan at once, before the
course is loaded; it then plans the lap with ``strategy``
(:func:`motorace.strategy.strategies.make_plan`) in a worker thread. A persisted plan of
another vehicle, course or strategy, or one that does not read as a limits file, is ignored
with a warning (:func:`motorace.strategy.live.plan_mismatch`). ``motorace run`` sets
``plan_file`` in its state directory.

Subscribes (STATE QoS): ``/lap/progress`` (distance from the lap line, speed, lap count),
``/battery/state`` (SOC in ``percentage``, cell temperature) and ``/battery/estimate`` (the
battery EKF's resistance factor, 1σs, RC current and hysteresis; optional). The re-plan
decisions are :class:`motorace.strategy.live.ReplanPolicy`'s (the same core as the in-process
closed loop and the replay): on a drift from the plan's prediction beyond ``soc_tolerance`` /
``temperature_tolerance_c``, a new lap, or an outlook (peak cell temperature, end SOC, ρ)
crossing the limits, the rest of the lap is re-planned from the live state with the bike as
measured and the limits minus ``k_sigma`` σ (:mod:`motorace.strategy.learned`), in the worker
thread, at most once per ``min_replan_interval_s`` of the node's clock (sim time on a
rehearsal or replay: the intervals of the race, not of a loaded CPU). With ``race_laps`` > 0
the lap's SOC floor shares what is left above ``reserve_soc`` over the laps still to ride.

Publishes (PLAN QoS: reliable, transient-local, depth 1, so a late subscriber gets the
current plan at once):

- ``/strategy/torque_limits`` ``std_msgs/Float64MultiArray``: one motor torque limit [N·m]
  per plan segment (straight, or power cut at 0 N·m), labelled ``S<k>:<start_m>-<end_m>``
  (distance from the lap line) in one layout dimension;
- ``/strategy/torque_limit`` ``std_msgs/Float64``: the limit where the bike is now (the
  motor's peak torque outside every segment), republished when it changes.

Publishes (STATE QoS) ``/strategy/stamp`` ``std_msgs/Float64``: the ``stamp_s`` of the newest
``/lap/progress`` acted on, once any re-plan it started is published (the virtual bike's
lock-step waits for it).

``/diagnostics``: plan state, drift from the prediction, re-plan count and latency (input
that triggered it to publication), predicted lap time and energy.
"""

from __future__ import annotations

import math
import threading
import time
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rclpy.node import Node
from std_msgs.msg import Float64, Float64MultiArray

from motorace.errors import ConfigError, MotoraceError
from motorace.estimation.gates import InputGates, RejectedError
from motorace.io.params import load_vehicle
from motorace.nodes._msgs import labelled_in, straights_msg
from motorace.nodes._runtime import (
    Health,
    NodeStatus,
    RaceInputs,
    declare,
    declare_conditions,
    declare_positive,
    spin_node,
)
from motorace.nodes.qos import publisher, subscription
from motorace.strategy import STRATEGIES
from motorace.strategy.limits import Limits, read_limits, write_limits
from motorace.strategy.live import LiveLimit, plan_mismatch
from motorace.topics import BATTERY_ESTIMATE, PLAN_STAMP, TORQUE_LIMIT, TORQUE_LIMITS
from motorace.units import NS_PER_S

if TYPE_CHECKING:
    from motorace.strategy.laps import MidLapState
    from motorace.strategy.live import ReplanPolicy
    from motorace.strategy.strategies import Plan

__all__ = ['DeploymentPlanner', 'create_node', 'main']

#: Pause before re-planning the lap when a persisted plan was republished at start-up [s]:
#: the DDS discovery of late subscribers (and the plan they get) comes first on a busy CPU.
RECOMPUTE_DELAY_S = 1.0
_ESTIMATE = BATTERY_ESTIMATE.path


class DeploymentPlanner(Node):
    """Plans at start-up, re-plans on drift or a new lap, publishes the limits."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('deployment_planner', **kwargs)
        # the persisted plan goes out before the course loads: a restart republishes at once
        self.plan_file = declare(self, 'plan_file', '', 'persisted current plan (limits YAML)')
        self.lock = threading.Lock()
        self.limits: Limits | None = None
        self.pub_limits = publisher(self, TORQUE_LIMITS)
        self.pub_limit = publisher(self, TORQUE_LIMIT)
        self.pub_stamp = publisher(self, PLAN_STAMP)
        self.inputs: RaceInputs | None = None
        self.vehicle = load_vehicle(
            declare(self, 'vehicle', 'tt2018', 'vehicle name or YAML path')
        )
        from motorace.model.powertrain import peak_torque_nm

        self.live = LiveLimit(self.vehicle, peak_torque_nm(self.vehicle))
        self.track_key = declare(self, 'track', 'isle_of_man_tt', 'track name or file')
        self.strategy = declare(self, 'strategy', 'energy', f'one of {", ".join(STRATEGIES)}')
        self._republish_persisted()
        energy = declare(self, 'energy_kwh', 0.0, 'energy target per lap [kWh] (0: none)')
        t_max = declare(self, 'max_cell_temp_c', 0.0, 'cell limit [°C] (0: the vehicle)')
        power = declare(self, 'power_limit_w', -1.0, 'global power cap [W] (<0 default, 0 none)')
        self.soc0 = declare(self, 'initial_soc', 1.0, 'SOC at the start line of the first plan')
        self.temp0 = declare(self, 'initial_cell_temp_c', 25.0, 'cell temperature then [°C]')
        self.conditions = declare_conditions(self)
        self.workers = int(declare(self, 'workers', 1, 'processes for the start-up plan'))
        self.soc_tol = declare_positive(self, 'soc_tolerance', 0.01, 'SOC drift that re-plans')
        self.temp_tol = declare_positive(
            self, 'temperature_tolerance_c', 2.0, 'cell temperature drift that re-plans [°C]'
        )
        self.min_interval_s = declare(
            self, 'min_replan_interval_s', 2.0, 'shortest time between re-plans [s]'
        )
        self.race_laps = int(declare(self, 'race_laps', 0, 'race laps (0: energy_kwh per lap)'))
        self.reserve_soc = declare(self, 'reserve_soc', 0.0, 'SOC to keep at the finish')
        self.k_sigma = declare(self, 'k_sigma', 1.0, 'plan to the limits minus k σ')
        rate = declare_positive(self, 'diagnostics_rate_hz', 1.0, 'heartbeat on /diagnostics')
        stale = declare_positive(self, 'stale_after_s', 3.0, 'input silence that is STALE [s]')
        if self.strategy not in STRATEGIES:
            raise ConfigError('deployment_planner', 'strategy', f'{self.strategy!r} unknown')
        self.energy_kwh = energy if energy > 0.0 else None
        self.max_cell_temp_c = t_max if t_max > 0.0 else None
        self.power_limit_w: float | str | None = 'default' if power < 0.0 else (power or None)
        self.policy: ReplanPolicy | None = None  # start-up plan, active plan, what is learned
        self.plan: Plan | None = None  # the active plan (start-up or re-planned)
        self.estimate: dict[str, float] = {}
        self.busy = False
        self.latency_s = math.nan
        self.error = ''
        required = (RaceInputs.PROGRESS, RaceInputs.BATTERY)
        self.health = Health(self, required, self._status, rate_hz=rate, stale_after_s=stale)
        self.inputs = RaceInputs(self, self.health, InputGates.from_vehicle(self.vehicle))
        self.inputs.on_progress = self.on_state
        self.inputs.on_battery = self.on_state
        subscription(self, BATTERY_ESTIMATE, self.health.guard(_ESTIMATE, self.on_estimate))
        # after a republished plan, late subscribers first: the lap is re-planned a bit later
        self._work(self._plan_lap, None, RECOMPUTE_DELAY_S if self.limits else 0.0)

    # ---- planning (worker thread) -------------------------------------------------------
    def _work(self, job: Any, t_input: float | None, *args: Any) -> None:
        self.busy = True
        threading.Thread(target=self._run, args=(job, t_input, *args), daemon=True).start()

    def _run(self, job: Any, t_input: float | None, *args: Any) -> None:
        try:
            plan = job(*args)
            with self.lock:
                self.plan = plan
            self._publish(plan.limits)
            if t_input is not None:
                self.latency_s = time.monotonic() - t_input
            self.error = ''
        except MotoraceError as exc:
            self.error = str(exc)
            self.get_logger().error(f'planning failed: {exc}')
        except Exception as exc:  # a bug must not leave the bike without limits: keep the last
            self.error = f'{type(exc).__name__}: {exc}'
            self.get_logger().error(f'planning failed: {traceback.format_exc()}')
        finally:
            self.busy = False
            self._acted()

    def _plan_lap(self, delay_s: float) -> Plan:
        # the planner's heavy imports come after the persisted plan is out (restart < 1 s)
        time.sleep(delay_s)
        from motorace.io.tracks import load_track
        from motorace.strategy.learned import Margins, Race
        from motorace.strategy.live import ReplanPolicy
        from motorace.strategy.strategies import PlanSettings, make_plan

        track = load_track(self.track_key)
        plan = make_plan(
            self.vehicle,
            track,
            self.strategy,
            PlanSettings(
                track_key=self.track_key,
                initial_soc=self.soc0,
                initial_cell_temp_c=self.temp0,
                conditions=self.conditions,
                workers=self.workers,
                energy_kwh=self.energy_kwh,
                max_cell_temp_c=self.max_cell_temp_c,
                power_limit_w=self.power_limit_w,
            ),
        )
        race = None
        if self.race_laps > 0:
            race = Race(laps=self.race_laps, reserve_soc=self.reserve_soc)
        self.policy = ReplanPolicy(
            base=plan,
            soc_tolerance=self.soc_tol,
            temperature_tolerance_c=self.temp_tol,
            min_interval_s=self.min_interval_s,
            margins=Margins(k_sigma=self.k_sigma),
            race=race,
        )
        state = self._state()
        if state is None or self.inputs is None:
            return plan
        now = self._now_s()
        self.policy.due(now, self.inputs.progress['lap'], state)
        return self.policy.replan(now, state)

    def _replan(self, now: float, state: MidLapState) -> Plan:
        assert self.policy is not None
        return self.policy.replan(now, state)

    def _state(self) -> MidLapState | None:
        """The live state, with the EKF's RC current and hysteresis when it sent them."""
        from motorace.strategy.laps import MidLapState
        from motorace.strategy.learned import pack_state_of

        state = self.inputs.state() if self.inputs is not None else None
        if state is None:
            return None
        rc, h = pack_state_of(self.estimate)
        return MidLapState(**state, rc_current_a=rc, hysteresis=h)

    def _publish(self, limits: Limits, *, persist: bool = True) -> None:
        with self.lock:
            self.limits = limits
            self.live.plan(limits)
        self.pub_limits.publish(straights_msg(limits.segments))
        if persist and self.plan_file:
            self._persist(limits)
        self._publish_current()

    # ---- the persisted plan -------------------------------------------------------------
    def _republish_persisted(self) -> None:
        """Publish the plan in ``plan_file`` if it is one of this vehicle, course, strategy."""
        if not self.plan_file or not Path(self.plan_file).exists():
            return
        try:
            limits = read_limits(self.plan_file)
            problem = plan_mismatch(limits, self.vehicle, self.track_key, self.strategy)
        except Exception as exc:  # a corrupt file must never stop the planner: plan anew
            limits, problem = None, f'{type(exc).__name__}: {exc}'
        if problem or limits is None:
            self.get_logger().warning(f'ignoring the persisted plan {self.plan_file}: {problem}')
            return
        self._publish(limits, persist=False)
        self.get_logger().info(
            f'republished the persisted plan {self.plan_file} ({len(limits.segments)} segments)'
        )

    def _persist(self, limits: Limits) -> None:
        """Replace ``plan_file`` (``write_limits`` writes atomically); warn on failure."""
        path = Path(self.plan_file)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            write_limits(limits, path)
        except (OSError, MotoraceError) as exc:
            self.get_logger().warning(
                f'cannot persist the plan to {path}: {exc}', throttle_duration_sec=30.0
            )

    # ---- live inputs --------------------------------------------------------------------
    def on_estimate(self, msg: Float64MultiArray) -> None:
        """``/battery/estimate``: what the re-plans learn (ignored when out of range)."""
        from motorace.strategy.learned import learned_from

        fields = labelled_in(msg)
        learned = learned_from(fields)
        if learned is None:
            raise RejectedError('malformed', f'{_ESTIMATE} lacks a valid resistance factor')
        if self.health.accept(_ESTIMATE, round(fields.get('stamp_s', 0.0) * 1e9)):
            self.estimate = fields
            if self.policy is not None:
                self.policy.learn(learned)

    def on_state(self) -> None:
        """New progress or battery state: current limit, re-plan check, maybe a re-plan."""
        self._publish_current()
        state = self._state()
        policy, inputs = self.policy, self.inputs
        if state is None or policy is None or inputs is None or self.plan is None or self.busy:
            return
        now = self._now_s()
        if policy.due(now, inputs.progress['lap'], state):
            self.busy = True  # the policy's next re-plan is this one
            self._work(self._replan, time.monotonic(), now, state)
        else:
            self._acted()

    def _now_s(self) -> float:
        """The policy's clock [s]: the node's (sim time on a rehearsal or replay).

        Its intervals are those of the race, not of a loaded CPU.
        """
        return self.get_clock().now().nanoseconds / NS_PER_S

    def _acted(self) -> None:
        """``/strategy/stamp``: the newest progress acted on, its re-plan published.

        The virtual bike's lock-step waits for it, so a re-plan costs no sim time.
        """
        stamp = (self.inputs.progress if self.inputs is not None else {}).get('stamp_s')
        if stamp is not None and not self.busy:
            self.health.publish(self.pub_stamp, PLAN_STAMP.path, Float64(data=float(stamp)))

    def _publish_current(self) -> None:
        if self.inputs is None:
            return
        progress = self.inputs.progress
        if not progress:
            return
        with self.lock:
            limit = self.live.at(progress['distance_m'], progress['speed_mps'])
        if limit is not None:
            self.health.publish(self.pub_limit, TORQUE_LIMIT.path, Float64(data=float(limit)))

    @property
    def current(self) -> float | None:
        """The torque limit last published."""
        return self.live.current

    @property
    def replans(self) -> int:
        """Re-plans made so far (the policy's)."""
        return self.policy.replans if self.policy is not None else 0

    def _status(self) -> NodeStatus:
        plan = self.plan
        policy = self.policy
        drift = policy.drift if policy is not None else (math.nan, math.nan)
        values: dict[str, object] = {
            'strategy': self.strategy,
            'replans': self.replans,
            'replan_latency_s': self.latency_s,
            'replan_reason': policy.reason if policy is not None else '',
            'soc_drift': drift[0],
            'temperature_drift_c': drift[1],
            'resistance_factor': policy.factors[0] if policy is not None else 1.0,
            'heat_factor': policy.factors[1] if policy is not None else 1.0,
            'segments': len(self.limits.segments) if self.limits else 0,
        }
        if self.live.current is not None:
            values['torque_limit_nm'] = self.live.current
        if plan is not None:
            values.update(
                predicted_lap_time_s=plan.result.lap_time_s,
                predicted_energy_kwh=plan.result.energy_kwh,
                predicted_max_cell_temp_c=plan.result.max_cell_temp_c,
                feasible=plan.feasible,
            )
        if self.error:
            return 'ERROR', f'planning failed: {self.error}', values
        if self.limits is not None and not self.limits.feasible:  # published, but say so
            return 'WARN', f'plan infeasible: {"; ".join(self.limits.violations)}', values
        if plan is None:
            return 'WARN', 'planning the lap', values
        return 'OK', f'plan of {len(plan.limits.segments)} segments', values


def create_node() -> Node:
    """The node, for ``main`` and for ``motorace run --single-process``."""
    return DeploymentPlanner()


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run motorace deployment_planner``."""
    return spin_node(create_node, args)
