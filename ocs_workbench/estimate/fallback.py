"""Frame lasers failing: their rows estimated the free-frame way, row by row.

With the frame measured, rows where a frame laser is missing (one or both, after the cleaner's
short bridges) have no spring-base line. The strip lasers alone still identify the load with
the frame free (:class:`.frames.FreeFrame`), so those rows are solved that way — heave fitted,
roll from the rows that tell it (:mod:`.roll`) — inside the same block as the measured rows:

1. the measured rows with the measured frame; the free rows' heave (damping from the frame line
   as far as known);
2. the free rows' heave again with the damping from that line (the pitch's damping reads as roll
   otherwise); with ``[estimation] frame_roll = "fit"``, their roll from that pass, and
3. the free rows with that roll known.

Runs whose frame lasers all read take none of this (their results are the measured frame's).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from ..kernels.frame import line_minus
from .frames import FitPasses, RollOf, SpringBases, free_line_rows
from .pointload import PointLoadFit

__all__ = ["FallbackSolve", "merge_fits", "merged", "scattered", "with_free_rows"]

#: (solver "measured"/"free", relative deflection for the damping or None, deflection to fit or
#: None (the spring bases'), rows to solve (n,) bool) → (fit, q_dyn (n, k), deflection fitted):
#: "measured" all n rows (deflection (n, L), fit (n,)); "free" the rows only (the deflection to fit
#: given on them, (k, L); fit and deflection fitted of those k rows)
FallbackSolve = Callable[
    [str, np.ndarray | None, np.ndarray | None, np.ndarray], tuple[PointLoadFit, np.ndarray, np.ndarray]
]


def merged(a: PointLoadFit, b: PointLoadFit, idx: np.ndarray) -> PointLoadFit:
    """``a`` (n rows) with the rows ``idx`` (k,) int taken from ``b`` (k rows): what
    ``merge_fits(a, scattered(b, rows), rows)`` gives, without the (n,) temporaries."""

    def put(x, y):
        out = np.array(x, dtype=np.result_type(x, y))
        out[idx] = y
        return out

    return PointLoadFit(put(a.force_N, b.force_N), put(a.position_m, b.position_m), put(a.offset_m, b.offset_m),
                        put(a.residual_rms_m, b.residual_rms_m), put(a.n_lasers, b.n_lasers))  # fmt: skip


def merge_fits(a: PointLoadFit, b: PointLoadFit, rows_b: np.ndarray) -> PointLoadFit:
    """``a`` with the rows ``rows_b`` (n,) bool taken from ``b``."""

    def pick(x, y):
        return np.where(rows_b, y, x)

    return PointLoadFit(
        pick(a.force_N, b.force_N),
        pick(a.position_m, b.position_m),
        pick(a.offset_m, b.offset_m),
        pick(a.residual_rms_m, b.residual_rms_m),
        pick(a.n_lasers, b.n_lasers),
    )


def scattered(fit: PointLoadFit, rows: np.ndarray) -> PointLoadFit:
    """The fit of the rows ``rows`` (n,) bool as a fit of all n rows (the others not solved: NaN,
    offset 0, no lasers: what the fit gives a row without readings)."""
    n = len(rows)
    out = PointLoadFit(np.full(n, np.nan), np.full(n, np.nan), np.zeros(n), np.full(n, np.nan),
                       np.zeros(n, dtype=np.asarray(fit.n_lasers).dtype))  # fmt: skip
    for f in dataclasses.fields(out):  # (astuple would copy)
        getattr(out, f.name)[rows] = getattr(fit, f.name)
    return out


def with_free_rows(
    solve: FallbackSolve,
    bases: SpringBases,
    free: np.ndarray,
    laser_height_m: np.ndarray,
    laser_x_m: np.ndarray,
    roll_of: RollOf | None,
) -> tuple[FitPasses, np.ndarray]:
    """The measured frame's fit with the rows ``free`` (n,) bool estimated free.

    Returns
    -------
    (fit, q_dyn (n, k), spring-base line (n, 2)), and the static-equivalent deflection (n, L) of
    the measured rows (NaN on the free rows: the two-contact check judges measured rows only).
    """
    y, x = laser_height_m, np.asarray(laser_x_m, dtype=float)
    idx = np.flatnonzero(free)  # the free rows' work on those rows only (the damping: near them)
    y_f = np.asarray(y, dtype=float)[idx]
    fit_m, q_m, vs_m = solve("measured", bases.deflection_m, None, ~free)  # (NaN on the free rows)
    line = bases.line_m.copy()

    def line_with(fit: PointLoadFit, slope_f: np.ndarray) -> np.ndarray:
        out = line.copy()
        out[idx] = free_line_rows(fit, slope_f, idx, len(free))
        return out

    def v_rel(ln: np.ndarray) -> np.ndarray:
        return line_minus(np.ascontiguousarray(ln), x, np.ascontiguousarray(y, dtype=float))

    zero = np.zeros(len(idx))
    first, _, _ = solve("free", bases.deflection_m, -y_f, free)
    fit_f, q_f, vs_f = solve("free", v_rel(line_with(first, zero)), -y_f, free)
    slope = zero
    if roll_of is not None:  # the roll from that pass, then the fit with it known
        vs_all = np.full(np.shape(y), np.nan)
        vs_all[idx] = vs_f
        slope = roll_of(vs_all, scattered(fit_f, free))[idx]
        ln = line_with(fit_f, slope)
        fit_f, q_f, _ = solve("free", v_rel(ln), -y_f - slope[:, None] * x[None, :], free)
    q_dyn = q_m.copy()
    q_dyn[idx] = q_f[idx]
    return (merged(fit_m, fit_f, idx), q_dyn, line_with(fit_f, slope)), vs_m
