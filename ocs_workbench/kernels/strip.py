"""The simulator's strip on its springs in one pass per sample (for :mod:`ocs_workbench.simulate.dynamics`).

Per sample: the contact point's element and Hermite values, the gathered tables, the modal loads,
one step of each modal oscillator (direct form II transposed, scipy ``lfilter``'s arithmetic in
its order) and the deflections at the lasers and the contact points. The numpy reference (the
einsum/``lfilter`` path this replaces) is in tests/test_kernels_strip.py.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _hermite(nodes, x, nv):
    """Element index of ``x`` (``searchsorted(nodes, x, 'right') - 1``, clipped) and its 4 Hermite
    values into ``nv``."""
    lo, hi = 0, nodes.shape[0]
    while lo < hi:  # first node > x
        mid = (lo + hi) // 2
        if nodes[mid] <= x:
            lo = mid + 1
        else:
            hi = mid
    e = min(max(lo - 1, 0), nodes.shape[0] - 2)
    h = nodes[e + 1] - nodes[e]
    s = (x - nodes[e]) / h
    s2 = s * s
    s3 = s * s * s
    nv[0] = 1 - 3 * s2 + 2 * s3
    nv[1] = h * (s - 2 * s2 + s3)
    nv[2] = 3 * s2 - 2 * s3
    nv[3] = h * (s3 - s2)
    return e


@njit(cache=True, nogil=True, inline="always")
def _gather(table_e, e, nv, out):
    for m in range(out.shape[0]):
        out[m] = (
            nv[0] * table_e[e, 0, m] + nv[1] * table_e[e, 1, m] + nv[2] * table_e[e, 2, m] + nv[3] * table_e[e, 3, m]
        )


@njit(cache=True, nogil=True, inline="always")
def _bilinear(mat, i0, j0, nv1, nv2):
    """``nv1 @ mat[i0:i0+4, j0:j0+4] @ nv2``."""
    acc = 0.0
    for i in range(4):
        row = 0.0
        for j in range(4):
            row += mat[i0 + i, j0 + j] * nv2[j]
        acc += nv1[i] * row
    return acc


@njit(cache=True, nogil=True, inline="always")
def _any_nonzero(v):
    for i in range(v.shape[0]):
        if v[i] != 0.0:
            return True
    return False


@njit(cache=True, nogil=True)
def strip_step(x_c, force, frame_acc, roll_acc, x2, f2, second, nodes, table_e, resid, ba, zi, coef, u_l, u_c, u_2):
    """One block of the strip's relative deflection (down-positive, m), in place.

    Parameters
    ----------
    x_c, force, frame_acc, roll_acc : (n,)
        Contact position (m), force (N), frame heave (m/s²) and roll (rad/s²) accelerations.
    x2, f2 : (n,)
        The second wire's position and force (read only when ``second``).
    nodes : (n_nodes,)
        Node positions, m, increasing.
    table_e : (n_elements, 4, n_modes + n_lasers + 2)
        Per-element rows of ``[Φ | R Nₗᵀ | R M e_h | R M e_p]``.
    resid : (n_dof, n_dof)
        Residual flexibility R.
    ba : (n_modes, 5)
        Oscillators' ``(b0, b1, b2, a1, a2)``, normalised by ``a0``.
    zi : (n_modes, 2)
        Oscillators' states, updated in place.
    coef : (n_lasers + 4, max(n_modes, n_lasers))
        Φ at the lasers, gʰ, gᵖ and the residual inertia terms at the lasers (:func:`pack_coefficients`).
    u_l : (n, n_lasers), u_c, u_2 : (n,)
        Outputs: the lasers, the contact point, the second contact point.
    """
    n = x_c.shape[0]
    n_m = ba.shape[0]
    n_l = u_l.shape[1]
    n_t = table_e.shape[2]
    has_frame = _any_nonzero(frame_acc)
    has_roll = _any_nonzero(roll_acc)
    phi_l = coef[:n_l]  # (n_l, n_m)
    g_heave = coef[n_l]
    g_pitch = coef[n_l + 1]
    res_l_heave = coef[n_l + 2]
    res_l_pitch = coef[n_l + 3]
    nv = np.empty(4)
    nv2 = np.empty(4)
    g = np.empty(n_t)
    g2 = np.empty(n_t)
    mf = np.empty(n_m)
    q = np.empty(n_m)
    for i in range(n):
        p = force[i]
        fa = frame_acc[i]
        ra = roll_acc[i]
        e = _hermite(nodes, x_c[i], nv)
        _gather(table_e, e, nv, g)
        for r in range(n_m):
            mf[r] = g[r] * p
        if has_frame:
            for r in range(n_m):
                mf[r] += fa * g_heave[r]
        if has_roll:
            for r in range(n_m):
                mf[r] += ra * g_pitch[r]
        e2 = 0
        if second:
            e2 = _hermite(nodes, x2[i], nv2)
            _gather(table_e, e2, nv2, g2)
            for r in range(n_m):
                mf[r] += g2[r] * f2[i]
        for r in range(n_m):  # lfilter's direct form II transposed
            xr = mf[r]
            y = zi[r, 0] + ba[r, 0] * xr
            zi[r, 0] = zi[r, 1] + xr * ba[r, 1] - y * ba[r, 3]
            zi[r, 1] = xr * ba[r, 2] - y * ba[r, 4]
            q[r] = y
        for lz in range(n_l):
            acc = 0.0
            for r in range(n_m):
                acc += q[r] * phi_l[lz, r]
            acc += g[n_m + lz] * p
            if has_frame:
                acc += fa * res_l_heave[lz]
            if has_roll:
                acc += ra * res_l_pitch[lz]
            if second:
                acc += g2[n_m + lz] * f2[i]
            u_l[i, lz] = acc
        acc = 0.0
        for r in range(n_m):
            acc += g[r] * q[r]
        acc += _bilinear(resid, 2 * e, 2 * e, nv, nv) * p
        if has_frame:
            acc += g[n_m + n_l] * fa
        if has_roll:
            acc += g[n_m + n_l + 1] * ra
        if second:
            acc += _bilinear(resid, 2 * e, 2 * e2, nv, nv2) * f2[i]
            a2 = 0.0
            for r in range(n_m):
                a2 += g2[r] * q[r]
            a2 += _bilinear(resid, 2 * e2, 2 * e2, nv2, nv2) * f2[i]
            a2 += _bilinear(resid, 2 * e2, 2 * e, nv2, nv) * p
            if has_frame:
                a2 += g2[n_m + n_l] * fa
            if has_roll:
                a2 += g2[n_m + n_l + 1] * ra
            u_2[i] = a2
        u_c[i] = acc


def pack_coefficients(
    phi_lasers: np.ndarray, g_heave: np.ndarray, g_pitch: np.ndarray, res_l_heave: np.ndarray, res_l_pitch: np.ndarray
) -> np.ndarray:
    """One (n_lasers + 4, max(n_modes, n_lasers)) table for :func:`strip_step`: rows Φₗ, gʰ, gᵖ
    (modes) and R-terms at the lasers (lasers), zero-padded."""
    n_l, n_m = phi_lasers.shape
    out = np.zeros((n_l + 4, max(n_m, n_l)))
    out[:n_l, :n_m] = phi_lasers
    out[n_l, :n_m] = g_heave
    out[n_l + 1, :n_m] = g_pitch
    out[n_l + 2, :n_l] = res_l_heave
    out[n_l + 3, :n_l] = res_l_pitch
    return out


@njit(cache=True, nogil=True)
def oscillator_bank(ba, zi, u, out):
    """Each column of ``u`` (n, n_osc) through its oscillator (``ba`` (n_osc, 5), states ``zi``
    (n_osc, 2) carried in place) into ``out``: ``lfilter``'s direct form II transposed."""
    for r in range(ba.shape[0]):
        b0, b1, b2, a1, a2 = ba[r, 0], ba[r, 1], ba[r, 2], ba[r, 3], ba[r, 4]
        z0, z1 = zi[r, 0], zi[r, 1]
        for i in range(u.shape[0]):
            x = u[i, r]
            y = z0 + b0 * x
            z0 = z1 + x * b1 - y * a1
            z1 = x * b2 - y * a2
            out[i, r] = y
        zi[r, 0], zi[r, 1] = z0, z1


@njit(cache=True, nogil=True)
def heights_in_place(b0, theta, x, u):
    """``u[i, j] ← (b0[i] + theta[i]·x[j]) − u[i, j]``: the strip underside's height from the
    frame's line and the down-positive deflection ``u`` (n, n_points), m, in place."""
    for i in range(u.shape[0]):
        for j in range(u.shape[1]):
            u[i, j] = (b0[i] + theta[i] * x[j]) - u[i, j]


@njit(cache=True, nogil=True)
def frame_plane(b0, theta, x, out):
    """``out[i, j] = b0[i] + theta[i]·x[j]``: the frame's line at the points ``x``, m."""
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            out[i, j] = b0[i] + theta[i] * x[j]


@njit(cache=True, nogil=True)
def ranges_f32(z, base_m, offsets_mm, out, col0):
    """``out[:, col0 + j] = float32(1000·(z[:, j] − base_m) − offsets_mm[j])``: laser ranges, mm."""
    for j in range(z.shape[1]):
        for i in range(z.shape[0]):
            out[i, col0 + j] = np.float32(1000.0 * (z[i, j] - base_m) - offsets_mm[j])


@njit(cache=True, nogil=True)
def add_noise_f32(out, noise, scale):
    """``out += noise · scale`` in float32 (the product rounded to float32 first, as numpy's
    ``noise *= scale; out += noise``); ``noise`` (n, m) row-major, ``out`` any layout."""
    for j in range(out.shape[1]):
        for i in range(out.shape[0]):
            out[i, j] = out[i, j] + np.float32(noise[i, j] * scale)


@njit(cache=True, nogil=True)
def abs_max_rows(x, a, e):
    """``np.max(np.abs(x[a:e]), axis=1)`` (NaN if a row holds one), shape (e − a,)."""
    out = np.empty(e - a)
    for i in range(a, e):
        m = 0.0
        for j in range(x.shape[1]):
            v = abs(x[i, j])
            if v > m or np.isnan(v):
                m = v
                if np.isnan(v):
                    break
        out[i - a] = m
    return out


@njit(cache=True, nogil=True)
def periodic_force(s, length_m, mean_N, span_ratio, dropper_ratio, dropper_spacing_m, out):
    """``out = mean_N·(1 + span_ratio·cos(2πs) + dropper_ratio·cos(2πs·n_d))``, ``n_d`` =
    ``max(1, round(length_m / dropper_spacing_m))`` (numpy's operations in its order)."""
    two_pi = 2 * np.pi
    for i in range(s.shape[0]):
        n_d = max(1.0, np.rint(length_m[i] / dropper_spacing_m))
        shape = 1.0 + span_ratio * np.cos(two_pi * s[i]) + dropper_ratio * np.cos(two_pi * s[i] * n_d)
        out[i] = mean_N[i] * shape
