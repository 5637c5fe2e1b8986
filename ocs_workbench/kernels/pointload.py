"""Gauss–Newton on (P, a[, β]) for one point load, row by row on the Green's-function cubics.

The compiled twin of the vectorised numpy iteration (kept as the reference in
tests/test_kernels.py): the same arithmetic per row, with G and dG/da evaluated in registers
rather than as (rows, lasers) temporaries, and one pass over the rows for all iterations.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .tables import element_of


@njit(cache=True, nogil=True, inline="always")
def _green_and_slope(coef, nodes, inv_h, a, g, dg):
    """G(x_L, a) and dG/da into ``g``, ``dg`` (L,) from the cubic coefficients (n_el, 4, L)."""
    e = element_of(nodes, a)
    s = (a - nodes[e]) * inv_h[e]
    for j in range(g.shape[0]):
        c0, c1, c2, c3 = coef[e, 0, j], coef[e, 1, j], coef[e, 2, j], coef[e, 3, j]
        g[j] = ((c3 * s + c2) * s + c1) * s + c0
        dg[j] = ((c2 * 2 + c3 * (3 * s)) * s + c1) * inv_h[e]


#: public name of the per-point evaluation, for the other kernels (:mod:`.roll`)
green_and_slope_at = _green_and_slope


@njit(cache=True, nogil=True, inline="always")
def _centre(x):
    mean = 0.0
    for j in range(x.shape[0]):
        mean += x[j]
    mean /= x.shape[0]
    for j in range(x.shape[0]):
        x[j] -= mean


@njit(cache=True, nogil=True, inline="always")
def _gn_sums(vr, g, dg, p):
    """gᵀg, gᵀdg, dgᵀdg, gᵀr, dgᵀr with r = vr − p·g, over the lasers in order."""
    gg = gd = dd = gr = dr = 0.0
    for j in range(vr.shape[0]):
        r = vr[j] - p * g[j]
        gg += g[j] * g[j]
        gd += g[j] * dg[j]
        dd += dg[j] * dg[j]
        gr += g[j] * r
        dr += dg[j] * r
    return gg, gd, dd, gr, dr


@njit(cache=True, nogil=True, inline="always")
def _gn_update(gg, gd, dd, gr, dr, a, p, h, a_lo, a_hi):
    """One step from the sums: normal equations of J = [g, P·dg],
    [[gg, P gd], [P gd, P² dd]] [dP, da] = [gr, P dr]; P ≥ 0, |da| ≤ h, a in [a_lo, a_hi].
    Returns (a, p, the step in a)."""
    det = gg * dd - gd * gd
    if not det > 1e-30 * gg * dd:
        det = np.inf
    dp = (dd * gr - gd * dr) / det
    da = (gg * dr - gd * gr) / (det * p) if p > 0 else 0.0
    if np.isnan(da):
        da = 0.0
    p = max(p + dp, 0.0) if not np.isnan(p + dp) else p + dp
    a_new = min(max(a + min(max(da, -h), h), a_lo), a_hi)
    return a_new, p, a_new - a


@njit(cache=True, nogil=True)
def gauss_newton_rows(v, coef, nodes, inv_h, a0, p0, with_offset, h, a_lo, a_hi, n_iter):
    """Gauss–Newton on (P, a[, β]) from a start, per row; steps in a limited to ±h.

    Parameters
    ----------
    v : ndarray, shape (m, L)
        Static-equivalent deflection at the rows' valid lasers, m; finite.
    coef : ndarray, shape (n_elements, 4, L)
        The Green's function as a cubic in the element coordinate, those lasers' columns.
    nodes, inv_h : ndarray, shapes (n_elements + 1,), (n_elements,)
        Element edges (m) and inverse lengths (1/m).
    a0, p0 : ndarray, shape (m,)
        Start: position (m) and force (N).
    with_offset : bool
        The heave offset β is eliminated by centring (variable projection).

    Returns
    -------
    a, p, step : ndarray, shape (m,)
        Position (m), force (N) and |last step in a| (m).
    g : ndarray, shape (m, L)
        G at the final a to first order in the last step (centred with the offset); zeros when
        ``n_iter`` is 0.
    """
    m, n_l = v.shape
    a_out = np.empty(m)
    p_out = np.empty(m)
    step_out = np.zeros(m)
    g_out = np.zeros((m, n_l))
    g, dg, vr = np.empty(n_l), np.empty(n_l), np.empty(n_l)
    g2, dg2, vr2 = np.empty(n_l), np.empty(n_l), np.empty(n_l)
    for i in range(0, m, 2):  # two rows at a time: their (dependent) steps overlap in the CPU
        two = i + 1 < m
        k = i + 1 if two else i  # (an odd last row is solved twice, the second time discarded)
        for j in range(n_l):
            vr[j] = v[i, j]
            vr2[j] = v[k, j]
        if with_offset:
            _centre(vr)
            _centre(vr2)
        a, p, step = a0[i], p0[i], 0.0
        b, q, step2 = a0[k], p0[k], 0.0
        for _ in range(n_iter):
            _green_and_slope(coef, nodes, inv_h, a, g, dg)
            _green_and_slope(coef, nodes, inv_h, b, g2, dg2)
            if with_offset:
                _centre(g)
                _centre(dg)
                _centre(g2)
                _centre(dg2)
            s1 = _gn_sums(vr, g, dg, p)
            s2 = _gn_sums(vr2, g2, dg2, q)
            a, p, step = _gn_update(s1[0], s1[1], s1[2], s1[3], s1[4], a, p, h, a_lo, a_hi)
            b, q, step2 = _gn_update(s2[0], s2[1], s2[2], s2[3], s2[4], b, q, h, a_lo, a_hi)
        a_out[i], p_out[i], step_out[i] = a, p, abs(step)
        if two:
            a_out[k], p_out[k], step_out[k] = b, q, abs(step2)
        if n_iter > 0:
            for j in range(n_l):
                g_out[i, j] = g[j] + step * dg[j]
                if two:
                    g_out[k, j] = g2[j] + step2 * dg2[j]
    return a_out, p_out, step_out, g_out


@njit(cache=True, nogil=True)
def grid_start_rows(v, g_grid, gg, grid, with_offset):
    """Best position on a grid per row with P eliminated in closed form (P >= 0), and its P.

    Parameters
    ----------
    v : ndarray, shape (m, L)
        Deflection at the valid lasers, m.
    g_grid : ndarray, shape (k, L)
        G at the grid positions for those lasers (centred over the lasers when ``with_offset``).
    gg : ndarray, shape (k,)
        Σ g_grid² per grid position.
    grid : ndarray, shape (k,)
        The positions, m.

    Returns
    -------
    a, p : ndarray, shape (m,)
        The first grid position of least misfit ‖v − P·g‖² (v centred with the offset) and P there.
    """
    m, n_l = v.shape
    n_k = grid.shape[0]
    a_out = np.empty(m)
    p_out = np.empty(m)
    vr = np.empty(n_l)
    g_t = np.ascontiguousarray(g_grid.T)  # (L, k): the grid positions innermost, in SIMD lanes
    gv = np.empty(n_k)
    f = np.empty(n_k)
    for i in range(m):
        for j in range(n_l):
            vr[j] = v[i, j]
        if with_offset:
            _centre(vr)
        vv = 0.0
        for j in range(n_l):
            vv += vr[j] * vr[j]
        for k in range(n_k):  # Σ_j vr_j·g_kj in the order of j for every k (as one k at a time)
            gv[k] = 0.0
        for j in range(n_l):
            for k in range(n_k):
                gv[k] += vr[j] * g_t[j, k]
        for k in range(n_k):
            gv[k] = max(gv[k], 0.0)  # the wire only pushes: P >= 0
            f[k] = vv - gv[k] * gv[k] / gg[k]
        best = np.inf
        kb = 0
        for k in range(n_k):  # the first least misfit
            if f[k] < best:
                best, kb = f[k], k
        pb = gv[kb] / gg[kb] if best < np.inf else 0.0
        a_out[i] = grid[kb]
        p_out[i] = pb
    return a_out, p_out


@njit(cache=True, nogil=True)
def green_and_slope_rows(coef, nodes, inv_h, a):
    """G and dG/da at the positions ``a`` (n,), each shape (n, L), from the cubics (n_el, 4, L)."""
    n = a.shape[0]
    n_l = coef.shape[2]
    g = np.empty((n, n_l))
    dg = np.empty((n, n_l))
    for i in range(n):
        _green_and_slope(coef, nodes, inv_h, a[i], g[i], dg[i])
    return g, dg


@njit(cache=True, nogil=True, inline="always")
def _final_row(v, g, with_offset, vc, gc):
    """(P, β, RMS misfit) of one row: ``v``, ``g`` (L,) the deflection and G; ``vc``, ``gc`` scratch."""
    n_l = v.shape[0]
    for j in range(n_l):
        vc[j] = v[j]
        gc[j] = g[j]
    if with_offset:
        _centre(vc)
        _centre(gc)
    gv = gg = vv = 0.0
    for j in range(n_l):
        gv += gc[j] * vc[j]
        gg += gc[j] * gc[j]
        vv += vc[j] * vc[j]
    gv = max(gv, 0.0)
    p = gv / gg
    off = 0.0
    if with_offset:
        s = 0.0
        for j in range(n_l):
            s += v[j] - p * g[j]
        off = s / n_l
    return p, off, np.sqrt(max(vv - gv * p, 0.0) / n_l)


@njit(cache=True, nogil=True)
def final_fit_rows(v, g, with_offset):
    """P, offset β and RMS misfit per row for G ``g`` (m, L) at the fitted positions.

    P = max(gᵀv, 0)/gᵀg (both centred over the lasers with the offset), β = mean(v − P·g), and
    the RMS misfit √(max(vᵀv − P·gᵀv, 0)/L) (centred), as the numpy reference computes them.
    """
    m, n_l = v.shape
    p_out = np.empty(m)
    off_out = np.zeros(m)
    res_out = np.empty(m)
    vc = np.empty(n_l)
    gc = np.empty(n_l)
    for i in range(m):
        p_out[i], off_out[i], res_out[i] = _final_row(v[i], g[i], with_offset, vc, gc)
    return p_out, off_out, res_out


@njit(cache=True, nogil=True)
def final_fit_at(v, coef, nodes, inv_h, a, with_offset):
    """:func:`final_fit_rows` with G at the positions ``a`` (m,) evaluated per row from the
    cubics ``coef`` (n_el, 4, L) of the rows' lasers (by Horner from the top, as
    :func:`~ocs_workbench.kernels.tables.horner_rows`) instead of an (m, L) input."""
    m, n_l = v.shape
    n_c = coef.shape[1]
    p_out = np.empty(m)
    off_out = np.zeros(m)
    res_out = np.empty(m)
    vc = np.empty(n_l)
    gc = np.empty(n_l)
    g = np.empty(n_l)
    for i in range(m):
        e = element_of(nodes, a[i])
        s = (a[i] - nodes[e]) * inv_h[e]
        for j in range(n_l):
            acc = coef[e, n_c - 1, j]
            for d in range(n_c - 2, -1, -1):
                acc = acc * s + coef[e, d, j]
            g[j] = acc
        p_out[i], off_out[i], res_out[i] = _final_row(v[i], g, with_offset, vc, gc)
    return p_out, off_out, res_out
