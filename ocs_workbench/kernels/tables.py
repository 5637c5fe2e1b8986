"""Piecewise polynomials along the strip evaluated per point, and the second central difference.

The Horner scheme runs in the same order as the numpy twins (tests/test_kernels.py), in one pass
instead of one gather and two temporaries per degree.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def element_of(nodes, x):
    """Element of the strip ``x`` lies in (edges ``nodes``), clipped to the first and last."""
    lo, hi = 0, nodes.shape[0]  # bisection: the number of nodes <= x (searchsorted, side "right")
    while lo < hi:
        mid = (lo + hi) // 2
        if nodes[mid] <= x:
            lo = mid + 1
        else:
            hi = mid
    return min(max(lo - 1, 0), nodes.shape[0] - 2)


@njit(cache=True, nogil=True)
def horner_rows(coef, nodes, inv_h, x):
    """Σ_d coef[e, d, :] · s^d at every point of ``x`` (n,), shape (n, k), by Horner from the top.

    ``coef`` (n_elements, degree + 1, k) holds the coefficients of s⁰ … s^degree per element.
    """
    n = x.shape[0]
    n_c, k = coef.shape[1], coef.shape[2]
    out = np.empty((n, k))
    for i in range(n):
        e = element_of(nodes, x[i])
        s = (x[i] - nodes[e]) * inv_h[e]
        for j in range(k):
            acc = coef[e, n_c - 1, j]
            for d in range(n_c - 2, -1, -1):
                acc = acc * s + coef[e, d, j]
            out[i, j] = acc
    return out


@njit(cache=True, nogil=True)
def second_difference_rows(x, fs2):
    """(x[i+1] − 2x[i] + x[i−1])·fs² down the rows of ``x`` (n, m), n >= 3, the end rows repeated."""
    n, m = x.shape
    out = np.empty((n, m))
    for i in range(1, n - 1):
        for j in range(m):
            out[i, j] = ((x[i, j] * -2.0 + x[i + 1, j]) + x[i - 1, j]) * fs2
    for j in range(m):
        out[0, j] = out[1, j]
        out[n - 1, j] = out[n - 2, j]
    return out


@njit(cache=True, nogil=True)
def abs_max_second_difference(xt, fs2, excluded):
    """Per row of ``excluded`` (n, m) bool: the largest |second central difference| (the end rows
    repeated, as :func:`second_difference_rows`) of the columns of ``xt`` (m, n) — the signals
    as rows — over the finite, not excluded columns; NaN where none is left. One pass instead of
    the (n, m) differences, a mask, |·| and the maximum as temporaries."""
    m, n = xt.shape
    out = np.empty(n)
    for i in range(n):
        c = min(max(i, 1), n - 2)  # the end rows repeat their neighbours' differences
        best = -1.0
        for j in range(m):
            if excluded[i, j]:
                continue
            v = ((xt[j, c] * -2.0 + xt[j, c + 1]) + xt[j, c - 1]) * fs2
            if np.isfinite(v) and abs(v) > best:
                best = abs(v)
        out[i] = best if best >= 0.0 else np.nan
    return out
