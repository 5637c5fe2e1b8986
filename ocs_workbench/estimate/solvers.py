"""The estimators: from the static-equivalent deflection at the lasers to (P, a) per sample.

One interface (:class:`ForceSolver`): called on ``vs`` (n, n_lasers; m, positive down, NaN =
laser not usable) it gives a :class:`.pointload.PointLoadFit`; ``quasi_static`` says whether the
inertia and damping loads are moved to the load side first.

- :class:`PointLoadSolver`: separable least squares for one point load on the FE Green's
  function, with the frame mode's options (any frame);
- :class:`TransferMatrixSolver`: the paper's P = Σᵢⱼ Mᵢⱼ Yⱼ with M = D⁻¹, quasi-static (fixed
  frame only: frame heave would read as force).

:func:`estimator_name` checks ``[estimation] estimator`` against the frame mode once;
:func:`build_solver` builds the chosen one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..config import Config
from ..errors import ConfigError
from ..model.fe import StripModel
from .frames import FitOptions, FrameMode
from .patterns import pattern_groups
from .pointload import GreenTable, PointLoadFit, fit_point_load

__all__ = ["ForceSolver", "PointLoadSolver", "TransferMatrixSolver", "build_solver", "estimator_name"]


class ForceSolver(Protocol):
    """One estimator: ``vs`` (n, n_lasers), m → fit per sample."""

    name: str
    quasi_static: bool

    def __call__(self, vs: np.ndarray) -> PointLoadFit: ...


@dataclass(frozen=True)
class PointLoadSolver:
    """The point-load fit on the Green's function table, with the frame mode's options."""

    table: GreenTable
    options: FitOptions
    a_range_m: tuple[float, float]
    name: str = "point_load"
    quasi_static: bool = False

    def __call__(self, vs: np.ndarray) -> PointLoadFit:
        o = self.options
        return fit_point_load(
            vs,
            self.table,
            with_offset=o.with_offset,
            a_range_m=self.a_range_m,
            n_grid=o.n_grid,
            n_iter=o.n_iter,
            min_lasers=o.min_lasers,
            start=o.start,
        )


@dataclass(frozen=True)
class TransferMatrixSolver:
    """The paper's estimator: F = D⁻¹ Y at the laser positions, P = ΣF, a = Σ F x / P."""

    model: StripModel
    laser_x_m: np.ndarray
    name: str = "transfer_matrix"
    quasi_static: bool = True  # the paper's method as published

    def __call__(self, vs: np.ndarray) -> PointLoadFit:
        x_l = self.laser_x_m
        n = vs.shape[0]
        force = np.full(n, np.nan)
        pos = np.full(n, np.nan)
        ok = np.isfinite(vs)
        for cols, group in pattern_groups(ok, 3):
            rows = np.arange(n) if group is None else group
            m = np.linalg.inv(self.model.flexibility(x_l[cols], x_l[cols]))
            f = vs[np.ix_(rows, cols)] @ m.T
            force[rows] = f.sum(axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                pos[rows] = (f @ x_l[cols]) / force[rows]
        counts = np.where(np.isfinite(force), ok.sum(axis=1), 0)
        return PointLoadFit(force, pos, np.zeros(n), np.zeros(n), counts)


def estimator_name(cfg: Config, frame: FrameMode) -> str:
    """``[estimation] estimator`` resolved (``auto`` → ``point_load``) and checked against the frame."""
    name = cfg.estimation.estimator
    if name == "auto":
        name = "point_load"
    if name == "transfer_matrix" and frame.name != "fixed":
        raise ConfigError(
            f"{cfg.source} [estimation].estimator: 'transfer_matrix' (the paper's P = ΣMY) is valid only "
            f"with a fixed frame; this run's frame is '{frame.name}' (frame heave would read as force)"
        )
    return name


def build_solver(
    name: str, model: StripModel, table: GreenTable, frame: FrameMode, half_length_m: float
) -> ForceSolver:
    """The estimator ``name`` (from :func:`estimator_name`) for this model and frame mode."""
    if name == "transfer_matrix":
        return TransferMatrixSolver(model, table.laser_x_m)
    return PointLoadSolver(table, frame.fit_options, (-half_length_m, half_length_m))
