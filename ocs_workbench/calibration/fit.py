"""The fit: :func:`calibrate` (least squares over the free parameters, their uncertainty in
tolerance units, the unidentifiable combinations frozen and warned about)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import scipy.optimize

from ..config import Config
from ..errors import ConfigError, InputDataError
from .holds import HoldMeans, Holds, TareZero, auto_settle_s, settled_means, tare_zero
from .model import TOLERANCES, UM, FitProblem, label, unique_positions
from .result import CalibrationResult

__all__ = ["MIN_POSITIONS", "calibrate", "check_lab_config"]

#: Distinct hold positions needed. One position gives one deflection shape (L numbers) for the
#: five unknowns: exactly determined with five lasers, so nothing is left to estimate the noise
#: or to check the model; two leave the weakest combination (both supports shifted with the
#: spring stiffnesses traded) resting on two shapes. Three spread across the strip are the
#: minimum; nine, including some near both ends (outboard of the springs), are recommended.
MIN_POSITIONS = 3
#: A combination with less information than this (standard error above ten tolerances) is not fitted.
FREEZE_BELOW = 0.1


# --------------------------------------------------------------------------- fit


def check_lab_config(cfg: Config) -> tuple[float, float]:
    """The tare window of a lab config; :class:`ConfigError` unless ``frame = "fixed"`` with a
    ``tare_window_s`` (a calibration run holds the spring bases still and starts at zero load)."""
    if cfg.sensors.frame_mode != "fixed":
        raise ConfigError(
            f'{cfg.source} [sensors].frame: a calibration run is a lab run on a fixed frame; set frame = "fixed" '
            f"(got '{cfg.sensors.frame_mode}')"
        )
    window = cfg.sensors.tare_window_s
    if window is None:
        raise ConfigError(
            f"{cfg.source} [sensors].tare_window_s: a calibration needs the zero-load window at the start of the run, "
            "e.g. tare_window_s = [0.0, 0.4]"
        )
    return window


def calibrate(
    time_s: np.ndarray,
    laser_range_m: np.ndarray,
    holds: Holds | Iterable[Sequence[float]],
    cfg: Config,
    *,
    settle_s: float | None = None,
    fit_zero: bool = False,
) -> CalibrationResult:
    """Fit EI, both spring stiffnesses and both spring positions to a lab run of static holds.

    Parameters
    ----------
    time_s : ndarray, shape (n,)
        Seconds since run start.
    laser_range_m : ndarray, shape (n, L)
        Strip-laser ranges, m, config offsets applied (``Run.laser_range_m``); NaN = dropout.
    holds : Holds or iterable of (start_s, end_s, force_N, x_m)
        The static holds (see :class:`Holds`, :func:`~ocs_workbench.io.calibration_io.read_holds_csv`).
    cfg : Config
        The nominal config: strip, lasers, ``[sensors] tare_window_s`` (zero load), the FE mesh.
        ``frame`` must be ``"fixed"`` (the rig holds the spring bases still).
    settle_s : float, optional
        Seconds skipped at the start of every hold before averaging (default
        :func:`auto_settle_s` of the nominal strip).
    fit_zero : bool
        Also fit a zero shift per laser (drift between the tare and the holds).

    Returns
    -------
    CalibrationResult

    Raises
    ------
    ConfigError
        The config is not a fixed-frame one with a tare window.
    InputDataError
        Bad holds (naming the row): overlapping windows, a window without data, force ≤ 0, a
        position off the strip, fewer than ``MIN_POSITIONS`` distinct positions; arrays of the
        wrong shape; a tare window without data.
    """
    window = check_lab_config(cfg)
    time_s, laser_range_m, holds = _checked_inputs(time_s, laser_range_m, holds, cfg, window)
    warnings: list[str] = []
    auto = settle_s is None
    settle = auto_settle_s(cfg.slider, cfg.model.n_elements) if auto else float(settle_s)
    if not auto and not (settle >= 0 and math.isfinite(settle)):
        raise InputDataError(f"calibrate: settle_s must be a finite number >= 0, got {settle_s}")
    tare = tare_zero(time_s, laser_range_m, window, cfg.sensors.laser_x_m)
    means = settled_means(time_s, laser_range_m, holds, settle, auto=auto, warnings=warnings)
    columns = tuple(las.column for las in cfg.sensors.laser)
    deflection = tare.range_m[None, :] - means.range_m  # (H, L), down positive
    se_d = np.sqrt(np.square(means.se_m) + np.square(tare.se_m)[None, :])
    mask = np.isfinite(deflection)
    for h, i in zip(*np.nonzero(~mask), strict=True):
        warnings.append(f"{holds.where(int(h))}: no valid samples of {columns[i]} in its settled part; left out")
    _drift_warnings(holds, means, columns, warnings)
    _plane_warning(tare, columns, warnings)

    prob, n_obs = _problem(cfg, holds, fit_zero, columns, mask)
    noise_um, hold_noise_um, tare_var_um2 = _noise_levels(se_d, mask, means, tare)
    laser_of_obs = np.nonzero(mask)[1]  # the fit's observations are the mask's (row-major) True cells
    theta, free, (cov, info, dirs, sigma_um), frozen_by = _fit_freezing_weak(
        prob, deflection, mask, hold_noise_um, laser_of_obs, tare_var_um2
    )
    std_z = np.sqrt(np.clip(np.diag(cov), 0, None))
    std = np.full(len(prob.names), np.inf)
    std[free] = std_z * prob.scale[free]
    resid = np.full(deflection.shape, np.nan)
    resid[mask] = (deflection - prob.predict(theta))[mask] / UM
    names = prob.names
    identifiable = {n: bool(free[j] and std[j] <= prob.tol[j]) for j, n in enumerate(names)}
    weak = _weak_combinations(info, dirs, prob, free)
    _identification_warnings(prob, free, identifiable, frozen_by, weak, warnings)
    return CalibrationResult(
        params={n: float(theta[j]) for j, n in enumerate(names)},
        nominal={n: float(prob.theta0[j]) for j, n in enumerate(names)},
        std_errors={n: float(std[j]) for j, n in enumerate(names)},
        identifiable=identifiable,
        fitted={n: bool(free[j]) for j, n in enumerate(names)},
        residuals_um=resid,
        warnings=warnings,
        holds=holds,
        means=means,
        tare=tare,
        deflection_m=deflection,
        laser_columns=columns,
        laser_x_m=tuple(cfg.sensors.laser_x_m),
        settle_s=settle,
        settle_auto=auto,
        sigma_um=sigma_um,
        noise_um=noise_um,
        information=[float(v) for v in info],
        weak_combinations=weak,
        n_obs=n_obs,
        n_params=int(free.sum()),
        strip_length_m=cfg.slider.length_m,
    )


def _problem(cfg: Config, holds: Holds, fit_zero: bool, columns: tuple[str, ...], mask: np.ndarray):
    """The fit problem and its number of observations (the valid deflections); too few for the
    unknowns (+2 for the residual's degrees of freedom) is an :class:`InputDataError`."""
    prob = FitProblem(cfg, holds, fit_zero, columns)
    n_p = len(prob.names)
    n_obs = int(mask.sum())
    need = n_p + 2
    if n_obs < need:
        raise InputDataError(
            f"{holds.source}: too few measurements: {n_obs} deflections (holds × valid lasers) for {n_p} unknowns; "
            f"at least {need} are needed"
        )
    return prob, n_obs


def _noise_levels(se_d: np.ndarray, mask: np.ndarray, means: HoldMeans, tare: TareZero):
    """RMS standard error of the deflections and of the hold means (µm), and the tare's variance
    per laser (µm², shape (L,))."""
    finite_se = np.isfinite(se_d) & mask
    noise_um = float(np.sqrt(np.mean(np.square(se_d[finite_se])))) / UM if finite_se.any() else 0.0
    hold_se = means.se_m[finite_se]
    hold_noise_um = float(np.sqrt(np.mean(np.square(hold_se)))) / UM if hold_se.size else 0.0
    tare_var_um2 = np.square(np.nan_to_num(tare.se_m / UM))
    return noise_um, hold_noise_um, tare_var_um2


def _checked_inputs(time_s, laser_range_m, holds, cfg: Config, window) -> tuple[np.ndarray, np.ndarray, Holds]:
    """The arrays as float and the holds validated (:class:`InputDataError` naming what is wrong)."""
    if not isinstance(holds, Holds):
        holds = Holds.from_rows(holds)
    time_s = np.asarray(time_s, dtype=float)
    laser_range_m = np.asarray(laser_range_m, dtype=float)
    n_l = len(cfg.sensors.laser)
    if time_s.ndim != 1 or laser_range_m.shape != (time_s.shape[0], n_l) or time_s.shape[0] < 2:
        raise InputDataError(
            f"calibrate: time_s shape {time_s.shape} and laser_range_m shape {laser_range_m.shape} do not fit "
            f"{n_l} lasers (need (n,) and (n, {n_l}) with n >= 2)"
        )
    holds.validate(cfg.slider.length_m, window)
    positions, _ = unique_positions(holds.x_m)
    if len(positions) < MIN_POSITIONS:
        raise InputDataError(
            f"{holds.source}: too few positions: {len(holds)} hold(s) at {len(positions)} distinct position(s) "
            f"{[round(float(p), 4) for p in positions]} m; at least {MIN_POSITIONS} distinct positions are needed to "
            "identify EI, both spring stiffnesses and both spring positions (9 across the strip, some outboard of "
            "the springs near both ends, are recommended)"
        )
    return time_s, laser_range_m, holds


def _fit_freezing_weak(prob: FitProblem, deflection, mask, hold_noise_um: float, laser_of_obs, tare_var_um2):
    """Fit; while a combination of parameters carries less information than ``FREEZE_BELOW``, keep
    its dominant parameter at the nominal value and fit again. Returns θ, the free parameters,
    (covariance, information, directions, σ µm) of the last fit and the frozen parameters with the
    combination that forced each."""
    n_p = len(prob.names)
    free = np.ones(n_p, dtype=bool)
    theta = prob.theta0.copy()
    frozen_by: dict[int, dict[str, Any]] = {}  # parameter kept nominal -> the combination that forced it
    for _ in range(n_p):
        theta, jac, sigma_um = _solve(prob, deflection, mask, free)
        s_r = max(sigma_um, hold_noise_um, 1e-6)
        cov, info, dirs = _uncertainty(jac, s_r, laser_of_obs, tare_var_um2, prob.tol[free] / prob.scale[free])
        to_freeze: list[int] = []
        weak_now = _weak_combinations(info, dirs, prob, free)
        for k in np.flatnonzero(info < FREEZE_BELOW):
            comp = np.zeros(n_p)
            comp[free] = dirs[k]
            cand = [int(j) for j in np.argsort(-np.abs(comp)) if free[j] and int(j) not in to_freeze]
            if cand:
                to_freeze.append(cand[0])
                frozen_by[cand[0]] = next(w for w in weak_now if w["information"] == float(info[k]))
        if not to_freeze or len(to_freeze) >= int(free.sum()):
            for j in to_freeze:
                frozen_by.pop(j, None)
            break
        for j in to_freeze:
            free[j] = False
            theta[j] = prob.theta0[j]
    return theta, free, (cov, info, dirs, sigma_um), frozen_by


def _identification_warnings(prob: FitProblem, free, identifiable, frozen_by, weak, warnings: list[str]) -> None:
    """Warnings for parameters kept nominal and for weakly determined combinations."""
    names = prob.names
    for j, w in frozen_by.items():
        warnings.append(
            f"these holds cannot identify {_combo_text(w['combination'])}: its standard error is "
            f"{1 / w['information']:.3g} tolerances ({_tol_text(w['combination'])}); {label(names[j])} kept at its "
            f"nominal value {prob.theta0[j]:.6g}; {w['hint']}"
        )
    for w in weak:
        worst = [n for n in w["combination"] if free[names.index(n)] and not identifiable[n]]
        if not worst:
            continue
        warnings.append(
            f"{_combo_text(w['combination'])} is determined only to ±{1 / w['information']:.2g} tolerances "
            f"({_tol_text(w['combination'])}) by these holds, so {', '.join(label(n) for n in worst)} "
            f"{'is' if len(worst) == 1 else 'are'} not identified to tolerance; {w['hint']}"
        )


def _solve(prob: FitProblem, deflection: np.ndarray, mask: np.ndarray, free: np.ndarray):
    """Least squares over the free parameters; returns (θ, Jacobian in scaled units, σ µm)."""
    theta0 = prob.theta0.copy()
    sc = prob.scale[free]

    def full(z: np.ndarray) -> np.ndarray:
        th = theta0.copy()
        th[free] = theta0[free] + z * sc
        return th

    def fun(z: np.ndarray) -> np.ndarray:
        return (prob.predict(full(z)) - deflection)[mask] / UM

    def jac(z: np.ndarray) -> np.ndarray:
        return prob.jacobian(full(z), free, mask)

    lo = (prob.lower[free] - theta0[free]) / sc
    hi = (prob.upper[free] - theta0[free]) / sc
    sol = scipy.optimize.least_squares(
        fun, np.zeros(int(free.sum())), jac=jac, bounds=(lo, hi), method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12
    )
    theta = full(sol.x)
    r = fun(sol.x)
    dof = max(r.size - int(free.sum()), 1)
    sigma_um = float(np.sqrt(np.sum(r * r) / dof))
    return theta, jac(sol.x), sigma_um


def _uncertainty(
    jac: np.ndarray, s_r_um: float, laser_of_obs: np.ndarray, tare_var_um2: np.ndarray, tol_z: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Covariance of the scaled unknowns and its principal combinations in tolerance units.

    ``cov = s²·(JᵀJ)⁻¹ + A·B·Σ_tare·Bᵀ·Aᵀ`` with ``A = J⁺``: the residual variance covers the
    independent errors of the hold means (and any model error); the second term is the tare's
    error, which every hold of a laser shares (so the residuals cannot show it).

    Returns
    -------
    cov : ndarray, (n, n)
        In scaled units (inf when J is rank deficient).
    information : ndarray, (n,)
        1 / (standard error) of each principal combination, in tolerance units, descending: below
        1 the holds do not pin that combination down to its tolerance.
    directions : ndarray, (n, n)
        Row k: the k-th combination (unit vector over the free parameters, tolerance units).
    """
    n = jac.shape[1]
    u, s, vt = np.linalg.svd(jac, full_matrices=False)
    if s[0] == 0 or s[-1] <= s[0] * 1e-10:  # structurally unidentifiable: no information along some direction
        _, si, vti = np.linalg.svd(jac * tol_z[None, :] / s_r_um, full_matrices=False)
        return np.full((n, n), np.inf), si, vti
    pinv = (vt.T / s) @ u.T  # (n, m)
    per_laser = np.stack([pinv[:, laser_of_obs == i].sum(axis=1) for i in range(len(tare_var_um2))], axis=1)
    cov = s_r_um**2 * (vt.T / s**2) @ vt + (per_laser * tare_var_um2[None, :]) @ per_laser.T
    c_tol = cov / np.outer(tol_z, tol_z)
    lam, vec = np.linalg.eigh((c_tol + c_tol.T) / 2)
    info = 1.0 / np.sqrt(np.clip(lam, 1e-300, None))  # λ ascending: information descending
    return cov, info, vec.T


def _weak_combinations(info: np.ndarray, dirs: np.ndarray, prob: FitProblem, free: np.ndarray) -> list[dict[str, Any]]:
    names = [n for j, n in enumerate(prob.names) if free[j]]
    out = []
    for k, s in enumerate(info):
        if s >= 1.0:
            continue
        v = dirs[k] * (1 if dirs[k][np.argmax(np.abs(dirs[k]))] > 0 else -1)
        combo = {names[j]: float(round(v[j], 3)) for j in np.argsort(-np.abs(v)) if abs(v[j]) >= 0.2}
        out.append({"information": float(s), "combination": combo, "hint": _hint(set(combo))})
    return out


def _combo_text(combo: Mapping[str, float]) -> str:
    if len(combo) == 1:
        return label(next(iter(combo)))
    terms = " ".join(f"{c:+.2f}·{label(n)}" for n, c in combo.items())
    return f"the combination {terms} (weights in tolerance units)"


def _tol_text(names: Iterable[str]) -> str:
    """``"tolerance EI 0.5 %, s_L 0.5 mm"``."""
    parts = []
    for n in names:
        kind, value = TOLERANCES["zero" if n.startswith("zero_") else n]
        if kind == "rel":
            parts.append(f"{label(n)} {100 * value:g} %")
        elif n.startswith("zero_"):
            parts.append(f"{label(n)} {value / UM:g} µm")
        else:
            parts.append(f"{label(n)} {value * 1e3:g} mm")
    return "tolerance " + ", ".join(parts)


def _hint(involved: set[str]) -> str:
    """Which holds would identify a combination of these parameters."""
    tips = []
    if {"spring_stiffness_left_N_m", "spring_position_left_m"} & involved:
        tips.append("holds on both sides of the left spring (one outboard of it, near the left end)")
    if {"spring_stiffness_right_N_m", "spring_position_right_m"} & involved:
        tips.append("holds on both sides of the right spring (one outboard of it, near the right end)")
    if "bending_stiffness_Nm2" in involved:
        tips.append("holds between the springs away from them (near the centre, where the strip bends most)")
    if any(n.startswith("zero_") for n in involved):
        tips.append("holds of two or more different weights at the same positions")
    if not tips:
        tips.append("more hold positions spread across the strip, including near both ends")
    return "add " + " and ".join(tips) + ", or average longer holds (the error falls as 1/sqrt(samples))"


def _drift_warnings(holds: Holds, means: HoldMeans, columns: Sequence[str], warnings: list[str]) -> None:
    """Warn where the second half of a settled window differs from the first by more than noise."""
    for h in range(len(holds)):
        se_diff = 2.0 * means.se_m[h]  # se of (mean of half 2 − mean of half 1) ≈ 2·se of the whole mean
        d = means.drift_m[h]
        bad = np.flatnonzero(np.isfinite(d) & (np.abs(d) > np.maximum(6.0 * se_diff, 0.2e-6)))
        if bad.size:
            i = int(bad[np.argmax(np.abs(d[bad]))])
            warnings.append(
                f"{holds.where(h)}: still moving in its settled part ({columns[i]} drifts {d[i] / UM:+.2f} µm between "
                f"its halves, {len(bad)} laser(s)): the load had not settled (creep or ringing); lengthen the hold "
                "or raise --settle-s"
            )


def _plane_warning(tare: TareZero, columns: Sequence[str], warnings: list[str]) -> None:
    """The lasers' zero readings off one plane by much more than their noise: report it."""
    res = tare.plane_residual_m
    big = np.flatnonzero(np.abs(res) > np.maximum(10e-6, 5 * tare.se_m))
    if big.size:
        parts = ", ".join(f"{columns[i]} {res[i] / UM:+.1f} µm" for i in big)
        warnings.append(
            f"at zero load the lasers are not on one plane ({parts} from the line through all); on a moving frame "
            "this reads as bending: subtract these from the lasers' offset_mm (in mm) if they are mounting offsets"
        )
