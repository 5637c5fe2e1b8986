"""The run reader's per-reading pass (issue 19): the laser readings of a block checked,
cleaned and converted to metres in one pass over the ``(rows, lasers)`` buffer, instead of
numpy's dozen passes over each strided column. Bit-equal (the same ``(x + offset) / 1000``);
numpy reference: tests/test_reader_kernel.py."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def clean_ranges_mm(x, offset_mm, max_mm):
    """Clean ``x`` (n, m) float64 readings in mm in place and convert them to m.

    Per column j: a non-finite reading (±inf, NaN) becomes NaN; a finite one below 0 or above
    ``max_mm`` (implausible) becomes NaN; then every value becomes ``(x + offset_mm[j]) / 1000``.

    Returns
    -------
    counts : ndarray of int64, shape (m, 3)
        Per column: non-finite readings, NaN readings (of those), implausible readings.
    """
    n, m = x.shape
    counts = np.zeros((m, 3), dtype=np.int64)
    for i in range(n):
        for j in range(m):
            v = x[i, j]
            if not np.isfinite(v):
                counts[j, 0] += 1
                if np.isnan(v):
                    counts[j, 1] += 1
                v = np.nan
            elif v < 0.0 or v > max_mm:
                counts[j, 2] += 1
                v = np.nan
            x[i, j] = (v + offset_mm[j]) / 1000.0
    return counts
