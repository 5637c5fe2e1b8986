"""The measured frame's spring-base line and the strip's deflection from it, one pass per row.

The same operations as the numpy formulation kept in tests/test_kernels_frame.py: the line
through the first two frame lasers, b1 = (h1 − h0)/(x1 − x0), b0 = h0 − b1·x0; a row with one
frame laser left takes its height and no roll; the deflection v = (b0 + b1·x_L) − y_L.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def frame_deflection(frame_h, xf, x_l, laser_h):
    """Spring-base line (n, 2), rows with one (n,) bool, and the deflection (n, L).

    Parameters
    ----------
    frame_h : ndarray, shape (n, n_frame)
        Frame-laser heights above rail, m; NaN where missing.
    xf : ndarray, shape (n_frame,)
        Their positions across the strip, m.
    x_l : ndarray, shape (L,)
        The strip lasers' positions, m.
    laser_h : ndarray, shape (n, L)
        Strip underside heights at the lasers, m; NaN where missing.
    """
    n, n_f = frame_h.shape
    n_l = x_l.shape[0]
    line = np.empty((n, 2))
    ok = np.zeros(n, dtype=np.bool_)
    v = np.empty((n, n_l))
    for i in range(n):
        b0 = np.nan
        b1 = 0.0
        if n_f >= 2 and np.isfinite(frame_h[i, 0]) and np.isfinite(frame_h[i, 1]):
            b1 = (frame_h[i, 1] - frame_h[i, 0]) / (xf[1] - xf[0])
            b0 = frame_h[i, 0] - b1 * xf[0]
        else:
            for j in range(n_f):  # one frame laser left: no roll
                if np.isfinite(frame_h[i, j]):
                    b0 = frame_h[i, j]
                    break
        line[i, 0] = b0
        line[i, 1] = b1
        ok[i] = np.isfinite(b0)
        for j in range(n_l):
            v[i, j] = (b0 + b1 * x_l[j]) - laser_h[i, j]
    return line, ok, v


@njit(cache=True, nogil=True)
def line_minus(line, x_l, laser_h):
    """(b0 + b1·x_L) − y_L per row, shape (n, L), from the line (n, 2) (b0 m, b1 m/m), the
    lasers' positions ``x_l`` (L,) and heights ``laser_h`` (n, L): numpy's
    ``line[:, :1] + line[:, 1:] * x_l - laser_h`` in one pass, without its two temporaries."""
    n, n_l = laser_h.shape
    v = np.empty((n, n_l))
    for i in range(n):
        b0 = line[i, 0]
        b1 = line[i, 1]
        for j in range(n_l):
            v[i, j] = (b0 + b1 * x_l[j]) - laser_h[i, j]
    return v
