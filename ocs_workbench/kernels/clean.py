"""The spike detector's per-sample work in one pass per laser: gaps filled linearly, the residual
from a centred 7-sample running median (ends held), the robust noise per chunk of rows and the
spike flags; and the bridging of short gaps.

The numbers are numpy's: the median of 7 is one of the samples whatever the method, the chunk
medians are exact (mean of the two middle values for an even count), and the linear fill uses
``np.interp``'s formula (tests/test_kernels_clean.py compares with the numpy reference).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .checks import fill_linear_into, median_of


@njit(cache=True, nogil=True)
def _fill_column(x, j, out):
    """Column ``j`` of ``x`` (n, k) into ``out`` (n,), NaN filled by linear interpolation between
    the finite neighbours, the ends held (``np.interp``); all NaN: zeros."""
    fill_linear_into(x[:, j], out, 0.0)


@njit(cache=True, nogil=True)
def _median7(a0, a1, a2, a3, a4, a5, a6):
    """The median of 7 values: the selection network of
    :data:`~ocs_workbench.estimate.preprocess.MEDIAN7_NETWORK`, branch-free (min/max)."""
    a0, a5 = min(a0, a5), max(a0, a5)
    a0, a3 = min(a0, a3), max(a0, a3)
    a1, a6 = min(a1, a6), max(a1, a6)
    a2, a4 = min(a2, a4), max(a2, a4)
    a0, a1 = min(a0, a1), max(a0, a1)
    a3, a5 = min(a3, a5), max(a3, a5)
    a2, a6 = min(a2, a6), max(a2, a6)
    a2, a3 = min(a2, a3), max(a2, a3)
    a3, a6 = min(a3, a6), max(a3, a6)
    a4, a5 = min(a4, a5), max(a4, a5)
    a1, a4 = min(a1, a4), max(a1, a4)
    a1, a3 = min(a1, a3), max(a1, a3)
    a3, a4 = min(a3, a4), max(a3, a4)
    return a3


@njit(cache=True, nogil=True)
def _chunk_median(x, a, b, buf):
    """``np.median(x[a:b])`` (NaN if one is) by a selection in ``buf``."""
    for i in range(a, b):
        if np.isnan(x[i]):
            return np.nan
        buf[i - a] = x[i]
    return median_of(buf, b - a)


@njit(cache=True, nogil=True)
def spike_residuals(x, threshold, mad_factor, row_offset, chunk):
    """Residual from the running median of 7 and the spike flags of every laser.

    Parameters
    ----------
    x : ndarray, shape (n, k), float64
        Signals, NaN where missing (never flagged).
    threshold, mad_factor : float
        A sample is a spike where |residual| > max(threshold, mad_factor · 1.4826 · MAD), the MAD
        per laser and per chunk of ``chunk`` rows counted from run row 0 (``x[0]`` is run row
        ``row_offset``; the partial chunks at the ends on their own rows).

    Returns
    -------
    resid : ndarray, shape (n, k)
    spike : ndarray of bool, shape (n, k)
    """
    n, k = x.shape
    resid = np.empty((n, k))
    spike = np.zeros((n, k), dtype=np.bool_)
    filled = np.empty(n)
    absr = np.empty(n)
    w = np.empty(7)
    buf = np.empty(min(chunk, n))
    first = (row_offset // chunk) * chunk - row_offset  # first chunk edge (<= 0) in x's rows
    for j in range(k):
        _fill_column(x, j, filled)
        for i in range(n):
            if 3 <= i < n - 3:
                m = _median7(filled[i - 3], filled[i - 2], filled[i - 1], filled[i], filled[i + 1], filled[i + 2],
                             filled[i + 3])  # fmt: skip
            else:  # the ends held
                for t in range(7):
                    w[t] = filled[min(max(i + t - 3, 0), n - 1)]
                m = _median7(w[0], w[1], w[2], w[3], w[4], w[5], w[6])
            r = filled[i] - m
            resid[i, j] = r
            absr[i] = abs(r)
        a = 0
        b = min(first + chunk, n)  # first + chunk lies in (0, chunk]
        while a < n:
            sigma = 1.4826 * _chunk_median(absr, a, b, buf)
            limit = max(threshold, mad_factor * sigma)
            for i in range(a, b):
                spike[i, j] = (absr[i] > limit) and np.isfinite(x[i, j])
            a = b
            b = min(b + chunk, n)
    return resid, spike


@njit(cache=True, nogil=True)
def bridge_gaps(x, max_gap):
    """Bridge the NaN runs of at most ``max_gap`` rows inside each column of ``x`` (n, k) in place
    by linear interpolation between the neighbours (runs touching an end stay NaN); returns the
    bridged samples, bool (n, k). One pass over the rows (every column at once)."""
    n, k = x.shape
    bridged = np.zeros((n, k), dtype=np.bool_)
    start = np.full(k, -1)  # first row of each column's current NaN run (-1: none)
    for i in range(n):
        for j in range(k):
            v = x[i, j]
            if np.isnan(v):
                if start[j] < 0:
                    start[j] = i
                continue
            s = start[j]
            if s < 0:
                continue
            start[j] = -1
            if s == 0 or i - s > max_gap:
                continue
            f0 = x[s - 1, j]
            slope = (v - f0) / (i - (s - 1))
            for t in range(s, i):
                x[t, j] = slope * (t - (s - 1)) + f0
                bridged[t, j] = True
    return bridged


@njit(cache=True, nogil=True)
def finite_copy(x):
    """A float copy of ``x`` (n, k) with every sample not finite NaN, and those samples (n, k) bool."""
    n, k = x.shape
    out = np.empty((n, k))
    bad = np.empty((n, k), dtype=np.bool_)
    for i in range(n):
        for j in range(k):
            v = x[i, j]
            ok = np.isfinite(v)
            out[i, j] = v if ok else np.nan
            bad[i, j] = not ok
    return out, bad


@njit(cache=True, nogil=True)
def crowded_rows(flags, max_count):
    """Rows (n,) bool of ``flags`` (n, k) with more than ``max_count`` set."""
    n, k = flags.shape
    out = np.empty(n, dtype=np.bool_)
    for i in range(n):
        c = 0
        for j in range(k):
            c += flags[i, j]
        out[i] = c > max_count
    return out


@njit(cache=True, nogil=True)
def remove_samples(x, spike, multi):
    """NaN into ``x`` (n, k) in place at the samples ``spike`` (n, k) and on the rows ``multi`` (n,)."""
    n, k = x.shape
    for i in range(n):
        for j in range(k):
            if spike[i, j] or multi[i]:
                x[i, j] = np.nan
