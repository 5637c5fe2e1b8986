"""The self-checks' per-row work (:mod:`ocs_workbench.estimate.selfcheck`): the fit's leverage,
medians over chunks ignoring NaN, and the lasers' robust noise, each one pass without the
(rows, lasers, unknowns) temporaries of the numpy formulation.

Medians are exact (the middle value, or the mean of the two middle values), so they equal numpy's
(the long ones are left to numpy's introselect: numba's median is several times slower on them);
the leverage inverts a 2×2 or 3×3 matrix by Gauss–Jordan elimination with partial pivoting,
unrolled in registers (bit-equal to the generic loops, tests/selfcheck_reference.py), equal to
LAPACK's inverse to rounding (tests/test_kernels_robust.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .pointload import green_and_slope_at


@njit(cache=True, nogil=True, inline="always")
def _invert2(m00, m01, m10, m11):
    """The inverse of [[m00, m01], [m10, m11]] by Gauss–Jordan elimination with partial pivoting
    (tests/selfcheck_reference.py ``invert_small``), unrolled, the same operations in the same
    order (pivot, scale, eliminate per column); returns (i00, i01, i10, i11)."""
    i00, i01, i10, i11 = 1.0, 0.0, 0.0, 1.0
    if abs(m10) > abs(m00):
        m00, m01, m10, m11 = m10, m11, m00, m01
        i00, i01, i10, i11 = i10, i11, i00, i01
    d = m00
    m00, m01, i00, i01 = m00 / d, m01 / d, i00 / d, i01 / d
    f = m10
    if f != 0.0:
        m10, m11, i10, i11 = m10 - f * m00, m11 - f * m01, i10 - f * i00, i11 - f * i01
    d = m11
    m10, m11, i10, i11 = m10 / d, m11 / d, i10 / d, i11 / d
    f = m01
    if f != 0.0:
        i00, i01 = i00 - f * i10, i01 - f * i11
    return i00, i01, i10, i11


@njit(cache=True, nogil=True, inline="always")
def _scaled(r, d):
    return (r[0] / d, r[1] / d, r[2] / d, r[3] / d, r[4] / d, r[5] / d)


@njit(cache=True, nogil=True, inline="always")
def _eliminated(r, f, q):
    return (r[0] - f * q[0], r[1] - f * q[1], r[2] - f * q[2], r[3] - f * q[3], r[4] - f * q[4], r[5] - f * q[5])


@njit(cache=True, nogil=True, inline="always")
def _invert3(r0, r1, r2):
    """The inverse of a 3×3 matrix as :func:`_invert2`, unrolled on its rows held with the inverse's, (a_r0, a_r1,
    a_r2, inv_r0, inv_r1, inv_r2) each, the same operations in the same order (pivot, swap,
    scale, eliminate per column); returns the inverse's rows (3-tuples)."""
    # column 0
    if abs(r1[0]) > abs(r0[0]):
        if abs(r2[0]) > abs(r1[0]):
            r0, r2 = r2, r0
        else:
            r0, r1 = r1, r0
    elif abs(r2[0]) > abs(r0[0]):
        r0, r2 = r2, r0
    r0 = _scaled(r0, r0[0])
    if r1[0] != 0.0:
        r1 = _eliminated(r1, r1[0], r0)
    if r2[0] != 0.0:
        r2 = _eliminated(r2, r2[0], r0)
    # column 1
    if abs(r2[1]) > abs(r1[1]):
        r1, r2 = r2, r1
    r1 = _scaled(r1, r1[1])
    if r0[1] != 0.0:
        r0 = _eliminated(r0, r0[1], r1)
    if r2[1] != 0.0:
        r2 = _eliminated(r2, r2[1], r1)
    # column 2
    r2 = _scaled(r2, r2[2])
    if r0[2] != 0.0:
        r0 = _eliminated(r0, r0[2], r2)
    if r1[2] != 0.0:
        r1 = _eliminated(r1, r1[2], r2)
    return (r0[3], r0[4], r0[5]), (r1[3], r1[4], r1[5]), (r2[3], r2[4], r2[5])


@njit(cache=True, nogil=True, inline="always")
def _leverage_row(g, dg, p, with_offset, ridge, j0, j1, out):
    """One row of :func:`leverage_rows`: ``out`` (L,) from G ``g`` and dG/da ``dg`` (L,) and the
    force ``p``; ``j0``, ``j1`` (L,) scratch."""
    n_l = g.shape[0]
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    for j in range(n_l):
        j0[j] = g[j]
        j1[j] = p * dg[j]
        s0 += j0[j] ** 2
        s1 += j1[j] ** 2
        s2 += 1.0
    n0, n1, c2 = np.sqrt(s0), np.sqrt(s1), 1.0  # the constant column: 1/√L after normalising
    for j in range(n_l):
        if n0 > 0:
            j0[j] /= n0
        if n1 > 0:
            j1[j] /= n1
    if with_offset and np.sqrt(s2) > 0:
        c2 /= np.sqrt(s2)
    t00 = t01 = t11 = t02 = t12 = t22 = 0.0
    for j in range(n_l):
        t00 += j0[j] * j0[j]
        t01 += j0[j] * j1[j]
        t11 += j1[j] * j1[j]
        t02 += j0[j] * c2
        t12 += j1[j] * c2
        t22 += c2 * c2
    if not with_offset:  # the 2×2 inverse in registers (:func:`_invert2`)
        i00, i01, i10, i11 = _invert2(t00 + ridge, t01 + 0.0, t01 + 0.0, t11 + ridge)
        for j in range(n_l):
            a0, a1 = j0[j], j1[j]
            u0 = (0.0 + a0 * i00) + a1 * i10
            u1 = (0.0 + a0 * i01) + a1 * i11
            out[j] = (0.0 + u0 * a0) + u1 * a1
        return
    m01, m02, m12 = t01 + 0.0, t02 + 0.0, t12 + 0.0  # the 3×3 inverse in registers, unrolled likewise
    v0, v1, v2 = _invert3((t00 + ridge, m01, m02, 1.0, 0.0, 0.0), (m01, t11 + ridge, m12, 0.0, 1.0, 0.0),
                          (m02, m12, t22 + ridge, 0.0, 0.0, 1.0))  # fmt: skip
    for j in range(n_l):
        a0, a1 = j0[j], j1[j]
        u0 = ((0.0 + a0 * v0[0]) + a1 * v1[0]) + c2 * v2[0]
        u1 = ((0.0 + a0 * v0[1]) + a1 * v1[1]) + c2 * v2[1]
        u2 = ((0.0 + a0 * v0[2]) + a1 * v1[2]) + c2 * v2[2]
        out[j] = ((0.0 + u0 * a0) + u1 * a1) + u2 * c2


@njit(cache=True, nogil=True)
def leverage_rows(g, dg, p, with_offset, ridge):
    """Diagonal of the linearised hat matrix of the point-load fit at each laser, shape (n, L).

    Parameters
    ----------
    g, dg : ndarray, shape (n, L)
        G(x_L, a) and dG/da at the fitted positions.
    p : ndarray, shape (n,)
        Fitted force (0 where none).
    with_offset : bool
        A third, constant column (the frame heave).
    ridge : float
        Added to the normal matrix's diagonal (the columns are normalised to unit length first).

    The Jacobian's columns [G, P·∂G/∂a, 1] held as two vectors and a constant, the normal matrix's
    upper triangle mirrored: the operations of the generic (L, k) formulation in its order, so equal
    to it bit for bit (tests/test_kernels_robust.py), in fewer passes.
    """
    n, n_l = g.shape
    out = np.empty((n, n_l))
    j0 = np.empty(n_l)
    j1 = np.empty(n_l)
    for i in range(n):
        _leverage_row(g[i], dg[i], p[i], with_offset, ridge, j0, j1, out[i])
    return out


@njit(cache=True, nogil=True)
def leverage_at(coef, nodes, inv_h, a, p, with_offset, ridge):
    """:func:`leverage_rows` at the positions ``a`` (n,) (m; not finite taken as 0) with the force
    ``p`` (n,) (N; as ``np.nan_to_num``), G and dG/da evaluated per row from the cubics (n_el, 4, L) (as
    :func:`~ocs_workbench.kernels.pointload.green_and_slope_rows`) rather than as (n, L) inputs."""
    n = a.shape[0]
    n_l = coef.shape[2]
    out = np.empty((n, n_l))
    g = np.empty(n_l)
    dg = np.empty(n_l)
    j0 = np.empty(n_l)
    j1 = np.empty(n_l)
    for i in range(n):
        ai = a[i] if np.isfinite(a[i]) else 0.0
        pi = p[i]
        if np.isnan(pi):
            pi = 0.0
        elif np.isinf(pi):
            pi = 1.7976931348623157e308 if pi > 0 else -1.7976931348623157e308
        green_and_slope_at(coef, nodes, inv_h, ai, g, dg)
        _leverage_row(g, dg, pi, with_offset, ridge, j0, j1, out[i])
    return out


@njit(cache=True, nogil=True)
def chunk_nanmedian(x):
    """Median over axis 1 of ``x`` (n_c, chunk, L) ignoring NaN; NaN where a chunk has none."""
    n_c, m, n_l = x.shape
    out = np.empty((n_c, n_l))
    buf = np.empty(m)
    for c in range(n_c):
        for j in range(n_l):
            cnt = 0
            for t in range(m):
                v = x[c, t, j]
                if np.isfinite(v):
                    buf[cnt] = v
                    cnt += 1
            out[c, j] = np.median(buf[:cnt]) if cnt else np.nan
    return out


@njit(cache=True, nogil=True)
def noise_samples(residual, use, j):
    """Laser ``j``'s finite residuals over the rows ``use`` and their finite first differences
    (consecutive rows both used and finite), each compacted, shapes (m,), (m_d,).

    Parameters
    ----------
    residual : ndarray, shape (n, L)
    use : ndarray of bool, shape (n,)
    """
    n = residual.shape[0]
    col = np.empty(n)
    d = np.empty(max(n - 1, 0))
    nc = 0
    nd = 0
    prev = np.nan
    for i in range(n):
        v = residual[i, j] if use[i] else np.nan
        if np.isfinite(v):
            col[nc] = v
            nc += 1
        if i > 0:
            dv = v - prev
            if np.isfinite(dv):
                d[nd] = dv
                nd += 1
        prev = v
    return col[:nc], d[:nd]


@njit(cache=True, nogil=True)
def running_median_nearest(x, size):
    """``scipy.ndimage.median_filter(x, size=size, mode="nearest")`` of a 1-D ``x`` (n,): the
    element of rank ``size // 2`` of each window [i − size//2, i + size − size//2 − 1], the ends
    held (for an even ``size`` the upper of the two middle values, as scipy)."""
    n = x.shape[0]
    out = np.empty(n)
    w = np.empty(size)
    lo = size // 2
    for i in range(n):
        for t in range(size):
            w[t] = x[min(max(i - lo + t, 0), n - 1)]
        w.sort()
        out[i] = w[size // 2]
    return out


def median_finite(x: np.ndarray) -> float:
    """``np.median`` of a 1-D array without NaN, equal to it exactly and several times faster on
    long arrays: one single-kth partition and, for an even count, the largest of the lower half
    (numpy's median partitions at three ranks and copies); NaN for an empty array."""
    n = x.size
    if n == 0:
        return float("nan")
    k = n // 2
    p = np.partition(x, k)
    if n % 2:
        return float(p[k])
    return float((p[:k].max() + p[k]) / 2.0)


def median_in_place(p: np.ndarray) -> float:
    """:func:`median_finite` of ``p`` (1-D float, no NaN), partitioning ``p`` itself (no copy)."""
    n = p.size
    if n == 0:
        return float("nan")
    k = n // 2
    p.partition(k)
    if n % 2:
        return float(p[k])
    return float((p[:k].max() + p[k]) / 2.0)


def median_and_mad(x: np.ndarray, overwrite: bool = False) -> tuple[float, float]:
    """``median_finite(x)`` and ``median_finite(np.abs(x - median_finite(x)))`` of a 1-D float
    ``x`` without NaN, equal to them exactly: ``x`` (or, unless ``overwrite``, one copy) is
    partitioned, its absolute deviations taken in place and partitioned again; NaN, NaN when empty."""
    p = x if overwrite else np.array(x, dtype=float)
    med = median_in_place(p)
    np.subtract(p, med, out=p)
    np.abs(p, out=p)
    return med, median_in_place(p)
