"""Per-row reductions of (rows, lasers) arrays in one pass: numpy's ``np.isfinite(x).all(axis=1)``
and ``m.any(axis=1)`` make a temporary and reduce along the short axis slowly (a few lasers per
row); these read each row once. Exact (booleans): tests/test_kernels_fit.py."""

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
