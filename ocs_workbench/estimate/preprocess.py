"""What real lasers need before any estimate: spikes out, short gaps bridged, the rest masked.

Spikes (arcing flashes, reflections) are single samples several mm off a smooth signal; after
differentiation they would become thousands of m/s². They are found against a running median
with a robust (MAD) threshold. Where few lasers jump at once (a flash hits one) the jumped
samples are spikes. Where several lasers jump at once, it is either a genuine fast motion of the
strip (a hard spot: smooth, over milliseconds, so it hardly leaves the running median) or
electrical interference on several channels: a jump that is gone again within
:data:`MULTI_MAX_SAMPLES` samples and would need more than :data:`MULTI_MIN_SPEED_M_S` — a strip
on springs cannot move like that. Such rows are removed on every laser (the jumped samples count
as spikes, the others of the row as bridged). Spikes become gaps. Gaps up to ``max_bridge_s``
are bridged by linear interpolation; longer ones stay NaN and the estimators use the remaining
lasers there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config
from ..kernels.clean import bridge_gaps, crowded_rows, finite_copy, remove_samples, spike_residuals
from ..kernels.faults import dilate_rows
from ..kernels.rowmask import any_rows
from ..rows import true_runs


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
    multi : ndarray of bool, shape (n_samples,)
        Rows removed on every laser as multi-laser interference (their jumped samples are in
        ``spike``).
    """

    values: np.ndarray
    spike: np.ndarray
    dropout: np.ndarray
    bridged: np.ndarray
    multi: np.ndarray

    @property
    def missing(self) -> np.ndarray:
        """Samples still NaN after bridging, shape (n_samples, n_lasers)."""
        return ~np.isfinite(self.values)


#: A jump of several lasers at once is interference only when it is gone within this many samples
MULTI_MAX_SAMPLES = 2
#: ... and when its size over one sample would need at least this strip speed, m/s (5 mm in
#: 0.2 ms is 25 m/s; a hard spot moves the strip at well under 1 m/s)
MULTI_MIN_SPEED_M_S = 3.0

#: Rows per chunk of the robust noise estimate, aligned to the run's row numbers, so that a block
#: of a streamed run sees the same thresholds as the whole run.
SIGMA_CHUNK = 8192


#: median-of-7 selection network (13 compare-exchanges; checked on all 0/1 inputs in the tests)
MEDIAN7_NETWORK = (
    (0, 5), (0, 3), (1, 6), (2, 4), (0, 1), (3, 5), (2, 6), (2, 3), (3, 6), (4, 5), (1, 4), (1, 3), (3, 4),
)  # fmt: skip


def find_spikes(
    x: np.ndarray,
    threshold: float,
    mad_factor: float,
    window: int = 7,
    max_simultaneous: int = 1,
    row_offset: int = 0,
    multi_min_jump: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Single-sample outliers against a running median, and rows of multi-laser interference.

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
        Where more lasers jump at once, the row is a spike only as multi-laser interference: gone
        again within :data:`MULTI_MAX_SAMPLES` rows and every jump at least ``multi_min_jump``
        (same unit as ``x``; None: no multi-laser spikes).

    Returns
    -------
    spike : ndarray of bool, shape (n_samples, n_lasers)
        The samples that jumped.
    multi : ndarray of bool, shape (n_samples,)
        Rows of multi-laser interference (to be removed on every laser).
    """
    resid, out = _residual_and_spikes(x, threshold, mad_factor, window, row_offset)
    crowded = crowded_rows(out, max_simultaneous)  # compiled
    multi = np.zeros(len(x), dtype=bool)
    if crowded.any() and multi_min_jump is not None:
        multi = interference_rows(resid, out, crowded, multi_min_jump)
        if multi.any():  # judge the rest again without them: they shifted the running median
            hits = out[multi]
            x2 = x.copy()
            x2[multi] = np.nan
            resid, out = _residual_and_spikes(x2, threshold, mad_factor, window, row_offset)
            crowded = crowded_rows(out, max_simultaneous)
            out[multi] = hits
    if crowded.any():
        out[crowded & ~multi, :] = False
    return out, multi


def _residual_and_spikes(x, threshold, mad_factor, window, row_offset) -> tuple[np.ndarray, np.ndarray]:
    """Residual from the running median (NaN filled linearly first) and the samples beyond the
    spike limit max(threshold, mad_factor · robust sigma per chunk), each shape of ``x``
    (compiled: :func:`~ocs_workbench.kernels.clean.spike_residuals`)."""
    if window != 7:
        raise ValueError(f"the spike detector's running median has 7 samples, not {window}")
    xc = np.ascontiguousarray(x, dtype=np.float64)
    return spike_residuals(xc, float(threshold), float(mad_factor), int(row_offset), SIGMA_CHUNK)


def interference_rows(resid: np.ndarray, jumped: np.ndarray, crowded: np.ndarray, min_jump: float) -> np.ndarray:
    """Rows (n,) of multi-laser interference: a crowded run's first one or two rows
    (:data:`MULTI_MAX_SAMPLES`) where the same lasers jump the same way by at least ``min_jump``,
    the row before free of any jump and the row after no longer that jump (the signal is back;
    a shifted running median may still leave smaller residuals behind, judged again by the
    caller)."""
    n = len(crowded)
    multi = np.zeros(n, dtype=bool)
    starts, _ = true_runs(crowded)
    any_jump = any_rows(jumped)

    def same(i: int, ref: int) -> bool:  # row i repeats row ref's jump (lasers, sign, ≥ half its size)
        if i >= n or not np.array_equal(jumped[i], jumped[ref]):
            return False
        r, r0 = resid[i, jumped[ref]], resid[ref, jumped[ref]]
        return bool(np.all((np.sign(r) == np.sign(r0)) & (np.abs(r) >= 0.5 * np.abs(r0))))

    for s in starts.tolist():
        if s == 0 or any_jump[s - 1]:
            continue
        length = 1
        while length <= MULTI_MAX_SAMPLES and same(s + length, s):
            length += 1
        if length > MULTI_MAX_SAMPLES or s + length >= n:
            continue
        if np.all(np.abs(resid[s : s + length][jumped[s : s + length]]) >= min_jump):
            multi[s : s + length] = True
    return multi


def clean_lasers(
    x: np.ndarray,
    *,
    spike_threshold: float,
    mad_factor: float,
    max_bridge_samples: int,
    row_offset: int = 0,
    multi_min_jump: float | None = None,
) -> CleanLasers:
    """Remove spikes (and rows of multi-laser interference on every laser), bridge short gaps,
    keep long gaps as NaN.

    Parameters
    ----------
    x : ndarray, shape (n_samples, n_lasers)
    spike_threshold : float
        Same unit as ``x`` (m inside the workbench).
    max_bridge_samples : int
        Longest gap bridged by linear interpolation, samples.
    multi_min_jump : float, optional
        Smallest jump of a multi-laser spike (same unit as ``x``); None: none removed.
    """
    x, dropout = finite_copy(np.asarray(x, dtype=float))  # compiled: a copy, NaN where not finite
    n_l = x.shape[1]
    spike, multi = find_spikes(
        x, spike_threshold, mad_factor, max_simultaneous=max(1, n_l // 3), row_offset=row_offset,
        multi_min_jump=multi_min_jump,
    )  # fmt: skip
    remove_samples(x, spike, multi)  # the whole row of ``multi``: interference also moves lasers below the threshold
    bridged = bridge_gaps(x, max_bridge_samples) if max_bridge_samples > 0 else np.zeros_like(dropout)
    return CleanLasers(values=x, spike=spike, dropout=dropout, bridged=bridged, multi=multi)


@dataclass(frozen=True)
class LaserCleaner:
    """:func:`clean_lasers` with the ``[estimation]`` settings of one run: call it on ranges
    (n, k), m."""

    spike_threshold_m: float
    mad_factor: float
    max_bridge_samples: int
    row_offset: int = 0
    multi_min_jump_m: float | None = None

    @classmethod
    def from_config(cls, cfg: Config, fs_hz: float, row_offset: int = 0) -> LaserCleaner:
        est = cfg.estimation
        bridge = round(est.max_bridge_s * fs_hz)
        return cls(est.spike_threshold_mm / 1000, est.spike_mad_factor, bridge, row_offset, MULTI_MIN_SPEED_M_S / fs_hz)

    def __call__(self, ranges_m: np.ndarray) -> CleanLasers:
        return clean_lasers(
            ranges_m,
            spike_threshold=self.spike_threshold_m,
            mad_factor=self.mad_factor,
            max_bridge_samples=self.max_bridge_samples,
            row_offset=self.row_offset,
            multi_min_jump=self.multi_min_jump_m,
        )


def dilate(mask: np.ndarray, margin: int) -> np.ndarray:
    """Grow True runs by ``margin`` samples on each side along axis 0, shape as ``mask`` (1-D or
    2-D); per column from the runs' edges, so a sparse mask costs little."""
    if margin <= 0 or not mask.any():
        return mask.copy()
    flat = np.ascontiguousarray(mask, dtype=bool).reshape(len(mask), -1)
    return dilate_rows(flat, int(margin)).reshape(mask.shape)  # compiled
