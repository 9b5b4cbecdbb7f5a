"""The battery forward model of the diagnosis: pack voltage and cell temperature.

Driven by the logged pack current with the current sensor's calibration undone
(``true = (logged − offset) / gain``), as two chains, so that a cause moves only the
channels it declares (:attr:`~motorace.diagnosis.causes.Cause.touches`):

thermal
    ``cell_temperature``: the RC-1 pack (5.22–5.29) with the cell resistance, the hysteresis M1
    and the entropic scale, its start SOC and hysteresis state fixed at those the accepted
    model reads from the log (:meth:`Context.reference_start
    <motorace.diagnosis.channels.Context.reference_start>`) through the candidate's
    current-sensor calibration. The heat (5.24) is ``i (V − OCV +
    T dOCV/dT)`` with the terminal voltage V of (5.27), which holds ``V_hyst = M1 h``: the
    hysteresis voltage times the current is cell heat, so M1 moves the temperature. A
    voltage-only cause (series resistance, the voltage sensor) never moves it. The start
    temperature is matched over the first 10 s; the air is at the start temperature (a
    thermistor offset therefore moves nothing the log can see: there is no cause for it).
voltage
    ``pack_voltage``: the pack with the cell resistance, the hysteresis M1 and a series
    resistance outside the cells (``R_DC``: voltage only), read through the voltage sensor's
    gain, its cells at the thermal chain's temperature without the entropic scale (no thermal
    relaxation of its own: a voltage-only cause — a series resistance, the voltage sensor —
    heats no cell; the hysteresis heats through the thermal chain). The start states a log
    leaves unknown — SOC ∈ [0, 1], hysteresis state ``h₀ ∈ [−1, 1]`` and the RC current — are
    fitted by bounded linear least squares on the fit part of the log (their voltage
    sensitivities: ``n_s OCV′(SOC(t))``, ``n_s M1 Π a_h``, ``−n_s R1 Π a_1``; one Gauss–Newton
    step from the rested state the first voltage implies, then re-simulated).

Both chains are remembered per context under the effects they read
(:meth:`Context.remembered <motorace.diagnosis.channels.Context.remembered>`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from motorace.diagnosis.prediction import Prediction
from motorace.errors import DataError
from motorace.model.battery import Pack, PackState, SimResult

__all__ = [
    'SHARED_CAUSES',
    'THERMAL_CAUSES',
    'VOLTAGE_CAUSES',
    'battery_predictions',
    'fit_start_state',
    'reference_start',
    'scaled_battery',
    'start_temperature',
]

Array = NDArray[np.float64]
Effects = Mapping[str, float]
Context = Any  # motorace.diagnosis.channels.Context (which imports this module)
_T0_WINDOW_S = 10.0  # the initial temperature is a nuisance: matched over the first 10 s
VOLTAGE_CAUSES = (
    'battery_resistance',
    'battery_hysteresis',
    'series_resistance_ohm',
    'voltage_gain',
    'current_gain',
    'current_offset_a',
)
"""The effects the voltage chain (and so the start SOC it reads) depends on."""
THERMAL_CAUSES = (
    'battery_resistance',
    'battery_hysteresis',
    'battery_entropic_heat',
    'current_gain',
    'current_offset_a',
)
"""The effects the thermal chain depends on (with the start state of the accepted model)."""
SHARED_CAUSES = ('current_gain', 'current_offset_a')
"""The current sensor's calibration: the start state it read moves the thermal chain's too.

The accepted model's start SOC and h₀ were fitted through the logged current; a candidate
calibration of that current changes what the same voltage implies. (The cell causes keep
the accepted start: M1 and h₀ share one voltage column, so a trial M1 would refit h₀ to
cancel the heat it makes.)
"""
_RIDGE = 1e-6  # relative ridge on the start-state fit: an invisible state stays at its prior


def scaled_battery(
    pack: Pack, resistance: float, hysteresis_m1_v: float, entropic: float, series_ohm: float = 0.0
) -> Pack:
    """The pack with R0, R1 (and the 0RC one) scaled, M1 set, dOCV/dT scaled, R_DC added."""

    def scale(coeffs: tuple[float, ...]) -> tuple[float, ...]:
        c = list(coeffs)  # (5.26) is linear in a1, a3, a4 together
        for k in (0, 2, 3):
            c[k] *= resistance
        return tuple(c)

    p = pack.params
    params = dataclasses.replace(
        p,
        r0_coeffs=scale(p.r0_coeffs),
        r1_coeffs=scale(p.r1_coeffs),
        r_fixed_ohm=p.r_fixed_ohm * resistance,
        hysteresis_m1_v=hysteresis_m1_v,
        r_dc_ohm=p.r_dc_ohm + series_ohm,
    )
    table = dataclasses.replace(
        pack.table, docv_dt_vpk=tuple(entropic * v for v in pack.table.docv_dt_vpk)
    )
    return dataclasses.replace(pack, params=params, table=table)


def start_temperature(t_s: Array, temp: Array, span_s: float = 3.0) -> float:
    """Temperature at the first sample: intercept of a line through the first seconds.

    The pack may heat from the first instant (a flying start); a mean would lag.
    """
    ok = np.flatnonzero(np.isfinite(temp))
    if ok.size == 0:
        return 25.0
    head = ok[t_s[ok] <= t_s[ok[0]] + span_s]
    if head.size < 3:
        return float(temp[ok[0]])
    _, intercept = np.polyfit(t_s[head] - t_s[ok[0]], temp[head], 1)
    return float(intercept)


def _first_voltage_index(voltage: Array, current: Array) -> int:
    """First voltage sample after the precharge ramp (voltage rising with no current)."""
    ok = np.flatnonzero(np.isfinite(voltage))
    k = 0
    while (
        k + 1 < ok.size
        and abs(current[ok[k]]) < 1.0
        and voltage[ok[k + 1]] > 1.01 * voltage[ok[k]]
    ):
        k += 1
    return int(ok[k])


def _true_current(ctx: Context, eff: Effects) -> tuple[Array, Array | None]:
    """The true pack current and its step mean square, the current sensor's calibration undone."""
    log = ctx.log
    gain, offset = eff['current_gain'], eff['current_offset_a']
    logged = ctx.current
    current = (logged - offset) / gain
    if not log.has('current_sq_a2'):
        return current, None
    ripple = np.maximum(ctx.current_sq - logged * logged, 0.0) / (gain * gain)
    return current, current * current + ripple


def _simulate(ctx: Context, pack: Pack, state0: PackState, current, current_ms, *, guess=None,
              temp=None) -> SimResult:  # fmt: skip
    """The pack along the log: its own thermal relaxation (from ``guess``), or at ``temp``."""
    log = ctx.log
    return pack.simulate(
        state0,
        current,
        t_s=log.t_s,
        t_air_c=state0.t_cell_c,
        speed_mps=ctx.speed_for_cooling,
        current_ms_a2=current_ms,
        t_cell_guess_c=guess,
        t_cell_c=temp,
    )


def fit_start_state(
    pack: Pack, sim: SimResult, state0: PackState, residual: Array, use: NDArray[np.bool_]
) -> PackState:
    """Start state that best removes ``residual`` (measured − simulated voltage) on ``use``.

    Bounded linear least squares in (ΔSOC, Δh₀, Δi_RC1,0) on their voltage sensitivities
    along ``sim`` (see the module doc), with SOC in [0, 1] and h₀ in [−1, 1]: a pack charged
    full and rested after it (h₀ = +1) reads a voltage above the full OCV, and a start
    state clipped after an unbounded solve would leave the others fitted to the clipped
    part.
    """
    from scipy.optimize import lsq_linear

    p = pack.params
    dt = np.append(np.diff(sim.t_s), 0.0)
    d = 1e-3
    slope = (pack.ocv(np.minimum(sim.soc + d, 1.0)) - pack.ocv(np.maximum(sim.soc - d, 0.0))) / (
        2 * d
    )
    q_as = p.cell_capacity_ah * 3600.0  # h[k+1] = a h[k] + u (5.23), η = 1
    a_h = np.exp(-np.abs(sim.current_a / p.cells_parallel * p.hysteresis_gamma * dt / q_as))
    carry_h = np.concatenate(([1.0], np.cumprod(a_h)[:-1]))
    _, r1, tau1, _, _ = pack.parameters(sim.t_cell_c, sim.ocv_v)
    carry_rc = np.concatenate(([1.0], np.cumprod(np.exp(-dt / tau1))[:-1]))
    n_s = p.cells_series
    columns = np.column_stack(
        (n_s * slope, n_s * p.hysteresis_m1_v * carry_h, -n_s * r1 * carry_rc)
    )
    ok = use & np.isfinite(residual)
    if ok.sum() < 10:
        return state0
    a, b = columns[ok], residual[ok]
    gram = a.T @ a  # a small ridge: a column of no weight (M1 = 0) stays at zero
    ridge = np.sqrt(_RIDGE * max(float(np.trace(gram)) / 3.0, 1e-12)) * np.eye(3)
    lower = [-state0.soc, -1.0 - state0.h, -np.inf]
    upper = [1.0 - state0.soc, 1.0 - state0.h, np.inf]
    x = lsq_linear(
        np.vstack((a, ridge)), np.concatenate((b, np.zeros(3))), bounds=(lower, upper),
        method='bvls',
    ).x  # fmt: skip
    return PackState(
        soc=float(np.clip(state0.soc + x[0], 0.0, 1.0)),
        i_rc=(state0.i_rc[0] + float(x[2]), state0.i_rc[1]),
        h=float(np.clip(state0.h + x[1], -1.0, 1.0)),
        t_cell_c=state0.t_cell_c,
    )


def _voltage(ctx: Context, eff: Effects, current, current_ms, t0: float, temp) -> SimResult:
    """Voltage chain: start states fitted on the fit part, then simulated.

    The cells at the temperature ``temp`` (the thermal chain's), or with ``None`` at the
    chain's own thermal relaxation.
    """
    log = ctx.log
    pack = scaled_battery(
        ctx.pack,
        eff['battery_resistance'],
        eff['battery_hysteresis'],
        1.0,
        eff['series_resistance_ohm'],
    )
    gain = eff['voltage_gain']
    voltage = log['voltage_v'] / gain  # the true voltage the sensor read
    k = _first_voltage_index(voltage, current)
    state0 = pack.rested_state_for(float(voltage[k]), float(current[k]), t0)
    sim = _simulate(ctx, pack, state0, current, current_ms, temp=temp)
    state0 = fit_start_state(pack, sim, state0, voltage - sim.voltage_v, ctx.fit)
    guess = sim.t_cell_c if temp is None else None
    return _simulate(ctx, pack, state0, current, current_ms, guess=guess, temp=temp)


def _thermal(
    ctx: Context, eff: Effects, start: tuple[float, float], t0: float, guess
) -> SimResult:
    """Thermal chain: cell resistance, hysteresis M1 and entropic heat from ``start`` (SOC, h₀)."""
    pack = scaled_battery(
        ctx.pack,
        eff['battery_resistance'],
        eff['battery_hysteresis'],
        eff['battery_entropic_heat'],
    )
    soc, h0 = start
    state0 = pack.initial_state(soc=soc, t_cell_c=t0, h=h0)
    return _simulate(ctx, pack, state0, *_true_current(ctx, eff), guess=guess)


def _nominal(ctx: Context, eff: Effects) -> dict[str, float]:
    """The effects the battery chains read: ``eff``'s, nominal where absent."""
    nominal = {
        'battery_resistance': 1.0,
        'battery_hysteresis': ctx.pack.params.hysteresis_m1_v,
        'series_resistance_ohm': 0.0,
        'voltage_gain': 1.0,
        'current_gain': 1.0,
        'current_offset_a': 0.0,
        'battery_entropic_heat': 1.0,
    }
    return nominal | {k: float(v) for k, v in eff.items() if k in nominal}


def _chains(ctx: Context, eff: Effects) -> tuple[Array, Array]:
    """Thermal chain ``t_cell_c`` and voltage chain ``voltage_v``, remembered.

    Each chain is remembered under the effects it reads (:data:`THERMAL_CAUSES` and the
    start state; :data:`VOLTAGE_CAUSES` and the cell temperature), so fitting a voltage-only
    cause never re-runs the thermal chain. The voltage chain's cells are at the thermal
    chain's temperature without the entropic scale (a voltage-only cause heats no cell;
    the entropic heat touches the temperature only). The thermal relaxation starts from
    the nominal model's temperature (fewer rounds; a start that depended on which trial
    came before would make the objective of a fit noisy at the relaxation's tolerance).

    The thermal chain's start SOC and h₀ are those of the accepted model's voltage chain
    with ``eff``'s current-sensor calibration (:data:`SHARED_CAUSES`): a current offset
    that biased the accepted model's start state — h₀ decays over a minute of racing, and
    ``i M1 h`` heats the cells — takes that bias away from the temperature too (a written
    +4 A on Assen: held-out temperature RMSE 0.154 → 0.088 K, the null log's, where it
    was named hysteresis + entropic heat), while a voltage-only cause moves no temperature.
    """
    eff = _nominal(ctx, eff)
    current, current_ms = _true_current(ctx, eff)
    t0 = start_temperature(ctx.log.t_s, ctx.temperature)
    ref = reference_start(ctx, {**ctx.committed, **{k: eff[k] for k in SHARED_CAUSES}})

    def thermal(e: Effects, start: tuple[float, float]) -> Array:
        def run() -> Array:
            guess = None if e == nominal else thermal(nominal, ctx.reference_start())
            return _thermal(ctx, e, start, t0, guess).t_cell_c

        return ctx.remembered(('battery-thermal', *(e[k] for k in THERMAL_CAUSES), start), run)

    nominal = _nominal(ctx, {})
    cells = {**eff, 'battery_entropic_heat': 1.0}

    def voltage() -> Array:
        return _voltage(ctx, eff, current, current_ms, t0, thermal(cells, ref)).voltage_v

    key = ('battery-voltage', *(eff[k] for k in VOLTAGE_CAUSES), ref)
    return thermal(eff, ref), ctx.remembered(key, voltage)


def reference_start(ctx: Context, committed: Effects) -> tuple[float, float]:
    """Start SOC and hysteresis state ``h₀`` of the voltage chain of the ``committed`` effects.

    That chain at its own thermal relaxation, nominal where an effect is absent (the
    thermal chain starts from this state).
    """
    eff = _nominal(ctx, committed)
    current, current_ms = _true_current(ctx, eff)
    t0 = start_temperature(ctx.log.t_s, ctx.temperature)

    def start() -> tuple[float, float]:
        sim = _voltage(ctx, eff, current, current_ms, t0, None)
        return float(sim.soc[0]), float(sim.h[0])

    return ctx.remembered(('battery-reference', *(eff[k] for k in VOLTAGE_CAUSES)), start)


def battery_predictions(ctx: Context, eff: Effects) -> dict[str, Prediction]:
    """``pack_voltage`` and ``cell_temperature`` (see the module doc)."""
    log = ctx.log
    if not log.has('voltage_v'):
        raise DataError(f'{log.source}: voltage_v has no finite sample')
    temp = ctx.temperature
    t_cell, volts = _chains(ctx, eff)
    early = np.isfinite(temp) & (log.t_s <= log.t_s[0] + _T0_WINDOW_S)
    offset = float(np.mean(temp[early] - t_cell[early])) if early.sum() > 2 else 0.0
    return {
        'pack_voltage': Prediction(
            measured=log['voltage_v'], predicted=eff['voltage_gain'] * volts
        ),
        'cell_temperature': Prediction(measured=temp, predicted=t_cell + offset),
    }
