"""The parameters a static calibration fits and the static model of the strip on its springs:
the rigid-body and pinned-beam flexibilities and the fit's problem (θ → deflections, Jacobian)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import scipy.linalg

from ..config import Config
from ..model.fe import StripModel, build_strip_model
from .holds import Holds

__all__ = [
    "LABELS",
    "PARAMETERS",
    "TOLERANCES",
    "UM",
    "FitProblem",
    "is_relative",
    "label",
    "pinned_flexibility",
    "rigid_flexibility",
    "unique_positions",
]

#: The strip parameters a static calibration fits, in order (SI units).
PARAMETERS = (
    "bending_stiffness_Nm2",
    "spring_stiffness_left_N_m",
    "spring_stiffness_right_N_m",
    "spring_position_left_m",
    "spring_position_right_m",
)
#: Short labels for tables and messages.
LABELS = {
    "bending_stiffness_Nm2": "EI",
    "spring_stiffness_left_N_m": "k_L",
    "spring_stiffness_right_N_m": "k_R",
    "spring_position_left_m": "s_L",
    "spring_position_right_m": "s_R",
}
#: Tolerance each parameter should be identified to: ("rel", fraction) or ("abs", SI value).
TOLERANCES: dict[str, tuple[str, float]] = {
    "bending_stiffness_Nm2": ("rel", 0.005),
    "spring_stiffness_left_N_m": ("rel", 0.005),
    "spring_stiffness_right_N_m": ("rel", 0.005),
    "spring_position_left_m": ("abs", 0.0005),
    "spring_position_right_m": ("abs", 0.0005),
    "zero": ("abs", 0.5e-6),
}
#: Positions closer than this are one position (m).
POSITION_TOL_M = 1e-3
#: Central-difference step of the support positions, m: rounding (~1e-10 relative) and
#: truncation errors of the derivative are both negligible at 0.1 mm.
_FD_STEP_POS_M = 1e-4
#: Scaling of the fit's unknowns: 10 % of a stiffness, 10 mm of a position, 1 µm of a zero shift.
_SCALE_REL = 0.1
_SCALE_POS_M = 0.01
_SCALE_ZERO_M = 1e-6
UM = 1e-6  # m per µm


def label(name: str) -> str:
    """Short label of a parameter name (``EI``, ``k_L``, ..., ``zero[laser_1_mm]``)."""
    if name in LABELS:
        return LABELS[name]
    if name.startswith("zero_") and name.endswith("_m"):
        return f"zero[{name[5:-2]}]"
    return name


def is_relative(name: str) -> bool:
    """Whether a parameter's change is meaningful as a ratio (stiffnesses) or not (positions, zeros)."""
    return TOLERANCES.get(name, ("abs", 0.0))[0] == "rel"


# --------------------------------------------------------------------------- model


class FitProblem:
    """θ → modelled deflections, with the scaling and bounds of the fit."""

    def __init__(
        self,
        cfg: Config,
        holds: Holds,
        fit_zero: bool,
        laser_columns: Sequence[str],
    ) -> None:
        s = cfg.slider
        self.base = s
        self.n_elements = cfg.model.n_elements
        self.x_l = np.asarray(cfg.sensors.laser_x_m, dtype=float)
        self.n_l = len(self.x_l)
        pos, idx = np.unique(np.asarray(holds.x_m, dtype=float), return_inverse=True)  # exact load points
        self.positions, self.pos_idx = pos, idx.ravel()
        self.force = np.asarray(holds.force_N, dtype=float)
        half = s.length_m / 2
        self.names = list(PARAMETERS)
        theta0 = [
            s.bending_stiffness_Nm2,
            s.spring_stiffness_N_m[0],
            s.spring_stiffness_N_m[1],
            s.spring_positions_m[0],
            s.spring_positions_m[1],
        ]
        scale = [_SCALE_REL * v for v in theta0[:3]] + [_SCALE_POS_M, _SCALE_POS_M]
        lower = [0.05 * v for v in theta0[:3]] + [-half, -half]
        upper = [20.0 * v for v in theta0[:3]] + [half, half]
        tol = [TOLERANCES[n][1] * (theta0[j] if TOLERANCES[n][0] == "rel" else 1.0) for j, n in enumerate(PARAMETERS)]
        if fit_zero:
            for c in laser_columns:
                self.names.append(f"zero_{c}_m")
                theta0.append(0.0)
                scale.append(_SCALE_ZERO_M)
                lower.append(-np.inf)
                upper.append(np.inf)
                tol.append(TOLERANCES["zero"][1])
        self.fit_zero = fit_zero
        self.points = [*self.x_l, *self.positions]
        self._cache: dict[tuple[float, float], np.ndarray] = {}
        self.theta0 = np.asarray(theta0, dtype=float)
        self.scale = np.asarray(scale, dtype=float)
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.tol = np.asarray(tol, dtype=float)

    def _bending(self, s_l: float, s_r: float) -> np.ndarray:
        """Bending flexibility at EI = 1 of the strip pinned at its supports, (L, P), m/N·N m²."""
        key = (s_l, s_r)
        if key not in self._cache:
            if len(self._cache) > 64:
                self._cache.clear()
            slider = dataclasses.replace(
                self.base, bending_stiffness_Nm2=1.0, spring_stiffness_N_m=(1.0, 1.0), spring_positions_m=(s_l, s_r)
            )
            self._cache[key] = pinned_flexibility(
                build_strip_model(slider, self.n_elements, self.points), self.x_l, self.positions
            )
        return self._cache[key]

    def green(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(G, rigid part, bending part at EI = 1), each (L, P), m/N."""
        ei, k_l, k_r, s_l, s_r = (float(v) for v in theta[:5])
        bend = self._bending(s_l, s_r)
        rigid = rigid_flexibility(k_l, k_r, s_l, s_r, self.x_l, self.positions)
        return rigid + bend / ei, rigid, bend

    def predict(self, theta: np.ndarray) -> np.ndarray:
        """Modelled deflection (H, L), m, positive down."""
        g, _, _ = self.green(theta)
        d = self.force[:, None] * g.T[self.pos_idx]
        if self.fit_zero:
            d = d + theta[5 : 5 + self.n_l][None, :]
        return d

    def _loaded(self, g: np.ndarray) -> np.ndarray:
        return self.force[:, None] * g.T[self.pos_idx]

    def jacobian(self, theta: np.ndarray, free: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """∂(modelled deflection, µm)/∂z (z = scaled free parameters), shape (n_obs, n_free).

        EI and the spring stiffnesses analytically (the bending part scales as 1/EI, each
        spring's share of the rigid part as 1/k); the support positions by central differences
        (one-sided at a bound) of the pinned-beam FE solution and the closed-form rigid part.
        """
        ei, k_l, k_r, s_l, s_r = (float(v) for v in theta[:5])
        cols = []
        for j in np.flatnonzero(free):
            if j == 0:
                _, _, bend = self.green(theta)
                d = self._loaded(-bend / ei**2)
            elif j in (1, 2):
                k = k_l if j == 1 else k_r
                only = rigid_flexibility(
                    1.0 if j == 1 else np.inf, np.inf if j == 1 else 1.0, s_l, s_r, self.x_l, self.positions
                )
                d = self._loaded(-only / k**2)
            elif j in (3, 4):
                h = _FD_STEP_POS_M
                up, dn = theta.copy(), theta.copy()
                up[j] = min(theta[j] + h, self.upper[j])
                dn[j] = max(theta[j] - h, self.lower[j])
                d = (self._loaded(self.green(up)[0]) - self._loaded(self.green(dn)[0])) / (up[j] - dn[j])
            else:  # zero shifts enter linearly
                d = np.zeros((len(self.force), self.n_l))
                d[:, j - 5] = 1.0
            cols.append(d[mask] * self.scale[j] / UM)
        return np.stack(cols, axis=1)


def rigid_flexibility(
    k_l: float, k_r: float, s_l: float, s_r: float, x_obs_m: np.ndarray, x_load_m: np.ndarray
) -> np.ndarray:
    """Rigid-body part of the static flexibility, (n_obs, n_load), m/N: a unit load at ``a`` has the
    (statically determinate) reactions ``(s_r − a)/(s_r − s_l)`` and ``(a − s_l)/(s_r − s_l)``; the
    springs compress by reaction/k and the strip moves as the line through those compressions.
    ``k = inf`` drops a spring's share."""
    span = s_r - s_l
    a = np.asarray(x_load_m, dtype=float)[None, :]
    x = np.asarray(x_obs_m, dtype=float)[:, None]
    c_l = (s_r - a) / span / k_l
    c_r = (a - s_l) / span / k_r
    return c_l * (s_r - x) / span + c_r * (x - s_l) / span


def pinned_flexibility(model: StripModel, x_obs_m: np.ndarray, x_load_m: np.ndarray) -> np.ndarray:
    """Bending part of the static flexibility, (n_obs, n_load), m/N: the FE beam with its
    deflection held at the two spring nodes (simply supported there, overhangs free).

    Statically the strip on two springs is this plus :func:`rigid_flexibility` exactly; solving
    the two parts apart avoids the ~1e9 condition number of the full stiffness matrix (soft
    springs under a stiff beam), whose ~1e-7 relative rounding would swamp the EI derivative.
    """
    keep = np.setdiff1d(np.arange(model.n_dof), np.asarray(model.spring_dofs))
    k = model.stiffness[np.ix_(keep, keep)]  # the springs sit on the removed diagonal entries only
    n_o = model.interpolation(x_obs_m)[:, keep]
    n_l = model.interpolation(x_load_m)[:, keep]
    x = scipy.linalg.cho_solve(scipy.linalg.cho_factor(k), n_l.T)
    return n_o @ x


def unique_positions(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct load positions (closer than ``POSITION_TOL_M`` merged to their mean) and the index
    of each hold's position."""
    order = np.argsort(x, kind="stable")
    groups: list[list[int]] = []
    for i in order:
        if groups and x[i] - x[groups[-1][0]] < POSITION_TOL_M:
            groups[-1].append(int(i))
        else:
            groups.append([int(i)])
    idx = np.empty(len(x), dtype=int)
    pos = np.empty(len(groups))
    for g, members in enumerate(groups):
        idx[members] = g
        pos[g] = x[members[0]] if len({float(x[m]) for m in members}) == 1 else float(np.mean(x[members]))
    return pos, idx
