"""The run reader's per-reading pass (issue 19): a piece of a block's laser readings, one column
per laser as read, checked, cleaned, converted to metres and written into the block's
``(rows, lasers)`` buffer in one pass, instead of numpy's strided copy per column and a dozen
passes over each strided column after it. Bit-equal (the same ``(x + offset) / 1000``); numpy
reference: tests/test_reader_kernel.py."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def clean_ranges_into(src, out, row, offset_mm, max_mm, counts):
    """Readings ``src`` (m, k) float64 in mm, one row per laser, cleaned into ``out[row:row + k]``
    ((n, m) float64, m) and counted into ``counts``.

    Per laser j: a non-finite reading (±inf, NaN) becomes NaN; a finite one below 0 or above
    ``max_mm`` (implausible) becomes NaN; then every value becomes ``(x + offset_mm[j]) / 1000``.
    ``counts`` (m, 3) int64 gains, per laser: non-finite readings, NaN readings (of those),
    implausible readings.
    """
    m, k = src.shape
    for i in range(k):
        for j in range(m):
            v = src[j, i]
            if not np.isfinite(v):
                counts[j, 0] += 1
                if np.isnan(v):
                    counts[j, 1] += 1
                v = np.nan
            elif v < 0.0 or v > max_mm:
                counts[j, 2] += 1
                v = np.nan
            out[row + i, j] = (v + offset_mm[j]) / 1000.0
