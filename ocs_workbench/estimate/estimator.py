"""Contact force, contact point, wire height and strip acceleration for a run, per frame mode.

Method (see ``notes/physics.md``): the strip's deflection relative to its spring bases, with the
d'Alembert inertia load and the modal damping force moved to the load side, equals the static
response to the contact force,

    v(x_L) + N_L K⁻¹ M Ψ c̈_abs + N_L K⁻¹ C Ψ ċ_rel = P · G(x_L, a)

where Ψ are the first ``n_basis`` modes, c_abs / c_rel the strip's absolute / relative motion in
them (least squares on the valid lasers), and G the FE Green's function. (P, a) follow from the
point-load fit (:mod:`.pointload`). The frame modes differ only in where the spring bases are:

- ``measured``: the frame lasers give the spring-base line b(x) (one laser: no roll);
- ``fixed``: the tare window gives each laser's zero-load reading;
- ``free``: unknown; a heave offset is fitted with (P, a) and the damping term uses the frame
  height of a first pass.

``transfer_matrix`` (fixed frame only) is the paper's P = Σᵢⱼ Mᵢⱼ Yⱼ with M = D⁻¹, quasi-static.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..config import Config
from ..errors import ConfigError, ModelError
from ..model.fe import StripModel
from ..model.response import build_model
from ..model.tables import mode_shape_table, self_flexibility_table
from .filters import band_limited_acceleration, first_difference, lowpass, second_difference
from .modal import basis_coordinates, fill_missing_lasers, fill_rows, shape_basis
from .patterns import pattern_groups
from .pointload import GreenTable, fit_point_load
from .preprocess import CleanLasers, clean_lasers, dilate

N_BASIS = 3  # heave, pitch, first bending: the modes whose inertia matters below ~200 Hz
MIN_CONTACT_N = 5.0  # below this (20 Hz band) the contact point is undefined


@dataclass(frozen=True)
class Estimate:
    """Everything the estimators give for one run, per input row.

    Attributes
    ----------
    contact_force_N : ndarray, shape (n,)
        Total contact force, wide band (``force_band_hz``), inertia included.
    contact_force_stats_N : ndarray, shape (n,)
        The same in the statistics band (``stats_band_hz``, 0–20 Hz).
    contact_position_m : ndarray, shape (n,)
        Contact point across the strip (stagger), statistics band; NaN without contact.
    wire_height_m : ndarray, shape (n,)
        Contact-wire height above rail at the contact point, statistics band (0–20 Hz).
    accel_m_s2 : ndarray, shape (n, n_lasers)
        Band-limited vertical strip acceleration per laser (up positive); NaN where that laser was
        not measured (with the filter's margin).
    accel_max_m_s2 : ndarray, shape (n,)
        Largest |acceleration| over the valid lasers.
    valid : ndarray of bool, shape (n,)
    force_raw_N, position_raw_m : ndarray, shape (n,)
        Full-rate point-load fit (before band limits).
    residual_rms_m : ndarray, shape (n,)
    n_lasers_used : ndarray of int, shape (n,)
    frame_line_m : ndarray, shape (n, 2)
        Spring-base line height b(x) = b0 + b1·x (m, m/m) above rail.
    spike_mask, dropout_mask : ndarray of bool, shape (n, n_lasers)
        Samples removed as spikes / missing in the input.
    frame_spike_mask : ndarray of bool, shape (n, n_frame)
        Frame-laser samples removed as spikes (all False unless the frame is ``measured``).
    dynamic_modal : ndarray, shape (n, N_BASIS)
        q_dyn = c̈_abs/ω² + 2ζ ċ_rel/ω: the static-equivalent deflection of the inertia and damping
        loads in the first modes (its shape at x is Ψ(x)·q_dyn); :func:`fitted_shape` needs it.
    diagnostics : dict
        Estimator, bands, filters, conditioning, residuals, coverage — provenance.
    """

    contact_force_N: np.ndarray
    contact_force_stats_N: np.ndarray
    contact_position_m: np.ndarray
    wire_height_m: np.ndarray
    accel_m_s2: np.ndarray
    accel_max_m_s2: np.ndarray
    valid: np.ndarray
    force_raw_N: np.ndarray
    position_raw_m: np.ndarray
    residual_rms_m: np.ndarray
    n_lasers_used: np.ndarray
    frame_line_m: np.ndarray
    laser_height_m: np.ndarray
    spike_mask: np.ndarray
    dropout_mask: np.ndarray
    frame_spike_mask: np.ndarray
    dynamic_modal: np.ndarray
    diagnostics: dict[str, Any] = field(default_factory=dict)

    def slice(self, sl: slice) -> Estimate:
        """The rows ``sl`` of every per-row array (diagnostics shared)."""
        kw = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            kw[f.name] = v[sl] if isinstance(v, np.ndarray) else v
        return Estimate(**kw)

    @property
    def spikes(self) -> np.ndarray:
        """Samples removed as spikes, per laser, shape (n_lasers,)."""
        return self.spike_mask.sum(axis=0)

    @property
    def dropouts(self) -> np.ndarray:
        """Samples missing (NaN/inf) in the input, per laser, shape (n_lasers,)."""
        return self.dropout_mask.sum(axis=0)

    def __post_init__(self) -> None:
        n = len(self.contact_force_N)
        for name in ("contact_position_m", "wire_height_m", "accel_max_m_s2", "valid", "force_raw_N"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"Estimate.{name} has {len(getattr(self, name))} rows, expected {n}")


def _frame_line(cfg: Config, frame_h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Spring-base line (b0, b1) per row from the frame lasers; rows with none are not ok."""
    xf = np.array([las.x_m for las in cfg.sensors.frame_laser])
    ok = np.isfinite(frame_h)
    line = np.full((len(frame_h), 2), np.nan)
    line[:, 1] = 0.0
    if len(xf) >= 2:
        both = ok[:, 0] & ok[:, 1]
        slope = (frame_h[:, 1] - frame_h[:, 0]) / (xf[1] - xf[0])
        line[both, 1] = slope[both]
        line[both, 0] = frame_h[both, 0] - slope[both] * xf[0]
    for j in range(len(xf)):  # one frame laser left: assume no roll
        alone = ok[:, j] & np.isnan(line[:, 0])
        line[alone, 0] = frame_h[alone, j]
    return line, np.isfinite(line[:, 0])


def check_identifiable(cfg: Config, model: StripModel, min_independence: float = 1e-3) -> None:
    """Raise :class:`ModelError` when the lasers cannot identify a point load (P, a) on the strip.

    The fit's Jacobian columns ∂v/∂P = G(x_L, a) and ∂v/∂a ∝ ∂G/∂a (centred when the frame heave is
    fitted too) must stay independent over the whole strip: the smallest to largest singular value
    of the normalised pair is checked on a grid of contact positions.
    """
    mode = cfg.sensors.frame_mode
    n_l = len(cfg.sensors.laser)
    if mode == "free" and n_l < 4:
        raise ModelError(
            f"{cfg.source}: frame 'free' fits the force, the contact point and the unmeasured frame heave "
            f"(3 unknowns per sample), which needs at least 4 strip lasers for a least-squares fit; got {n_l}"
        )
    half = cfg.slider.length_m / 2
    a = np.linspace(-half, half, 81)
    g, dg = GreenTable(model, cfg.sensors.laser_x_m).with_slope(a)
    if mode == "free":
        g, dg = g - g.mean(axis=1, keepdims=True), dg - dg.mean(axis=1, keepdims=True)
    worst, where = np.inf, 0.0
    for i in range(len(a)):
        ng, nd = np.linalg.norm(g[i]), np.linalg.norm(dg[i])
        if ng == 0 or nd == 0:
            ratio = 0.0
        else:
            sv = np.linalg.svd(np.stack([g[i] / ng, dg[i] / nd], axis=1), compute_uv=False)
            ratio = sv[-1] / sv[0]
        if ratio < worst:
            worst, where = ratio, a[i]
    if worst < min_independence:
        raise ModelError(
            f"{cfg.source}: the strip lasers at {list(cfg.sensors.laser_x_m)} m cannot tell the force from the "
            f"contact point near x = {where:+.3f} m (independence {worst:.1e} < {min_independence:g}); "
            "spread the lasers across the strip"
        )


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


def estimate_run(
    time_s: np.ndarray,
    laser_range_m: np.ndarray,
    frame_range_m: np.ndarray,
    cfg: Config,
    *,
    model: StripModel | None = None,
    fs_hz: float | None = None,
    tare_m: np.ndarray | None = None,
    row_offset: int = 0,
) -> Estimate:
    """Run the configured estimator on a run's laser ranges.

    Parameters
    ----------
    time_s : ndarray, shape (n,)
        Seconds, strictly increasing, nominally uniform; the sampling rate is derived from it.
    laser_range_m : ndarray, shape (n, n_lasers)
        Range from the laser plane up to the strip underside, m, offsets applied; NaN = dropout.
    frame_range_m : ndarray, shape (n, n_frame)
        Frame lasers (spring-base line), m; ``(n, 0)`` when not measured.
    cfg : Config
    model : StripModel, optional
        Reuse a built model (must be the FE model of ``cfg``).
    fs_hz : float, optional
        Sampling rate, Hz; default 1 / median step of ``time_s``. A streamed run passes the
        run's rate so every block uses the same filters.
    tare_m : ndarray, shape (n_lasers,), optional
        Fixed frame: zero-load ranges (m); default the median over ``tare_window_s`` in these rows.
    row_offset : int
        Run row of the first row here (aligns the spike detector's noise chunks).
    """
    est_cfg, det = cfg.estimation, cfg.detection
    n = laser_range_m.shape[0]
    if n < 8:
        raise ModelError(f"a run needs at least 8 samples to estimate, got {n}")
    fs = float(fs_hz) if fs_hz is not None else 1.0 / float(np.median(np.diff(time_s)))
    mode = cfg.sensors.frame_mode
    estimator = est_cfg.estimator
    if estimator == "auto":
        estimator = "point_load"
    if estimator == "transfer_matrix" and mode != "fixed":
        raise ConfigError(
            f"{cfg.source} [estimation].estimator: 'transfer_matrix' (the paper's P = ΣMY) is valid only "
            f"with a fixed frame; this run's frame is '{mode}' (frame heave would read as force)"
        )
    if model is None:
        if cfg.model.kind != "fe":
            raise ConfigError(f"{cfg.source} [model].kind: estimators need the 'fe' model, got '{cfg.model.kind}'")
        model = build_model(cfg)
        check_identifiable(cfg, model)  # a caller passing its model (the pipeline) checked it once
    h0 = cfg.sensors.base_height_m
    x_l = np.asarray(cfg.sensors.laser_x_m)

    def cleaned(ranges_m: np.ndarray) -> CleanLasers:
        return clean_lasers(
            ranges_m,
            spike_threshold=est_cfg.spike_threshold_mm / 1000,
            mad_factor=est_cfg.spike_mad_factor,
            max_bridge_samples=round(est_cfg.max_bridge_s * fs),
            row_offset=row_offset,
        )

    clean = cleaned(laser_range_m)
    y = h0 + clean.values  # strip underside height above rail, m, (n, L)

    # spring bases: v = b(x_L) − y (down-positive deflection relative to the unloaded strip)
    row_ok = np.ones(n, dtype=bool)
    frame_spike = np.zeros(frame_range_m.shape, dtype=bool)
    if mode == "measured":
        fclean = cleaned(frame_range_m)
        frame_spike = fclean.spike
        line, frame_ok = _frame_line(cfg, h0 + fclean.values)
        row_ok &= frame_ok
        v = line[:, :1] + line[:, 1:] * x_l[None, :] - y
    elif mode == "fixed":
        y0 = h0 + (tare_m if tare_m is not None else tare_ranges(time_s, laser_range_m, cfg))
        coef = np.polyfit(x_l, y0, 1)  # unloaded strip line (laser mounting residuals kept in y0)
        line = np.tile([coef[1], coef[0]], (n, 1))
        v = y0[None, :] - y
    else:
        line = np.zeros((n, 2))
        v = -y

    psi = model.modes[:, :N_BASIS]
    psi_l = model.interpolation(x_l) @ psi
    basis = shape_basis(model, x_l)
    y_filled = fill_missing_lasers(y, basis)  # for the modal motion only; the fit uses measured lasers
    c_abs, abs_ok = basis_coordinates(-y_filled, psi_l)
    band = min(est_cfg.inertia_band_hz, 0.45 * fs)  # the inertia correction's band (wider than the output's)
    c_abs_dd = second_difference(lowpass(fill_rows(c_abs, abs_ok), fs, band, est_cfg.filter_order), fs)
    # K⁻¹ M Ψ = Ψ diag(1/ω²) and K⁻¹ C Ψ = Ψ diag(2ζ/ω) (modal damping): the inertia and damping
    # loads' static response is Ψ·q_dyn with q_dyn = c̈_abs/ω² + 2ζ ċ_rel/ω, per sample (n, k)
    omega = model.omega_rad_s[:N_BASIS]
    zeta = cfg.slider.damping_ratio
    q_inertia = c_abs_dd / omega**2
    table = GreenTable(model, x_l)
    half = cfg.slider.length_m / 2
    a_range = (-half, half)
    with_offset = mode == "free"
    min_lasers = 4 if with_offset else 3

    def solve(v_rel: np.ndarray | None):
        q_dyn = q_inertia.copy()
        if v_rel is not None:
            c_rel, rel_ok = basis_coordinates(fill_missing_lasers(v_rel, basis), psi_l)
            c_rel_d = first_difference(lowpass(fill_rows(c_rel, rel_ok), fs, band, est_cfg.filter_order), fs)
            q_dyn += c_rel_d * (2 * zeta / omega)
        if estimator == "transfer_matrix":  # the paper's method as published: quasi-static
            q_dyn[:] = 0.0
        vs = v + q_dyn @ psi_l.T
        vs[~row_ok] = np.nan
        if estimator == "transfer_matrix":
            return _transfer_matrix(model, x_l, vs), q_dyn
        fit = fit_point_load(
            vs,
            table,
            with_offset=with_offset,
            a_range_m=a_range,
            n_grid=41 if with_offset else 11,
            n_iter=6 if with_offset else 2,
            min_lasers=min_lasers,
            start="grid" if with_offset else "linear",
        )
        return fit, q_dyn

    if mode == "free":
        first, _ = solve(None)
        b0 = -fill_rows(first.offset_m, np.isfinite(first.force_N))
        line = np.stack([b0, np.zeros(n)], axis=1)
        fit, q_dyn = solve(line[:, :1] - y)
        line[:, 0] = -fill_rows(fit.offset_m, np.isfinite(fit.force_N))
    else:
        fit, q_dyn = solve(v)

    solved = np.isfinite(fit.force_N)
    order = est_cfg.filter_order
    p_raw = fill_rows(fit.force_N, solved)
    a_raw = fill_rows(fit.position_m, solved)
    p_wide = lowpass(p_raw, fs, min(est_cfg.force_band_hz, 0.45 * fs), order)
    stats_band = min(est_cfg.stats_band_hz, 0.45 * fs)
    p_stats = lowpass(p_raw, fs, stats_band, order)
    moment = lowpass(p_raw * a_raw, fs, stats_band, order)
    with np.errstate(invalid="ignore", divide="ignore"):
        a_stats = np.where(p_stats > MIN_CONTACT_N, moment / p_stats, np.nan)
    a_stats = np.clip(a_stats, -half, half)
    # margin the filters smear an unsolved row over
    margin = math.ceil(2.0 * fs / stats_band)
    # a gap in time_s breaks the uniform sampling every filter assumes: the rows on both sides of
    # it are unusable for the filters' margin (they are kept, with valid = False)
    step = np.diff(time_s)
    brk = np.zeros(n, dtype=bool)
    jumps = np.flatnonzero(step > 1.5 / fs)
    brk[jumps] = True
    brk[jumps + 1] = True
    valid = ~dilate(~solved | brk, margin)

    # strip underside at the contact point: b(a) − [P·G(a,a) − inertia(a) − damping(a)]
    a_eval = np.where(np.isfinite(a_stats), a_stats, 0.0)
    g_aa = self_flexibility_table(model)(a_eval)[:, 0]
    v_a = p_wide * g_aa - np.einsum("nk,nk->n", mode_shape_table(model, N_BASIS)(a_eval), q_dyn)
    b_a = line[:, 0] + line[:, 1] * a_eval
    # the wire height is geometry, like the stagger: reported in the statistics band. Rows without
    # a spring-base line (frame lasers missing) are bridged for the filter, which would otherwise
    # spread their NaN over the whole block, and reported NaN themselves.
    wire_raw = b_a - v_a
    wire_ok = np.isfinite(wire_raw)
    wire = lowpass(fill_rows(wire_raw, wire_ok), fs, stats_band, order) + cfg.sensors.strip_height_m
    wire = np.where(np.isfinite(a_stats) & wire_ok, wire, np.nan)

    # acceleration per laser from the lasers that were measured; gaps filled with the fit's shape
    missing = ~np.isfinite(y) | clean.bridged | brk[:, None]
    y_fill = y.copy()
    gaps = np.flatnonzero(missing.any(axis=1))  # the fitted shape is needed only there
    if gaps.size:
        line_g = line[gaps]
        y_fit = (
            line_g[:, :1]
            + line_g[:, 1:] * x_l[None, :]
            - (p_raw[gaps, None] * table(a_raw[gaps]) - q_dyn[gaps] @ psi_l.T)
        )
        y_fill[gaps] = np.where(missing[gaps], y_fit, y[gaps])
    finite = np.isfinite(y_fill).all(axis=1)
    if not finite.all():
        y_fill = np.where(np.isfinite(y_fill), y_fill, fill_rows(y_fill, finite))
    a_band = min(det.accel_band_hz, 0.45 * fs)
    accel = band_limited_acceleration(y_fill, fs, a_band, order)
    acc_margin = math.ceil(2.0 * fs / a_band)
    accel[dilate(missing, acc_margin)] = np.nan
    mag = np.where(np.isfinite(accel), np.abs(accel), -1.0)
    accel_max = mag.max(axis=1)
    accel_max[accel_max < 0] = np.nan

    diag = {
        "estimator": estimator,
        "frame_mode": mode,
        "fs_hz": fs,
        "force_band_hz": float(min(est_cfg.force_band_hz, 0.45 * fs)),
        "stats_band_hz": float(stats_band),
        "accel_band_hz": float(a_band),
        "filter": f"zero-phase Butterworth order {order} (forward-backward), central differences",
        "inertia_basis_modes": N_BASIS,
        "residual_rms_um_median": float(np.nanmedian(fit.residual_rms_m) * 1e6) if solved.any() else None,
        "rows_solved_pct": float(100.0 * solved.mean()),
        "rows_valid_pct": float(100.0 * valid.mean()),
        "spikes_removed": int(clean.spike.sum()),
        "frame_spikes_removed": int(frame_spike.sum()),
        "samples_bridged": int(clean.bridged.sum()),
        "samples_missing": int(clean.missing.sum()),
        "time_gaps": len(jumps),
    }
    return Estimate(
        contact_force_N=p_wide,
        contact_force_stats_N=p_stats,
        contact_position_m=a_stats,
        wire_height_m=wire,
        accel_m_s2=-accel,  # heights are up-positive already; sign kept up-positive
        accel_max_m_s2=accel_max,
        valid=valid,
        force_raw_N=fit.force_N,
        position_raw_m=fit.position_m,
        residual_rms_m=fit.residual_rms_m,
        n_lasers_used=fit.n_lasers,
        frame_line_m=line,
        laser_height_m=y,
        spike_mask=clean.spike,
        dropout_mask=clean.dropout,
        frame_spike_mask=frame_spike,
        dynamic_modal=q_dyn,
        diagnostics=diag,
    )


def fitted_shape(est: Estimate, model: StripModel, rows: np.ndarray, x_m: np.ndarray) -> np.ndarray:
    """The strip underside's fitted height along the strip for selected rows.

    y(x) = b(x) − [P·G(x, a) − Ψ(x)·q_dyn] with the full-rate point-load fit (P, a), the spring-base
    line b and the inertia and damping correction; NaN for rows the fit did not solve.

    Parameters
    ----------
    rows : ndarray of int, shape (k,)
    x_m : ndarray, shape (n_points,)
        Positions across the strip, m.

    Returns
    -------
    ndarray, shape (k, n_points), m above rail
    """
    rows = np.asarray(rows)
    x = np.asarray(x_m, dtype=float)
    table = GreenTable(model, x)
    p = est.force_raw_N[rows]
    a = np.where(np.isfinite(est.position_raw_m[rows]), est.position_raw_m[rows], 0.0)
    dyn = est.dynamic_modal[rows] @ model.mode_shapes(x, N_BASIS).T
    line = est.frame_line_m[rows]
    y = line[:, :1] + line[:, 1:] * x[None, :] - (p[:, None] * table(a) - dyn)
    return y


def _transfer_matrix(model: StripModel, x_l: np.ndarray, vs: np.ndarray):
    """The paper's estimator: F = D⁻¹ Y at the laser positions, P = ΣF, a = Σ F x / P."""
    from .pointload import PointLoadFit

    n = vs.shape[0]
    force = np.full(n, np.nan)
    pos = np.full(n, np.nan)
    ok = np.isfinite(vs)
    for cols, group in pattern_groups(ok, 3):
        rows = np.arange(n) if group is None else group
        m = np.linalg.inv(model.flexibility(x_l[cols], x_l[cols]))
        f = vs[np.ix_(rows, cols)] @ m.T
        force[rows] = f.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            pos[rows] = (f @ x_l[cols]) / force[rows]
    counts = np.where(np.isfinite(force), ok.sum(axis=1), 0)
    return PointLoadFit(force, pos, np.zeros(n), np.zeros(n), counts)


__all__ = ["CleanLasers", "Estimate", "estimate_run"]
