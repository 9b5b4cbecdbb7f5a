"""Residual statistics of the diagnosis: correlation length, RMSE and where it lives."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from motorace.diagnosis.prediction import Prediction

__all__ = ['channel_stats', 'correlation_length']

Array = NDArray[np.float64]


def correlation_length(residual: Array) -> float:
    """Samples over which a residual stays correlated: ``2 ×`` the lag where its ACF < 1/e."""
    r = residual[np.isfinite(residual)]
    if r.size < 8:
        return 1.0
    r = r - r.mean()
    spec = np.fft.rfft(r, 2 * r.size)
    acf = np.fft.irfft(spec * np.conj(spec))[: r.size]
    if acf[0] <= 0.0:
        return 1.0
    below = np.flatnonzero(acf / acf[0] < np.exp(-1.0))
    return float(max(1, 2 * (below[0] if below.size else r.size)))


def _binned_rms(x: Array, r: Array, edges: Array) -> tuple[list[float | None], list[float]]:
    """RMS of ``r`` in the bins of ``x`` between ``edges``, and the worst bin's span."""
    parts = edges.size - 1
    part = np.clip(np.searchsorted(edges, x, side='right') - 1, 0, parts - 1)
    sums = np.bincount(part, r * r, minlength=parts)
    counts = np.bincount(part, minlength=parts)
    rms = np.sqrt(np.divide(sums, counts, out=np.full(parts, np.nan), where=counts > 0))
    worst = int(np.nanargmax(rms))
    return (
        [None if not np.isfinite(v) else round(float(v), 6) for v in rms],
        [round(float(edges[worst]), 1), round(float(edges[worst + 1]), 1)],
    )


def channel_stats(
    pred: Prediction,
    t_s: Array,
    parts: int = 10,
    *,
    lap_m: Array | None = None,
    lap_length_m: float = 0.0,
) -> dict[str, Any]:
    """RMSE, bias, samples, and where the residual lives.

    Per tenth of the log (``rmse_by_tenth``, ``worst_span_s``) and, with the position along
    the course ``lap_m``, per twentieth of the lap over all laps (``rmse_by_lap_twentieth``,
    ``worst_lap_span_m``: a corner or a straight the model gets wrong every lap).
    """
    mask = pred.mask
    r = pred.residual[mask]
    if r.size == 0:
        return {'rmse': None, 'bias': None, 'samples': 0}
    by_tenth, worst_s = _binned_rms(t_s[mask], r, np.linspace(t_s[0], t_s[-1], parts + 1))
    out: dict[str, Any] = {
        'rmse': float(np.sqrt(np.mean(r * r))),
        'bias': float(np.mean(r)),
        'samples': int(r.size),
        'rmse_by_tenth': by_tenth,
        'worst_span_s': worst_s,
    }
    if lap_m is not None and lap_length_m > 0.0:
        edges = np.linspace(0.0, lap_length_m, 21)
        out['rmse_by_lap_twentieth'], out['worst_lap_span_m'] = _binned_rms(lap_m[mask], r, edges)
    return out
