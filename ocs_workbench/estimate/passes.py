"""One fit pass of the estimator: the frame mode's passes with the per-row frame fallback, then
the two-contact check; and the readings' checks before it (plausibility, stuck samples).

Split from :mod:`.estimator` (which composes them); shapes: n rows, L strip lasers.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..config import Config
from ..errors import InputDataError
from ..kernels.rowmask import any_rows
from ..rows import time_gaps
from .fallback import with_free_rows
from .frames import FrameInputs, FreeFrame
from .frozen import frozen_mask
from .pointload import PointLoadFit
from .preprocess import CleanLasers
from .roll import roll_slope
from .selfcheck import FitPass, plausibility_error, stuck_mask
from .solvers import build_solver
from .twocontact import two_contacts, with_two_contacts

__all__ = ["cut_at_gaps", "faults_removed", "fit_frame", "fit_pass", "touched_rows", "without_phantoms"]


def cut_at_gaps(vs_m: np.ndarray, time_s: np.ndarray, fs_hz: float) -> np.ndarray:
    """``vs_m`` (n, L) with the rows on either side of each time gap NaN (a copy when there are
    gaps): the two-contact evidence is filtered by row, so nothing is judged across a gap."""
    jumps = time_gaps(time_s, 1.0 / fs_hz)
    if not jumps.size:
        return vs_m
    out = vs_m.copy()
    out[np.r_[jumps, jumps + 1]] = np.nan
    return out


def fit_frame(cfg: Config, frame, name: str, parts, bases, loads, y: np.ndarray, fs: float):
    """The frame mode's passes of the fit, with the measured frame's rows that miss a frame laser
    estimated free (:mod:`.fallback`). Returns (fit, q_dyn (n, k), spring-base line (n, 2), the
    deflection the two-contact check reads (n, L), rows estimated free (n,) or None)."""
    model, table, solver = parts
    n = len(y)
    last: dict[str, np.ndarray] = {}

    roll_fitted = cfg.estimation.frame_roll == "fit"
    free_rows = bases.free_rows if bases.free_rows is not None and name == "point_load" else None
    solvers = {"measured": solver}
    if free_rows is not None and free_rows.any():  # frame lasers missing: those rows the free way
        solvers["free"] = build_solver(name, model, table, FreeFrame(cfg), cfg.slider.length_m / 2)

    def solve_rows(which: str, v_rel, deflection_m, rows) -> tuple[PointLoadFit, np.ndarray, np.ndarray]:
        if v_rel is not None and v_rel is last.get("v_rel"):  # the same damping input: the same q_dyn
            q_dyn = last["q_dyn"]
        elif which == "free" and v_rel is not None:  # the free rows only (near them: the filter's reach)
            q_dyn = loads.q_dyn_near(v_rel, rows)
        else:
            q_dyn = loads.q_dyn(v_rel, n)
            last["v_rel"], last["q_dyn"] = v_rel, q_dyn
        if which == "free":  # the free rows only (rows are solved independently): their fit and deflection
            deflection = bases.deflection_m[rows] if deflection_m is None else deflection_m  # given on the rows
            vs = deflection + q_dyn[rows] @ loads.psi_l.T
            return solvers[which](vs), q_dyn, vs
        deflection = bases.deflection_m if deflection_m is None else deflection_m
        vs = deflection + q_dyn @ loads.psi_l.T
        vs[~rows] = np.nan
        if deflection_m is None or roll_fitted:  # the two-contact check reads the last pass (its roll fitted: a
            last["vs"] = vs  # frame roll would read as a second load, though the roll can absorb one)
        return solvers[which](vs), q_dyn, vs

    def solve(v_rel: np.ndarray | None, deflection_m: np.ndarray | None) -> tuple[PointLoadFit, np.ndarray, np.ndarray]:
        return solve_rows("measured", v_rel, deflection_m, bases.row_ok)

    def roll_of(vs: np.ndarray, first: PointLoadFit) -> np.ndarray:
        return roll_slope(vs, first, table, fs, (-cfg.slider.length_m / 2, cfg.slider.length_m / 2))[0]

    fit_roll = roll_of if roll_fitted else None
    if "free" in solvers:
        (fit, q_dyn, line), last["vs"] = with_free_rows(solve_rows, bases, free_rows, y, table.laser_x_m, fit_roll)
    else:
        fit, q_dyn, line = frame.fit(solve, bases, y, fit_roll)
    return fit, q_dyn, line, last["vs"], free_rows


def faults_removed(clean: CleanLasers, laser_range_m: np.ndarray, fs: float, checking: bool):
    """The readings checked plausible, with stuck samples (exact repeats, or windows far quieter
    than the laser's noise: :mod:`.frozen`) removed (a stuck reading is no reading:
    the fit goes on without that laser); and the stuck mask (n, L)."""
    implausible = plausibility_error(clean.values)
    if implausible:
        raise InputDataError(implausible)
    fault = (
        stuck_mask(laser_range_m, fs) | frozen_mask(laser_range_m, fs)
        if checking
        else np.zeros(laser_range_m.shape, dtype=bool)
    )
    if fault.any():
        clean = dataclasses.replace(clean, values=np.where(fault, np.nan, clean.values))
    return clean, fault


def touched_rows(clean: CleanLasers, fault: np.ndarray) -> np.ndarray:
    """Rows where preprocessing touched a strip laser (dropout, spike, bridge, interference, fault)."""
    return any_rows(clean.dropout | clean.spike | clean.bridged | fault) | clean.multi


def fit_pass(inputs: FrameInputs, frame, parts, loads, fs: float, cfg: Config, name: str,
              row_offset: int) -> tuple[FitPass, np.ndarray | None]:  # fmt: skip
    """One fit of the run: the frame mode's passes (:func:`fit_frame`), then the two-contact
    check; and the rows estimated free (n,) or None."""
    table = parts[1]
    bases = frame.spring_bases(inputs)
    fit, q_dyn, line, vs_last, free_rows = fit_frame(cfg, frame, name, parts, bases, loads, inputs.laser_height_m, fs)
    tc = two_contacts(name, cut_at_gaps(vs_last, inputs.time_s, fs), bases.deflection_m, table, fs, cfg,
                      frame.fit_options.with_offset, row_offset)  # fmt: skip
    return FitPass(with_two_contacts(fit, tc), q_dyn, line, tc, bases, loads, vs_last, fit), free_rows


def without_phantoms(valid: np.ndarray, tc, with_offset: bool, free_rows: np.ndarray | None):
    """``valid`` (n,) without the rows of two-contact zones whose loads are not identifiable where
    the one-load force is off too (frame free, or rows estimated free), and those zones' rows
    (n,) bool (their position and height are NaN: no phantom wire)."""
    phantom = tc.rows if tc.mode == "detect" else np.zeros(len(valid), dtype=bool)
    if with_offset:
        return valid & ~phantom, phantom
    if free_rows is not None:
        return valid & ~(phantom & free_rows), phantom
    return valid, phantom
