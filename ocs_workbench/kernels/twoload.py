"""The two-load fit's grid search (:func:`ocs_workbench.estimate.twoload.fit_two_loads`) per row:
for every pair of grid positions the forces (P₁, P₂) in closed form and the residual, the first
least one kept, in one pass instead of six (rows, lasers) products per pair.

Its sums run in its own order, not numpy's ``einsum``'s, so each residual agrees with numpy's to
rounding only (~1e-15 of vᵀv). The pick is then numpy's wherever it is decided by more than that:
a row is flagged (and the caller picks numpy's way there) when another pair's residual could come
within rounding of the least (:data:`TIE_RTOL` of vᵀv, more for ill-conditioned pairs:
:data:`COND_RTOL`), or when the least pair's forces are within rounding of 0 (their sign decides
whether the pair counts), so the pair picked is numpy's on every row.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: a second residual this close to the least (relative to vᵀv) leaves the pick to numpy
TIE_RTOL = 1e-10
#: forces within this share of their terms' size of 0 leave the pick to numpy
SIGN_RTOL = 1e-9
#: a pair's residual is trusted to this share of vᵀv times its condition number (aa·bb/det)
COND_RTOL = 1e-13


@njit(cache=True, nogil=True)
def _pair_sums(g, gi, gj, with_offset, det_rtol):
    """G centred with the offset (n_grid, L), and per pair aa, ab, bb, det, whether it is not
    degenerate and whether that is within rounding of numpy's test (k,)."""
    n_l = g.shape[1]
    n_p = gi.shape[0]
    gc = g.copy()
    if with_offset:
        for r in range(gc.shape[0]):
            mean = 0.0
            for j in range(n_l):
                mean += gc[r, j]
            mean /= n_l
            for j in range(n_l):
                gc[r, j] -= mean
    aa = np.empty(n_p)
    ab = np.empty(n_p)
    bb = np.empty(n_p)
    det = np.empty(n_p)
    pair_unsure = np.zeros(n_p, dtype=np.bool_)
    pair_ok = np.zeros(n_p, dtype=np.bool_)
    for k in range(n_p):
        x, y = gi[k], gj[k]
        s_aa = s_ab = s_bb = 0.0
        for j in range(n_l):
            s_aa += gc[x, j] * gc[x, j]
            s_ab += gc[x, j] * gc[y, j]
            s_bb += gc[y, j] * gc[y, j]
        aa[k], ab[k], bb[k] = s_aa, s_ab, s_bb
        det[k] = s_aa * s_bb - s_ab * s_ab
        limit = det_rtol * s_aa * s_bb
        pair_ok[k] = det[k] > limit
        pair_unsure[k] = abs(det[k] - limit) <= 1e-6 * abs(limit) + 1e-300
    return gc, aa, ab, bb, det, pair_ok, pair_unsure


@njit(cache=True, nogil=True)
def two_load_grid_rows(v, g, gi, gj, with_offset, det_rtol):
    """The first least-residual pair of grid positions per row, both forces ≥ 0.

    Parameters
    ----------
    v : ndarray, shape (m, L)
        Deflection, m; finite.
    g : ndarray, shape (n_grid, L)
        G at the grid positions.
    gi, gj : ndarray of int, shape (k,)
        The pairs (gi < gj).
    with_offset : bool
        Centre v and G over the lasers (a heave offset eliminated).
    det_rtol : float
        A pair is degenerate where det ≤ det_rtol·aa·bb (numpy's test).

    Returns
    -------
    k_best : ndarray of int, shape (m,)
        The pair picked (0 where none is valid).
    found : ndarray of bool, shape (m,)
        Whether a pair is valid.
    unsure : ndarray of bool, shape (m,)
        Rows whose pick is not decided beyond rounding (to be picked numpy's way).
    """
    m, n_l = v.shape
    n_p = gi.shape[0]
    gc, aa, ab, bb, det, pair_ok, pair_unsure = _pair_sums(g, gi, gj, with_offset, det_rtol)
    k_best = np.zeros(m, dtype=np.int64)
    found = np.zeros(m, dtype=np.bool_)
    unsure = np.zeros(m, dtype=np.bool_)
    vr = np.empty(n_l)
    for i in range(m):
        mean = 0.0
        for j in range(n_l):
            vr[j] = v[i, j]
            mean += vr[j]
        if with_offset:
            mean /= n_l
            for j in range(n_l):
                vr[j] -= mean
        vv = 0.0
        for j in range(n_l):
            vv += vr[j] * vr[j]
        best = np.inf
        best_err = 0.0
        others = np.inf  # the least residual any other pair could have in numpy's rounding
        kb = 0
        best_unsure = False
        for k in range(n_p):
            if not pair_ok[k] and not pair_unsure[k]:
                continue
            x, y = gi[k], gj[k]
            av = bv = 0.0
            for j in range(n_l):
                av += gc[x, j] * vr[j]
                bv += gc[y, j] * vr[j]
            n1 = bb[k] * av - ab[k] * bv
            n2 = aa[k] * bv - ab[k] * av
            p1 = n1 / det[k]
            p2 = n2 / det[k]
            d1 = SIGN_RTOL * (abs(bb[k] * av) + abs(ab[k] * bv)) / abs(det[k])
            d2 = SIGN_RTOL * (abs(aa[k] * bv) + abs(ab[k] * av)) / abs(det[k])
            if p1 < -d1 or p2 < -d2 or not (p1 == p1 and p2 == p2):
                continue  # surely a negative force: numpy drops the pair too
            rss = max(vv - p1 * av - p2 * bv, 0.0)
            err = COND_RTOL * vv * (1.0 + aa[k] * bb[k] / abs(det[k]))  # the forces' rounding, amplified
            doubt = pair_unsure[k] or p1 <= d1 or p2 <= d2
            if rss < best:
                others = min(others, best - best_err)
                best, best_err, kb, best_unsure = rss, err, k, doubt
            else:
                others = min(others, rss - err)
        k_best[i] = kb
        found[i] = best < np.inf
        unsure[i] = best_unsure or (others <= best + best_err + TIE_RTOL * vv)
    return k_best, found, unsure
