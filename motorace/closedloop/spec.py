"""What a closed-loop rehearsal is (:class:`LoopSpec`) and what it gives (:class:`LoopResult`).

Both are frozen and plain, so a campaign can build thousands of specs, send them to worker
processes and keep the results. The spec names the vehicle and course (shipped names or
files, as ``motorace rehearse``), the hidden effects of the real bike, the race and the
planner's settings; the engine (:func:`motorace.closedloop.engine.run_closed_loop`) runs it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from motorace.errors import UsageError
from motorace.model.atmosphere import Conditions

__all__ = ['LoopResult', 'LoopSpec']

_OBEY = ('plan', 'limit')


@dataclass(frozen=True, kw_only=True)
class LoopSpec:
    """One closed-loop race: real bike, course, race, planner, rates.

    Parameters
    ----------
    vehicle, track
        Vehicle name or YAML path; course name or file (the planner's nominal model).
    laps
        Race distance in laps.
    seed
        Rider variation and sensor noise.
    effects
        Hidden effects of the real bike, ``('battery_resistance=1.25', ...)``
        (:func:`motorace.model.effects.parse_effects`); the planner does not know them.
    strategy
        Planner strategy (``None``: no planner, the rider rides flat out).
    initial_soc, initial_cell_temp_c
        Start of the race.
    conditions
        The day's air and wind (:class:`~motorace.model.atmosphere.Conditions`): the ride's,
        the battery estimator's air temperature, the predictor's and the planner's (default:
        none given, the vehicle file's air and 25 °C, as the nodes' defaults).
    reserve
        Energy kept back (fraction of the start energy) by the per-lap energy target.
    energy_kwh
        Per-lap energy target of the planner (``None``: from ``reserve``,
        :func:`motorace.closedloop.engine.energy_target_kwh`).
    obey
        ``'plan'``: the bike applies the planner's whole limits file by its own position (the
        rehearsal's default); ``'limit'``: the live ``/strategy/torque_limit``.
    imu_rate_hz, battery_rate_hz
        IMU and BMS/motor-controller rates of the virtual bike (the DDS rehearsal's at its
        default ``--rate 20``).
    step_s
        Sim time the bike advances at once; the planner's limits reach the bike at the next
        step (the DDS bike ticks 50 times per wall second: ``rate``/50 s of sim time).
    prediction_period_s
        Sim time between lap predictions (the node: once per wall second).
    soc_tolerance, temperature_tolerance_c, min_replan_interval_s
        The planner's re-plan policy (:class:`~motorace.strategy.live.ReplanPolicy`).
    """

    vehicle: str = 'tt2018'
    track: str = 'isle_of_man_tt'
    laps: int = 1
    seed: int = 0
    effects: tuple[str, ...] = ()
    strategy: str | None = 'combined'
    initial_soc: float = 1.0
    initial_cell_temp_c: float = 25.0
    conditions: Conditions = field(default_factory=Conditions)
    reserve: float = 0.05
    energy_kwh: float | None = None
    obey: str = 'plan'
    imu_rate_hz: float = 50.0
    battery_rate_hz: float = 20.0
    step_s: float = 0.5
    prediction_period_s: float = 20.0
    soc_tolerance: float = 0.01
    temperature_tolerance_c: float = 2.0
    min_replan_interval_s: float = 2.0

    def __post_init__(self) -> None:
        if self.laps < 1:
            raise UsageError(f'laps must be >= 1, got {self.laps}')
        if self.obey not in _OBEY:
            raise UsageError(f"obey must be 'plan' or 'limit', got {self.obey!r}")
        positive = ('imu_rate_hz', 'battery_rate_hz', 'step_s', 'prediction_period_s')
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise UsageError(f'{name} must be > 0, got {value}')
        if not 0.0 < self.initial_soc <= 1.0:
            raise UsageError(f'initial_soc must be in (0, 1], got {self.initial_soc}')
        if not 0.0 <= self.reserve < 0.5:
            raise UsageError(f'reserve must be in [0, 0.5), got {self.reserve}')
        effects: Any = self.effects  # from a caller without type checking
        if isinstance(effects, str):  # a lone 'NAME=VALUE' would iterate by character
            raise UsageError(f'effects must be a tuple of NAME=VALUE, got {effects!r}')


@dataclass(frozen=True, kw_only=True)
class LoopResult:
    """What a closed-loop race gave (the virtual bike's summary, and the loop's own figures).

    ``laps`` are the virtual bike's per-lap rows (true time, energy, peak cell and winding
    temperature, SOC: :meth:`motorace.synth.live.LiveRide.lap_table`); ``replans`` the bike's
    re-planned horizons (as the DDS rehearsal counts them), ``planner_replans`` the
    planner's re-plans, ``limits_received`` the torque limits the planner sent.
    """

    spec: LoopSpec
    laps: list[dict[str, Any]]
    race_time_s: float
    finished: bool
    replans: int
    planner_replans: int
    limits_received: int
    plans: int
    effects: dict[str, float]
    energy_target_kwh: float | None
    messages: int
    wall_s: float
    errors: dict[str, int] = field(default_factory=dict)
    planned: dict[str, Any] = field(default_factory=dict)

    @property
    def energy_kwh(self) -> float:
        """Battery energy of the race (sum of the laps) [kWh]."""
        return float(sum(row['energy_kwh'] for row in self.laps))

    @property
    def peak_cell_temp_c(self) -> float:
        """Hottest true cell temperature of the race [°C]."""
        return max((row['peak_cell_temp_c'] for row in self.laps), default=math.nan)

    @property
    def final_soc(self) -> float:
        """True SOC at the finish."""
        return self.laps[-1]['end_soc'] if self.laps else math.nan

    def bike_summary(self) -> dict[str, Any]:
        """The virtual bike node's ``summary_path`` content (what ``rehearse`` reads)."""
        return {
            'laps': self.laps,
            'race_time_s': self.race_time_s,
            'replans': self.replans,
            'limits_received': self.limits_received,
            'effects': self.effects,
        }
