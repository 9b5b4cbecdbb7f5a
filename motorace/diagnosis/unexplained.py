"""What the selected model leaves unexplained, where it lives, and what would explain it.

For every channel whose held-out residual stays well above its noise floor (RMSE over the
white-noise σ of the baseline residual, above :data:`FLOOR_RATIO` — the largest ratio the
channel shows on null virtual-bike logs, with margin):

``where``
    the worst tenth of the log, the worst twentieth of the lap (with a track), and the
    operating region: the residual's RMS in quintiles of pack current, road speed, cell
    temperature and charge drawn, the worst quintile and its ratio to the whole.
``correlations``
    Pearson correlation of the held-out residual with each regressor of :func:`regressors`
    (current, current², speed², temperature, charge drawn, lateral acceleration, the rates
    of current and speed; a channel's own measurement is left out: the cell temperature for
    the cell temperature, the speed's rate for the road acceleration).
``best_cause``
    the catalogue cause touching the channel that, fitted on this channel on top of the
    selected model, explains most of its held-out residual, with the channels it
    contradicts (whose held-out RMSE it worsens) and by how much it moves them, in words.
``extension``
    a sparse regression of the residual on the regressors (forward selection on the fit part,
    at most :data:`MAX_TERMS` terms, each cutting the fit-part residual by ≥ 5 %), scored on
    the held-out part like a cause (gain on the channel and ΔBIC with one parameter per
    term): the "extend the model" step when no named cause fits, named by its regressors.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from motorace.diagnosis.causes import Cause
from motorace.diagnosis.channels import CHANNELS, Prediction, _bridged, _smooth_derivative
from motorace.diagnosis.stats import channel_stats, correlation_length

if TYPE_CHECKING:
    from motorace.diagnosis.select import CandidateFit, _Problem, _ScoreOptions

__all__ = ['FLOOR_RATIO', 'MAX_TERMS', 'Explainer', 'regressors']

Array = NDArray[np.float64]
MAX_TERMS = 3
FLOOR_RATIO: dict[str, float] = {
    # null virtual-bike logs (Assen, Mugello, Sachsenring, 4 seeds): at most 1.1 on the
    # battery, IMU and apex channels, 1.5 on the motor speed (GPS latency jitter) and 4.4
    # on the road acceleration (its 1.5 s filter hides the white noise the σ is read from)
    'pack_voltage': 2.5,
    'cell_temperature': 2.5,
    'acceleration': 8.0,
    'motor_speed': 3.0,
    'lateral_acceleration': 2.5,
    'apex_lateral': 2.5,
    'motor_torque': 3.0,
    'motor_ud': 3.0,
    'motor_uq': 3.0,
}
"""Held-out RMSE over the white-noise σ above which a channel is reported unexplained."""
_CONTRADICTS_PCT = 5.0  # a cause contradicts a channel whose held-out RMSE it worsens this much
_TERM_GAIN = 0.05
_OWN = {'cell_temperature': ('temperature_c',), 'acceleration': ('speed_rate_mps2',)}
"""Regressors that are the channel's own measurement (circular) and never explain it."""


def regressors(ctx: Any) -> dict[str, Array]:
    """The candidate regressors on the log grid (those the log has), by name with unit."""
    log = ctx.log
    out: dict[str, Array] = {}
    dt = log.dt_s
    if log.has('current_a'):
        i = ctx.current
        out['current_a'] = i
        out['current²_a2'] = i * i
        out['current_rate_aps'] = _smooth_derivative(i, dt, 1.0)
        out['charge_ah'] = np.concatenate(([0.0], np.cumsum(i[:-1] * np.diff(log.t_s)))) / 3600.0
    speed = None
    if log.has('motor_speed_rad_s'):
        speed = ctx.wheel_speed
    elif log.has('gps_speed_mps'):
        speed = _bridged(log['gps_speed_mps'])
    if speed is not None:
        out['speed²_m2ps2'] = speed * speed
        out['speed_rate_mps2'] = _smooth_derivative(speed, dt, 1.0)
    if log.has('temperature_c'):
        out['temperature_c'] = _bridged(log['temperature_c'])
    if log.has('imu_ay_mps2'):
        out['lateral_accel_mps2'] = _bridged(log['imu_ay_mps2'])
    return out


def _region(res: Array, x: Array, ok: NDArray[np.bool_]) -> dict[str, Any] | None:
    """RMS of the residual in quintiles of ``x``: the worst quintile and its ratio."""
    m = ok & np.isfinite(x)
    if m.sum() < 25:
        return None
    edges = np.unique(np.quantile(x[m], np.linspace(0.0, 1.0, 6)))
    if edges.size < 3:
        return None
    part = np.clip(np.searchsorted(edges, x[m], side='right') - 1, 0, edges.size - 2)
    r = res[m]
    rms = np.array([np.sqrt(np.mean(r[part == b] ** 2)) if np.any(part == b) else 0.0
                    for b in range(edges.size - 1)])  # fmt: skip
    worst = int(np.argmax(rms))
    whole = float(np.sqrt(np.mean(r * r)))
    return {
        'worst': [round(float(edges[worst]), 3), round(float(edges[worst + 1]), 3)],
        'ratio_to_all': round(float(rms[worst] / whole), 2) if whole > 0 else None,
    }


class Explainer:
    """Reports the unexplained channels of a selected model (see the module doc).

    Parameters
    ----------
    problem
        The diagnosis' split, masks and noise.
    causes
        Every cause the log supports (the best-cause search looks at all of them).
    opts
        The significance settings of the diagnosis.
    fit, score
        The diagnosis' own fit of one cause on one channel on top of given effects (its
        value), and its held-out scoring of a trial against a base.
    """

    def __init__(
        self,
        problem: _Problem,
        causes: Sequence[Cause],
        opts: _ScoreOptions,
        *,
        fit: Callable[[Mapping[str, float], Cause, str], float],
        score: Callable[[Mapping[str, float], Mapping[str, float], Cause], CandidateFit],
    ) -> None:
        self.problem = problem
        self.causes = causes
        self.opts = opts
        self.fit = fit
        self.score = score
        self.regs = regressors(problem.ctx)

    def report(
        self,
        current: Mapping[str, float],
        after: Mapping[str, Prediction],
        last_round: Sequence[CandidateFit],
    ) -> list[dict[str, Any]]:
        """One entry per unexplained channel, worst first."""
        out = []
        for k, pred in after.items():
            entry = self._channel(k, pred, current)
            if entry is not None:
                out.append(entry)
        return sorted(out, key=lambda e: -e['ratio_to_noise'])

    def _channel(
        self, k: str, pred: Prediction, current: Mapping[str, float]
    ) -> dict[str, Any] | None:
        p = self.problem
        if k not in p.masks:
            return None
        res = pred.residual
        held = p.held & p.masks[k] & pred.mask
        if held.sum() < 10:
            return None
        rmse = float(np.sqrt(np.mean(res[held] ** 2)))
        sigma = float(np.sqrt(max(p.noise.get(k, 0.0), 1e-18)))
        ratio = rmse / sigma
        if ratio <= FLOOR_RATIO.get(k, 3.0):
            return None
        unit = CHANNELS[k].unit
        entry: dict[str, Any] = {
            'channel': k,
            'unit': unit,
            'heldout_rmse': round(rmse, 6),
            'heldout_bias': round(float(np.mean(res[held])), 6),
            'noise_sigma': round(sigma, 6),
            'ratio_to_noise': round(ratio, 2),
            'where': self._where(res, pred.mask),
            'correlations': self._correlations(res, held, _OWN.get(k, ())),
        }
        entry['best_cause'] = self._best_cause(k, current)
        entry['extension'] = self._extension(k, res, pred.mask)
        return entry

    def _where(self, res: Array, mask: NDArray[np.bool_]) -> dict[str, Any]:
        ctx = self.problem.ctx
        lap_m = ctx.lap_position
        length = 0.0 if ctx.track is None or lap_m is None else float(ctx.track.length_m)
        stats = channel_stats(
            Prediction(measured=res, predicted=np.zeros(res.size)), ctx.log.t_s, lap_m=lap_m,
            lap_length_m=length,
        )  # fmt: skip
        out: dict[str, Any] = {'worst_span_s': stats.get('worst_span_s')}
        if 'worst_lap_span_m' in stats:
            out['worst_lap_span_m'] = stats['worst_lap_span_m']
        ok = mask & np.isfinite(res)
        for name in ('current_a', 'speed²_m2ps2', 'temperature_c', 'charge_ah'):
            if name in self.regs:
                x = np.sqrt(self.regs[name]) if name.startswith('speed') else self.regs[name]
                label = 'speed_mps' if name.startswith('speed') else name
                region = _region(res, x, ok)
                if region is not None:
                    out[label] = region
        return out

    def _correlations(
        self, res: Array, held: NDArray[np.bool_], own: tuple[str, ...]
    ) -> dict[str, float]:
        out = {}
        for name, x in self.regs.items():
            if name in own:
                continue
            m = held & np.isfinite(x)
            if m.sum() < 10 or np.std(x[m]) == 0.0 or np.std(res[m]) == 0.0:
                continue
            out[name] = round(float(np.corrcoef(x[m], res[m])[0, 1]), 3)
        return dict(sorted(out.items(), key=lambda kv: -abs(kv[1])))

    def _best_cause(self, k: str, current: Mapping[str, float]) -> dict[str, Any] | None:
        best = None
        for c in self.causes:
            if k not in c.touches:
                continue
            value = self.fit(current, c, k)
            trial = {**current, c.name: value}
            scored = self.score(current, trial, c)
            before, after = scored.channels.get(k, (np.nan, np.nan))
            if not (np.isfinite(before) and np.isfinite(after)) or before <= 0.0:
                continue
            explains = 100.0 * (1.0 - after / before)
            if best is None or explains > best[0]:
                best = (explains, c, value, scored, trial)
        if best is None or best[0] <= 0.0:
            return None
        explains, c, value, scored, trial = best
        return self._describe(k, c, value, explains, scored, current, trial)

    def _describe(self, k, c, value, explains, scored, current, trial) -> dict[str, Any]:
        p = self.problem
        groups = list(c.groups)
        base = p.predictions(current, groups)
        moved = p.predictions(trial, groups)
        contradicts = []
        for j, (b, a) in scored.channels.items():
            if j == k or not (b > 0.0 and a > b * (1.0 + _CONTRADICTS_PCT / 100.0)):
                continue
            d = moved[j].predicted - base[j].predicted
            m = p.held & np.isfinite(d)
            change = float(np.mean(d[m])) if m.any() else 0.0
            contradicts.append(
                {
                    'channel': j,
                    'unit': CHANNELS[j].unit,
                    'predicted_change': round(change, 4),
                    'rmse_before': round(b, 6),
                    'rmse_after': round(a, 6),
                }
            )
        text = f'{c.name} {value:.4g} {c.unit} would explain {explains:.0f} % of the {k} residual'
        if contradicts:
            worst = max(contradicts, key=lambda e: e['rmse_after'] / e['rmse_before'])
            text += (
                f' but predicts {worst["predicted_change"]:+.3g} {worst["unit"]} of '
                f'{worst["channel"]} that the log does not show (its held-out RMSE '
                f'{worst["rmse_before"]:.3g} -> {worst["rmse_after"]:.3g})'
            )
        return {
            'cause': c.name,
            'kind': c.kind,
            'parameters': {c.name: round(float(value), 6)},
            'explains_pct': round(explains, 1),
            'contradicts': contradicts,
            'text': text,
        }

    def _extension(self, k: str, res: Array, mask: NDArray[np.bool_]) -> dict[str, Any] | None:
        """Sparse regression of the residual on the regressors, held-out tested."""
        p = self.problem
        own = _OWN.get(k, ())
        names = [n for n, x in self.regs.items() if n not in own and np.isfinite(x[mask]).all()]
        if not names:
            return None
        x_all = np.column_stack([self.regs[n] for n in names] + [np.ones(res.size)])
        ok = mask & np.isfinite(res)
        fit, held = ok & p.fit, ok & p.held
        if fit.sum() < 30 or held.sum() < 10:
            return None
        mean = x_all[fit].mean(axis=0)
        centred = x_all - np.where(np.arange(x_all.shape[1]) < len(names), mean, 0.0)
        chosen: list[int] = [len(names)]  # the constant is always in
        sse = float(np.sum(res[fit] ** 2))
        while len(chosen) < MAX_TERMS + 1:
            trials = []
            for j in range(len(names)):
                if j in chosen:
                    continue
                cols = centred[fit][:, [*chosen, j]]
                beta, *_ = np.linalg.lstsq(cols, res[fit], rcond=None)
                trials.append((float(np.sum((res[fit] - cols @ beta) ** 2)), j))
            if not trials:
                break
            best_sse, j = min(trials)
            if best_sse > (1.0 - _TERM_GAIN) * sse:
                break
            chosen.append(j)
            sse = best_sse
        if len(chosen) == 1:
            return None
        beta, *_ = np.linalg.lstsq(centred[fit][:, chosen], res[fit], rcond=None)
        model = centred[:, chosen] @ beta
        before, after = res[held], res[held] - model[held]
        gain = 100.0 * (1.0 - np.sqrt(np.mean(after**2)) / np.sqrt(np.mean(before**2)))
        n_eff = held.sum() / correlation_length(after)
        terms = len(chosen) - 1
        delta = n_eff * float(np.log(np.mean(after**2) / np.mean(before**2))) + (
            terms * np.log(max(n_eff, 2.0))
        )
        coefs = {
            names[j]: float(f'{b:.4g}')
            for j, b in zip(chosen, beta, strict=True)
            if j < len(names)
        }
        return {
            'name': f'{k} extension in ' + ' + '.join(coefs),
            'terms': coefs,
            'centred_on': {names[j]: float(f'{mean[j]:.5g}') for j in chosen if j < len(names)},
            'gain_pct': round(float(gain), 2),
            'delta_bic': round(float(delta), 2),
            'significant': bool(
                gain >= self.opts['min_gain_pct'] and delta < -self.opts['bic_margin']
            ),
        }
