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

Design choices (see also ``docs/method.md#calibration``):

- **The model, well conditioned.** Statically the strip on two springs is a rigid body on the
  springs (reactions are statically determinate) plus the beam pinned at the spring nodes, so
  ``G = G_rigid(k_L, k_R, s_L, s_R) + G_pinned(s_L, s_R)/EI`` exactly. ``G_pinned`` is solved on
  the FE mesh with the two support deflections removed (:func:`pinned_flexibility`), because the
  full stiffness matrix has a condition number ~1e9 (soft springs under a stiff beam): its
  ~1e-7 relative rounding made a finite-difference Jacobian ~5 % wrong in EI and stalled the
  fit 10 mm from the answer. The Jacobian is analytic in EI and k, central differences (0.1 mm)
  in the support positions. Each hold's own position is a load point (exact, no interpolation).
- **Settled samples only.** The strip rings on its 7–8 Hz heave mode after each load change;
  averaging a window that still rings biases the fit (docs/method.md: 1.5 % / 6 mm with 0.2 s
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

The code lives in :mod:`ocs_workbench.calibration` (``holds``, ``model``, ``result``, ``fit``);
this module re-exports its public names.
"""

from __future__ import annotations

from .calibration.fit import FREEZE_BELOW as FREEZE_BELOW
from .calibration.fit import MIN_POSITIONS, calibrate, check_lab_config
from .calibration.holds import MIN_AVERAGE_S as MIN_AVERAGE_S
from .calibration.holds import MIN_SETTLE_S as MIN_SETTLE_S
from .calibration.holds import OUTLIER_SIGMAS as OUTLIER_SIGMAS
from .calibration.holds import SETTLE_DECAYS as SETTLE_DECAYS
from .calibration.holds import HoldMeans, Holds, TareZero, auto_settle_s, settled_means, tare_zero
from .calibration.model import LABELS, PARAMETERS, TOLERANCES, label, pinned_flexibility, rigid_flexibility
from .calibration.model import POSITION_TOL_M as POSITION_TOL_M
from .calibration.result import CalibrationResult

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
