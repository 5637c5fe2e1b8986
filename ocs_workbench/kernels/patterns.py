"""Rows by validity pattern in two passes: the bit codes of every row, then a counting sort.

The groups equal ``np.flatnonzero(codes == code)`` per code (rows ascending within each group),
without one pass over the rows per pattern.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def pattern_codes_rows(ok):
    """Bit j of row i set when ``ok[i, j]``, shape (n,) int64, from ``ok`` (n, L) bool, L ≤ 62."""
    n, n_l = ok.shape
    out = np.zeros(n, dtype=np.int64)
    for i in range(n):
        c = 0
        for j in range(n_l):
            if ok[i, j]:
                c |= np.int64(1) << j
        out[i] = c
    return out


@njit(cache=True, nogil=True)
def finite_codes_rows(v):
    """:func:`pattern_codes_rows` of ``np.isfinite(v)`` for ``v`` (n, L) float, L ≤ 62, and the
    count of finite columns per row (``np.isfinite(v).sum(axis=1)``), each shape (n,) int64, in
    one pass (no (n, L) mask)."""
    n, n_l = v.shape
    codes = np.zeros(n, dtype=np.int64)
    counts = np.zeros(n, dtype=np.int64)
    for i in range(n):
        c = 0
        k = 0
        for j in range(n_l):
            if np.isfinite(v[i, j]):
                c |= np.int64(1) << j
                k += 1
        codes[i] = c
        counts[i] = k
    return codes, counts


@njit(cache=True, nogil=True)
def rows_by_code(codes, n_codes):
    """Counting sort of ``codes`` (n,) in [0, n_codes): the count and first position of each code,
    each shape (n_codes,), and the row indices ordered by code, ascending within a code (n,)."""
    counts = np.zeros(n_codes, dtype=np.int64)
    for i in range(codes.shape[0]):
        counts[codes[i]] += 1
    start = np.empty(n_codes, dtype=np.int64)
    s = 0
    for k in range(n_codes):
        start[k] = s
        s += counts[k]
    pos = start.copy()
    order = np.empty(codes.shape[0], dtype=np.int64)
    for i in range(codes.shape[0]):
        c = codes[i]
        order[pos[c]] = i
        pos[c] += 1
    return counts, start, order
