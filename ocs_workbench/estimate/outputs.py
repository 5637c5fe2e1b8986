"""From the full-rate point-load fit to the reported signals: band-limited force and contact
point, the rows the filters may be trusted on, the wire height and the strip acceleration.

All filters are zero-phase Butterworth low-passes (:mod:`.filters`); every band is capped at
0.45 × the sampling rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config
from ..kernels.rowmask import all_finite_rows, any_rows
from ..kernels.tables import abs_max_second_difference
from ..model.fe import StripModel
from ..model.tables import mode_shape_table, self_flexibility_table
from ..rows import time_gaps
from .filters import band_limited_acceleration, lowpass, margin_rows
from .modal import fill_rows
from .pointload import GreenTable, PointLoadFit
from .preprocess import CleanLasers, dilate

__all__ = ["BandLimited", "band_limited", "strip_acceleration_max", "valid_rows", "wire_height"]

MIN_CONTACT_N = 5.0  # below this (20 Hz band) the contact point is undefined


@dataclass(frozen=True)
class BandLimited:
    """The fit in the output bands, per row (n,).

    Attributes
    ----------
    force_raw_N, position_raw_m : the fit, rows it did not solve bridged (for the filters)
    force_N : wide band (``force_band_hz``), N
    force_stats_N : statistics band (``stats_band_hz``), N
    position_m : contact point, statistics band, clipped to the strip; NaN below MIN_CONTACT_N
    stats_band_hz : the statistics band used, Hz
    """

    force_raw_N: np.ndarray
    position_raw_m: np.ndarray
    force_N: np.ndarray
    force_stats_N: np.ndarray
    position_m: np.ndarray
    stats_band_hz: float


def band_limited(fit: PointLoadFit, fs_hz: float, cfg: Config) -> BandLimited:
    """Force in the wide and statistics bands; contact point as the 0–20 Hz moment over force."""
    est, fs = cfg.estimation, fs_hz
    solved = np.isfinite(fit.force_N)
    order = est.filter_order
    half = cfg.slider.length_m / 2
    p_raw = fill_rows(fit.force_N, solved)
    a_raw = fill_rows(fit.position_m, solved)
    p_wide = lowpass(p_raw, fs, min(est.force_band_hz, 0.45 * fs), order)
    stats_band = min(est.stats_band_hz, 0.45 * fs)
    p_stats, moment = lowpass(np.stack([p_raw, p_raw * a_raw]), fs, stats_band, order, axis=1)  # one pass, two channels
    with np.errstate(invalid="ignore", divide="ignore"):
        a_stats = np.where(p_stats > MIN_CONTACT_N, moment / p_stats, np.nan)
    a_stats = np.clip(a_stats, -half, half)
    return BandLimited(p_raw, a_raw, p_wide, p_stats, a_stats, stats_band)


def valid_rows(solved: np.ndarray, time_s: np.ndarray, fs_hz: float, stats_band_hz: float):
    """Rows the filtered outputs can be trusted on, shape (n,) bool: not within the filters'
    margin of an unsolved row or of a time gap (:func:`~ocs_workbench.rows.time_gaps`; the
    filters assume uniform sampling). Also returns the rows on either side of a gap (n,) bool
    and the gaps' indices (k,)."""
    n = len(solved)
    margin = margin_rows(fs_hz, stats_band_hz)
    jumps = time_gaps(time_s, 1.0 / fs_hz)
    brk = np.zeros(n, dtype=bool)
    brk[jumps] = True
    brk[jumps + 1] = True
    return ~dilate(~solved | brk, margin), brk, jumps


def wire_height(
    model: StripModel, cfg: Config, fs_hz: float, bl: BandLimited, line_m: np.ndarray, q_dyn: np.ndarray
) -> np.ndarray:
    """Contact-wire height above rail at the contact point, statistics band, m, shape (n,).

    The strip underside there is b(a) − [P·G(a,a) − Ψ(a)·q_dyn], plus the strip height. Rows
    without a spring-base line (frame lasers missing) are bridged for the filter, which would
    otherwise spread their NaN over the whole block, and are NaN themselves (as are rows without
    a contact point)."""
    a_eval = np.where(np.isfinite(bl.position_m), bl.position_m, 0.0)
    g_aa = self_flexibility_table(model)(a_eval)[:, 0]
    v_a = bl.force_N * g_aa - np.einsum("nk,nk->n", mode_shape_table(model, q_dyn.shape[1])(a_eval), q_dyn)
    b_a = line_m[:, 0] + line_m[:, 1] * a_eval
    wire_raw = b_a - v_a
    wire_ok = np.isfinite(wire_raw)
    order = cfg.estimation.filter_order
    wire = lowpass(fill_rows(wire_raw, wire_ok), fs_hz, bl.stats_band_hz, order) + cfg.sensors.strip_height_m
    return np.where(np.isfinite(bl.position_m) & wire_ok, wire, np.nan)


def strip_acceleration_max(
    cfg: Config,
    fs_hz: float,
    clean: CleanLasers,
    laser_height_m: np.ndarray,
    at_gap: np.ndarray,
    fitted: tuple[np.ndarray, GreenTable, np.ndarray, BandLimited, np.ndarray],
) -> np.ndarray:
    """Largest |band-limited vertical acceleration| over the lasers measured, m/s², shape (n,).

    Laser samples not measured (or at a time gap ``at_gap`` (n,)), other than the rows bridged
    as multi-laser interference, are filled with the fit's
    shape for the filter and excluded, with the filter's margin; NaN where no laser is left.
    ``fitted`` = (spring-base line (n, 2), Green's table, Ψ at the lasers (L, k), the fit in the
    bands, q_dyn (n, k)).
    """
    line, table, psi_l, bl, q_dyn = fitted
    y = laser_height_m
    x_l = table.laser_x_m
    # rows of multi-laser interference are one or two samples bridged on every laser: a smooth
    # motion is linear to a few µm over them, so they stay in (a hard spot under them is kept whole)
    missing = ~np.isfinite(y) | (clean.bridged & ~clean.multi[:, None]) | at_gap[:, None]
    y_fill = y.copy()
    gaps = np.flatnonzero(any_rows(missing))  # the fitted shape is needed only there
    if gaps.size:
        line_g = line[gaps]
        y_fit = (
            line_g[:, :1]
            + line_g[:, 1:] * x_l[None, :]
            - (bl.force_raw_N[gaps, None] * table(bl.position_raw_m[gaps]) - q_dyn[gaps] @ psi_l.T)
        )
        # the fit's inertia loads are not known within their filter's margin of a time gap (the
        # filter saw the gap's step): there the samples are bridged from the rows around instead
        band = min(cfg.estimation.inertia_band_hz, 0.45 * fs_hz)
        y_fit[dilate(at_gap, margin_rows(fs_hz, band))[gaps]] = np.nan
        y_fill[gaps] = np.where(missing[gaps], y_fit, y[gaps])
    finite = all_finite_rows(y_fill)
    if not finite.all():
        y_fill = np.where(np.isfinite(y_fill), y_fill, fill_rows(y_fill, finite))
    a_band = min(cfg.detection.accel_band_hz, 0.45 * fs_hz)
    if len(y_fill) < 3:  # (the kernel needs three rows; the contract's function says what then)
        accel = band_limited_acceleration(y_fill, fs_hz, a_band, cfg.estimation.filter_order)
        accel[dilate(missing, margin_rows(fs_hz, a_band))] = np.nan
        accel_max = np.where(np.isfinite(accel), np.abs(accel), -1.0).max(axis=1)
        accel_max[accel_max < 0] = np.nan
        return accel_max
    # the band-limited acceleration's largest |·| per row, in one pass over the filtered heights
    smooth = lowpass(y_fill, fs_hz, a_band, cfg.estimation.filter_order)  # (n, L), a view of (L, n)
    excluded = dilate(missing, margin_rows(fs_hz, a_band))
    return abs_max_second_difference(np.ascontiguousarray(smooth.T), fs_hz * fs_hz, excluded)
