"""The edge of a contact loss as the time the load reaches zero, from a model of the edge.

Around an edge the full-rate fitted load is the true load smeared by the inertia correction's
zero-phase band (``inertia_band_hz``, order ``filter_order``: a known linear filter) and clipped
at zero (P ≥ 0). Outside the loss the true load near the edge is modelled as ``c + s·u + q·u²``
(``u``: time from the edge into the loaded side; ``c`` ≥ 0 the load left at the edge — a break —
and ``s``, ``q`` the fade towards it); inside, zero. Smeared by the known band the model is linear
in (``c``, ``s``, ``q``) for a given edge, so each candidate edge (every 1/:data:`FRAC` row, from
:data:`SEARCH_OUT_S` outside the 5 N core to :data:`SEARCH_IN_S` inside) is a small least-squares
fit over :data:`WINDOW_S` outside the core; the best candidate is the edge. Rows at or below a
floor — the core level, or :data:`FLOOR_SIGMAS` times the first fit's residual rms when that is
more (the data's own noise) — only bound the model from above: near zero load the estimator's own
error (the free strip's tail) is not the wire's load.

Which model, decided from the data: a break (``c`` > 0) is preferred to a pure fade (``c`` = 0)
only when its sum of squares is smaller by :data:`KAPPA` residual variances; a "fade" that levels
off within the window (a smeared step mimicked by the curvature, :data:`FLATTEN`) is no fade. The
edge model decides a side only when the load is mostly a fade (a break leaving at most
:data:`BREAK_SHARE` of its level at the edge) and far above the noise (its load at the window's
outer end ≥ :data:`LEVEL_SNR` residual rms and :data:`LEVEL_ENTERS` core levels); a clear break
is left to the half-level rule of :mod:`.contact_loss` (exact for a symmetrically smeared step),
and so is every side the model cannot decide (unjudged rows in its window). See
docs/method.md#contact-loss.

A break is placed between two rows, not finer: with its step column free, the ten candidates
between the same two rows fit the same loaded rows by the same model (moving the edge within the
row only re-parametrises ``c`` and ``s``), so their sums of squares are equal; the first of them
(the search's order) is the break, and its ``c`` is the break's load at the edge. The search is
one compiled call per search (:func:`search`, ``kernels/lossedge.py``): one per side, a second
when the floor is raised.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..estimate.filters import lowpass
from ..kernels.lossedge import search_side

__all__ = [
    "BREAK_SHARE",
    "FLATTEN",
    "FLOOR_SIGMAS",
    "FRAC",
    "KAPPA",
    "LEVEL_ENTERS",
    "LEVEL_SNR",
    "SEARCH_IN_S",
    "SEARCH_OUT_S",
    "VAR_MIN_N2",
    "WINDOW_S",
    "responses",
    "search",
    "table_half_rows",
    "zero_edge",
]

#: Sub-row steps of the edge's position.
FRAC = 10
#: Rows the model is fitted over: this long (s) outside the core's boundary, plus the core's rows
#: within :data:`SEARCH_IN_S`.
WINDOW_S = 0.005
#: Candidate edges: up to this far (s) outside the core's boundary …
SEARCH_OUT_S = 0.003
#: … and up to this far inside it.
SEARCH_IN_S = 0.001
#: A break is chosen over a fade when its sum of squares is smaller by this many residual variances.
KAPPA = 16.0
#: A side is a break (the half-level rule decides) when the break fit leaves more than this share
#: of its level at the edge.
BREAK_SHARE = 0.5
#: The residual variance is taken as at least this (N²): the model's own mismatch on noiseless loads.
VAR_MIN_N2 = 1.0
#: A fade part whose slope falls by more than this share of itself over the window (levelling off
#: away from the edge) is a smeared step, not a fade.
FLATTEN = 0.25
#: Loads at or below this many residual rms (the data's noise) only bound the model from above.
FLOOR_SIGMAS = 3.0
#: The model decides only where its load at the window's outer end is at least this many times
#: the core level …
LEVEL_ENTERS = 4.0
#: … and this many residual rms.
LEVEL_SNR = 10.0
_HALF = 48  # rows each side of the edge in the response tables (more where the window needs them)


def table_half_rows(fs_hz: float) -> int:
    """Rows each side of the edge in the response table at ``fs_hz``: :data:`_HALF`, or as many as
    the window and the candidates reach (above ~8 kHz)."""
    n_out, n_in, out = (round(s * fs_hz) for s in (WINDOW_S, SEARCH_IN_S, SEARCH_OUT_S))
    return max(_HALF, n_out + n_in, n_in + out)


@lru_cache(maxsize=8)
def responses(fs_hz: float, band_hz: float, order: int) -> np.ndarray:
    """``table[d, j, n]``: the smeared ``u₊^j`` (j = 0 step, 1 ramp, 2 parabola; ``u`` in ms) at row
    ``n − half`` (``half``: :func:`table_half_rows`) for an edge at ``d / FRAC`` rows, loaded for
    rows after it."""
    half = table_half_rows(fs_hz)
    n = np.arange(-3 * half, 3 * half + 1, dtype=float)
    tab = np.empty((FRAC, 3, 2 * half + 1))
    for d in range(FRAC):
        u = (n - d / FRAC) / fs_hz * 1000.0
        for j in range(3):
            seq = np.where(u > 0, np.maximum(u, 0.0) ** j, 0.0)
            tab[d, j] = lowpass(seq, fs_hz, band_hz, order)[2 * half : 4 * half + 1]
    return tab


def search(y: np.ndarray, row0: int, tab: np.ndarray, span: tuple[int, int], step: int, floor_N: float):
    """The best edge over the candidate rows ``span`` for the load ``y`` of rows ``row0 …``: (sum
    of squares, edge row, the model's load at the window's outer end, the break's load at the edge
    — infinite when its fade part levels off: a step), a break preferred to a fade by
    :data:`KAPPA` residual variances. Each candidate (every 1/:data:`FRAC` row) is a least-squares
    fit of both models, rows at or below ``floor_N`` entering only where the model exceeds it: one
    compiled call (:func:`ocs_workbench.kernels.lossedge.search_side`).

    Raises IndexError when a candidate's rows fall outside the response table ``tab``."""
    n, size = len(y), tab.shape[2]
    half = (size - 1) // 2
    if step < 0:  # the table's row index of every candidate, its extremes
        lo, hi = span[0] - (row0 + n - 1) + half, span[1] - 1 - row0 + (1 if FRAC > 1 else 0) + half
    else:
        lo, hi = row0 - (span[1] - 1) + half, row0 + n - 1 - span[0] + half
    if span[1] > span[0] and (lo < 0 or hi >= size):
        raise IndexError(f"edge candidates reach rows {lo} … {hi} of a response table of {size}")
    y = np.ascontiguousarray(y, dtype=float)
    return search_side(y, int(row0), tab, int(span[0]), int(span[1]), int(step), float(floor_N),
                       1000.0 * WINDOW_S, FLATTEN, KAPPA, VAR_MIN_N2)  # fmt: skip


def zero_edge(
    p: np.ndarray,
    ok: np.ndarray,
    i: int,
    step: int,
    inner: int,
    fs_hz: float,
    enter_N: float,
    band_hz: float,
    order: int,
) -> float | None:
    """Where the load reaches zero on one side of a core, a fractional row; None when the model
    cannot decide (unjudged rows in its window, a clear break, or the load outside not far above
    the noise).

    Parameters
    ----------
    p, ok : ndarray, shape (n,)
        Full-rate fitted load (N) and the rows judged.
    i, step : int
        The core's boundary: its first row with ``step`` −1 (the start: loaded before the
        returned position), the row after it with +1 (the end: loaded after it).
    inner : int
        The core's rows: the window and the candidates reach no further into the core.
    fs_hz, enter_N : float
        Sampling rate (Hz) and the core level (N).
    band_hz, order : the inertia band (Hz) and its filter order.

    The floor below which loads only bound the model is the core level, raised to
    :data:`FLOOR_SIGMAS` times the first fit's residual rms (the data's noise) when that is more.
    """
    n_out, n_in = round(WINDOW_S * fs_hz), min(round(SEARCH_IN_S * fs_hz), inner)
    rows = np.arange(i - n_out, i + n_in) if step < 0 else np.arange(i - n_in, i + n_out)
    if rows[0] < 0 or rows[-1] >= len(p) or not ok[rows].all():
        return None
    y = p[rows]
    if (y > enter_N).sum() < 6:
        return None
    tab = responses(float(fs_hz), float(band_hz), int(order))
    out = round(SEARCH_OUT_S * fs_hz)
    span = (i - out, i + n_in) if step < 0 else (i - n_in, i + out)
    sse, edge, level, step_N = search(y, int(rows[0]), tab, span, step, enter_N)
    floor = FLOOR_SIGMAS * math.sqrt(sse / len(rows))
    if floor > enter_N and (y > floor).sum() >= 6:
        sse, edge, level, step_N = search(y, int(rows[0]), tab, span, step, floor)
    rms = math.sqrt(sse / len(rows))
    if step_N > BREAK_SHARE * level or not math.isfinite(edge) or level < max(LEVEL_SNR * rms, LEVEL_ENTERS * enter_N):
        return None
    return edge
