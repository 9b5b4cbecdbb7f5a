"""The numba kernels (imported by :func:`motorace.model.kernels.compiled` only).

Each is the line-for-line twin of its reference in :mod:`motorace.model.lapsim` or
:mod:`motorace.model.battery`: same operations in the same order, no fast-math. Arguments
are packed so a kernel has one type signature (one compile): the lap tables as a tuple of
1-D arrays, their scalars as one array, the course as rows of one 2-D array.

Lap tables ``lut`` (:attr:`motorace.model.laptables.LapTables.arrays`): ``ay_max, x_min,
x_max, frr, f_coast, f_gain, f_offset, f_min, t_max_fast, t_max_full, vdc``; scalars ``sc``:
``1/Δv, k_max, n_θ, m, m_eq, m g, θ scale, V_dc,0, 1/ΔV_dc, n_Vdc``. Course rows ``cr``:
``ds (padded), κ, sin θ, headwind, ½ρC_DA, v_cap, torque cap, braking utilisation``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_jit = numba.njit(cache=True, nogil=True, error_model='python')


@_jit
def _grip(ay_max, table, sc, k, wv, ay):
    """GGV force of ``table`` (x_max or x_min) at speed cell ``k`` + ``wv`` and |a_y| ``ay``.

    The tables' θ = asin(a_y / a_y,max) grid, bilinear; 0 at or beyond the lateral limit.
    """
    nt = int(sc[2])
    r = ay / (ay_max[k] + (ay_max[k + 1] - ay_max[k]) * wv)
    if r >= 1.0:
        return 0.0
    th = math.asin(r) * sc[6]
    j = min(int(th), nt - 2)
    wt = th - j
    p = k * nt + j
    lo_v = table[p] + (table[p + 1] - table[p]) * wt
    p += nt
    hi_v = table[p] + (table[p + 1] - table[p]) * wt
    return lo_v + (hi_v - lo_v) * wv


@_jit
def backward(lut, sc, cr, v_end):
    """Braking envelope (6.11–6.14), the twin of ``lapsim._backward``."""
    ay_max, x_min, frr = lut[0], lut[1], lut[3]
    inv_dv, kmax, m, mg = sc[0], int(sc[1]), sc[3], sc[5]
    ds, kap, grad, wind, kd, scale = cr[0], cr[1], cr[2], cr[3], cr[4], cr[7]
    n = cr.shape[1]
    vb = cr[5].copy()
    vb[n - 1] = min(vb[n - 1], v_end)
    for i in range(n - 2, -1, -1):
        v = vb[i + 1]
        x = v * inv_dv
        k = min(int(x), kmax)
        wv = x - k
        xb = _grip(ay_max, x_min, sc, k, wv, v * v * abs(kap[i])) * scale[i]
        air = v + wind[i]
        resist = kd[i] * air * abs(air) + frr[k] + (frr[k + 1] - frr[k]) * wv + mg * grad[i]
        v2 = v * v - 2.0 * ds[i] * (xb - resist) / m
        vi = math.sqrt(v2) if v2 > 0.0 else 0.0
        if vi < vb[i]:
            vb[i] = vi
    return vb


@_jit
def _drive_force(lut, sc, cr, i, k, wv, v, vdc):
    """Step ``i``: the GGV traction force, whether the torque cap binds, the motor force."""
    ay_max, x_max, coast, gain, offset = lut[0], lut[2], lut[4], lut[5], lut[6]
    t_fast, t_full = lut[8], lut[9]
    xt = _grip(ay_max, x_max, sc, k, wv, v * v * abs(cr[1, i]))
    if vdc.size == 0:
        tm = t_fast[k] + (t_fast[k + 1] - t_fast[k]) * wv
    else:
        n_vdc = int(sc[9])
        y = min(max((vdc[i] - sc[7]) * sc[8], 0.0), n_vdc - 1.000001)
        q = int(y)
        wq = y - q
        p = k * n_vdc + q
        lo_t = t_full[p] + (t_full[p + 1] - t_full[p]) * wq
        p += n_vdc
        hi_t = t_full[p] + (t_full[p + 1] - t_full[p]) * wq
        tm = lo_t + (hi_t - lo_t) * wv
    capped = cr[6, i] < tm
    if capped:
        tm = cr[6, i]
    if tm > 0.0:
        fm = (
            (gain[k] + (gain[k + 1] - gain[k]) * wv) * tm
            + offset[k]
            + (offset[k + 1] - offset[k]) * wv
        )
    else:
        fm = coast[k] + (coast[k + 1] - coast[k]) * wv
    return xt, capped, fm


@_jit
def forward(lut, sc, cr, vb, vdc, start, codes):
    """Traction pass (6.15–6.19), the twin of ``lapsim._forward``.

    ``start`` = (v0, first unpowered point, penalty speed, stalled speed); ``codes`` = the
    labels PART, COAST, REGEN, BRAKING, STALLED, MOTOR, TORQUE_LIMIT, TYRE; ``vdc`` empty:
    fast mode.
    """
    v0, stop, penalty_speed, min_speed = start
    part, coast_l, regen, braking, stalled, motor, torque_l, tyre = (
        codes[0],
        codes[1],
        codes[2],
        codes[3],
        codes[4],
        codes[5],
        codes[6],
        codes[7],
    )
    frr, coast, fmin = lut[3], lut[4], lut[7]
    inv_dv, kmax, m_eq, mg = sc[0], int(sc[1]), sc[4], sc[5]
    ds, grad, wind, kd, vcap = cr[0], cr[2], cr[3], cr[4], cr[5]
    n = cr.shape[1]
    vf = np.zeros(n)
    force = np.zeros(n)
    label = np.full(n, part, dtype=np.int8)
    vf[0] = min(v0, vb[0])
    for i in range(n - 1):
        v = vf[i]
        x = v * inv_dv
        k = min(int(x), kmax)
        wv = x - k
        air = v + wind[i]
        resist = kd[i] * air * abs(air) + frr[k] + (frr[k + 1] - frr[k]) * wv + mg * grad[i]
        powered = i < stop
        if powered:
            xt, capped, fm = _drive_force(lut, sc, cr, i, k, wv, v, vdc)
            lab = torque_l if capped else motor
            if v >= vcap[i] * (1.0 - 1e-9) and xt < resist:
                xt = resist  # steady cornering at the thesis' lateral limit holds the speed
            if xt < fm:
                fm, lab = xt, tyre
            f_low = fmin[k] + (fmin[k + 1] - fmin[k]) * wv
        else:
            fm = coast[k] + (coast[k + 1] - coast[k]) * wv
            f_low, lab = fm, coast_l
        v2 = v * v + 2.0 * ds[i] * (fm - resist) / m_eq
        vn = math.sqrt(v2) if v2 > 0.0 else 0.0
        if vn > vb[i + 1]:
            vn = vb[i + 1]
            need = m_eq * (vn * vn - v * v) / (2.0 * ds[i]) + resist
            if need >= 0.0:
                fm, lab = need, (part if powered else coast_l)
            elif need >= f_low:
                fm, lab = need, (regen if powered else coast_l)
            else:
                fm, lab = f_low, (braking if powered else coast_l)
        floor = min_speed if powered else penalty_speed
        if vn < floor:
            vn = min(floor, vb[i + 1])
            lab = stalled if powered else coast_l
        vf[i + 1] = vn
        force[i] = fm
        label[i] = lab
    force[n - 1], label[n - 1] = force[n - 2], label[n - 2]
    return vf, force, label


@_jit
def ltv_scan(a, u, x0):
    """``x[k+1] = a[k] x[k] + u[k]``, x[0 … n]: the scan that ``battery.ltv_filter`` closes."""
    n = a.size
    out = np.empty(n + 1)
    out[0] = x0
    x = x0
    for k in range(n):
        x = a[k] * x + u[k]
        out[k + 1] = x
    return out
