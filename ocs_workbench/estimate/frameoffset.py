"""Frame-laser offset shifts (issue 17): observable with two frame lasers and ≥ 5 strip lasers.

With the frame measured the spring-base line comes from the two frame lasers; an offset error δ
on one of them tilts and shifts that line by δ·(x − x_other)/(x_f − x_other), which the strip
lasers see as a line beyond the load (the free frame's heave and roll, which the strip lasers
alone determine): :func:`~.roll.line_error` gives (β₀, β₁) per row, and β₀ + β₁·x_f is frame laser
f's reading error as the strip sees it. It is tracked like a strip laser's
(:func:`~.selfcheck.laser_offsets`: 50 ms chunk medians, a 2 s running median, flagged past
0.1 mm for 2 s, the frame laser with the larger error the one), reported as ``laser_offset``
(``detail`` = the frame column) and compensated on the frame laser's range — where the other
frame laser agrees (:data:`OTHER_MAX_RATIO`) and the level is a step (:data:`STEP_MAX_SPREAD`),
from where a step fitted to it steps (:func:`step_start`), and not where a strip laser's offset
explains the strip lasers better (:func:`frame_or_strip`: the line fitted through five strip
lasers leans to one strip laser's shift).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..kernels.robust import chunk_nanmedian
from ..kernels.rowmask import all_finite_rows
from .pointload import GreenTable, PointLoadFit, fit_point_load
from .roll import line_error
from .selfcheck import OFFSET_CHUNK_S, OFFSET_PERSIST_S, OFFSET_WINDOW_S, OffsetStretch, laser_offsets

__all__ = [
    "LINE_EVERY_ROWS",
    "OTHER_MAX_RATIO",
    "STEP_MAX_SPREAD",
    "frame_line_m",
    "frame_offsets",
    "frame_or_strip",
    "median_rms",
    "step_start",
]

#: the line is fitted on every this many rows (its cost; the tracking's chunks are 250 rows)
LINE_EVERY_ROWS = 4
#: the other frame laser's error over the stretch must stay below this share of the shift (a
#: second wire, or the strip's own model error, reads on both)
OTHER_MAX_RATIO = 0.3
#: the tracked level's interquartile range over the stretch must stay below this share of the
#: shift (a mounting shift is a step; a weak second wire's apparent line wanders)
STEP_MAX_SPREAD = 0.3


def frame_offsets(
    vs_m: np.ndarray,
    fit: PointLoadFit,
    table: GreenTable,
    frame_x_m: np.ndarray,
    fs_hz: float,
    half_m: float,
    exclude: np.ndarray | None = None,
) -> tuple[np.ndarray, list[OffsetStretch]]:
    """Each frame laser's offset shift (m of range, positive = reads longer) per row, shape
    (n, F), 0 where none was found; and the stretches found (``laser`` = the frame laser's index).

    Parameters
    ----------
    vs_m : ndarray, shape (n, L)
        The measured frame's static-equivalent deflection (m).
    fit : PointLoadFit
        Its one-load fit.
    frame_x_m : ndarray, shape (F,)
        The frame lasers' positions across the strip, m (F = 2; otherwise nothing is tracked).
    exclude : ndarray of bool, shape (n,), optional
        Rows that do not inform it (near two-contact zones: a second wire is no line); a stretch
        needs :data:`~.selfcheck.OFFSET_PERSIST_S` of rows outside them (the running median fills
        the excluded rows from their neighbours).
    """
    n = len(vs_m)
    frame_x_m = np.asarray(frame_x_m, dtype=float)
    if len(frame_x_m) != 2 or vs_m.shape[1] < 5:
        return np.zeros((n, len(frame_x_m))), []
    k = LINE_EVERY_ROWS  # every k-th row tells the line (a 50 ms chunk's median of 62 rows, not 250)
    sub = PointLoadFit(*(np.asarray(v)[::k] for v in dataclasses.astuple(fit)))
    b0, b1 = (np.repeat(b, k)[:n] for b in line_error(vs_m[::k], sub, table, (-half_m, half_m)))
    err = b0[:, None] + b1[:, None] * frame_x_m[None, :]  # (n, F): each frame laser's reading error
    use = all_finite_rows(err)
    if exclude is not None:
        use &= ~exclude
    offset, found = laser_offsets(-np.nan_to_num(err), np.zeros(err.shape), use, fs_hz)
    kept = []
    for o in found:  # a frame laser's shift: the other agrees, and the level is a step, not a wander
        level = offset[o.start : o.stop, o.laser]
        other = err[o.start : o.stop, 1 - o.laser][use[o.start : o.stop]]
        q25, q75 = np.percentile(level, [25, 75])
        agrees = other.size > 0 and abs(float(np.median(other))) < OTHER_MAX_RATIO * abs(o.shift_m)
        clear = o.stop - o.start if exclude is None else int((~exclude[o.start : o.stop]).sum())
        if agrees and q75 - q25 < STEP_MAX_SPREAD * abs(o.shift_m) and clear >= OFFSET_PERSIST_S * fs_hz:
            start = step_start(np.where(use, err[:, o.laser], np.nan), o, fs_hz)
            offset[o.start : start, o.laser] = 0.0
            kept.append(dataclasses.replace(o, start=start))
        else:
            offset[o.start : o.stop, o.laser] = 0.0
    return offset, kept


def step_start(err_m: np.ndarray, o: OffsetStretch, fs_hz: float) -> int:
    """The row where the step ``o`` (a frame laser's shift: a step, not a drift) starts: the
    step from 0 to ``o.shift_m`` fitted to the 50 ms chunk medians of the reading error ``err_m``
    (n,), m, NaN = not observed, over the stretch's first :data:`~.selfcheck.OFFSET_WINDOW_S` × 2
    (least squares; in a stretch of unobserved chunks, its middle). The tracker's extension
    (past a quarter of 0.1 mm) runs ahead of a step by up to the running median's half window:
    the line's chunk medians scatter by ~0.1 mm, and the window's median leans to the shifted side."""
    chunk = max(16, round(OFFSET_CHUNK_S * fs_hz))
    a = o.start - o.start % chunk
    n_c = min((o.stop - a) // chunk, round(2 * OFFSET_WINDOW_S / OFFSET_CHUNK_S))
    if n_c < 2:
        return o.start
    x = err_m[a : a + n_c * chunk].reshape(n_c, chunk, 1)
    dc = chunk_nanmedian(np.ascontiguousarray(x))[:, 0]
    dc[np.isfinite(x[:, :, 0]).sum(axis=1) < chunk // 2] = np.nan
    fin = np.isfinite(dc)
    if fin.sum() < 4:
        return o.start
    s = o.shift_m
    gain = np.where(fin, (dc - s / 2) * s, 0.0)  # cost(k) = const - sum over i >= k of gain_i
    cost = -np.concatenate([np.cumsum(gain[::-1])[::-1], [0.0]])  # cost[k]: the step at chunk k
    best = np.flatnonzero(cost <= cost.min() + 1e-18)
    k = int(best[len(best) // 2])  # ties (unobserved chunks): the middle
    return max(o.start, a + k * chunk)


def frame_line_m(shift_m: float, laser: int, frame_x_m: np.ndarray, x_m: np.ndarray) -> np.ndarray:
    """The line (L,), m, a frame laser's offset ``shift_m`` adds to the strip lasers' deflection at
    ``x_m`` (L,): δ·(x − x_other)/(x_f − x_other) (its lever on every laser)."""
    xf, xo = float(frame_x_m[laser]), float(frame_x_m[1 - laser])
    return shift_m * (np.asarray(x_m, dtype=float) - xo) / (xf - xo)


def median_rms(vs_m: np.ndarray, table: GreenTable, half_m: float) -> float:
    """Median over the rows of the one-load fit's residual rms (m) of ``vs_m`` (m, L), spring bases
    known; inf when no row is solved."""
    fit = fit_point_load(vs_m, table, with_offset=False, a_range_m=(-half_m, half_m), n_grid=41, n_iter=6,
                         min_lasers=3, start="grid")  # fmt: skip
    return float(np.nanmedian(fit.residual_rms_m)) if np.isfinite(fit.residual_rms_m).any() else float("inf")


def frame_or_strip(vs_m, force_N, strip_m, found, frame_x_m, table, half_m) -> list[bool]:
    """For each frame-laser stretch ``found``: whether it explains the strip lasers' residuals
    better than the strip-laser offsets ``strip_m`` (n, L) found there (a strip laser's shift is
    local to it and leaks into the fitted line; a frame laser's moves every laser by its lever).
    Decided on up to 400 loaded rows of the stretch that have a strip offset: the one-load fit's
    median residual rms with the frame laser's line removed against with the strip offsets
    compensated (``vs_m + strip_m``)."""
    out = []
    for o in found:
        sl = slice(o.start, o.stop)  # the rows both explain: where a strip offset was found
        rows = o.start + np.flatnonzero((np.nan_to_num(force_N[sl]) > 20.0) & strip_m[sl].any(axis=1))
        rows = rows[:: max(1, rows.size // 400)]
        if rows.size < 32:
            out.append(True)  # no strip-laser offset there to weigh against
            continue
        line = frame_line_m(o.shift_m, o.laser, frame_x_m, table.laser_x_m)
        as_frame = median_rms(vs_m[rows] - line[None, :], table, half_m)
        as_strip = median_rms(vs_m[rows] + strip_m[rows], table, half_m)
        out.append(as_frame < as_strip)
    return out
