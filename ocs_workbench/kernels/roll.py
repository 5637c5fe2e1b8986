"""The frame-line fit's normal equations (:func:`ocs_workbench.estimate.roll.line_error`) in one
pass per row, without the (rows, lasers, 4) Jacobian the numpy formulation builds.

The sums run over the lasers in their order, as numpy's einsum does, and the scaling is the
same operations; :func:`load_and_line_rows` runs whole Gauss–Newton steps per row (the Green's
function, these equations and the 4×4 solve in LAPACK's order, :mod:`.linsolve`), equal to the
numpy formulation bit for bit (tests/test_kernels_fit.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .linsolve import solve_small
from .pointload import green_and_slope_at


@njit(cache=True, nogil=True, inline="always")
def normal_row(v, g, dg, p, c0, c1, x, ridge, s, b, d, jtj, rhs):
    """One row of :func:`line_normal_rows`: ``v``, ``g``, ``dg`` (L,), scalars ``p``, ``c0``, ``c1``;
    into ``s`` (4, 4), ``b`` (4,), ``d`` (4,) (``jtj`` (4, 4), ``rhs`` (4,) scratch)."""
    n_l = v.shape[0]
    # JᵀJ's ten distinct sums and Jᵀr, each over the lasers in order (J = [g, p·dg, 1, x]; a
    # product with the column of ones is exact, so it is left out, and JᵀJ is symmetric)
    s00 = s01 = s02 = s03 = s11 = s12 = s13 = s22 = s23 = s33 = 0.0
    r0 = r1 = r2 = r3 = 0.0
    for t in range(n_l):
        j0 = g[t]
        j1 = p * dg[t]
        j3 = x[t]
        r = v[t] - p * g[t] - c0 - c1 * x[t]
        r0 += j0 * r
        r1 += j1 * r
        r2 += r
        r3 += j3 * r
        s00 += j0 * j0
        s01 += j0 * j1
        s02 += j0
        s03 += j0 * j3
        s11 += j1 * j1
        s12 += j1
        s13 += j1 * j3
        s22 += 1.0
        s23 += j3
        s33 += j3 * j3
    jtj[0, 0], jtj[0, 1], jtj[0, 2], jtj[0, 3] = s00, s01, s02, s03
    jtj[1, 1], jtj[1, 2], jtj[1, 3] = s11, s12, s13
    jtj[2, 2], jtj[2, 3], jtj[3, 3] = s22, s23, s33
    rhs[0], rhs[1], rhs[2], rhs[3] = r0, r1, r2, r3
    for k in range(4):
        d[k] = np.sqrt(max(jtj[k, k], 1e-300))
    for k in range(4):
        b[k] = rhs[k] / d[k]
        s[k, k] = jtj[k, k] / (d[k] * d[k]) + ridge
        for j in range(k + 1, 4):
            s[k, j] = jtj[k, j] / (d[k] * d[j])
            s[j, k] = s[k, j]


@njit(cache=True, nogil=True)
def line_normal_rows(v, g, dg, p, c0, c1, x, ridge):
    """Column-scaled normal equations of v ≈ P·G(x, a) + c0 + c1·x in (P, a, c0, c1) per row.

    Parameters
    ----------
    v, g, dg : ndarray, shape (m, L)
        Deflection (m), G(x_L, a) and ∂G/∂a at the rows' contact points.
    p, c0, c1 : ndarray, shape (m,)
    x : ndarray, shape (L,)
    ridge : float
        Added to the scaled system's diagonal.

    Returns
    -------
    s (m, 4, 4), the scaled JᵀJ + ridge·I; b (m, 4) = Jᵀr / d; d (m, 4) the column norms
    (the step is solve(s, b) / d).
    """
    m = v.shape[0]
    s = np.empty((m, 4, 4))
    b = np.empty((m, 4))
    d = np.empty((m, 4))
    jtj = np.empty((4, 4))
    rhs = np.empty(4)
    for i in range(m):
        normal_row(v[i], g[i], dg[i], p[i], c0[i], c1[i], x, ridge, s[i], b[i], d[i], jtj, rhs)
    return s, b, d


@njit(cache=True, nogil=True)
def load_and_line_rows(v, coef, nodes, inv_h, p0, a0, b00, b10, x, ridge, a_lo, a_hi, n_iter):
    """Gauss–Newton steps of one load (P, a) with a line c0 + c1·x under the lasers, row by row:
    G and ∂G/∂a from the cubics (:func:`~.pointload.green_and_slope_rows`), the scaled normal
    equations (:func:`line_normal_rows`), the 4×4 step (:func:`~.linsolve.solve_small`, LAPACK's
    arithmetic), P ≥ 0 and the step in a limited to ±5 cm inside [a_lo, a_hi]; ``n_iter`` steps per row in one pass.

    Parameters
    ----------
    v : ndarray, shape (m, L)
        Deflection, m; finite.
    coef, nodes, inv_h : the Green's table's cubics (n_el, 4, L), edges and inverse lengths.
    p0, a0, b00, b10 : ndarray, shape (m,)
        The start (N, m, m, m/m).
    x : ndarray, shape (L,)

    Returns
    -------
    p, a, c0, c1 : ndarray, shape (m,)
    """
    m, n_l = v.shape
    p_out, a_out, c0_out, c1_out = p0.copy(), a0.copy(), b00.copy(), b10.copy()
    g = np.empty(n_l)
    dg = np.empty(n_l)
    jtj = np.empty((4, 4))
    rhs = np.empty(4)
    s = np.empty((4, 4))
    bb = np.empty(4)
    d = np.empty(4)
    step = np.empty(4)
    work = np.empty((4, 4))
    piv = np.empty(4, dtype=np.int64)
    for i in range(m):
        p, a, c0, c1 = p_out[i], a_out[i], c0_out[i], c1_out[i]
        for _ in range(n_iter):
            green_and_slope_at(coef, nodes, inv_h, a, g, dg)
            normal_row(v[i], g, dg, p, c0, c1, x, ridge, s, bb, d, jtj, rhs)
            solve_small(s, bb, step, work, piv)
            for k in range(4):
                step[k] = step[k] / d[k]
            p = p + step[0]
            p = p if not p < 0.0 else 0.0  # np.maximum(p, 0): NaN stays NaN
            da = step[1]
            da = -0.05 if da < -0.05 else (0.05 if da > 0.05 else da)
            a = a + da
            a = a_lo if a < a_lo else (a_hi if a > a_hi else a)
            c0 = c0 + step[2]
            c1 = c1 + step[3]
        p_out[i], a_out[i], c0_out[i], c1_out[i] = p, a, c0, c1
    return p_out, a_out, c0_out, c1_out
