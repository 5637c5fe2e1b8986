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
    ``max_repeat_fraction`` outside such runs; cleared on rows where more than L − 3 lasers are."""
    n, n_l = values.shape
    out = np.zeros((n, n_l), dtype=np.bool_)
    for j in range(n_l):
        total = 0  # repeats
        n_long = 0  # repeats inside long runs
        i = 0
        while i < n - 1:
            if values[i + 1, j] != values[i, j]:
                i += 1
                continue
            a = i
            while i < n - 1 and values[i + 1, j] == values[i, j]:
                i += 1
            total += i - a
            if i - a + 1 >= min_rows:
                n_long += i - a
        if total - n_long > max_repeat_fraction * max(n - 1 - n_long, 1):
            continue  # a coarsely quantised laser repeats values anyway: not judged
        i = 0
        while i < n - 1:
            if values[i + 1, j] != values[i, j]:
                i += 1
                continue
            a = i
            while i < n - 1 and values[i + 1, j] == values[i, j]:
                i += 1
            if i - a + 1 >= min_rows:
                for t in range(a, i + 1):
                    out[t, j] = True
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
def quiet_windows(values, j, centre, w, limit, out):
    """Set out[:, j] where a window of ``w`` samples of laser ``j`` of ``values`` (n, L) has a
    standard deviation below ``limit`` (about ``centre`` by running sums; a window with a sample
    not finite is not quiet); True if any was."""
    n = values.shape[0]
    c1 = np.zeros(n + 1)
    c2 = np.zeros(n + 1)
    cn = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        v = values[i, j]
        ok = np.isfinite(v)
        xf = v - centre if ok else 0.0
        c1[i + 1] = c1[i] + xf
        c2[i + 1] = c2[i] + xf * xf
        cn[i + 1] = cn[i] + (0 if ok else 1)
    last = -1  # the last quiet window's start
    found = False
    for i in range(n):
        s = i
        if s <= n - w and cn[s + w] - cn[s] == 0:
            s1 = (c1[s + w] - c1[s]) / w
            var = (c2[s + w] - c2[s]) / w - s1 * s1
            if np.sqrt(var if var > 0.0 else 0.0) < limit:
                last = s
                found = True
        if last >= 0 and last > i - w:
            out[i, j] = True
    return found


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
