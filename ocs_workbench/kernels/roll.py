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
def normal_row(v, g, dg, p, c0, c1, x, ridge, s, b, d, jac, jtj, rhs):
    """One row of :func:`line_normal_rows`: ``v``, ``g``, ``dg`` (L,), scalars ``p``, ``c0``, ``c1``;
    into ``s`` (4, 4), ``b`` (4,), ``d`` (4,) (``jac`` (L, 4), ``jtj`` (4, 4), ``rhs`` (4,) scratch)."""
    n_l = v.shape[0]
    for t in range(n_l):
        jac[t, 0] = g[t]
        jac[t, 1] = p * dg[t]
        jac[t, 2] = 1.0
        jac[t, 3] = x[t]
    for k in range(4):
        rhs[k] = 0.0
        for j in range(4):
            jtj[k, j] = 0.0
    for t in range(n_l):
        r = v[t] - p * g[t] - c0 - c1 * x[t]
        for k in range(4):
            rhs[k] += jac[t, k] * r
            for j in range(4):
                jtj[k, j] += jac[t, k] * jac[t, j]
    for k in range(4):
        d[k] = np.sqrt(max(jtj[k, k], 1e-300))
    for k in range(4):
        b[k] = rhs[k] / d[k]
        for j in range(4):
            s[k, j] = jtj[k, j] / (d[k] * d[j]) + (ridge if k == j else 0.0)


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
    m, n_l = v.shape
    s = np.empty((m, 4, 4))
    b = np.empty((m, 4))
    d = np.empty((m, 4))
    jac = np.empty((n_l, 4))
    jtj = np.empty((4, 4))
    rhs = np.empty(4)
    for i in range(m):
        normal_row(v[i], g[i], dg[i], p[i], c0[i], c1[i], x, ridge, s[i], b[i], d[i], jac, jtj, rhs)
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
    jac = np.empty((n_l, 4))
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
            normal_row(v[i], g, dg, p, c0, c1, x, ridge, s, bb, d, jac, jtj, rhs)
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
