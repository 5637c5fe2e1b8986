"""Contact loss: the rows where the wire does not touch the strip, each loss found once.

What a loss is, physically: the strip flies free — no load. The estimator's point-load fit holds
P ≥ 0 (the wire only pushes), so during a loss its full-rate load is zero but for the noise;
while the strip is loaded it stays far from zero. Around the loss the full-rate load is smeared
over about ±1 ms by the inertia correction's band (``inertia_band_hz``), symmetrically about the
true break and re-contact. So a loss is decided in two steps (docs/method.md#contact-loss):

1. **Core** — rows whose full-rate load is at or below ``contact_loss_force_N`` (5 N); cores
   separated by less than :data:`BRIDGE_S` (re-crossings on noise) are one core.
2. **Edges** — from the core, outwards while the load stays below half the contact level around
   the loss (the median load 3–20 ms before it, and after it, each side its own). The half-level
   crossing of a symmetric smear is the true edge, so the duration is the time with no load, and
   ringing of the free strip during a long loss (load back above 5 N but below half the contact
   level) does not split it.

Rows not judged — not ``valid`` (unsolved rows, time gaps, with the filters' margin) or within the
filters' settling margin of the run's first and last row — neither start nor extend a loss.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ..rows import true_runs

__all__ = ["BRIDGE_S", "REFERENCE_S", "LossRun", "edge_rows", "judged_rows", "loss_runs"]

#: Cores closer than this (s) are one loss (re-crossings of the 5 N level on noise).
BRIDGE_S = 0.001
#: The contact level of a loss's edge: the median load this far (s) before / after its core.
REFERENCE_S = (0.003, 0.020)


@dataclass(frozen=True)
class LossRun:
    """One contact loss, rows ``start`` … ``end`` (exclusive) of the arrays it was found in; ``peak``
    the row of its core's smallest load; ``censored`` when an edge met an unjudged row."""

    start: int
    end: int
    peak: int
    censored: bool


def judged_rows(valid: np.ndarray, row_offset: int, n_rows: int, settle_rows: int) -> np.ndarray:
    """Rows a loss may be decided on: ``valid`` and at least ``settle_rows`` from the run's first and
    last row (``row_offset``: run row of the first row here; ``n_rows``: rows in the run)."""
    rows = row_offset + np.arange(len(valid))
    return valid & (rows >= settle_rows) & (rows < n_rows - settle_rows)


@dataclass
class _Open:
    """A loss being assembled from its cores: extended edges, peak, and its cores' own rows."""

    start: int
    end: int
    peak: int
    censored: bool
    steep: bool
    core_start: int
    core_end: int

    def closed(self) -> LossRun:
        # a break is a smeared step: at least one edge reaches half the contact level within
        # ``reach`` rows; a load that only fades to near zero and back keeps its cores' rows
        if self.steep:
            return LossRun(self.start, self.end, self.peak, self.censored)
        return LossRun(self.core_start, self.core_end, self.peak, self.censored)


def _level(force: np.ndarray, ok: np.ndarray, lo: int, hi: int) -> float:
    lo, hi = max(lo, 0), min(hi, len(force))
    if hi <= lo:
        return math.nan
    sel = force[lo:hi][ok[lo:hi]]
    return float(np.median(sel)) if sel.size else math.nan


@functools.lru_cache(maxsize=16)
def edge_rows(fs_hz: float, band_hz: float, order: int) -> int:
    """Rows within which an edge's half-level must be reached: three times the time the zero-phase
    low-pass of the inertia band takes from 50 % to 99 % of a step (1.0 ms at 300 Hz, order 4)."""
    from ..estimate.filters import lowpass

    n = 4 * math.ceil(fs_hz / band_hz) + 64
    y = lowpass(np.r_[np.zeros(n), np.ones(n)], fs_hz, band_hz, order)
    return max(2, 3 * int(np.argmax(y >= 0.99) - np.argmax(y >= 0.5)))


def _edge(p: np.ndarray, ok: np.ndarray, i: int, step: int, level: float, far: int) -> tuple[int, int]:
    """From the core's boundary ``i`` (its first row, ``step`` −1; or its end, +1) outwards while the
    load stays below ``level`` (at most ``far`` rows): (the edge, the rows it moved)."""
    j = i
    for moved in range(far):
        k = j - 1 if step < 0 else j
        if k < 0 or k >= len(p) or not ok[k] or p[k] >= level:
            return j, moved
        j += step
    return i, far


def loss_runs(
    force_raw_N: np.ndarray, judged: np.ndarray, fs_hz: float, enter_N: float, edge: int | None = None
) -> list[LossRun]:
    """The contact losses in one stretch of rows.

    Parameters
    ----------
    force_raw_N : ndarray, shape (n,)
        Full-rate fitted load, N (P ≥ 0; NaN where unsolved).
    judged : ndarray of bool, shape (n,)
        Rows a loss may be decided on (:func:`judged_rows`).
    fs_hz : float
        Sampling rate, Hz.
    enter_N : float
        Core level, N (``[detection] contact_loss_force_N``).
    edge : int, optional
        Rows within which an edge reaches its half-level (:func:`edge_rows`); default that of the
        300 Hz, order-4 inertia band.
    """
    p = np.asarray(force_raw_N, dtype=float)
    ok = judged & np.isfinite(p)
    with np.errstate(invalid="ignore"):
        core = ok & (p <= enter_N)
    starts, ends = true_runs(core)
    if not len(starts):
        return []
    bridge = max(1, round(BRIDGE_S * fs_hz))
    keep = np.concatenate([[True], (starts[1:] - ends[:-1]) > bridge])  # a new core after a long gap
    starts, ends = starts[keep], np.concatenate([ends[np.flatnonzero(keep[1:])], ends[-1:]])
    r_lo, r_hi = (round(s * fs_hz) for s in REFERENCE_S)
    reach = edge if edge is not None else edge_rows(fs_hz, min(300.0, 0.45 * fs_hz), 4)
    losses: list[_Open] = []
    half_of_loss = math.nan  # half the contact level before the current loss
    for s, e in zip(starts.tolist(), ends.tolist(), strict=True):
        before = _level(p, ok, s - r_hi, s - r_lo)
        after = _level(p, ok, e + r_lo, e + r_hi)
        before = after if math.isnan(before) else before
        after = before if math.isnan(after) else after
        half_before = max(0.5 * before, enter_N) if not math.isnan(before) else enter_N
        half_after = max(0.5 * after, enter_N) if not math.isnan(after) else enter_N
        a, moved_a = _edge(p, ok, s, -1, half_before, r_hi)
        b, moved_b = _edge(p, ok, e, +1, half_after, r_hi)
        censored = a == 0 or b == len(p) or not ok[a - 1] or not ok[b]
        peak = s + int(np.argmin(np.where(core[s:e], p[s:e], np.inf)))
        if losses:
            prev = losses[-1]
            gap = slice(prev.end, a)
            # one loss while the strip never took half its contact load back between two cores
            # (a long loss: the free strip's ringing lifts the fitted load above 5 N for a while)
            if a <= prev.end or (ok[gap].all() and (p[gap] < half_of_loss).all()):
                prev.end, prev.core_end = max(prev.end, b), e
                prev.peak = prev.peak if p[prev.peak] <= p[peak] else peak
                prev.censored = prev.censored or censored
                prev.steep = prev.steep or moved_b <= reach
                continue
        losses.append(_Open(a, b, peak, censored, moved_a <= reach or moved_b <= reach, s, e))
        half_of_loss = half_before
    out = [loss.closed() for loss in losses]
    return out
