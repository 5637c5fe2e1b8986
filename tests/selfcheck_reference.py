"""The numpy reference of the self-checks' per-row work (the production path is compiled,
:mod:`ocs_workbench.kernels.checks`): the code of ``estimate/selfcheck.py`` and
``estimate/frozen.py`` before those kernels (at cbce63c), with the older kernels it called replaced
by their numpy / scipy formulation, kept to test the kernels against (tests/test_kernels_checks.py)."""

from __future__ import annotations

import itertools

import numpy as np
import scipy.ndimage
from numba import njit

from ocs_workbench.estimate.selfcheck import (
    MISFIT_CHUNK_S,
    MISFIT_WINDOW_S,
    OFFSET_CHUNK_S,
    OFFSET_EXTEND_RATIO,
    OFFSET_MIN_M,
    OFFSET_PERSIST_S,
    OFFSET_WINDOW_S,
    STUCK_MAX_REPEAT_FRACTION,
    STUCK_MIN_S,
    OffsetStretch,
)


def chunk_median(x: np.ndarray) -> np.ndarray:
    """Median over axis 1 of (n_c, chunk, L) of the finite values; NaN where a chunk has none."""
    x = np.where(np.isfinite(x), x, np.nan)
    empty = ~np.isfinite(x).any(axis=1)
    filled = np.where(empty[:, None, :], 0.0, x)
    with np.errstate(invalid="ignore"):
        out = np.nanmedian(filled, axis=1)
    out[empty] = np.nan
    return out


def runs(flag: np.ndarray) -> list[tuple[int, int]]:
    edges = np.flatnonzero(np.diff(np.concatenate([[0], flag.view(np.int8), [0]])))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def close_gaps(flag: np.ndarray, max_gap: int) -> np.ndarray:
    out = flag.copy()
    for (_, b), (a, _) in itertools.pairwise(runs(flag)):
        if a - b < max_gap:
            out[b:a] = True
    return out


def nan_running_median(x: np.ndarray, win: int) -> np.ndarray:
    out = np.empty_like(x)
    for j in range(x.shape[1]):
        col = x[:, j]
        ok = np.isfinite(col)
        if not ok.any():
            out[:, j] = np.nan
            continue
        filled = np.interp(np.arange(len(col)), np.flatnonzero(ok), col[ok])
        out[:, j] = scipy.ndimage.median_filter(filled, size=win, mode="nearest")
    return out


def misfit_ratio(residual_m: np.ndarray, sigma_m: np.ndarray, fs_hz: float) -> np.ndarray:
    z2 = (residual_m / sigma_m[None, :]) ** 2
    ok = np.isfinite(z2)
    cnt = ok.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        q = np.where(cnt > 0, np.where(ok, z2, 0.0).sum(axis=1) / np.maximum(cnt, 1), np.nan)
    fin = np.isfinite(q)
    c = max(1, round(MISFIT_CHUNK_S * fs_hz))
    n_c = -(-len(q) // c)
    pad = n_c * c - len(q)
    qc = np.concatenate([np.where(fin, q, 0.0), np.zeros(pad)]).reshape(n_c, c).sum(axis=1)
    nc = np.concatenate([fin, np.zeros(pad, dtype=bool)]).reshape(n_c, c).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_c = np.where(nc > c // 2, qc / np.maximum(nc, 1), np.nan)
    w = max(1, round(MISFIT_WINDOW_S / MISFIT_CHUNK_S)) | 1
    smooth = nan_running_median(mean_c[:, None], w)[:, 0]
    smooth[~np.isfinite(mean_c)] = np.nan
    return np.where(fin, np.repeat(smooth, c)[: len(q)], np.nan)


def laser_offsets(residual_m, lev, use, fs_hz):
    n, n_l = residual_m.shape
    chunk = max(16, round(OFFSET_CHUNK_S * fs_hz))
    n_c = n // chunk
    offset = np.zeros((n, n_l))
    if n_c < 4:
        return offset, []
    one_minus = np.clip(1.0 - lev, 0.05, 1.0)
    d = np.where(use[:, None], -residual_m / one_minus, np.nan)[: n_c * chunk].reshape(n_c, chunk, n_l)
    z = np.where(use[:, None], residual_m / np.sqrt(one_minus), np.nan)[: n_c * chunk].reshape(n_c, chunk, n_l)
    enough = (np.isfinite(d).sum(axis=1) >= chunk // 2).all(axis=1)
    dc = chunk_median(d)
    zc = np.abs(chunk_median(z))
    dc[~enough] = np.nan
    win = max(3, round(OFFSET_WINDOW_S / OFFSET_CHUNK_S) | 1)
    smooth = nan_running_median(dc, win)
    worst = np.argmax(np.nan_to_num(zc, nan=-1.0), axis=1)
    persist = max(2, round(OFFSET_PERSIST_S / OFFSET_CHUNK_S))
    stretches = []
    for j in range(n_l):
        level_j = np.abs(np.nan_to_num(smooth[:, j]))
        flag = close_gaps((level_j > OFFSET_MIN_M) & (worst == j), persist)
        around = level_j > OFFSET_MIN_M * OFFSET_EXTEND_RATIO
        for a, b in runs(flag):
            if b - a < persist:
                continue
            while a > 0 and around[a - 1]:
                a -= 1
            while b < n_c and around[b]:
                b += 1
            if stretches and stretches[-1].laser == j and stretches[-1].stop >= a * chunk:
                continue
            stop = n if b == n_c else b * chunk
            fin = dc[a:b, j][np.isfinite(dc[a:b, j])]
            shift = float(np.median(fin)) if fin.size else float(np.nan_to_num(smooth[a, j]))
            stretches.append(OffsetStretch(j, int(a * chunk), int(stop), shift))
            level = np.repeat(np.nan_to_num(smooth[a:b, j]), chunk)
            if b == n_c:
                level = np.concatenate([level, np.full(n - n_c * chunk, level[-1])])
            offset[a * chunk : stop, j] = level[: stop - a * chunk]
    return offset, stretches


def stuck_mask(values: np.ndarray, fs_hz: float) -> np.ndarray:
    n, n_l = values.shape
    out = np.zeros((n, n_l), dtype=bool)
    if n < 3:
        return out
    min_rows = max(8, round(STUCK_MIN_S * fs_hz))
    same = values[1:] == values[:-1]
    for j in range(n_l):
        s = same[:, j]
        edges = np.flatnonzero(np.diff(np.concatenate([[0], s.view(np.int8), [0]])))
        long_runs = [(a, b) for a, b in zip(edges[::2], edges[1::2], strict=True) if b - a + 1 >= min_rows]
        n_long = sum(b - a for a, b in long_runs)
        if (s.sum() - n_long) > STUCK_MAX_REPEAT_FRACTION * max(len(s) - n_long, 1):
            continue
        for a, b in long_runs:
            out[a : b + 1, j] = True
    together = out.sum(axis=1) > max(n_l - 3, 0)
    out[together] = False
    return out


def window_std(x: np.ndarray, w: int) -> np.ndarray:
    ok = np.isfinite(x)
    with np.errstate(invalid="ignore"):
        xf = np.where(ok, x - np.median(x[~np.isnan(x)]), 0.0)
    c1, c2 = np.concatenate([[0.0], np.cumsum(xf)]), np.concatenate([[0.0], np.cumsum(xf * xf)])
    cn = np.concatenate([[0], np.cumsum(~ok)])
    var = np.maximum((c2[w:] - c2[:-w]) / w - ((c1[w:] - c1[:-w]) / w) ** 2, 0.0)
    return np.where(cn[w:] - cn[:-w] == 0, np.sqrt(var), np.nan)


def frozen_mask(values: np.ndarray, fs_hz: float, window_s: float = 0.02, ratio: float = 0.5) -> np.ndarray:
    n, n_l = values.shape
    w = max(8, round(window_s * fs_hz))
    out = np.zeros((n, n_l), dtype=bool)
    if n < 4 * w:
        return out
    for j in range(n_l):
        col = values[:, j]
        with np.errstate(invalid="ignore"):
            d2 = np.diff(col, 2)
        d2 = d2[np.isfinite(d2)]
        if d2.size < 64:
            continue
        sigma = 1.4826 * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0)
        if not sigma > 0:
            continue
        quiet = window_std(col, w) < ratio * sigma
        if quiet.any():
            starts = np.flatnonzero(quiet)
            cover = np.zeros(n + 1, dtype=np.int64)
            np.add.at(cover, starts, 1)
            np.add.at(cover, starts + w, -1)
            out[:, j] = np.cumsum(cover)[:n] > 0
    together = out.sum(axis=1) > max(n_l - 3, 0)
    out[together] = False
    return out


def dilate(mask: np.ndarray, margin: int) -> np.ndarray:
    if margin <= 0 or not mask.any():
        return mask.copy()
    flat = mask.reshape(len(mask), -1)
    n = len(flat)
    out = np.zeros(flat.shape, dtype=bool)
    for j in range(flat.shape[1]):
        m = np.concatenate([[False], flat[:, j], [False]])
        d = np.diff(m.astype(np.int8))
        starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
        if not starts.size:
            continue
        edge = np.zeros(n + 1, dtype=np.int32)
        np.add.at(edge, np.maximum(starts - margin, 0), 1)
        np.add.at(edge, np.minimum(ends + margin, n), -1)
        out[:, j] = np.cumsum(edge[:n]) > 0
    return out.reshape(mask.shape)


def plausibility_noise(values_m: np.ndarray) -> list[float]:
    """The plausibility check's noise per laser (1.4826·MAD of the second difference / √6), m."""
    d2 = np.diff(values_m, n=2, axis=0)
    noise = []
    for j in range(d2.shape[1]):
        col = d2[np.isfinite(d2[:, j]), j]
        if col.size >= 64:
            noise.append(1.4826 * float(np.median(np.abs(col - np.median(col)))) / np.sqrt(6.0))
    return noise


def hysteresis(x: np.ndarray, on: float, off: float, min_rows: int) -> np.ndarray:
    x = np.nan_to_num(x, nan=-np.inf)
    above_off = x > off
    edges = np.flatnonzero(np.diff(np.concatenate([[0], above_off.view(np.int8), [0]])))
    out = np.zeros(len(x), dtype=bool)
    for a, b in zip(edges[::2], edges[1::2], strict=False):
        if b - a >= min_rows and (x[a:b] > on).any():
            out[a:b] = True
    return out


# the leverage kernel's generic (L, k) formulation (at cbce63c): the production kernel must equal it bit for bit
@njit(cache=False)
def invert_small(a, inv):
    """``inv`` = a⁻¹ for a small square ``a`` (k, k), destroyed (Gauss–Jordan, partial pivoting)."""
    k = a.shape[0]
    for r in range(k):
        for c in range(k):
            inv[r, c] = 1.0 if r == c else 0.0
    for c in range(k):
        piv = c
        for r in range(c + 1, k):
            if abs(a[r, c]) > abs(a[piv, c]):
                piv = r
        if piv != c:
            for t in range(k):
                a[c, t], a[piv, t] = a[piv, t], a[c, t]
                inv[c, t], inv[piv, t] = inv[piv, t], inv[c, t]
        d = a[c, c]
        for t in range(k):
            a[c, t] /= d
            inv[c, t] /= d
        for r in range(k):
            if r != c:
                f = a[r, c]
                if f != 0.0:
                    for t in range(k):
                        a[r, t] -= f * a[c, t]
                        inv[r, t] -= f * inv[c, t]


@njit(cache=False)
def leverage_generic(g, dg, p, with_offset, ridge):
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
    """
    n, n_l = g.shape
    k = 3 if with_offset else 2
    out = np.empty((n, n_l))
    jac = np.empty((n_l, k))
    jtj = np.empty((k, k))
    inv = np.empty((k, k))
    for i in range(n):
        for j in range(n_l):
            jac[j, 0] = g[i, j]
            jac[j, 1] = p[i] * dg[i, j]
            if with_offset:
                jac[j, 2] = 1.0
        for c in range(k):
            s = 0.0
            for j in range(n_l):
                s += jac[j, c] ** 2
            norm = np.sqrt(s)
            if norm > 0:
                for j in range(n_l):
                    jac[j, c] /= norm
        for a in range(k):
            for b in range(k):
                s = 0.0
                for j in range(n_l):
                    s += jac[j, a] * jac[j, b]
                jtj[a, b] = s + (ridge if a == b else 0.0)
        invert_small(jtj, inv)
        for j in range(n_l):
            h = 0.0
            for b in range(k):
                s = 0.0
                for a in range(k):
                    s += jac[j, a] * inv[a, b]
                h += s * jac[j, b]
            out[i, j] = h
    return out


@njit(cache=False)
def residual_rows(vs, g, p, off, with_offset):
    """The residual with G given, as the compiled :func:`~ocs_workbench.kernels.checks.residual_at`
    computed it before it evaluated G itself: r = vs − (p·g + off) per row and laser, shape
    (n, L), column-major (NaN where the fit gave none). ``vs``, ``g`` (n, L); ``p``, ``off`` (n,)."""
    n, n_l = vs.shape
    out = np.empty((n_l, n)).T
    for i in range(n):
        for j in range(n_l):
            f = p[i] * g[i, j]
            if with_offset:
                f = f + off[i]
            out[i, j] = vs[i, j] - f
    return out
