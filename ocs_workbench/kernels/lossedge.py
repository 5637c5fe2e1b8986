"""The contact-loss edge model's candidate search (:mod:`ocs_workbench.detect.loss_edges`) in one
call per side: every candidate edge, both models (break and fade), each a small least-squares fit
with the floor iterations, in one compiled pass.

The fits are Householder QR solves (LAPACK ``geqr2``'s reflectors, then the triangular solve)
where the numpy twin runs ``np.linalg.lstsq`` (``gelsd``: an SVD). Both are backward stable on
these full-rank 2- and 3-column systems (a step, a ramp and a parabola on ≥ 6 loaded rows), so
coefficients and sums of squares agree to rounding (~1e-13 relative), not bit for bit; every
decision (a row above the floor, a negative break, a fade levelling off, a better candidate, a
break over a fade) is the same unless the two sides of a comparison are within that rounding of
each other. Candidates are visited in the twin's order and a better one must be strictly better,
so exact ties go to the first candidate in both. Reference: tests/lossedge_reference.py
(tests/test_kernels_lossedge.py, on the edges of simulated runs' contact losses).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def lstsq_rows(a, target, sel, c0, k, coef, w, z):
    """``coef[:k]`` = the least-squares solution of ``a[sel, c0:c0+k] · x = target[sel]`` by
    Householder QR; returns the rows used. ``w`` (n, 3) and ``z`` (n,) are scratch. A column with
    nothing left to reflect (zero diagonal) gives inf/NaN (``gelsd`` would give the minimum-norm
    solution: never on the edge model's systems, each with at least 6 loaded rows); fewer rows than
    ``k`` give NaN."""
    m = 0
    for r in range(a.shape[0]):
        if sel[r]:
            for j in range(k):
                w[m, j] = a[r, c0 + j]
            z[m] = target[r]
            m += 1
    if m < k:  # fewer rows than unknowns: no least-squares solution here (never on the edge model's systems)
        for j in range(k):
            coef[j] = math.nan
        return m
    for j in range(k):
        xn2 = 0.0
        for r in range(j + 1, m):
            xn2 += w[r, j] * w[r, j]
        if xn2 == 0.0:
            continue  # nothing below the diagonal: H = I (geqr2's tau = 0)
        alpha = w[j, j]
        beta = -math.copysign(math.sqrt(alpha * alpha + xn2), alpha)
        tau = (beta - alpha) / beta
        s = 1.0 / (alpha - beta)
        for r in range(j + 1, m):
            w[r, j] *= s
        w[j, j] = beta
        for c in range(j + 1, k):  # H = I − τ v vᵀ (v = [1, w[j+1:, j]]) on the columns right of j
            t = w[j, c]
            for r in range(j + 1, m):
                t += w[r, j] * w[r, c]
            t *= tau
            w[j, c] -= t
            for r in range(j + 1, m):
                w[r, c] -= t * w[r, j]
        t = z[j]
        for r in range(j + 1, m):
            t += w[r, j] * z[r]
        t *= tau
        z[j] -= t
        for r in range(j + 1, m):
            z[r] -= t * w[r, j]
    for j in range(k - 1, -1, -1):
        t = z[j]
        for c in range(j + 1, k):
            t -= w[j, c] * coef[c]
        coef[j] = t / w[j, j]
    return m


@njit(cache=True, nogil=True)
def model_at(a, r, c0, k, coef):
    """The model's load at row ``r``: Σ_j a[r, c0 + j]·coef[j]."""
    t = 0.0
    for j in range(k):
        t += a[r, c0 + j] * coef[j]
    return t


@njit(cache=True, nogil=True)
def floor_fit(a, y, floor_N, c0, k, low, target, coef, use, w, z):
    """The edge model's fit on columns ``c0 … c0+k`` of ``a`` (n, 3): rows ``low`` (at or below
    ``floor_N``; ``target`` the floor there, else ``y``) enter only where the model exceeds the
    floor, decided afresh from each fit, two iterations at most; returns the sum of squares
    (``coef[:k]`` the coefficients)."""
    n = y.shape[0]
    for r in range(n):
        use[r] = not low[r]
    lstsq_rows(a, target, use, c0, k, coef, w, z)
    for _ in range(2):
        over = False
        for r in range(n):
            if low[r]:
                enter = model_at(a, r, c0, k, coef) > floor_N
                use[r] = enter
                over = over or enter
        if not over:
            break
        lstsq_rows(a, target, use, c0, k, coef, w, z)
    sse = 0.0
    for r in range(n):
        m = max(model_at(a, r, c0, k, coef), 0.0)
        res = max(m - floor_N, 0.0) if low[r] else y[r] - m
        sse += res * res
    return sse


@njit(cache=True, nogil=True)
def candidate_columns(tab, row0, e_int, d, step, a):
    """``a[r, j]``: the smeared ``u₊^j`` at row ``row0 + r`` for an edge at ``e_int + d/FRAC``,
    loaded after it (``step`` +1) or before it (−1: the table mirrored)."""
    frac, half = tab.shape[0], (tab.shape[2] - 1) // 2
    for r in range(a.shape[0]):
        if step < 0:
            dd, idx = (frac - d) % frac, e_int - (row0 + r) + (1 if d else 0) + half
        else:
            dd, idx = d, row0 + r - e_int + half
        for j in range(3):
            a[r, j] = tab[dd, j, idx]


@njit(cache=True, nogil=True)
def search_side(y, row0, tab, span_lo, span_hi, step, floor_N, window_ms, flatten, kappa, var_min):
    """The best edge over the candidate rows ``span_lo … span_hi`` (every 1/FRAC row, FRAC =
    ``tab.shape[0]``) for the load ``y`` (n,) of rows ``row0 …``: (sum of squares, edge row, the
    model's load at the window's outer end, the break's load at the edge — inf when its fade part
    levels off), a break preferred to a fade by ``kappa`` residual variances (at least
    ``var_min``). ``tab`` (FRAC, 3, 2·half + 1): the smeared step, ramp and parabola; the caller
    checks that every candidate's rows fall inside it."""
    n, frac = y.shape[0], tab.shape[0]
    outer = n - 1 if step > 0 else 0
    a, w = np.empty((n, 3)), np.empty((n, 3))
    z, target = np.empty(n), np.empty(n)
    low, use = np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_)
    coef = np.zeros(3)
    best_sse, best_edge, best_level = np.full(2, np.inf), np.full(2, np.nan), np.zeros(2)
    for r in range(n):  # the rows at or below the floor, and the floor as their target
        low[r] = y[r] <= floor_N
        target[r] = floor_N if low[r] else y[r]
    step_N = np.inf
    seen = span_lo - 2  # the last edge group (rows between two rows) a break was taken from
    for e_int in range(span_lo, span_hi):
        for d in range(frac):
            candidate_columns(tab, row0, e_int, d, step, a)
            group = e_int - 1 if step < 0 and d == 0 else e_int
            for b in range(2):  # 0: the break (step, ramp, parabola), 1: the fade (ramp, parabola)
                if b == 0 and group == seen:
                    continue  # the same fit as the group's first break: never strictly better
                c0 = b
                k = 3 - b
                sse = floor_fit(a, y, floor_N, c0, k, low, target, coef, use, w, z)
                if b == 0 and coef[0] < 0:
                    continue
                if b == 0:
                    seen = group
                flat = coef[k - 1] < -flatten * coef[k - 2] / window_ms  # the fade part levels off
                if flat and b == 1:
                    continue  # a "fade" levelling off within the window is a smeared step
                if sse < best_sse[b]:
                    best_sse[b] = sse
                    best_edge[b] = e_int + d / frac
                    best_level[b] = model_at(a, outer, c0, k, coef)
                    if b == 0:
                        step_N = np.inf if flat else coef[0]
    var = max(best_sse[0] / max(n - 3, 1), var_min)
    if best_sse[0] < best_sse[1] - kappa * var:
        return best_sse[0], best_edge[0], best_level[0], step_N
    return best_sse[1], best_edge[1], best_level[1], 0.0
