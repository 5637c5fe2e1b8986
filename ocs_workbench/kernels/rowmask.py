"""Reductions of (rows, lasers) arrays in one pass: numpy's ``np.isfinite(x).all(axis=1)`` and
``m.any(axis=1)`` make a temporary and reduce along the short axis slowly (a few lasers per row),
and ``m.sum(axis=0)`` of a boolean (rows, lasers) mask casts and strides (~7 ms per 340 000 × 5);
these read each row once. Exact (booleans, counts): tests/test_kernels_fit.py,
tests/test_kernels_counts.py."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def all_finite_rows(x):
    """``np.isfinite(x).all(axis=1)`` of ``x`` (n, m) float, shape (n,) bool."""
    n, m = x.shape
    out = np.empty(n, dtype=np.bool_)
    for i in range(n):
        ok = True
        for j in range(m):
            if not np.isfinite(x[i, j]):
                ok = False
                break
        out[i] = ok
    return out


@njit(cache=True, nogil=True)
def any_rows(mask):
    """``mask.any(axis=1)`` of ``mask`` (n, m) bool, shape (n,) bool."""
    n, m = mask.shape
    out = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        for j in range(m):
            if mask[i, j]:
                out[i] = True
                break
    return out


@njit(cache=True, nogil=True)
def column_counts(x):
    """``np.count_nonzero(x, axis=0)`` of ``x`` (n, m) (bool or float: NaN counts), shape (m,) int64."""
    n, m = x.shape
    out = np.zeros(m, dtype=np.int64)
    for i in range(n):
        for j in range(m):
            out[j] += x[i, j] != 0  # branch-free
    return out


@njit(cache=True, nogil=True)
def column_nan_counts(x):
    """``np.isnan(x).sum(axis=0)`` of ``x`` (n, m) float, shape (m,) int64."""
    n, m = x.shape
    out = np.zeros(m, dtype=np.int64)
    for i in range(n):
        for j in range(m):
            out[j] += np.isnan(x[i, j])
    return out
