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

from collections.abc import Callable

import numpy as np

from ..kernels.frame import line_minus
from .frames import FitPasses, RollOf, SpringBases, free_line_at
from .pointload import PointLoadFit

__all__ = ["FallbackSolve", "merge_fits", "with_free_rows"]

#: (solver "measured"/"free", relative deflection for the damping or None, deflection to fit or
#: None (the spring bases'), rows to solve (n,) bool) → (fit, q_dyn (n, k), deflection fitted (n, L))
FallbackSolve = Callable[
    [str, np.ndarray | None, np.ndarray | None, np.ndarray], tuple[PointLoadFit, np.ndarray, np.ndarray]
]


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
    measured = ~free
    fit_m, q_m, vs_m = solve("measured", bases.deflection_m, None, measured)
    line = bases.line_m.copy()

    def line_with(fit: PointLoadFit, slope: np.ndarray) -> np.ndarray:
        out = line.copy()
        out[free] = free_line_at(fit, slope, free)
        return out

    def v_rel(ln: np.ndarray) -> np.ndarray:
        return line_minus(np.ascontiguousarray(ln), x, np.ascontiguousarray(y, dtype=float))

    zero = np.zeros(len(y))
    first, _, _ = solve("free", bases.deflection_m, -y, free)
    fit_f, q_f, vs_f = solve("free", v_rel(line_with(first, zero)), -y, free)
    slope = zero
    if roll_of is not None:  # the roll from that pass, then the fit with it known
        slope = np.where(free, roll_of(np.where(free[:, None], vs_f, np.nan), fit_f), 0.0)
        ln = line_with(fit_f, slope)
        fit_f, q_f, _ = solve("free", v_rel(ln), -y - slope[:, None] * x[None, :], free)
    fit = merge_fits(fit_m, fit_f, free)
    q_dyn = np.where(free[:, None], q_f, q_m)
    vs_m = np.where(free[:, None], np.nan, vs_m)
    return (fit, q_dyn, line_with(fit_f, slope)), vs_m
