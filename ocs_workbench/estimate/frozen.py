"""Frozen readings that are not exact repeats: a laser stuck at a value with a little quantisation
jitter (issue 17, item 6).

A live laser's reading is the strip's motion plus its white noise, so over any window of W
samples its standard deviation is at least about the noise σ (for W = 100 the chance of
s < 0.5 σ from white noise alone is 1.6·10⁻¹⁵ per window: ~10⁻⁷ false windows in an hour of
five lasers at 5 kHz). σ per laser is estimated from the block robustly
(1.4826·MAD of the second difference / √6); windows of :data:`FROZEN_WINDOW_S` whose standard
deviation is below :data:`FROZEN_NOISE_RATIO` σ are frozen there. Not judged on a laser whose
σ comes out 0 (a noiseless or coarsely quantised signal), nor where (nearly) all lasers are
quiet at once (a noiseless strip at rest).
"""

from __future__ import annotations

import numpy as np

from ..kernels.faults import clear_together, column_major, not_nan, quiet_windows, second_differences
from ..kernels.robust import median_and_mad, median_in_place

__all__ = ["FROZEN_NOISE_RATIO", "FROZEN_WINDOW_S", "frozen_mask"]

#: window (s) whose standard deviation is judged; 20 ms = 100 samples at 5 kHz
FROZEN_WINDOW_S = 0.02
#: a window quieter than this share of the laser's own noise is frozen
FROZEN_NOISE_RATIO = 0.5


def frozen_mask(values: np.ndarray, fs_hz: float) -> np.ndarray:
    """Samples (n, L) bool inside windows quieter than :data:`FROZEN_NOISE_RATIO` of the laser's
    noise (see the module docstring); ``values`` (n, L) the readings in any unit, NaN = missing."""
    n, n_l = values.shape
    w = max(8, round(FROZEN_WINDOW_S * fs_hz))
    out = np.zeros((n, n_l), dtype=bool)
    if n < 4 * w:
        return out
    x = column_major(np.asarray(values, dtype=float))  # compiled: one pass; each laser's samples contiguous
    out = np.zeros((n_l, n), dtype=bool).T  # column-major too
    for j in range(n_l):
        d2 = second_differences(x, j)  # compiled: the finite ones
        if d2.size < 64:
            continue
        sigma = 1.4826 * median_and_mad(d2, overwrite=True)[1] / np.sqrt(6.0)  # exact medians, in place
        if not sigma > 0:
            continue
        # windows' standard deviation by running sums about the median (for rounding), compiled
        quiet_windows(x, j, median_in_place(not_nan(x, j)), w, FROZEN_NOISE_RATIO * sigma, out)
    clear_together(out)  # (nearly) all lasers quiet at once: a noiseless strip at rest
    return np.ascontiguousarray(out)
