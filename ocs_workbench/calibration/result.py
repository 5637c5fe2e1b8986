"""What a calibration found: :class:`CalibrationResult`."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..config import Config, SliderConfig
from ..errors import ConfigError
from .holds import HoldMeans, Holds, TareZero
from .model import UM, is_relative, label

__all__ = ["CalibrationResult"]


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """What :func:`calibrate` found.

    Attributes
    ----------
    params : dict of str to float
        Fitted value of every parameter (``PARAMETERS``, then ``zero_<column>_m`` with
        ``fit_zero``), SI units; parameters not fitted keep their nominal value.
    nominal : dict of str to float
        The starting (config) values.
    std_errors : dict of str to float
        Standard error of each fitted value (inf for a parameter that was not fitted).
    identifiable : dict of str to bool
        True when the holds pin the parameter down to its tolerance (``TOLERANCES``).
    fitted : dict of str to bool
        False for a parameter kept at its nominal value (unidentifiable, see ``warnings``).
    residuals_um : ndarray, shape (H, L)
        Measured minus modelled deflection per hold and laser, µm (NaN where not measured).
    warnings : list of str
        Unidentifiable or poorly determined combinations (with the holds that would fix them),
        drifting or short holds, lasers not on one plane.
    holds : Holds
    means : HoldMeans
    tare : TareZero
    deflection_m : ndarray, shape (H, L)
        Measured deflection (tare minus settled mean), m, positive down.
    laser_columns : tuple of str
    laser_x_m : tuple of float
    settle_s : float
        Settling skip asked for (the automatic value unless given).
    settle_auto : bool
    sigma_um : float
        Residual standard deviation ``sqrt(RSS / (m − p))``, µm.
    noise_um : float
        RMS standard error of the measured deflections (hold-mean and tare noise), µm.
    information : list of float
        1 / standard error of each principal parameter combination of the final fit, in units of
        the parameters' tolerances, descending (with independent noise only, these are the
        singular values of the Jacobian scaled by the tolerances and by 1/σ). Below 1: that
        combination is not identified to tolerance.
    weak_combinations : list of dict
        ``{"information": s, "combination": {name: weight}, "hint": text}`` per combination with
        information below 1 (weights in tolerance units, a unit vector).
    n_obs, n_params : int
        Deflections fitted and parameters fitted.
    strip_length_m : float
        Length of the calibrated strip (``apply`` checks a target config against it).
    """

    params: dict[str, float]
    nominal: dict[str, float]
    std_errors: dict[str, float]
    identifiable: dict[str, bool]
    fitted: dict[str, bool]
    residuals_um: np.ndarray
    warnings: list[str]
    holds: Holds
    means: HoldMeans
    tare: TareZero
    deflection_m: np.ndarray
    laser_columns: tuple[str, ...]
    laser_x_m: tuple[float, ...]
    settle_s: float
    settle_auto: bool
    sigma_um: float
    noise_um: float
    information: list[float] = field(default_factory=list)
    weak_combinations: list[dict[str, Any]] = field(default_factory=list)
    n_obs: int = 0
    n_params: int = 0
    strip_length_m: float = math.nan

    @property
    def all_identifiable(self) -> bool:
        return all(self.identifiable.values())

    @property
    def rms_um(self) -> float:
        """RMS of all residuals, µm."""
        return float(np.sqrt(np.nanmean(np.square(self.residuals_um))))

    @property
    def rms_per_hold_um(self) -> np.ndarray:
        """RMS residual of each hold over the lasers, µm, shape (H,)."""
        return _nanrms(self.residuals_um, axis=1)

    @property
    def rms_per_laser_um(self) -> np.ndarray:
        """RMS residual of each laser over the holds, µm, shape (L,)."""
        return _nanrms(self.residuals_um, axis=0)

    def slider(self, base: SliderConfig) -> SliderConfig:
        """``base`` with the fitted EI, spring stiffnesses and spring positions."""
        p = self.params
        return dataclasses.replace(
            base,
            bending_stiffness_Nm2=p["bending_stiffness_Nm2"],
            spring_stiffness_N_m=(p["spring_stiffness_left_N_m"], p["spring_stiffness_right_N_m"]),
            spring_positions_m=(p["spring_position_left_m"], p["spring_position_right_m"]),
        )

    def apply(self, cfg: Config) -> Config:
        """``cfg`` with the calibrated slider (validated); any frame mode, e.g. the track config."""
        if abs(cfg.slider.length_m - self.strip_length_m) > 1e-9:
            raise ConfigError(
                f"{cfg.source}: strip length {cfg.slider.length_m:g} m differs from the calibrated strip's "
                f"{self.strip_length_m:g} m"
            )
        slider = self.slider(cfg.slider)
        slider._validate(f"{cfg.source} [slider] (calibrated)")
        return dataclasses.replace(cfg, slider=slider)

    def config_updates(self) -> dict[str, float | list[float]]:
        """``[slider]`` keys to rewrite and their new values (only keys with a fitted component)."""
        p, f = self.params, self.fitted
        out: dict[str, float | list[float]] = {}
        if f["bending_stiffness_Nm2"]:
            out["bending_stiffness_Nm2"] = p["bending_stiffness_Nm2"]
        if f["spring_stiffness_left_N_m"] or f["spring_stiffness_right_N_m"]:
            out["spring_stiffness_N_m"] = [p["spring_stiffness_left_N_m"], p["spring_stiffness_right_N_m"]]
        if f["spring_position_left_m"] or f["spring_position_right_m"]:
            out["spring_positions_m"] = [p["spring_position_left_m"], p["spring_position_right_m"]]
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-able summary (inf/NaN left as floats: pass through ``jsonable``)."""
        names = list(self.params)
        return {
            "parameters": [
                {
                    "name": n,
                    "label": label(n),
                    "nominal": self.nominal[n],
                    "fitted": self.params[n],
                    "std_error": self.std_errors[n],
                    "change": self.params[n] - self.nominal[n],
                    "change_rel": (self.params[n] / self.nominal[n] - 1) if is_relative(n) else None,
                    "identifiable": self.identifiable[n],
                    "was_fitted": self.fitted[n],
                }
                for n in names
            ],
            "config_updates": self.config_updates(),
            "residual_rms_um": self.rms_um,
            "residual_sigma_um": self.sigma_um,
            "noise_um": self.noise_um,
            "n_obs": self.n_obs,
            "n_params": self.n_params,
            "settle_s": self.settle_s,
            "settle_auto": self.settle_auto,
            "lasers": [
                {
                    "column": c,
                    "x_m": x,
                    "tare_mm": float(self.tare.range_m[i] * 1e3),
                    "tare_se_um": float(self.tare.se_m[i] / UM),
                    "plane_residual_um": float(self.tare.plane_residual_m[i] / UM),
                    "residual_rms_um": float(self.rms_per_laser_um[i]),
                }
                for i, (c, x) in enumerate(zip(self.laser_columns, self.laser_x_m, strict=True))
            ],
            "holds": [
                {
                    "row": int(self.holds.row[h]),
                    "start_s": float(self.holds.start_s[h]),
                    "end_s": float(self.holds.end_s[h]),
                    "force_N": float(self.holds.force_N[h]),
                    "x_m": float(self.holds.x_m[h]),
                    "settle_s": float(self.means.settle_s[h]),
                    "samples": int(self.means.n[h].max()),
                    "residuals_um": self.residuals_um[h].tolist(),
                    "residual_rms_um": float(self.rms_per_hold_um[h]),
                }
                for h in range(len(self.holds))
            ],
            "information": self.information,
            "weak_combinations": self.weak_combinations,
            "warnings": list(self.warnings),
        }


def _nanrms(x: np.ndarray, axis: int) -> np.ndarray:
    ok = np.isfinite(x)
    sq = np.where(ok, np.square(np.where(ok, x, 0.0)), 0.0).sum(axis=axis)
    n = ok.sum(axis=axis)
    return np.where(n > 0, np.sqrt(sq / np.maximum(n, 1)), np.nan)
