"""The paper's response matrix D (lasers × load points) and transfer matrix M = D⁻¹, with the
conditioning that says how much laser noise they amplify; and the model factory.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..config import Config
from .fe import StripModel, build_strip_model
from .paper import PaperModel


@dataclass(frozen=True)
class ResponseMatrices:
    """D, M and their diagnostics for one strip and sensor layout.

    Attributes
    ----------
    laser_x_m : ndarray, shape (n_lasers,)
    load_x_m : ndarray, shape (n_loads,)
    D_m_per_N : ndarray, shape (n_lasers, n_loads)
        Static deflection at laser i per unit load at point j (positive down).
    M_N_per_m : ndarray, shape (n_loads, n_lasers)
        D⁻¹, or the Moore–Penrose pseudo-inverse when D is not square.
    cond : float
        2-norm condition number of D.
    force_weights_N_per_m : ndarray, shape (n_lasers,)
        1ᵀM: the paper's total-force estimator P = Σ_ij M_ij Y_j as weights on the lasers.
    noise_gain_N_per_um : float
        RMS force error per µm of independent laser noise, ‖1ᵀM‖₂ · 1e-6.
    """

    laser_x_m: np.ndarray
    load_x_m: np.ndarray
    D_m_per_N: np.ndarray
    M_N_per_m: np.ndarray
    cond: float
    pseudo_inverse: bool

    @property
    def force_weights_N_per_m(self) -> np.ndarray:
        return self.M_N_per_m.sum(axis=0)

    @property
    def noise_gain_N_per_um(self) -> float:
        return float(np.linalg.norm(self.force_weights_N_per_m) * 1e-6)


def build_model(config: Config) -> StripModel | PaperModel:
    """The strip model the config asks for (``[model] kind``), with nodes at every laser."""
    if config.model.kind == "paper":
        return PaperModel(config.slider, n_modes=config.model.n_modes, roots=config.model.paper_roots)
    points = [*config.sensors.laser_x_m, *(las.x_m for las in config.sensors.frame_laser)]
    return build_strip_model(config.slider, config.model.n_elements, points)


def response_matrices(
    model: StripModel | PaperModel, laser_x_m: Sequence[float], load_x_m: Sequence[float] | None = None
) -> ResponseMatrices:
    """D from the model's static Green's function, M = D⁻¹ (pinv when not square), cond(D).

    ``load_x_m`` defaults to the laser positions (the paper's collocated layout).
    """
    lx = np.asarray(laser_x_m, dtype=float)
    px = lx if load_x_m is None else np.asarray(load_x_m, dtype=float)
    d = model.flexibility(lx, px)
    square = d.shape[0] == d.shape[1]
    m = np.linalg.inv(d) if square else np.linalg.pinv(d)
    return ResponseMatrices(lx, px, d, m, float(np.linalg.cond(d)), pseudo_inverse=not square)
