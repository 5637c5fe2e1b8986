"""The recording's strip view in display coordinates (issue 19): for each strip frame, the frame
line's and the fitted shape's points, the lasers' points, the contact points on the drawn shape
and the force arrows, packed as ragged rows in one pass (the numpy formulation made some forty
passes over (frames, points, 2) temporaries). Bit-equal, float32 where numpy rounds to float32;
numpy reference: tests/test_recording_columns.py."""

from __future__ import annotations

import numpy as np
from numba import njit

BIG = np.finfo(np.float64).max


@njit(cache=True, nogil=True, inline="always")
def _display_y(height, b0, scale):
    """Screen-down display y (float32) of a height above rail, m."""
    return np.float32(-(height - b0) * scale)


@njit(cache=True, nogil=True, inline="always")
def _finite_or(v):
    """``np.nan_to_num`` of one float64: NaN → 0, ±inf → ±the largest float."""
    if np.isnan(v):
        return 0.0
    if v == np.inf:
        return BIG
    if v == -np.inf:
        return -BIG
    return v


@njit(cache=True, nogil=True)
def strip_drawing(shape_h, x, b0, b1, springs, laser_x, laser_h, a, force, valid, scale, half, force_scale):
    """The strip frames of ``k`` rows as ragged display rows.

    Parameters
    ----------
    shape_h : ndarray, shape (k, n)
        Fitted underside heights at ``x`` (n,) m, m above rail (NaN: not solved).
    b0, b1 : ndarray, shape (k,)
        Spring-base line, m above rail and m/m.
    springs : ndarray, shape (2,)
        Spring positions across the strip, m.
    laser_x : ndarray, shape (L,); laser_h : ndarray, shape (k, L)
        Laser positions (m) and measured underside heights (m above rail, NaN: dropout).
    a, force : ndarray, shape (k, 2)
        Contact positions (m) and loads (N) per wire (NaN: none).
    valid : ndarray of bool, shape (k,)
    scale, half, force_scale : float
        Deflection exaggeration, half the strip length (m), arrow length per newton (m/N).

    Returns
    -------
    points (P, 2) f4, point_counts (k,) i4, lengths (Q,) i4, length_counts (k,) i4,
    lasers (M, 2) f4, laser_counts (k,) i4, contact (C, 2) f4, contact_counts (k,) i4,
    origins (C, 2) f4, vectors (C, 2) f4
        Per row: the frame line's 2 points (when finite) then the shape's n (when all finite),
        the number of points of each of those strips, the lasers that read, and per wire with a
        drawn contact its point on the shape, the arrow's origin and vector.
    """
    k, n = shape_h.shape
    nl = laser_x.shape[0]
    points = np.empty((k * (n + 2), 2), np.float32)
    lengths = np.empty(2 * k, np.int32)
    lasers = np.empty((k * nl, 2), np.float32)
    contact = np.empty((2 * k, 2), np.float32)
    origins = np.empty((2 * k, 2), np.float32)
    vectors = np.empty((2 * k, 2), np.float32)
    counts = np.zeros((4, k), np.int32)
    shape_y = np.empty(n, np.float32)
    np_, nq, nm, nc = 0, 0, 0, 0
    for r in range(k):
        shape_ok = True
        for i in range(n):
            shape_y[i] = _display_y(shape_h[r, i], b0[r], scale)
            if not (np.isfinite(shape_y[i]) and np.isfinite(np.float32(x[i]))):
                shape_ok = False
        fy0 = _display_y(b0[r] + b1[r] * springs[0], b0[r], scale)
        fy1 = _display_y(b0[r] + b1[r] * springs[1], b0[r], scale)
        fx0, fx1 = np.float32(springs[0]), np.float32(springs[1])
        if np.isfinite(fy0) and np.isfinite(fy1) and np.isfinite(fx0) and np.isfinite(fx1):
            points[np_, 0], points[np_, 1] = fx0, fy0
            points[np_ + 1, 0], points[np_ + 1, 1] = fx1, fy1
            np_ += 2
            lengths[nq] = 2
            nq += 1
            counts[0, r] += 2
            counts[1, r] += 1
        if shape_ok:
            for i in range(n):
                points[np_, 0], points[np_, 1] = np.float32(x[i]), shape_y[i]
                np_ += 1
            lengths[nq] = n
            nq += 1
            counts[0, r] += n
            counts[1, r] += 1
        for j in range(nl):
            ly, lx = _display_y(laser_h[r, j], b0[r], scale), np.float32(laser_x[j])
            if np.isfinite(ly) and np.isfinite(lx):
                lasers[nm, 0], lasers[nm, 1] = lx, ly
                nm += 1
                counts[2, r] += 1
        for w in range(2):
            u = (_finite_or(a[r, w]) + half) / (2 * half) * (n - 1)
            u = min(max(u, 0.0), float(n - 1))
            i0 = min(int(np.floor(u)), n - 2)
            wt = np.float32(u - i0)
            yc = shape_y[i0] * (np.float32(1.0) - wt) + shape_y[i0 + 1] * wt
            if shape_ok and valid[r] and np.isfinite(a[r, w]) and np.isfinite(force[r, w]):
                vy = np.float32(force[r, w] * force_scale)
                cx = np.float32(a[r, w])
                contact[nc, 0], contact[nc, 1] = cx, yc
                origins[nc, 0], origins[nc, 1] = cx - np.float32(0.0), yc - vy
                vectors[nc, 0], vectors[nc, 1] = np.float32(0.0), vy
                nc += 1
                counts[3, r] += 1
    return (points[:np_], counts[0], lengths[:nq], counts[1], lasers[:nm], counts[2], contact[:nc], counts[3],
            origins[:nc], vectors[:nc])  # fmt: skip
