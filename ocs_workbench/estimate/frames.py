"""The frame modes: where the strip's spring bases are, as strategy objects with one interface.

Each mode gives the spring-base line b(x) = b0 + b1·x and the strip's deflection relative to it
at the lasers, v = b(x_L) − y (m, positive down), the point-load fit's options, and how the fit
is run (one pass, or the free frame's two):

- :class:`MeasuredFrame`: the frame lasers give b(x) (one laser: no roll);
- :class:`FixedFrame`: the tare window gives each laser's zero-load reading;
- :class:`FreeFrame`: unknown; the frame line (heave and roll) is fitted with (P, a), and the
  damping term of the second pass uses the frame line of the first.

:func:`frame_mode` picks the strategy from ``[sensors] frame_mode``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..config import Config
from ..errors import ConfigError, ModelError
from ..kernels.frame import frame_deflection, line_minus
from ..kernels.rowmask import all_finite_rows
from .modal import fill_rows
from .pointload import PointLoadFit
from .preprocess import LaserCleaner

__all__ = [
    "FitOptions",
    "FixedFrame",
    "FrameInputs",
    "FrameMode",
    "FreeFrame",
    "MeasuredFrame",
    "SpringBases",
    "frame_line",
    "frame_mode",
    "free_line",
    "free_line_at",
    "free_line_rows",
    "tare_ranges",
]

#: One solve of the estimator: the relative deflection for the damping term (None: inertia only)
#: and the deflection to fit (None: the spring bases') → (fit, q_dyn (n, N_BASIS), the
#: static-equivalent deflection fitted (n, n_lasers)).
Solve = Callable[[np.ndarray | None, np.ndarray | None], tuple[PointLoadFit, np.ndarray, np.ndarray]]
#: The free frame's roll from a heave-only fit: (static-equivalent deflection (n, L), fit) → the
#: frame line's slope as the lasers see it, β₁ (n,) m/m (:func:`.roll.roll_slope`).
RollOf = Callable[[np.ndarray, PointLoadFit], np.ndarray]
#: (fit, q_dyn (n, N_BASIS), spring-base line (n, 2)) after all passes
FitPasses = tuple[PointLoadFit, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class FitOptions:
    """How the point-load fit runs for a frame mode (see :func:`.pointload.fit_point_load`)."""

    with_offset: bool  # fit a frame-heave offset β with (P, a)
    min_lasers: int  # fewest valid lasers a sample is solved with
    n_grid: int  # contact positions of the coarse search
    n_iter: int  # Gauss–Newton iterations
    start: str  # "linear" (closed-form start) or "grid"


#: the fit without an offset (measured, fixed) and with it (free)
STATIC_FIT = FitOptions(with_offset=False, min_lasers=3, n_grid=11, n_iter=2, start="linear")
OFFSET_FIT = FitOptions(with_offset=True, min_lasers=4, n_grid=41, n_iter=6, start="grid")


@dataclass(frozen=True)
class FrameInputs:
    """What a frame mode may read for one run or block.

    Attributes
    ----------
    time_s : ndarray, shape (n,)
    laser_range_m : ndarray, shape (n, n_lasers)
        Raw strip-laser ranges (the tare window reads them), m.
    laser_height_m : ndarray, shape (n, n_lasers)
        Cleaned strip underside height above rail, m; NaN where missing.
    frame_range_m : ndarray, shape (n, n_frame)
    clean : LaserCleaner
        The cleaning the strip lasers got (the frame lasers get the same).
    tare_m : ndarray, shape (n_lasers,), optional
        Fixed frame: zero-load ranges, m (default: from the tare window in these rows).
    """

    time_s: np.ndarray
    laser_range_m: np.ndarray
    laser_height_m: np.ndarray
    frame_range_m: np.ndarray
    clean: LaserCleaner
    tare_m: np.ndarray | None = None


@dataclass(frozen=True)
class SpringBases:
    """The spring bases of one run or block.

    Attributes
    ----------
    line_m : ndarray, shape (n, 2)
        Spring-base line (b0 m, b1 m/m) above rail; zeros for the free frame (not known yet).
    deflection_m : ndarray, shape (n, n_lasers)
        v = b(x_L) − y, m, positive down (the free frame: −y).
    row_ok : ndarray of bool, shape (n,)
        Rows whose spring bases are known (measured frame: a frame laser read).
    frame_spike : ndarray of bool, shape (n, n_frame)
        Frame-laser samples removed as spikes.
    free_rows : ndarray of bool, shape (n,), optional
        Measured frame: rows where a frame laser is missing, to be estimated with the frame free
        (:mod:`.fallback`); None for the other modes.
    """

    line_m: np.ndarray
    deflection_m: np.ndarray
    row_ok: np.ndarray
    frame_spike: np.ndarray
    free_rows: np.ndarray | None = None


class FrameMode(Protocol):
    """Where the spring bases are: one strategy per ``[sensors] frame_mode``."""

    name: str
    fit_options: FitOptions

    def spring_bases(self, inputs: FrameInputs) -> SpringBases:
        """The spring-base line and the deflection relative to it."""
        ...

    def fit(
        self, solve: Solve, bases: SpringBases, laser_height_m: np.ndarray, roll_of: RollOf | None = None
    ) -> FitPasses:
        """Run the estimator: (fit, q_dyn (n, k), spring-base line (n, 2) as finally known)."""
        ...


def _one_pass(solve: Solve, bases: SpringBases) -> FitPasses:
    fit, q_dyn, _ = solve(bases.deflection_m, None)
    return fit, q_dyn, bases.line_m


def frame_line(cfg: Config, frame_height_m: np.ndarray, laser_height_m: np.ndarray):
    """Spring-base line (b0, b1) per row, shape (n, 2), from the frame-laser heights (n, n_frame,
    m above rail); which rows have one, shape (n,); and the strip's deflection from it at the
    lasers (n, L), from their heights ``laser_height_m`` (n, L). One frame laser left: no roll.
    Compiled: :func:`~ocs_workbench.kernels.frame.frame_deflection`."""
    xf = np.array([las.x_m for las in cfg.sensors.frame_laser], dtype=float)
    x_l = np.asarray(cfg.sensors.laser_x_m, dtype=float)
    f = np.ascontiguousarray(frame_height_m, dtype=float)
    return frame_deflection(f, xf, x_l, np.ascontiguousarray(laser_height_m, dtype=float))


def tare_ranges(time_s: np.ndarray, laser_range_m: np.ndarray, cfg: Config) -> np.ndarray:
    """Zero-load range of each laser: the median over ``[sensors] tare_window_s``, m, shape (L,)."""
    window = cfg.sensors.tare_window_s
    if window is None:
        raise ConfigError(f"{cfg.source} [sensors].tare_window_s: frame 'fixed' needs a zero-load tare window")
    tare = (time_s >= window[0]) & (time_s <= window[1])
    if tare.sum() < 2:
        raise ModelError(f"tare window {list(window)} s holds {int(tare.sum())} samples; need at least 2")
    with np.errstate(all="ignore"):
        y0 = np.nanmedian(laser_range_m[tare], axis=0)
    if not np.isfinite(y0).all():
        raise ModelError(f"tare window {list(window)} s: a laser has no valid reading in it")
    return y0


@dataclass(frozen=True)
class MeasuredFrame:
    """Frame lasers measure the spring-base line."""

    cfg: Config
    name: str = "measured"
    fit_options: FitOptions = STATIC_FIT

    def spring_bases(self, inputs: FrameInputs) -> SpringBases:
        fclean = inputs.clean(inputs.frame_range_m)
        line, frame_ok, v = frame_line(self.cfg, self.cfg.sensors.base_height_m + fclean.values, inputs.laser_height_m)
        free = ~all_finite_rows(fclean.values)
        return SpringBases(line, v, frame_ok, fclean.spike, free)

    def fit(self, solve: Solve, bases: SpringBases, laser_height_m: np.ndarray, roll_of: RollOf | None = None):
        return _one_pass(solve, bases)


@dataclass(frozen=True)
class FixedFrame:
    """The frame does not move: each laser's zero-load reading (the tare) is its spring base."""

    cfg: Config
    name: str = "fixed"
    fit_options: FitOptions = STATIC_FIT

    def spring_bases(self, inputs: FrameInputs) -> SpringBases:
        tare = inputs.tare_m
        if tare is None:
            tare = tare_ranges(inputs.time_s, inputs.laser_range_m, self.cfg)
        y0 = self.cfg.sensors.base_height_m + tare
        x_l = np.asarray(self.cfg.sensors.laser_x_m)
        n = len(inputs.time_s)
        coef = np.polyfit(x_l, y0, 1)  # unloaded strip line (laser mounting residuals kept in y0)
        line = np.tile([coef[1], coef[0]], (n, 1))
        v = y0[None, :] - inputs.laser_height_m
        return SpringBases(line, v, np.ones(n, dtype=bool), np.zeros(inputs.frame_range_m.shape, dtype=bool))

    def fit(self, solve: Solve, bases: SpringBases, laser_height_m: np.ndarray, roll_of: RollOf | None = None):
        return _one_pass(solve, bases)


@dataclass(frozen=True)
class FreeFrame:
    """Frame not measured: its heave is fitted with (P, a); a first pass gives the frame height for
    the damping term of the second. With ``[estimation] frame_roll = "fit"`` the second pass also
    gives the rows' roll (:mod:`.roll`, smoothed in time) and a third fits with that roll known."""

    cfg: Config
    name: str = "free"
    fit_options: FitOptions = OFFSET_FIT

    def spring_bases(self, inputs: FrameInputs) -> SpringBases:
        n = len(inputs.time_s)
        no_spikes = np.zeros(inputs.frame_range_m.shape, dtype=bool)
        return SpringBases(np.zeros((n, 2)), -inputs.laser_height_m, np.ones(n, dtype=bool), no_spikes)

    def fit(self, solve: Solve, bases: SpringBases, laser_height_m: np.ndarray, roll_of: RollOf | None = None):
        x_l = np.asarray(self.cfg.sensors.laser_x_m)
        slope = np.zeros(len(laser_height_m))
        first, _, _ = solve(None, None)
        fit, q_dyn, vs = solve(free_line(first, slope)[:, :1] - laser_height_m, None)
        if roll_of is not None:  # the roll from a pass with the damping (its pitch reads as roll otherwise)
            slope = roll_of(vs, fit)
            line = free_line(fit, slope)
            v_rel = line_minus(line, np.asarray(x_l, dtype=float), np.ascontiguousarray(laser_height_m, dtype=float))
            heave = fit
            fit, q_dyn, _ = solve(v_rel, bases.deflection_m - slope[:, None] * x_l[None, :])
            fit, slope = keep_unloaded(heave, fit, slope)
        return fit, q_dyn, free_line(fit, slope)


#: rows the heave-only pass finds (nearly) unloaded keep that pass's fit: the roll is not told
#: there (no bending), and the smoothed roll from their neighbours would lend them a load
UNLOADED_N = 20.0


def keep_unloaded(heave: PointLoadFit, rolled: PointLoadFit, slope: np.ndarray) -> tuple[PointLoadFit, np.ndarray]:
    """``rolled`` with the rows where ``heave`` has less than :data:`UNLOADED_N` taken from
    ``heave`` (their roll set to 0); and the slope to go with it."""
    low = ~(heave.force_N >= UNLOADED_N) & np.isfinite(heave.force_N)
    if not low.any():
        return rolled, slope

    def pick(a, b):
        return np.where(low, a, b)

    fit = PointLoadFit(pick(heave.force_N, rolled.force_N), pick(heave.position_m, rolled.position_m),
                       pick(heave.offset_m, rolled.offset_m), pick(heave.residual_rms_m, rolled.residual_rms_m),
                       pick(heave.n_lasers, rolled.n_lasers))  # fmt: skip
    return fit, np.where(low, 0.0, slope)


def free_line(fit: PointLoadFit, slope: np.ndarray) -> np.ndarray:
    """The frame line (b0 m, b1 m/m) per row, shape (n, 2), from a free-frame fit's heave offset β
    and the roll β₁ the lasers see (b = −(β + β₁·x)); rows not solved take their neighbours' β."""
    return np.stack([-fill_rows(fit.offset_m, np.isfinite(fit.force_N)), -slope], axis=1)


def free_line_at(fit: PointLoadFit, slope: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``free_line(fit, slope)[rows]`` (k, 2) for the rows ``rows`` (n,) bool, computed there only
    (the fill of unsolved rows is a pointwise interpolation: the same values)."""
    solved = np.isfinite(fit.force_N)
    offset = np.asarray(fit.offset_m, dtype=float)
    if solved.all():
        b0 = offset[rows]
    elif not solved.any():
        b0 = np.zeros(int(np.count_nonzero(rows)))
    else:
        idx = np.flatnonzero(solved)
        b0 = np.interp(np.flatnonzero(rows), idx, offset[idx])
    return np.stack([-b0, -np.asarray(slope)[rows]], axis=1)


def free_line_rows(fit: PointLoadFit, slope: np.ndarray, idx: np.ndarray, n: int) -> np.ndarray:
    """``free_line_at(scattered(fit, rows), slope_full, rows)`` (k, 2) from the fit of the rows
    ``idx`` (k,) int of n rows alone (``fit`` and ``slope`` (k,) on those rows): the unsolved
    rows' β interpolated between the solved ones among them, as there (the same values)."""
    solved = np.isfinite(fit.force_N)
    offset = np.asarray(fit.offset_m, dtype=float)
    if solved.all() and len(idx) == n:
        b0 = offset
    elif not solved.any():
        b0 = np.zeros(len(idx))
    else:
        b0 = np.interp(idx, idx[solved], offset[solved])
    return np.stack([-b0, -np.asarray(slope)], axis=1)


_MODES = {"measured": MeasuredFrame, "fixed": FixedFrame, "free": FreeFrame}


def frame_mode(cfg: Config) -> FrameMode:
    """The strategy for ``[sensors] frame_mode`` (validated by the config)."""
    return _MODES[cfg.sensors.frame_mode](cfg)
