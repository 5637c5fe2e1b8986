"""Zero-phase biquad cascade: scipy's ``sosfiltfilt`` (odd padding, ``sosfilt_zi`` start) per channel
in one contiguous buffer, forward and backward, without scipy's padded copies and temporaries.

The arithmetic is scipy's (direct form II transposed, the same operations in the same order), so
the result equals scipy's to rounding (tests/test_kernels.py). A biquad recursion is bound by its
latency (each output waits for the previous one); two sections run fused per sample with their
states in registers, so the two chains overlap in the CPU (measured 1.8x one section at a time).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _pair(c, z, buf, backward):
    """Two biquads ``c`` (2, 5) = (b0, b1, b2, a1, a2) in cascade over ``buf`` (n,) in place, from
    its first (last, ``backward``) sample on, from the states ``z`` (2, 2)."""
    b0, b1, b2, a1, a2 = c[0, 0], c[0, 1], c[0, 2], c[0, 3], c[0, 4]
    e0, e1, e2, f1, f2 = c[1, 0], c[1, 1], c[1, 2], c[1, 3], c[1, 4]
    p0, p1, q0, q1 = z[0, 0], z[0, 1], z[1, 0], z[1, 1]
    n = buf.shape[0]
    step = -1 if backward else 1
    i = n - 1 if backward else 0
    for _ in range(n):
        x = buf[i]
        y = b0 * x + p0
        p0 = b1 * x - a1 * y + p1
        p1 = b2 * x - a2 * y
        u = e0 * y + q0
        q0 = e1 * y - f1 * u + q1
        q1 = e2 * y - f2 * u
        buf[i] = u
        i += step


@njit(cache=True, nogil=True)
def _cascade(sos, zi0, buf, backward):
    """All sections of ``sos`` over ``buf`` (n,) in place, two at a time; each section starts from
    its steady state for the cascade's first input (``sosfilt_zi(sos) * x[0]``, as scipy). An odd
    last section runs paired with an identity section (b0 = 1, the rest 0: exact)."""
    x_start = buf[buf.shape[0] - 1] if backward else buf[0]
    n_sec = sos.shape[0]
    for s in range(0, n_sec, 2):
        c = np.zeros((2, 5))
        z = np.zeros((2, 2))
        c[1, 0] = 1.0
        for k in range(min(2, n_sec - s)):
            c[k, 0], c[k, 1], c[k, 2], c[k, 3], c[k, 4] = (
                sos[s + k, 0],
                sos[s + k, 1],
                sos[s + k, 2],
                sos[s + k, 4],
                sos[s + k, 5],
            )
            z[k, 0] = zi0[s + k, 0] * x_start
            z[k, 1] = zi0[s + k, 1] * x_start
        _pair(c, z, buf, backward)


@njit(cache=True, nogil=True)
def _pair2(c, z, w, buf, backward):
    """:func:`_pair` on the two rows of ``buf`` (2, n) at once, from the states ``z`` and ``w``
    (2, 2) of row 0 and row 1: the same operations per row, two chains in flight instead of one."""
    b0, b1, b2, a1, a2 = c[0, 0], c[0, 1], c[0, 2], c[0, 3], c[0, 4]
    e0, e1, e2, f1, f2 = c[1, 0], c[1, 1], c[1, 2], c[1, 3], c[1, 4]
    p0, p1, q0, q1 = z[0, 0], z[0, 1], z[1, 0], z[1, 1]
    r0, r1, t0, t1 = w[0, 0], w[0, 1], w[1, 0], w[1, 1]
    n = buf.shape[1]
    step = -1 if backward else 1
    i = n - 1 if backward else 0
    for _ in range(n):
        x = buf[0, i]
        xx = buf[1, i]
        y = b0 * x + p0
        yy = b0 * xx + r0
        p0 = b1 * x - a1 * y + p1
        r0 = b1 * xx - a1 * yy + r1
        p1 = b2 * x - a2 * y
        r1 = b2 * xx - a2 * yy
        u = e0 * y + q0
        uu = e0 * yy + t0
        q0 = e1 * y - f1 * u + q1
        t0 = e1 * yy - f1 * uu + t1
        q1 = e2 * y - f2 * u
        t1 = e2 * yy - f2 * uu
        buf[0, i] = u
        buf[1, i] = uu
        i += step


@njit(cache=True, nogil=True)
def _cascade2(sos, zi0, buf, backward):
    """:func:`_cascade` on the two rows of ``buf`` (2, n) at once."""
    last = buf.shape[1] - 1
    xa = buf[0, last] if backward else buf[0, 0]
    xb = buf[1, last] if backward else buf[1, 0]
    n_sec = sos.shape[0]
    for s in range(0, n_sec, 2):
        c = np.zeros((2, 5))
        z = np.zeros((2, 2))
        w = np.zeros((2, 2))
        c[1, 0] = 1.0
        for k in range(min(2, n_sec - s)):
            c[k, 0], c[k, 1], c[k, 2], c[k, 3], c[k, 4] = (
                sos[s + k, 0],
                sos[s + k, 1],
                sos[s + k, 2],
                sos[s + k, 4],
                sos[s + k, 5],
            )
            z[k, 0] = zi0[s + k, 0] * xa
            z[k, 1] = zi0[s + k, 1] * xa
            w[k, 0] = zi0[s + k, 0] * xb
            w[k, 1] = zi0[s + k, 1] * xb
        _pair2(c, z, w, buf, backward)


@njit(cache=True, nogil=True)
def _extend(x, j, padlen, ext):
    """Row ``j`` of ``x`` (m, n) into ``ext`` (n + 2·padlen,) with odd extension at both ends."""
    n = x.shape[1]
    x0 = x[j, 0]
    x1 = x[j, n - 1]
    for i in range(padlen):
        ext[i] = 2.0 * x0 - x[j, padlen - i]
        ext[n + padlen + i] = 2.0 * x1 - x[j, n - 2 - i]
    ext[padlen : padlen + n] = x[j]


@njit(cache=True, nogil=True)
def sosfiltfilt_rows(sos, zi0, x, padlen):
    """Forward–backward filter of every row of ``x`` (m, n) with odd extension by ``padlen``.

    Parameters
    ----------
    sos : ndarray, shape (n_sections, 6)
        Second-order sections, a0 = 1.
    zi0 : ndarray, shape (n_sections, 2)
        ``scipy.signal.sosfilt_zi(sos)``: the steady state for a unit step.
    x : ndarray, shape (m, n), float64
        One signal per row, any layout (each row is copied into the padded buffer first; the
        layout scipy filters in is contiguous rows, the same values).
    padlen : int
        0 <= padlen < n.

    Returns
    -------
    ndarray, shape (m, n): ``scipy.signal.sosfiltfilt(sos, x, axis=-1, padtype="odd", padlen=padlen)``.
    """
    m, n = x.shape
    out = np.empty((m, n))
    ext = np.empty((2, n + 2 * padlen))
    j = 0
    while j + 1 < m:  # rows two at a time: two independent recursions overlap in the CPU
        _extend(x, j, padlen, ext[0])
        _extend(x, j + 1, padlen, ext[1])
        _cascade2(sos, zi0, ext, False)
        _cascade2(sos, zi0, ext, True)
        out[j] = ext[0, padlen : padlen + n]
        out[j + 1] = ext[1, padlen : padlen + n]
        j += 2
    if j < m:
        _extend(x, j, padlen, ext[0])
        _cascade(sos, zi0, ext[0], False)
        _cascade(sos, zi0, ext[0], True)
        out[j] = ext[0, padlen : padlen + n]
    return out
