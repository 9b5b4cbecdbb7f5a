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


#: The tyre's coefficients in the order of the array the slip kernel takes (``Tyre`` fields
#: ``lambda_mu_x``, ``lambda_mu_y``, then ``TyreCoefficients`` fields).
TYRE_FIELDS = (
    'lambda_mu_x', 'lambda_mu_y', 'fz0_n', 'p_dx1', 'p_dx2', 'p_dy1', 'p_dy2', 'p_dy3',
    'p_kx1', 'p_kx2', 'p_kx3', 'p_ex1', 'p_ex2', 'p_ex3', 'p_ex4', 'p_cx1',
    'p_ky1', 'p_ky2', 'p_ky3', 'p_ky4', 'p_ky5', 'p_ky6', 'p_ky7',
    'p_ey1', 'p_ey2', 'p_ey3', 'p_ey4', 'p_ey5', 'p_cy1', 'p_cy2',
    'r_bx1', 'r_bx2', 'r_cx1',
)  # fmt: skip
(LMX, LMY, FZ0, PDX1, PDX2, PDY1, PDY2, PDY3, PKX1, PKX2, PKX3, PEX1, PEX2, PEX3, PEX4) = range(15)
(PCX1, PKY1, PKY2, PKY3, PKY4, PKY5, PKY6, PKY7, PEY1, PEY2, PEY3, PEY4, PEY5) = range(15, 28)
(PCY1, PCY2, RBX1, RBX2, RCX1) = range(28, 33)
_HALF_PI = 0.5 * math.pi


@_jit
def _mf(b, c, e, x):
    """Magic Formula argument C·atan(Bx − E(Bx − atan Bx)) (4.1, 4.2)."""
    bx = b * x
    return c * math.atan(bx - e * (bx - math.atan(bx)))


_PEAK, _LATERAL, _LONGITUDINAL = 0, 1, 2  # the functions _excess solves


@_jit
def _excess(kind, x, q):
    """The increasing function whose root :func:`_root` finds, at ``x``.

    ``_PEAK``: ``u − E(u − atan u) − ψ``, q = (E, ψ). ``_LATERAL``: ``Fy0(α) − Fy`` (4.2),
    q = (By, Dy, Ey+, Ey−, camber, C_y, Fy): only Ey depends on the sign of α (at α = 0
    its term vanishes). ``_LONGITUDINAL``: ``Gxα Fx0(κ) − |Fx|`` (4.1 combined) for κ of
    the force's sign s, q = (Bx, Dx, Ex, C_x, α, r_Bx1, r_Bx2, r_Cx1, s, |Fx|).
    """
    if kind == _PEAK:
        return x - q[0] * (x - math.atan(x)) - q[1]
    if kind == _LATERAL:
        ey = q[2] if x >= 0.0 else q[3]
        return q[1] * math.sin(_mf(q[0], q[5], ey, x) + q[4]) - q[6]
    kappa = q[8] * x
    b_xa = q[5] * math.cos(math.atan(q[6] * kappa))
    g_xa = math.cos(q[7] * math.atan(b_xa * q[4]))
    return q[8] * (g_xa * (q[1] * math.sin(_mf(q[0], q[3], q[2], kappa)))) - q[9]


@_jit
def _root(kind, q, lo, hi):
    """Root of the increasing :func:`_excess` on [lo, hi] (Illinois regula falsi).

    Where it does not change sign in the bracket, the nearer end (as the reference's
    bisection, ``tyre.solve_increasing``, returns it); converged to 1e-14 relative.
    """
    f_lo, f_hi = _excess(kind, lo, q), _excess(kind, hi, q)
    if f_lo >= 0.0:
        return lo
    if f_hi < 0.0:
        return hi
    x, side = lo, 0
    for _ in range(200):
        prev = x
        x = hi - f_hi * (hi - lo) / (f_hi - f_lo)
        if not lo < x < hi:
            x = 0.5 * (lo + hi)
        fx = _excess(kind, x, q)
        if fx < 0.0:
            lo, f_lo = x, fx
            if side < 0:
                f_hi *= 0.5
            side = -1
        else:
            hi, f_hi = x, fx
            if side > 0:
                f_lo *= 0.5
            side = 1
        if fx == 0.0 or abs(x - prev) <= 1e-14 * abs(x) or hi - lo <= 1e-15 * abs(x):
            break
    return x


@_jit
def _peak_argument(c, e, target):
    """The u ≥ 0 of C·atan(u − E(u − atan u)) = target, on [0, 1e3] (``tyre``)."""
    psi = math.tan(min(max(target / c, 0.0), _HALF_PI - 1e-6))
    return _root(_PEAK, np.array([e, psi]), 0.0, 1e3)


@_jit
def _x_shape(c, sign, fz):
    """(Bx, Dx, Ex) of the longitudinal curve at load ``fz`` (> 0)."""
    dfz = (fz - c[FZ0]) / c[FZ0]
    dx = c[LMX] * (c[PDX1] + c[PDX2] * dfz) * fz
    kx = fz * (c[PKX1] + c[PKX2] * dfz) * math.exp(c[PKX3] * dfz)
    ex = (c[PEX1] + c[PEX2] * dfz + c[PEX3] * dfz**2) * (1.0 - c[PEX4] * sign)
    return kx / (c[PCX1] * dx), dx, min(ex, 1.0)


@_jit
def _y_shape(c, gamma, fz):
    """(By, Dy, Ey+, Ey−, camber argument) of the lateral curve (4.2) at load ``fz`` (> 0)."""
    dfz = (fz - c[FZ0]) / c[FZ0]
    g2 = gamma**2
    dy = c[LMY] * c[PDY1] * math.exp(c[PDY2] * dfz) / (1.0 + c[PDY3] * g2) * fz
    load = math.atan(fz / ((c[PKY3] + c[PKY4] * g2) * c[FZ0]))
    ky = c[PKY1] * c[FZ0] * math.sin(c[PKY2] * load) / (1.0 + c[PKY5] * g2)
    ey = c[PEY1] + c[PEY2] * g2
    side = c[PEY3] + c[PEY4] * gamma
    kyg = (c[PKY6] + c[PKY7] * dfz) * fz
    camber = _mf(kyg / (c[PCY2] * dy), c[PCY2], c[PEY5], gamma)
    return ky / (c[PCY1] * dy), dy, min(ey + side, 1.0), min(ey - side, 1.0), camber


@_jit
def _alpha_for_force(c, fy, gamma, fz, cap):
    """Side slip on the stable branch of (4.2) giving ``fy`` (``Tyre.alpha_for_force``)."""
    by, dy, ey_pos, ey_neg, camber = _y_shape(c, gamma, fz)
    hi = cap
    if _HALF_PI - camber < c[PCY1] * (_HALF_PI - 1e-3):
        hi = min(_peak_argument(c[PCY1], ey_pos, _HALF_PI - camber) / by, cap)
    q = np.array([by, dy, ey_pos, ey_neg, camber, c[PCY1], fy])
    return _root(_LATERAL, q, -cap, hi)


@_jit
def _kappa_for_combined_force(c, fx, alpha, fz):
    """Slip κ of combined force ``fx`` at side slip α (``Tyre.kappa_for_combined_force``)."""
    signed = -1.0 if fx < 0.0 else 1.0
    bx, dx, ex = _x_shape(c, signed, fz)
    peak = _peak_argument(c[PCX1], ex, _HALF_PI) / bx
    q = np.array([bx, dx, ex, c[PCX1], alpha, c[RBX1], c[RBX2], c[RCX1], signed, abs(fx)])
    return signed * _root(_LONGITUDINAL, q, 0.0, peak)


@_jit
def rear_slip(c, fz, fy, phi, fx, cap):
    """κ of the rear tyre at each point (``ggv.rear_slip`` after the loads; 4.1–4.2)."""
    out = np.zeros(fz.size)
    for i in range(fz.size):
        if fz[i] > 0.0 and fx[i] != 0.0:
            load = max(fz[i], 1e-6)  # as the reference's shapes take it
            alpha = _alpha_for_force(c, fy[i], phi[i], load, cap)
            out[i] = _kappa_for_combined_force(c, fx[i], alpha, load)
    return out
