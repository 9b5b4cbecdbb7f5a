"""What the ride teaches the planner: the bike as measured, trends, margins, race budget.

The start-up plan is made with the vehicle file. During the ride the estimators learn where
the real bike differs, and the live re-plan (:class:`~motorace.strategy.live.ReplanPolicy`)
plans the rest of the lap with that:

- :class:`Learned`: the battery EKF's resistance factor ρ (R0, R1 scale) and the 1σ of it,
  of the SOC and of the cell temperature (``/battery/estimate``);
- :class:`Span` / :func:`span`: measured against predicted cell-temperature rise and SOC drop
  over a stretch ridden under one plan; :func:`heat_factor` and :func:`energy_factor` fit
  the residual factors κ (heat) and ε (SOC use) over all stretches, by Bayesian linear
  regression with a prior 1 ± ``prior_std`` (``m = κ p + noise``, the prediction ``p``
  rescaled to the factors of now);
- :func:`measured_battery`: the pack as measured — R0/R1 maps scaled by ρ (as the
  ``battery_resistance`` effect does), cell heat capacity divided by κ (every temperature
  rise κ times the model's);
- :class:`Margins` / :func:`rest_constraints`: the constraints of the rest of the lap, the
  limit minus ``k σ``: ``σ_T² = σ_cell² + (ΔT_rest σ_rel)²`` with
  ``σ_rel² = (σ_ρ/ρ)² + σ_κ²`` and ``ΔT_rest`` the rise still ahead; SOC floor plus
  ``k σ_SOC`` plus the energy trigger's dead band (:func:`soc_margin`), the SOC use ahead
  divided by ε. Best effort: above the temperature limit
  already, the rest may not get hotter than now + ``slack_c`` (the slowest safe plan would
  park the bike); :func:`~motorace.strategy.replan.replan` keeps the least-violating
  deployment when nothing meets them;
- :class:`Race` / :func:`lap_soc_floor`: over a multi-lap race the lap's SOC floor is the
  start-of-race budget re-shared at every re-plan: the usable SOC left (above the reserve)
  split between the rest of this lap (by the plan's share of the lap's SOC use still
  ahead) and the laps after it;
- :func:`outlook`: peak cell temperature and end SOC the active plan will reach, corrected
  by what was measured since it started: the re-plan trigger;
- :func:`curves`: a plan's trace as these read it (distance, energy used, peak ahead), made
  once per plan: the policy reads it at every live state.
"""

from __future__ import annotations

import dataclasses
import math
import weakref
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from motorace.errors import ModelError
from motorace.model.effects import EFFECTS, RealBike
from motorace.model.vehicle import Vehicle
from motorace.strategy.laps import MidLapState
from motorace.strategy.strategies import Constraints, Plan

__all__ = [
    'Curves',
    'Learned',
    'Margins',
    'Outlook',
    'Race',
    'Span',
    'curves',
    'energy_factor',
    'heat_factor',
    'lap_soc_floor',
    'learned_from',
    'measured_vehicle',
    'outlook',
    'pack_state_of',
    'predicted',
    'rebased',
    'rest_constraints',
    'soc_margin',
    'span',
    'temperature_sigma',
]

_FACTOR_RANGE = (0.5, 2.0)  # residual heat / SOC-use factors are clipped into this


@dataclass(frozen=True, kw_only=True)
class Learned:
    """The estimators' view of the pack (defaults: the vehicle file, no uncertainty)."""

    resistance_factor: float = 1.0
    resistance_factor_std: float = 0.0
    soc_std: float = 0.0
    cell_temp_std_c: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.resistance_factor) and 0.3 <= self.resistance_factor <= 5):
            raise ModelError(f'resistance factor {self.resistance_factor!r} out of [0.3, 5]')
        for name in ('resistance_factor_std', 'soc_std', 'cell_temp_std_c'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ModelError(f'{name} = {value!r} must be finite and >= 0')


def learned_from(fields: Mapping[str, float]) -> Learned | None:
    """:class:`Learned` from a battery estimate (``/battery/estimate``, ``BatteryCore``).

    Keys ``resistance_factor``, ``resistance_factor_std``, ``soc_std``, ``cell_temp_std_c``;
    None when one is missing, not finite or out of range (the last view is kept).
    """
    keys = ('resistance_factor', 'resistance_factor_std', 'soc_std', 'cell_temp_std_c')
    try:
        return Learned(**{k: float(fields[k]) for k in keys})
    except (KeyError, TypeError, ValueError, ModelError):
        return None


def pack_state_of(fields: Mapping[str, float]) -> tuple[float, float]:
    """``(rc_current_a, hysteresis)`` of a battery estimate for a :class:`MidLapState`.

    Missing or not finite: 0 (a rested pack); hysteresis clipped to [−1, 1].
    """
    rc = float(fields.get('rc_current_a', 0.0))
    h = float(fields.get('hysteresis', 0.0))
    rc = float(np.clip(rc, -1e4, 1e4)) if math.isfinite(rc) else 0.0
    return rc, float(np.clip(h, -1.0, 1.0)) if math.isfinite(h) else 0.0


@dataclass(frozen=True, kw_only=True)
class Span:
    """A stretch ridden under one plan: predicted and measured change, the plan's factors.

    ``rho`` and ``heat`` are the resistance and heat factors of the pack the plan was made
    with (its temperature prediction is that of the ρ-scaled model, κ times faster).
    """

    predicted_rise_c: float
    measured_rise_c: float
    predicted_drop: float
    measured_drop: float
    rho: float = 1.0
    heat: float = 1.0


@dataclass(frozen=True)
class Curves:
    """A plan's trace as the live re-plan reads it (:func:`curves`)."""

    s_m: np.ndarray  # distance from the line
    energy_kwh: np.ndarray  # battery energy used from the plan's start
    peak_ahead_c: np.ndarray  # hottest cell from each point to the plan's end


_CURVES: weakref.WeakKeyDictionary[Plan, Curves] = weakref.WeakKeyDictionary()


def curves(plan: Plan) -> Curves:
    """:class:`Curves` of ``plan``, computed once per plan (plans are immutable)."""
    got = _CURVES.get(plan)
    if got is None:
        r = plan.result
        e = np.concatenate([[0.0], np.cumsum(r.battery_power_w[:-1] * np.diff(r.t_s))]) / 3.6e6
        peak = np.maximum.accumulate(r.t_cell_c[::-1])[::-1]
        got = _CURVES[plan] = Curves(r.s_m + plan.start_m, e, peak)
    return got


def predicted(plan: Plan, distance_m: float) -> tuple[float, float, float]:
    """Energy used from the plan's start [kWh], SOC and cell temperature at a distance.

    The distance is from the line, clamped to the plan's span.
    """
    r, c = plan.result, curves(plan)
    return (
        float(np.interp(distance_m, c.s_m, c.energy_kwh)),
        float(np.interp(distance_m, c.s_m, r.soc)),
        float(np.interp(distance_m, c.s_m, r.t_cell_c)),
    )


def span(
    plan: Plan, start: MidLapState, now: MidLapState, *, at_m: float | None = None,
    rho: float = 1.0, heat: float = 1.0,
) -> Span:  # fmt: skip
    """Predicted and measured change from ``start`` (where ``plan`` began) to ``now``.

    ``at_m``: where ``now`` is on the plan (default ``now.distance_m``; the lap length when
    ``now`` is past the line); ``rho``, ``heat``: the factors the plan was made with.
    """
    _, soc0, temp0 = predicted(plan, start.distance_m)
    _, soc1, temp1 = predicted(plan, max(now.distance_m if at_m is None else at_m, 0.0))
    return Span(
        predicted_rise_c=temp1 - temp0,
        measured_rise_c=now.cell_temp_c - start.cell_temp_c,
        predicted_drop=soc0 - soc1,
        measured_drop=start.soc - now.soc,
        rho=rho,
        heat=heat,
    )


def _fit(pairs: list[tuple[float, float]], noise: float, prior_std: float) -> tuple[float, float]:
    """Posterior mean and 1σ of ``f`` in ``m = f p + N(0, noise²)``, prior ``N(1, prior_std²)``."""
    precision = 1.0 / prior_std**2 + sum(p * p for p, _ in pairs) / noise**2
    mean = (1.0 / prior_std**2 + sum(p * m for p, m in pairs) / noise**2) / precision
    return float(np.clip(mean, *_FACTOR_RANGE)), float(1.0 / math.sqrt(precision))


def heat_factor(
    spans: tuple[Span, ...], rho_now: float, *, noise_c: float = 0.5, prior_std: float = 0.05
) -> tuple[float, float]:
    """Residual heat factor κ and its 1σ: measured rise against the model at ``rho_now``.

    Each span's prediction is rescaled to the nominal heat (÷ its ``heat``) at the resistance
    factor of now (× ``rho_now / rho``); ``noise_c`` is the 1σ of one measured rise.
    """
    pairs = [(s.predicted_rise_c * rho_now / (s.rho * s.heat), s.measured_rise_c) for s in spans]
    return _fit(pairs, noise_c, prior_std)


def energy_factor(
    spans: tuple[Span, ...], *, noise: float = 0.003, prior_std: float = 0.05
) -> tuple[float, float]:
    """SOC-use factor ε and its 1σ: measured SOC drop against the model's."""
    return _fit([(s.predicted_drop, s.measured_drop) for s in spans], noise, prior_std)


def measured_vehicle(vehicle: Vehicle, resistance_factor: float, heat: float = 1.0) -> Vehicle:
    """``vehicle`` with the pack as measured: R0/R1 maps × ρ, cell heat capacity ÷ κ."""
    bike = RealBike.nominal(vehicle)
    if resistance_factor != 1.0:
        bike = EFFECTS['battery_resistance'].apply(bike, resistance_factor)
    battery = bike.vehicle.battery
    if heat != 1.0:
        battery = dataclasses.replace(battery, cell_cp_jpkgk=battery.cell_cp_jpkgk / heat)
    return dataclasses.replace(vehicle, battery=battery)


def rebased(base: Plan, vehicle: Vehicle) -> Plan:
    """``base`` planned again, whole lap, for ``vehicle``'s pack (the bike as measured).

    The strategy, energy target, cell limit, power cap, start state and search settings are
    the base plan's. A re-plan only re-allocates the base's family over the straights ahead
    (on ``combined``: power cuts over its speed limits, made for the nominal pack); with a
    pack far from the file the whole plan is made again.
    """
    from motorace.strategy.strategies import make_plan

    r = base.runner
    settings = dataclasses.replace(
        base.settings,
        track_key=base.limits.track,
        energy_kwh=base.constraints.energy_kwh,
        max_cell_temp_c=r.max_cell_temp_c,
        power_limit_w=r.power_limit_w,
        initial_soc=r.initial_soc,
        initial_cell_temp_c=r.initial_cell_temp_c,
        workers=r.workers,
        mode=r.mode,
    )
    vehicle = dataclasses.replace(r.vehicle, battery=vehicle.battery)
    return make_plan(vehicle, r.track, base.strategy, settings)


@dataclass(frozen=True, kw_only=True)
class Margins:
    """How far inside the limits the re-plan aims, and what re-plans.

    Parameters
    ----------
    k_sigma
        The plan aims at the limit minus ``k_sigma`` σ.
    slack_c
        Best effort above the temperature limit: the rest may reach now + ``slack_c``.
    temperature_tolerance_c, soc_tolerance
        Outlook past the planned limit (or, on a binding limit, short of it by
        ``under_use`` times this) that re-plans; the end-SOC shortfall that re-plans is at
        most half the SOC margin (:func:`soc_margin`).
    under_use
        Factor on the tolerances for a binding limit left unused.
    resistance_change
        Change of ρ since the active plan (or 3σ of it, the larger) that re-plans.
    min_soc_std
        Floor on the SOC 1σ of the margin: the EKF's own σ shrinks to 0.0002 while a pack
        hysteresis unlike the file's biases its SOC by up to 0.002.
    outlook_interval_s
        Shortest time between re-plans the outlook triggers (drift, a new lap and ρ keep
        ``min_interval_s``): the fitted factors move a little with every measurement.
    rebase
        Resistance or heat factor this far from the start-up plan's (and known to 3σ):
        the whole lap is planned again for the pack as measured (:func:`rebased`), at most
        ``max_rebases`` times.
    """

    k_sigma: float = 1.0
    slack_c: float = 0.2
    temperature_tolerance_c: float = 0.3
    soc_tolerance: float = 0.003
    under_use: float = 2.0
    resistance_change: float = 0.02
    min_soc_std: float = 0.002
    outlook_interval_s: float = 20.0
    rebase: float = 0.05
    max_rebases: int = 2


def soc_margin(margins: Margins, soc_std: float) -> tuple[float, float]:
    """SOC the target keeps above the floor, and the outlook shortfall under it that re-plans.

    ``(k σ + band, band)`` with ``band = min(soc_tolerance, k σ / 2)`` and ``σ`` at least
    ``min_soc_std``: the energy trigger's dead band lies inside the target's margin, so a
    plan the trigger leaves running ends, as predicted, at least ``k σ`` above the floor
    (the reserve on a race's last lap). A band wider than the margin (0.003 under a target
    0.002 above the reserve, issue 21) let a race end under the reserve unnoticed.
    """
    k_sigma = margins.k_sigma * max(soc_std, margins.min_soc_std)
    band = min(margins.soc_tolerance, 0.5 * k_sigma)
    return k_sigma + band, band


@dataclass(frozen=True, kw_only=True)
class Race:
    """The race: its laps and the SOC to keep at the finish."""

    laps: int
    reserve_soc: float = 0.0

    def __post_init__(self) -> None:
        if self.laps < 1 or not 0.0 <= self.reserve_soc < 1.0:
            raise ModelError(f'race of {self.laps} laps with reserve {self.reserve_soc}')


def lap_soc_floor(
    race: Race, laps_after: int, soc_now: float, rest_share: float, margin_soc: float = 0.0
) -> float:
    """SOC at the end of this lap that leaves the laps after it their share of the budget.

    ``rest_share``: the part of a lap's SOC use still ahead in this lap (1 at the line);
    ``margin_soc`` is kept back with the reserve.
    """
    usable = soc_now - race.reserve_soc - margin_soc
    share = max(rest_share, 1e-6)
    return float(soc_now - max(usable, 0.0) * share / (share + max(laps_after, 0)))


@dataclass(frozen=True, kw_only=True)
class Outlook:
    """Where the active plan ends up, corrected by what was measured since it began."""

    peak_c: float
    end_soc: float
    rise_ahead_c: float


def outlook(plan: Plan, now: MidLapState, temp_scale: float, drop_scale: float) -> Outlook:
    """Peak cell temperature and end SOC if the rest follows ``plan``.

    The plan's rise still ahead is scaled by ``temp_scale`` (what was learned since the plan
    over what it assumed) and its SOC use ahead by ``drop_scale``, from the measured state.
    """
    r, c = plan.result, curves(plan)
    _, soc_pred, temp_pred = predicted(plan, now.distance_m)
    k = int(np.searchsorted(c.s_m, now.distance_m, side='left'))  # the first point ahead
    peak_ahead = float(c.peak_ahead_c[k]) if k < len(c.s_m) else temp_pred
    rise = max(peak_ahead - temp_pred, 0.0) * temp_scale
    return Outlook(
        peak_c=max(now.cell_temp_c, now.cell_temp_c + rise),
        end_soc=now.soc - (soc_pred - r.final_soc) * drop_scale,
        rise_ahead_c=rise,
    )


def temperature_sigma(learned: Learned, heat_std: float, rise_ahead_c: float) -> float:
    """1σ of the peak cell temperature ahead: ``√(σ_cell² + (ΔT_ahead σ_rel)²)``.

    ``σ_rel² = (σ_ρ/ρ)² + σ_κ²``: the rise still ahead scales with both factors.
    """
    rel = math.hypot(learned.resistance_factor_std / learned.resistance_factor, heat_std)
    return float(math.hypot(learned.cell_temp_std_c, max(rise_ahead_c, 0.0) * rel))


def rest_constraints(
    limit_c: float | None,
    floor_soc: float,
    now: MidLapState,
    sigma: tuple[float, float],
    margins: Margins,
    drop_scale: float = 1.0,
) -> Constraints:
    """Constraints of the rest of the lap: limit − ``k σ_T``, SOC floor + ``k σ_SOC``.

    ``sigma`` is ``(σ_T, σ_SOC)``; the SOC the model may use ahead is what the floor leaves,
    divided by ``drop_scale`` (ε: the bike uses that much more than the model). Above the
    limit already, the rest may reach now + ``slack_c`` (best effort: the limit itself would
    leave only the lower bound).
    """
    k = margins.k_sigma
    t_max = None
    if limit_c is not None:
        t_max = max(limit_c - k * sigma[0], now.cell_temp_c + margins.slack_c)
    allowed = max(now.soc - floor_soc - k * sigma[1], 0.0) / drop_scale
    return Constraints(max_cell_temp_c=t_max, min_soc=max(now.soc - allowed, 0.0))
