"""The sensor-fault checks' per-row work (:mod:`ocs_workbench.estimate.frozen`,
:func:`ocs_workbench.estimate.selfcheck.stuck_mask`, the plausibility check) and row masks: runs
of exactly repeated readings, windows quieter than the noise, second differences, the dilation of
a mask. Boolean results equal the numpy formulation's exactly; the window standard deviation
is its running sums in its order (tests/test_kernels_checks.py, tests/selfcheck_reference.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def stuck_rows(values, min_rows, max_repeat_fraction):
    """Samples (n, L) bool inside a run of ≥ ``min_rows`` exactly repeated readings of a laser
    (NaN never repeats), on the lasers that do not repeat values more often than
    ``max_repeat_fraction`` outside such runs; cleared on rows where more than L − 3 lasers are.
    Two passes over the rows (every laser at once): the repeats counted, then the long runs set."""
    n, n_l = values.shape
    out = np.zeros((n, n_l), dtype=np.bool_)
    total = np.zeros(n_l, dtype=np.int64)  # repeats
    n_long = np.zeros(n_l, dtype=np.int64)  # repeats inside long runs
    start = np.zeros(n_l, dtype=np.int64)  # row where each laser's current run of repeats starts
    for i in range(n):  # rows i - 1, i compared; a run [a, i) of repeats ends where row i differs (or at the end)
        for j in range(n_l):
            if i < n - 1 and values[i + 1, j] == values[i, j]:
                continue
            run = i - start[j]  # repeats in the run values[start .. i]
            total[j] += run
            if run + 1 >= min_rows:
                n_long[j] += run
            start[j] = i + 1
    judged = np.empty(n_l, dtype=np.bool_)
    for j in range(n_l):  # a coarsely quantised laser repeats values anyway: not judged
        judged[j] = not (total[j] - n_long[j] > max_repeat_fraction * max(n - 1 - n_long[j], 1))
        start[j] = 0
    for i in range(n):
        for j in range(n_l):
            if i < n - 1 and values[i + 1, j] == values[i, j]:
                continue
            if judged[j] and i - start[j] + 1 >= min_rows:
                for t in range(start[j], i + 1):
                    out[t, j] = True
            start[j] = i + 1
    clear_together(out)
    return out


@njit(cache=True, nogil=True)
def clear_together(out):
    """Clear the rows of ``out`` (n, L) bool where more than max(L − 3, 0) lasers are set."""
    n, n_l = out.shape
    limit = max(n_l - 3, 0)
    for i in range(n):
        cnt = 0
        for j in range(n_l):
            cnt += out[i, j]
        if cnt > limit:
            for j in range(n_l):
                out[i, j] = False


@njit(cache=True, nogil=True)
def second_differences(values, j):
    """Laser ``j``'s finite second differences (x[i+2] − x[i+1]) − (x[i+1] − x[i]) of ``values``
    (n, L) in row order, compacted (``np.diff(x, 2)``)."""
    n = values.shape[0]
    d2 = np.empty(max(n - 2, 0))
    m = 0
    for i in range(n - 2):
        d = (values[i + 2, j] - values[i + 1, j]) - (values[i + 1, j] - values[i, j])
        if np.isfinite(d):
            d2[m] = d
            m += 1
    return d2[:m]


@njit(cache=True, nogil=True)
def not_nan(values, j):
    """Laser ``j``'s readings of ``values`` (n, L) that are not NaN, compacted."""
    n = values.shape[0]
    kept = np.empty(n)
    k = 0
    for i in range(n):
        v = values[i, j]
        if not np.isnan(v):
            kept[k] = v
            k += 1
    return kept[:k]


@njit(cache=True, nogil=True)
def sqrt_below(limit):
    """The smallest t ≥ 0 with ``np.sqrt(t) >= limit`` (limit > 0): for v ≥ 0, sqrt(v) < limit
    exactly where v < t (the rounded square root is monotonic), without a root per value."""
    t = limit * limit
    while t > 0.0 and np.sqrt(np.nextafter(t, 0.0)) >= limit:
        t = np.nextafter(t, 0.0)
    while np.sqrt(t) < limit:
        t = np.nextafter(t, np.inf)
    return t


@njit(cache=True, nogil=True)
def quiet_windows(values, j, centre, w, limit, out):
    """Set out[:, j] where a window of ``w`` samples of laser ``j`` of ``values`` (n, L) has a
    standard deviation below ``limit`` > 0 (about ``centre`` by running sums, the numpy
    formulation's order; a window with a sample not finite is not quiet); True if any was."""
    n = values.shape[0]
    c1 = np.empty(n + 1)
    c2 = np.empty(n + 1)
    cn = np.empty(n + 1, dtype=np.int64)
    a1, a2, an = 0.0, 0.0, 0
    c1[0], c2[0], cn[0] = a1, a2, an
    for i in range(n):
        v = values[i, j]
        ok = np.isfinite(v)
        xf = v - centre if ok else 0.0
        a1 += xf
        a2 += xf * xf
        an += 0 if ok else 1
        c1[i + 1], c2[i + 1], cn[i + 1] = a1, a2, an
    m = max(n - w + 1, 0)
    quiet = np.empty(m, dtype=np.bool_)
    t = sqrt_below(limit)  # std < limit  <=>  var < t
    for s in range(m):
        s1 = (c1[s + w] - c1[s]) / w
        var = (c2[s + w] - c2[s]) / w - s1 * s1
        quiet[s] = (cn[s + w] == cn[s]) & ((var if var > 0.0 else 0.0) < t)
    last = -w - 1  # the last quiet window's start (none yet)
    for i in range(n):
        if i < m and quiet[i]:
            last = i
        if last > i - w:
            out[i, j] = True
    return last >= 0


@njit(cache=True, nogil=True)
def dilate_rows(mask, margin):
    """``mask`` (n, k) bool with each True run grown by ``margin`` rows on either side, per column."""
    n, k = mask.shape
    out = np.zeros((n, k), dtype=np.bool_)
    for j in range(k):
        i = 0
        while i < n:
            if not mask[i, j]:
                i += 1
                continue
            s = i
            while i < n and mask[i, j]:
                i += 1
            for t in range(max(s - margin, 0), min(i + margin, n)):
                out[t, j] = True
    return out


@njit(cache=True, nogil=True)
def column_major(x):
    """A float copy of ``x`` (n, k) in column-major (Fortran) order, shape (n, k): the per-laser
    passes then read contiguous memory (one pass here instead of one strided pass per laser)."""
    n, k = x.shape
    out = np.empty((k, n))
    for i in range(n):
        for j in range(k):
            out[j, i] = x[i, j]
    return out.T


@njit(cache=True, nogil=True)
def hysteresis_rows(x, on, off, min_rows):
    """Rows (n,) bool in the runs of ``x`` (n,) above ``off`` at least ``min_rows`` long that pass
    ``on`` somewhere (NaN counts as below)."""
    n = x.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    i = 0
    while i < n:
        if not x[i] > off:
            i += 1
            continue
        a = i
        peak = False
        while i < n and x[i] > off:
            peak |= x[i] > on
            i += 1
        if peak and i - a >= min_rows:
            out[a:i] = True
    return out
