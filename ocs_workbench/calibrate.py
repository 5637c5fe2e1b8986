"""Static in-situ calibration of the strip model from a lab (fixed-frame) run of known weights.

A lab or depot rig holds the strip's spring bases still and puts known weights ``F_h`` at known
positions ``a_h`` for a while each (the *holds*). The tare window (zero load, start of the run)
gives every laser's zero reading; the deflection of laser ``i`` in hold ``h`` (positive down, so
the range decreases) is

    D_i(h) = tare_i − mean(range_i over the settled part of hold h) = F_h · G(x_i, a_h; θ) [+ δ_i]

with ``G`` the static Green's function of the FE strip model
(:func:`~ocs_workbench.model.fe.build_strip_model`) and θ = (EI, k_L, k_R, s_L, s_R).
:func:`calibrate` fits θ by least squares (``scipy.optimize.least_squares``, unknowns scaled to
10 % of each stiffness and 10 mm of each position), reports each parameter with its standard
error and the residuals, and warns about the parameter combinations the holds cannot identify.

Design choices (see also ``notes/physics.md``):

- **The model, well conditioned.** Statically the strip on two springs is a rigid body on the
  springs (reactions are statically determinate) plus the beam pinned at the spring nodes, so
  ``G = G_rigid(k_L, k_R, s_L, s_R) + G_pinned(s_L, s_R)/EI`` exactly. ``G_pinned`` is solved on
  the FE mesh with the two support deflections removed (:func:`pinned_flexibility`), because the
  full stiffness matrix has a condition number ~1e9 (soft springs under a stiff beam): its
  ~1e-7 relative rounding made a finite-difference Jacobian ~5 % wrong in EI and stalled the
  fit 10 mm from the answer. The Jacobian is analytic in EI and k, central differences (0.1 mm)
  in the support positions. Each hold's own position is a load point (exact, no interpolation).
- **Settled samples only.** The strip rings on its 7–8 Hz heave mode after each load change;
  averaging a window that still rings biases the fit (physics notes: 1.5 % / 6 mm with 0.2 s
  ramps). Each hold's first ``settle_s`` seconds are skipped: by default
  ``max(0.3 s, 5 / (ζ·ω_heave))`` of the *nominal* model (five decay time constants of the
  slowest mode: 3.7 s for ``configs/default.toml``). A hold too short for that keeps its last
  half (with a warning). A drift between the first and second half of the averaged part (creep,
  ringing) is warned about. Samples further than 8 robust sigmas from a window's median
  (spikes) are dropped.
- **Zero offsets** come from the tare window (a robust mean of its samples per laser). They are
  *reported* — the tare reading of each laser and its deviation from the straight line through
  all of them (the part of ``offset_mm`` that would bring the lasers to one plane) — but not
  written. By default they are not fitted jointly: the tare measures them directly. With
  ``fit_zero=True`` a per-laser zero shift δ_i (tare → holds drift) is fitted as well.
- **Standard errors**: ``cov = s²·(JᵀJ)⁻¹ + J⁺·B·Σ_tare·Bᵀ·J⁺ᵀ`` with ``J`` the Jacobian at
  the solution, ``s²`` the residual variance ``RSS / (m − p)`` (floored by the scatter of the
  hold means, so a near-perfect fit does not claim infinite precision) and the second term the
  tare's error, which all holds of a laser share (the residuals cannot show it).
- **Identifiability.** The covariance is expressed in units of each parameter's tolerance
  (``TOLERANCES``: 0.5 % for EI and the springs, 0.5 mm for the supports, 0.5 µm for zero
  shifts); its principal combinations with a standard error above one tolerance are not pinned
  down by the holds (with independent noise these are the singular values below 1 of the
  Jacobian scaled by the tolerances and 1/s). Each is warned about, naming the parameters it
  mixes and the holds that would fix it. A combination more than ten tolerances uncertain is
  not fitted: its dominant parameter keeps the nominal value and the fit is repeated.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
import scipy.optimize

from .config import Config, SliderConfig
from .errors import ConfigError, InputDataError
from .model.fe import StripModel, build_strip_model

__all__ = [
    "LABELS",
    "MIN_POSITIONS",
    "PARAMETERS",
    "TOLERANCES",
    "CalibrationResult",
    "HoldMeans",
    "Holds",
    "TareZero",
    "auto_settle_s",
    "calibrate",
    "check_lab_config",
    "label",
    "pinned_flexibility",
    "rigid_flexibility",
    "settled_means",
    "tare_zero",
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
#: Distinct hold positions needed. One position gives one deflection shape (L numbers) for the
#: five unknowns: exactly determined with five lasers, so nothing is left to estimate the noise
#: or to check the model; two leave the weakest combination (both supports shifted with the
#: spring stiffnesses traded) resting on two shapes. Three spread across the strip are the
#: minimum; nine, including some near both ends (outboard of the springs), are recommended.
MIN_POSITIONS = 3
#: Positions closer than this are one position (m).
POSITION_TOL_M = 1e-3
#: Minimum automatic settling skip, s, and the heave-mode decay constants skipped.
MIN_SETTLE_S = 0.3
SETTLE_DECAYS = 5.0
#: A hold needs at least this long, s, after the settling skip (else its last half is used).
MIN_AVERAGE_S = 0.2
#: Outlier rejection in a window: further than this many robust sigmas from the window median.
OUTLIER_SIGMAS = 8.0
#: A combination with less information than this (standard error above ten tolerances) is not fitted.
FREEZE_BELOW = 0.1
#: Central-difference step of the support positions, m: rounding (~1e-10 relative) and
#: truncation errors of the derivative are both negligible at 0.1 mm.
_FD_STEP_POS_M = 1e-4
#: Scaling of the fit's unknowns: 10 % of a stiffness, 10 mm of a position, 1 µm of a zero shift.
_SCALE_REL = 0.1
_SCALE_POS_M = 0.01
_SCALE_ZERO_M = 1e-6
_UM = 1e-6


# --------------------------------------------------------------------------- holds


@dataclass(frozen=True, eq=False)
class Holds:
    """Static holds of known weights: one entry per hold, in input order.

    Attributes
    ----------
    start_s, end_s : ndarray, shape (n,)
        Hold window, seconds since run start (the load is constant over it).
    force_N : ndarray, shape (n,)
        The weight's force, N (down, > 0).
    x_m : ndarray, shape (n,)
        Load position across the strip, m from the centre.
    row : ndarray of int, shape (n,)
        Row number of each hold in its source (1-based data rows), for messages.
    line : ndarray of int, shape (n,)
        Line number in the source file (0 when not from a file).
    source : str
        Where the holds came from (the CSV path), for messages.
    """

    start_s: np.ndarray
    end_s: np.ndarray
    force_N: np.ndarray
    x_m: np.ndarray
    row: np.ndarray
    line: np.ndarray
    source: str = "holds"

    @classmethod
    def from_rows(cls, rows: Iterable[Sequence[float]], source: str = "holds") -> Holds:
        """From ``(start_s, end_s, force_N, x_m)`` tuples (the holds CSV's column order)."""
        data = np.asarray([tuple(map(float, r)) for r in rows], dtype=float).reshape(-1, 4)
        n = len(data)
        return cls(data[:, 0], data[:, 1], data[:, 2], data[:, 3], np.arange(1, n + 1), np.zeros(n, dtype=int), source)

    @classmethod
    def from_simulation(cls, holds: Iterable[Sequence[float]], source: str = "holds") -> Holds:
        """From the simulator's ``(force_N, x_m, start_s, end_s)`` tuples."""
        return cls.from_rows(((h[2], h[3], h[0], h[1]) for h in holds), source)

    def __len__(self) -> int:
        return int(self.force_N.shape[0])

    def where(self, i: int) -> str:
        """``"<source>: hold row N (line L)"`` for hold ``i`` (0-based)."""
        line = f" (line {int(self.line[i])})" if int(self.line[i]) > 0 else ""
        return f"{self.source}: hold row {int(self.row[i])}{line}"

    def validate(self, strip_length_m: float, tare_window_s: tuple[float, float] | None = None) -> None:
        """Raise :class:`InputDataError` (naming the hold row) for holds that cannot be used.

        Checks: values finite, ``end_s > start_s >= 0``, ``force_N > 0``, ``x_m`` on the strip,
        no two windows overlapping, none overlapping the tare window.
        """
        if len(self) == 0:
            raise InputDataError(f"{self.source}: no holds")
        half = strip_length_m / 2
        for i in range(len(self)):
            vals = (self.start_s[i], self.end_s[i], self.force_N[i], self.x_m[i])
            if not all(math.isfinite(v) for v in vals):
                raise InputDataError(f"{self.where(i)}: values must be finite numbers, got {list(vals)}")
            if self.start_s[i] < 0 or not self.end_s[i] > self.start_s[i]:
                raise InputDataError(
                    f"{self.where(i)}: need 0 <= start_s < end_s, got start_s = {self.start_s[i]:g}, "
                    f"end_s = {self.end_s[i]:g}"
                )
            if not self.force_N[i] > 0:
                raise InputDataError(
                    f"{self.where(i)}: force_N must be > 0 (a weight pressing down), got {self.force_N[i]:g}"
                )
            if abs(self.x_m[i]) > half + 1e-12:
                raise InputDataError(
                    f"{self.where(i)}: x_m = {self.x_m[i]:g} m lies outside the strip [-{half:g}, {half:g}] m"
                )
            if tare_window_s is not None and self.start_s[i] < tare_window_s[1] and self.end_s[i] > tare_window_s[0]:
                raise InputDataError(
                    f"{self.where(i)}: window [{self.start_s[i]:g}, {self.end_s[i]:g}] s overlaps the tare window "
                    f"{list(tare_window_s)} s (which must be at zero load)"
                )
        order = np.argsort(self.start_s, kind="stable")
        for a, b in itertools.pairwise(order):
            if self.start_s[b] < self.end_s[a]:
                raise InputDataError(
                    f"{self.where(int(b))}: window [{self.start_s[b]:g}, {self.end_s[b]:g}] s overlaps hold row "
                    f"{int(self.row[a])} [{self.start_s[a]:g}, {self.end_s[a]:g}] s"
                )


# --------------------------------------------------------------------------- averaging


@dataclass(frozen=True)
class TareZero:
    """Zero-load readings from the tare window.

    Attributes
    ----------
    range_m : ndarray, shape (L,)
        Robust mean range per laser over the tare window, m (config offsets applied).
    se_m : ndarray, shape (L,)
        Its standard error, m.
    n : ndarray of int, shape (L,)
        Samples used.
    plane_residual_m : ndarray, shape (L,)
        Deviation of each tare reading from the least-squares line through all of them, m: the
        lasers' departure from one plane (mounting, strip shape). Adding ``-plane_residual`` (in
        mm) to a laser's ``offset_mm`` brings the lasers to one plane.
    """

    range_m: np.ndarray
    se_m: np.ndarray
    n: np.ndarray
    plane_residual_m: np.ndarray


@dataclass(frozen=True)
class HoldMeans:
    """Settled means of each hold.

    Attributes
    ----------
    range_m : ndarray, shape (H, L)
        Robust mean range over the settled part of each hold, m; NaN where a laser had no samples.
    se_m : ndarray, shape (H, L)
        Standard error of that mean (sample scatter / √n), m.
    n : ndarray of int, shape (H, L)
        Samples averaged.
    settle_s : ndarray, shape (H,)
        Seconds skipped at the start of each hold.
    drift_m : ndarray, shape (H, L)
        Mean of the second half of the averaged samples minus the first half, m.
    """

    range_m: np.ndarray
    se_m: np.ndarray
    n: np.ndarray
    settle_s: np.ndarray
    drift_m: np.ndarray


def _robust_mean(x: np.ndarray) -> tuple[float, float, int, float]:
    """Mean, standard error, count and half-to-half drift of the finite samples of ``x`` after
    rejecting outliers (spikes) further than ``OUTLIER_SIGMAS`` robust sigmas from the median."""
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan, 0, math.nan
    med = float(np.median(x))
    mad = float(np.median(np.abs(x - med))) * 1.4826
    keep = np.abs(x - med) <= max(OUTLIER_SIGMAS * mad, 1e-9)
    x = x[keep]
    n = int(x.size)
    mean = float(np.mean(x))
    se = float(np.std(x, ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    drift = float(np.mean(x[n // 2 :]) - np.mean(x[: n // 2])) if n >= 4 else math.nan
    return mean, se, n, drift


def _span(time_s: np.ndarray, a: float, b: float) -> slice:
    """Rows with ``a <= time_s <= b`` (time strictly increasing)."""
    return slice(int(np.searchsorted(time_s, a, side="left")), int(np.searchsorted(time_s, b, side="right")))


def tare_zero(
    time_s: np.ndarray, laser_range_m: np.ndarray, window_s: tuple[float, float], laser_x_m: Sequence[float]
) -> TareZero:
    """Zero-load readings per laser from the tare window (:class:`TareZero`).

    Raises
    ------
    InputDataError
        The window holds fewer than 2 valid samples of some laser.
    """
    sel = _span(time_s, window_s[0], window_s[1])
    n_l = laser_range_m.shape[1]
    out = np.array([_robust_mean(laser_range_m[sel, i]) for i in range(n_l)], dtype=float).reshape(n_l, 4)
    n = out[:, 2].astype(int)
    bad = np.flatnonzero(n < 2)
    if bad.size:
        raise InputDataError(
            f"tare window {list(window_s)} s holds {int(n[bad[0]])} valid sample(s) of laser #{int(bad[0]) + 1} "
            f"(run covers {float(time_s[0]):g}-{float(time_s[-1]):g} s); need at least 2 at zero load"
        )
    x = np.asarray(laser_x_m, dtype=float)
    coef = np.polyfit(x, out[:, 0], 1)
    return TareZero(out[:, 0], out[:, 1], n, out[:, 0] - np.polyval(coef, x))


def auto_settle_s(slider: SliderConfig, n_elements: int = 40) -> float:
    """Default settling skip: ``max(MIN_SETTLE_S, SETTLE_DECAYS / (ζ·ω))`` of the slowest mode
    (the rigid heave) of the strip on its springs, s (inf when ζ = 0)."""
    omega = float(build_strip_model(slider, n_elements).omega_rad_s[0])
    zeta = slider.damping_ratio
    if zeta <= 0:
        return math.inf
    return max(MIN_SETTLE_S, SETTLE_DECAYS / (zeta * omega))


def settled_means(
    time_s: np.ndarray,
    laser_range_m: np.ndarray,
    holds: Holds,
    settle_s: float,
    *,
    auto: bool = True,
    warnings: list[str] | None = None,
) -> HoldMeans:
    """Robust means of the settled part ``[start + settle, end]`` of each hold.

    With ``auto`` (the settle time was not given by the user) a hold shorter than
    ``settle_s + MIN_AVERAGE_S`` keeps its last half, with a warning; otherwise such a hold is an
    error.

    Raises
    ------
    InputDataError
        A hold window outside the run, with no valid samples on any laser, or with nothing left
        after an explicit ``settle_s``.
    """
    warn = warnings if warnings is not None else []
    n_h, n_l = len(holds), laser_range_m.shape[1]
    mean = np.full((n_h, n_l), np.nan)
    se = np.full((n_h, n_l), np.nan)
    count = np.zeros((n_h, n_l), dtype=int)
    drift = np.full((n_h, n_l), np.nan)
    skip = np.zeros(n_h)
    t_lo, t_hi = float(time_s[0]), float(time_s[-1])
    short: list[str] = []
    for h in range(n_h):
        a, b = float(holds.start_s[h]), float(holds.end_s[h])
        if b <= t_lo or a >= t_hi:
            raise InputDataError(
                f"{holds.where(h)}: window [{a:g}, {b:g}] s has no data: the run covers {t_lo:g}-{t_hi:g} s"
            )
        length = b - a
        s = settle_s
        if length <= s + (MIN_AVERAGE_S if auto else 0.0):
            if not auto:
                raise InputDataError(
                    f"{holds.where(h)}: window [{a:g}, {b:g}] s is not longer than the settling time "
                    f"{settle_s:g} s (--settle-s): no settled samples to average"
                )
            s = 0.5 * length
            short.append(f"{int(holds.row[h])}")
        skip[h] = s
        sel = _span(time_s, a + s, b)
        if sel.start >= sel.stop:
            raise InputDataError(
                f"{holds.where(h)}: no samples in its settled part [{a + s:g}, {b:g}] s (the run covers "
                f"{t_lo:g}-{t_hi:g} s)"
            )
        for i in range(n_l):
            mean[h, i], se[h, i], count[h, i], drift[h, i] = _robust_mean(laser_range_m[sel, i])
        if not (count[h] > 0).any():
            raise InputDataError(
                f"{holds.where(h)}: window [{a:g}, {b:g}] s has no data: every laser is NaN in its settled part"
            )
        if a + s < t_lo or b > t_hi:
            warn.append(f"{holds.where(h)}: window [{a:g}, {b:g}] s extends beyond the run ({t_lo:g}-{t_hi:g} s)")
    if short:
        warn.append(
            f"{holds.source}: hold row(s) {', '.join(short)} are shorter than the settling time {settle_s:.3g} s "
            f"+ {MIN_AVERAGE_S:g} s: averaged their last half only, where the heave mode may still ring "
            "(lengthen the holds, or set --settle-s)"
        )
    return HoldMeans(mean, se, count, skip, drift)


# --------------------------------------------------------------------------- result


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
                    "change_rel": (self.params[n] / self.nominal[n] - 1) if _relative(n) else None,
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
                    "tare_se_um": float(self.tare.se_m[i] / _UM),
                    "plane_residual_um": float(self.tare.plane_residual_m[i] / _UM),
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


def label(name: str) -> str:
    """Short label of a parameter name (``EI``, ``k_L``, ..., ``zero[laser_1_mm]``)."""
    if name in LABELS:
        return LABELS[name]
    if name.startswith("zero_") and name.endswith("_m"):
        return f"zero[{name[5:-2]}]"
    return name


def _relative(name: str) -> bool:
    """Whether a parameter's change is meaningful as a ratio (stiffnesses) or not (positions, zeros)."""
    return TOLERANCES.get(name, ("abs", 0.0))[0] == "rel"


def _nanrms(x: np.ndarray, axis: int) -> np.ndarray:
    ok = np.isfinite(x)
    sq = np.where(ok, np.square(np.where(ok, x, 0.0)), 0.0).sum(axis=axis)
    n = ok.sum(axis=axis)
    return np.where(n > 0, np.sqrt(sq / np.maximum(n, 1)), np.nan)


# --------------------------------------------------------------------------- model


class _Problem:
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
            cols.append(d[mask] * self.scale[j] / _UM)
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


def _unique_positions(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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
    positions, _ = _unique_positions(holds.x_m)
    if len(positions) < MIN_POSITIONS:
        raise InputDataError(
            f"{holds.source}: too few positions: {len(holds)} hold(s) at {len(positions)} distinct position(s) "
            f"{[round(float(p), 4) for p in positions]} m; at least {MIN_POSITIONS} distinct positions are needed to "
            "identify EI, both spring stiffnesses and both spring positions (9 across the strip, some outboard of "
            "the springs near both ends, are recommended)"
        )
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

    prob = _Problem(cfg, holds, fit_zero, columns)
    n_p = len(prob.names)
    n_obs = int(mask.sum())
    need = n_p + 2
    if n_obs < need:
        raise InputDataError(
            f"{holds.source}: too few measurements: {n_obs} deflections (holds × valid lasers) for {n_p} unknowns; "
            f"at least {need} are needed"
        )
    finite_se = np.isfinite(se_d) & mask
    noise_um = float(np.sqrt(np.mean(np.square(se_d[finite_se])))) / _UM if finite_se.any() else 0.0
    hold_se = means.se_m[finite_se]
    hold_noise_um = float(np.sqrt(np.mean(np.square(hold_se)))) / _UM if hold_se.size else 0.0
    tare_var_um2 = np.square(np.nan_to_num(tare.se_m / _UM))
    laser_of_obs = np.nonzero(mask)[1]  # the fit's observations are the mask's (row-major) True cells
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
    std_z = np.sqrt(np.clip(np.diag(cov), 0, None))
    std = np.full(n_p, np.inf)
    std[free] = std_z * prob.scale[free]
    resid = np.full(deflection.shape, np.nan)
    resid[mask] = (deflection - prob.predict(theta))[mask] / _UM
    names = prob.names
    identifiable = {n: bool(free[j] and std[j] <= prob.tol[j]) for j, n in enumerate(names)}
    weak = _weak_combinations(info, dirs, prob, free)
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


def _solve(prob: _Problem, deflection: np.ndarray, mask: np.ndarray, free: np.ndarray):
    """Least squares over the free parameters; returns (θ, Jacobian in scaled units, σ µm)."""
    theta0 = prob.theta0.copy()
    sc = prob.scale[free]

    def full(z: np.ndarray) -> np.ndarray:
        th = theta0.copy()
        th[free] = theta0[free] + z * sc
        return th

    def fun(z: np.ndarray) -> np.ndarray:
        return (prob.predict(full(z)) - deflection)[mask] / _UM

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


def _weak_combinations(info: np.ndarray, dirs: np.ndarray, prob: _Problem, free: np.ndarray) -> list[dict[str, Any]]:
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
            parts.append(f"{label(n)} {value / _UM:g} µm")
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
                f"{holds.where(h)}: still moving in its settled part ({columns[i]} drifts {d[i] / _UM:+.2f} µm between "
                f"its halves, {len(bad)} laser(s)): the load had not settled (creep or ringing); lengthen the hold "
                "or raise --settle-s"
            )


def _plane_warning(tare: TareZero, columns: Sequence[str], warnings: list[str]) -> None:
    """The lasers' zero readings off one plane by much more than their noise: report it."""
    res = tare.plane_residual_m
    big = np.flatnonzero(np.abs(res) > np.maximum(10e-6, 5 * tare.se_m))
    if big.size:
        parts = ", ".join(f"{columns[i]} {res[i] / _UM:+.1f} µm" for i in big)
        warnings.append(
            f"at zero load the lasers are not on one plane ({parts} from the line through all); on a moving frame "
            "this reads as bending: subtract these from the lasers' offset_mm (in mm) if they are mounting offsets"
        )
