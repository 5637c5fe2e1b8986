"""What real lasers need before any estimate: spikes out, short gaps bridged, the rest masked.

Spikes (arcing flashes, reflections) are single samples several mm off a smooth signal; after
differentiation they would become thousands of m/s². They are found against a running median
with a robust (MAD) threshold, and only where few lasers jump at once (a genuine fast strip
motion moves every laser; a flash hits one). Spikes become gaps. Gaps up to ``max_bridge_s`` are
bridged by linear interpolation; longer ones stay NaN and the estimators use the remaining
lasers there.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import scipy.ndimage


@dataclass(frozen=True)
class CleanLasers:
    """Laser signals after preprocessing, with why each sample was touched.

    Attributes
    ----------
    values : ndarray, shape (n_samples, n_lasers)
        Cleaned signal (same unit as the input); NaN where unusable.
    spike : ndarray of bool, shape (n_samples, n_lasers)
        Samples removed as spikes.
    dropout : ndarray of bool, shape (n_samples, n_lasers)
        Samples NaN/inf in the input.
    bridged : ndarray of bool, shape (n_samples, n_lasers)
        Samples filled by linear interpolation (gaps ≤ ``max_bridge_samples``).
    """

    values: np.ndarray
    spike: np.ndarray
    dropout: np.ndarray
    bridged: np.ndarray

    @property
    def missing(self) -> np.ndarray:
        """Samples still NaN after bridging, shape (n_samples, n_lasers)."""
        return ~np.isfinite(self.values)


def _fill_linear(x: np.ndarray) -> np.ndarray:
    """Linear interpolation over non-finite samples of a 1-D series (ends held)."""
    ok = np.isfinite(x)
    if ok.all() or not ok.any():
        return np.where(ok, x, 0.0) if not ok.any() else x.copy()
    idx = np.arange(len(x))
    return np.interp(idx, idx[ok], x[ok])


def gap_runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (exclusive) indices of the True runs of a 1-D bool mask."""
    m = np.concatenate([[False], mask, [False]])
    d = np.diff(m.astype(np.int8))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


#: Rows per chunk of the robust noise estimate, aligned to the run's row numbers, so that a block
#: of a streamed run sees the same thresholds as the whole run.
SIGMA_CHUNK = 8192


def find_spikes(
    x: np.ndarray,
    threshold: float,
    mad_factor: float,
    window: int = 7,
    max_simultaneous: int = 1,
    row_offset: int = 0,
) -> np.ndarray:
    """Single-sample outliers against a running median.

    Parameters
    ----------
    x : ndarray, shape (n_samples, n_lasers)
        Signals; NaN allowed (never flagged).
    threshold : float
        Minimum jump from the running median to count (same unit as ``x``).
    mad_factor : float
        And at least this many robust sigmas (1.4826·MAD of the residual, per laser, per chunk of
        :data:`SIGMA_CHUNK` rows counted from the run's first row).
    row_offset : int
        Run row of ``x[0]`` (for the chunk alignment).
    max_simultaneous : int
        A sample is a spike only where at most this many lasers jump at once.

    Returns
    -------
    ndarray of bool, shape (n_samples, n_lasers)
    """
    n_l = x.shape[1]
    resid = np.zeros_like(x)
    for j in range(n_l):
        filled = _fill_linear(x[:, j])
        resid[:, j] = filled - scipy.ndimage.median_filter(filled, size=window, mode="nearest")
    limit = np.empty_like(resid)
    bounds = np.arange((row_offset // SIGMA_CHUNK) * SIGMA_CHUNK, row_offset + len(x) + SIGMA_CHUNK, SIGMA_CHUNK)
    for a, b in itertools.pairwise(bounds.tolist()):
        lo, hi = max(a - row_offset, 0), min(b - row_offset, len(x))
        if hi > lo:
            sigma = 1.4826 * np.median(np.abs(resid[lo:hi]), axis=0)
            limit[lo:hi] = np.maximum(threshold, mad_factor * sigma)[None, :]
    out = (np.abs(resid) > limit) & np.isfinite(x)
    crowded = out.sum(axis=1) > max_simultaneous
    out[crowded, :] = False
    return out


def clean_lasers(
    x: np.ndarray,
    *,
    spike_threshold: float,
    mad_factor: float,
    max_bridge_samples: int,
    row_offset: int = 0,
) -> CleanLasers:
    """Remove spikes, bridge short gaps, keep long gaps as NaN.

    Parameters
    ----------
    x : ndarray, shape (n_samples, n_lasers)
    spike_threshold : float
        Same unit as ``x`` (m inside the workbench).
    max_bridge_samples : int
        Longest gap bridged by linear interpolation, samples.
    """
    x = np.array(x, dtype=float, copy=True)
    dropout = ~np.isfinite(x)
    x[dropout] = np.nan
    n_l = x.shape[1]
    spike = find_spikes(x, spike_threshold, mad_factor, max_simultaneous=max(1, n_l // 3), row_offset=row_offset)
    x[spike] = np.nan
    bridged = np.zeros_like(dropout)
    if max_bridge_samples > 0:
        for j in range(n_l):
            starts, ends = gap_runs(np.isnan(x[:, j]))
            short = (ends - starts <= max_bridge_samples) & (starts > 0) & (ends < len(x))
            if not short.any():
                continue
            filled = _fill_linear(x[:, j])
            for s, e in zip(starts[short], ends[short], strict=True):
                x[s:e, j] = filled[s:e]
                bridged[s:e, j] = True
    return CleanLasers(values=x, spike=spike, dropout=dropout, bridged=bridged)


def dilate(mask: np.ndarray, margin: int) -> np.ndarray:
    """Grow True runs by ``margin`` samples on each side along axis 0 (cumulative-sum window)."""
    if margin <= 0 or not mask.any():
        return mask.copy()
    n = mask.shape[0]
    c = np.concatenate([np.zeros((1, *mask.shape[1:]), dtype=np.int64), np.cumsum(mask, axis=0)])
    idx = np.arange(n)
    hi = np.minimum(idx + margin + 1, n)
    lo = np.maximum(idx - margin, 0)
    return (c[hi] - c[lo]) > 0
