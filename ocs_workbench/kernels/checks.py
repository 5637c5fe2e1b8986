"""The self-checks' per-row work in one pass each (:mod:`ocs_workbench.estimate.selfcheck`,
:mod:`ocs_workbench.estimate.frozen`): the fit's per-laser residual, the offset tracker's chunk
medians of the deleted and studentised residuals, the model-misfit ratio (row means, chunk
means, running median), the stuck and frozen readings' runs. No (rows, lasers) temporaries.

The numbers are numpy's: medians are exact (a selection, the mean of the two middle values for an
even count), sums over a row or a chunk follow numpy's pairwise summation (:func:`pairwise_sum`),
the gap filling is ``np.interp``'s formula (tests/test_kernels_checks.py compares with the numpy
reference, tests/selfcheck_reference.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .tables import element_of


@njit(cache=True, nogil=True)
def _block_sum(a, lo, n):
    """numpy's pairwise sum of a[lo : lo + n] for n ≤ 128: sequential below 8 values, else 8
    accumulators and the rest added one by one."""
    if n < 8:
        s = 0.0
        for i in range(lo, lo + n):
            s += a[i]
        return s
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - n % 8:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    s = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        s += a[lo + i]
        i += 1
    return s


@njit(cache=True, nogil=True)
def pairwise_sum(a, lo, n):
    """``np.add.reduce`` of a[lo : lo + n] (1-D, float) in numpy's order: blocks of ≤ 128 values
    (:func:`_block_sum`), longer ranges as the sum of their halves (the first a multiple of 8),
    evaluated with an explicit stack (numba's cache does not load self-recursive functions)."""
    if n <= 128:
        return _block_sum(a, lo, n)
    los = np.empty(64, dtype=np.int64)
    ns = np.empty(64, dtype=np.int64)
    state = np.zeros(64, dtype=np.int64)
    vals = np.empty(64)
    sp, vp = 1, 0
    los[0], ns[0] = lo, n
    while sp > 0:
        t = sp - 1
        half = ns[t] // 2
        half -= half % 8
        if ns[t] <= 128:
            vals[vp] = _block_sum(a, los[t], ns[t])
            vp += 1
            sp -= 1
        elif state[t] == 0:
            state[t] = 1
            los[sp], ns[sp], state[sp] = los[t], half, 0
            sp += 1
        elif state[t] == 1:
            state[t] = 2
            los[sp], ns[sp], state[sp] = los[t] + half, ns[t] - half, 0
            sp += 1
        else:
            vals[vp - 2] = vals[vp - 2] + vals[vp - 1]
            vp -= 1
            sp -= 1
    return vals[0]


@njit(cache=True, nogil=True)
def select_kth(a, n, k):
    """The element of rank ``k`` of a[:n] (no NaN), reordering a[:n] so that a[:k] ≤ a[k] ≤ a[k+1:n]:
    quickselect with a median-of-three pivot and branch-free Lomuto partitions (the values below
    the pivot, then those equal to it: ties end the search), insertion sort below 16 values."""
    lo, hi = 0, n - 1
    while hi - lo >= 16:
        mid = (lo + hi) >> 1
        if a[mid] < a[lo]:
            a[mid], a[lo] = a[lo], a[mid]
        if a[hi] < a[lo]:
            a[hi], a[lo] = a[lo], a[hi]
        if a[hi] < a[mid]:
            a[hi], a[mid] = a[mid], a[hi]
        a[mid], a[hi] = a[hi], a[mid]  # the median of the three is the pivot, at hi
        pivot = a[hi]
        s = lo
        for i in range(lo, hi):  # a[lo:s] < pivot <= a[s:i]
            v = a[i]
            a[i] = a[s]
            a[s] = v
            s += v < pivot
        if k < s:
            hi = s - 1
            continue
        e = s
        for i in range(s, hi + 1):  # a[s:e] == pivot <= a[e:i]
            v = a[i]
            a[i] = a[e]
            a[e] = v
            e += v <= pivot
        if k < e:
            return pivot
        lo = e
    for i in range(lo + 1, hi + 1):
        v = a[i]
        j = i - 1
        while j >= lo and a[j] > v:
            a[j + 1] = a[j]
            j -= 1
        a[j + 1] = v
    return a[k]


@njit(cache=True, nogil=True)
def median_of(a, n):
    """``np.median`` of a[:n] (no NaN; a[:n] reordered); NaN when n = 0."""
    if n == 0:
        return np.nan
    k = n // 2
    v = select_kth(a, n, k)
    if n % 2:
        return v
    lower = a[0]
    for i in range(1, k):  # the largest of the lower half: the other middle value
        lower = max(lower, a[i])
    return (lower + v) / 2.0


@njit(cache=True, nogil=True)
def residual_at(vs, coef, nodes, inv_h, a, p, off, with_offset):
    """r = vs − (p·G + off) per row and laser, shape (n, L), column-major (the self-checks work
    laser by laser; NaN where the fit gave none), with G at the positions ``a`` (n,) (m; not
    finite taken as 0) evaluated per row from the cubics ``coef`` (n_el, 4, L) inside the pass
    (by Horner from the top, as :func:`~ocs_workbench.kernels.tables.horner_rows`)."""
    n, n_l = vs.shape
    n_c = coef.shape[1]
    out = np.empty((n_l, n)).T
    for i in range(n):
        x = a[i] if np.isfinite(a[i]) else 0.0
        e = element_of(nodes, x)
        s = (x - nodes[e]) * inv_h[e]
        for j in range(n_l):
            g = coef[e, n_c - 1, j]
            for d in range(n_c - 2, -1, -1):
                g = g * s + coef[e, d, j]
            f = p[i] * g
            if with_offset:
                f = f + off[i]
            out[i, j] = vs[i, j] - f
    return out


@njit(cache=True, nogil=True)
def _chunk_values(r, lev, use, c, chunk, j, studentised, buf):
    """Laser ``j``'s finite deleted residuals −r/(1 − h) (or, ``studentised``, r/√(1 − h)) over
    the rows ``use`` of chunk ``c`` into ``buf``, 1 − h clipped to [0.05, 1]; their count."""
    m = 0
    for i in range(c * chunk, (c + 1) * chunk):
        if not use[i]:
            continue
        om = np.minimum(np.maximum(1.0 - lev[i, j], 0.05), 1.0)  # np.clip, NaN kept
        v = r[i, j] / np.sqrt(om) if studentised else -r[i, j] / om
        if np.isfinite(v):
            buf[m] = v
            m += 1
    return m


@njit(cache=True, nogil=True)
def offset_chunk_medians(r, lev, use, chunk, n_c):
    """Per chunk of ``chunk`` rows and laser, the median of the deleted residual −r/(1 − h) over
    the rows ``use``, shape (n_c, L); NaN where none, and on every laser of a chunk where a laser
    has fewer than chunk // 2. ``r``, ``lev`` (n, L); ``use`` (n,) bool."""
    n_l = r.shape[1]
    dc = np.empty((n_c, n_l))
    buf = np.empty(chunk)
    for c in range(n_c):
        enough = True
        for j in range(n_l):
            m = _chunk_values(r, lev, use, c, chunk, j, False, buf)
            dc[c, j] = median_of(buf, m)
            enough &= m >= chunk // 2
        if not enough:
            dc[c, :] = np.nan
    return dc


@njit(cache=True, nogil=True)
def studentised_chunk_medians(r, lev, use, chunk, wanted):
    """|median| of the studentised residual r/√(1 − h) over the rows ``use`` per chunk and laser,
    shape (n_c, L), on the chunks ``wanted`` (n_c,) bool only (NaN elsewhere and where none)."""
    n_c, n_l = wanted.shape[0], r.shape[1]
    zc = np.full((n_c, n_l), np.nan)
    buf = np.empty(chunk)
    for c in range(n_c):
        if wanted[c]:
            for j in range(n_l):
                zc[c, j] = abs(median_of(buf, _chunk_values(r, lev, use, c, chunk, j, True, buf)))
    return zc


@njit(cache=True, nogil=True)
def running_median_finite(x, size):
    """``scipy.ndimage.median_filter(x, size=size, mode="nearest")`` of a 1-D ``x`` (n,) without
    NaN, by a sliding sorted window (one removal and one insertion per row): the element of rank
    ``size // 2`` of the window [i − size//2, i + size − size//2 − 1], the ends held."""
    n = x.shape[0]
    out = np.empty(n)
    if n == 0:
        return out
    lo = size // 2
    w = np.empty(size)
    for t in range(size):
        w[t] = x[min(max(t - lo, 0), n - 1)]
    w.sort()
    out[0] = w[lo]
    for i in range(1, n):
        old = x[min(max(i - 1 - lo, 0), n - 1)]
        new = x[min(max(i - lo + size - 1, 0), n - 1)]
        if old != new:
            a, b = 0, size  # remove one ``old``: the first not below it
            while a < b:
                m = (a + b) >> 1
                if w[m] < old:
                    a = m + 1
                else:
                    b = m
            p = a
            if new > old:  # shift left over the values below ``new``
                while p + 1 < size and w[p + 1] < new:
                    w[p] = w[p + 1]
                    p += 1
            else:
                while p > 0 and w[p - 1] > new:
                    w[p] = w[p - 1]
                    p -= 1
            w[p] = new
        out[i] = w[lo]
    return out


@njit(cache=True, nogil=True)
def fill_linear_into(col, out, empty_value):
    """``np.interp(arange(n), finite rows, their values)`` of a 1-D ``col`` (n,) into ``out``
    (n,): NaN filled linearly between the finite neighbours, the ends held; all NaN:
    ``empty_value`` everywhere."""
    n = col.shape[0]
    prev = -1
    for i in range(n):
        v = col[i]
        if not np.isfinite(v):
            continue
        if prev < 0:
            for t in range(i):
                out[t] = v
        elif i - prev > 1:
            f0 = col[prev]
            slope = (v - f0) / (i - prev)
            for t in range(prev + 1, i):
                out[t] = slope * (t - prev) + f0
        out[i] = v
        prev = i
    if prev < 0:
        out[:] = empty_value
    else:
        for t in range(prev + 1, n):
            out[t] = col[prev]


@njit(cache=True, nogil=True)
def fill_linear(col):
    """:func:`fill_linear_into` of ``col`` (n,) into a new array; all NaN stays all NaN."""
    out = np.empty(col.shape[0])
    fill_linear_into(col, out, np.nan)
    return out


@njit(cache=True, nogil=True)
def nan_running_median(col, size):
    """The running median (:func:`running_median_finite`) of ``col`` (n,) with its NaN filled
    linearly first (:func:`fill_linear`); all NaN: NaN."""
    filled = fill_linear(col)
    if col.shape[0] == 0 or np.isnan(filled[0]):
        return filled
    return running_median_finite(filled, size)


@njit(cache=True, nogil=True)
def misfit_rows(r, sigma, skip, c, w):
    """The model-misfit ratio per row (n,): the mean over the lasers of (r/σ)² (finite terms; NaN
    where none or on rows ``skip``), its means over chunks of ``c`` rows (NaN unless more than
    c // 2 rows count), their running median over ``w`` chunks (gaps filled linearly), back at
    every row counted (NaN elsewhere and in chunks without a mean). ``r`` (n, L), ``sigma`` (L,)."""
    n, n_l = r.shape
    q = np.empty(n)
    row = np.empty(n_l)
    for i in range(n):
        cnt = 0
        for j in range(n_l):
            z2 = (r[i, j] / sigma[j]) ** 2 if not skip[i] else np.nan
            if np.isfinite(z2):
                row[j] = z2
                cnt += 1
            else:
                row[j] = 0.0
        q[i] = pairwise_sum(row, 0, n_l) / cnt if cnt > 0 else np.nan
    n_c = -(-n // c)
    mean_c = np.empty(n_c)
    part = np.zeros(c)
    for k in range(n_c):
        m = 0
        for t in range(c):
            i = k * c + t
            if i < n and np.isfinite(q[i]):
                part[t] = q[i]
                m += 1
            else:
                part[t] = 0.0
        mean_c[k] = pairwise_sum(part, 0, c) / max(m, 1) if m > c // 2 else np.nan
    smooth = nan_running_median(mean_c, w)
    out = np.empty(n)
    for i in range(n):
        k = i // c
        out[i] = smooth[k] if np.isfinite(q[i]) and np.isfinite(mean_c[k]) else np.nan
    return out
