"""Where the strip carries two wires: model selection one / two loads, and the two-load outputs.

Decided on the 0–20 Hz evidence (``stats_band_hz``), never per full-rate sample:

1. the static-equivalent deflection ``vs`` (inertia and damping on the load side, as for the
   one-load fit) is averaged over blocks of ``fs / (10·band)`` rows, low-passed to the
   statistics band and judged per block (:class:`Decimated`);
2. the one-load misfit there in units of its noise, χ²₁ = RSS₁ / σ_b², where σ_b is the band's
   share of the lasers' white noise (second differences of the deflection, robust), divided by
   the block's typical misfit (:func:`misfit_scale`: a model error is not a second wire);
3. ``fit`` mode (spring bases known, ≥ 5 lasers): the two-load fit gives χ²₂ and the evidence is
   the information-criterion difference against the better of one load (BIC: two parameters
   more) and one load with one laser left out (one parameter more: a one-laser pattern is a
   sensor's matter, :mod:`.onelaser`), ``E = min(χ²₁ − 2·ln L, χ²ₛ − ln L) − χ²₂``, where the
   two loads are plausible (both positive, the weaker ≥ :data:`MIN_SHARE`, ≥ 50 mm apart) and
   explain the readings (χ²₂ < :data:`EVIDENCE_ON`), else −∞; ``detect`` mode (frame free, or too
   few lasers for four unknowns): ``E = χ²₁ − dof₁`` — a misfit that the one load cannot
   explain — and a zone one laser carries is dropped (:func:`~.onelaser.one_laser_zones`);
4. hysteresis: a zone starts where E passes :data:`EVIDENCE_ON` and extends while E stays above
   :data:`EVIDENCE_OFF` (holding across unjudged blocks for :data:`HOLD_S`); zones shorter than
   :data:`MIN_ZONE_S` are dropped and the rest joined across :data:`JOIN_S`, so the choice does
   not flicker on noise.

In ``fit`` zones the positions are the band fit's (interpolated to full rate) and the forces are
solved at full rate with the positions fixed (a linear 2 × 2 least squares per row), so the total
force keeps its wide band and the inertia treatment of the one-load fit.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

from ..config import Config
from ..kernels.robust import median_in_place, running_median_nearest
from ..kernels.rowmask import all_finite_rows
from ..rows import true_runs
from .filters import lowpass, margin_rows
from .modal import fill_rows
from .onelaser import one_laser_fits, one_laser_zones
from .outputs import MIN_CONTACT_N
from .patterns import pattern_groups
from .pointload import GreenTable, PointLoadFit, fit_point_load
from .preprocess import dilate
from .twoload import MIN_SEPARATION_M, TwoLoadFit, fit_two_loads, forces_at

__all__ = [
    "EVIDENCE_OFF", "EVIDENCE_ON", "TwoContact", "analyse_two_contacts", "second_wire_outputs", "two_contact_mode",
    "two_contacts", "widest_stagger", "with_two_contacts",
]  # fmt: skip

#: evidence (χ² units) at which a two-contact zone starts, and below which it ends
EVIDENCE_ON = 25.0
EVIDENCE_OFF = 9.0
#: zones closer than this are one; shorter ones are dropped, s
JOIN_S = 0.5
MIN_ZONE_S = 0.1
#: a zone holds across rows that could not be judged (a dropout and its filter margin) this long, s
HOLD_S = 1.0
#: the weaker wire must carry at least this share for a fitted two-contact row (below it its
#: position is noise: the second wire is not reported, the row keeps the one-load fit)
MIN_SHARE = 0.1
#: the fitted positions are median-filtered over this long, s
POSITION_MEDIAN_S = 0.1


@dataclass(frozen=True)
class TwoContact:
    """The two-contact analysis of one run or block.

    Attributes
    ----------
    mode : str
        ``"fit"`` (two loads fitted), ``"detect"`` (zones found, loads not identifiable) or
        ``"off"`` (the lasers leave no residual to judge).
    rows : ndarray of bool, shape (n,)
        Rows inside a two-contact zone (the second wire may still be too weak there to be
        reported: then its columns are NaN).
    force_raw_N : ndarray, shape (n,)
        Full-rate total force: P₁ + P₂ in ``fit`` zones, NaN elsewhere.
    force_2_raw_N : ndarray, shape (n,)
        Full-rate load on the second wire (larger x) in ``fit`` zones, NaN elsewhere.
    position_1_m, position_2_m : ndarray, shape (n,)
        Both wires in the statistics band in ``fit`` zones (position_1 < position_2), NaN elsewhere.
    evidence : ndarray, shape (n,)
        The decision statistic E (interpolated between judged rows; NaN where not judged).
    """

    mode: str
    rows: np.ndarray
    force_raw_N: np.ndarray
    force_2_raw_N: np.ndarray
    position_1_m: np.ndarray
    position_2_m: np.ndarray
    evidence: np.ndarray
    diagnostics: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def none(cls, n: int, mode: str) -> TwoContact:
        nan = np.full(n, np.nan)
        return cls(mode, np.zeros(n, dtype=bool), nan, nan.copy(), nan.copy(), nan.copy(), nan.copy())


def two_contact_mode(n_lasers: int, with_offset: bool) -> str:
    """``fit`` when four unknowns (P₁, a₁, P₂, a₂) leave a residual (spring bases known, ≥ 5
    lasers); ``detect`` when one load does (≥ 3 lasers, or ≥ 4 with the frame heave); else ``off``."""
    if not with_offset and n_lasers >= 5:
        return "fit"
    return "detect" if n_lasers > (3 if with_offset else 2) else "off"


@lru_cache(maxsize=16)
def _band_gain(fs_hz: float, band_hz: float, order: int) -> float:
    """σ of the zero-phase low-pass's output per unit σ of white input (√Σh²)."""
    n = int(20 * fs_hz / band_hz) + 1
    imp = np.zeros(n)
    imp[n // 2] = 1.0
    return float(np.sqrt(np.sum(lowpass(imp, fs_hz, band_hz, order) ** 2)))


def white_noise_m(deflection_m: np.ndarray, max_rows: int = 100_000) -> float:
    """Robust σ of each laser's white noise (rms over lasers), m: 1.4826·MAD(Δ²)/√6, from at
    most ``max_rows`` evenly spread second differences."""
    n = len(deflection_m)
    every = max(1, (n - 2) // max_rows)
    m = len(range(0, max(n - 2, 0), every))  # the differences used: at rows 0, every, 2·every, …
    span = (m - 1) * every + 1 if m else 0  # strided views, not gathers (the same values)
    x = deflection_m
    d2 = x[2 : 2 + span : every] - 2 * x[1 : 1 + span : every] + x[:span:every]
    sig = []
    for j in range(d2.shape[1]):
        col = d2[:, j][np.isfinite(d2[:, j])]
        if col.size > 16:
            sig.append(1.4826 * median_in_place(np.abs(col)) / math.sqrt(6.0))  # np.median's, exactly
    return float(np.sqrt(np.mean(np.square(sig)))) if sig else float("nan")


@dataclass(frozen=True)
class Decimated:
    """Block means of ``step`` rows (aligned to run rows that are multiples of ``step``): the
    anti-alias filter before the statistics band (for white noise the same band noise as a
    full-rate low-pass; a 2 % loss at 20 Hz for 25-row blocks).

    Attributes
    ----------
    mean_m : ndarray, shape (m, n_lasers)
    ok : ndarray of bool, shape (m,)
        Blocks whose every row is usable.
    centres : ndarray, shape (m,)
        Row (fractional) at each block's centre.
    block_of_row : ndarray of int, shape (n,)
    """

    mean_m: np.ndarray
    ok: np.ndarray
    centres: np.ndarray
    block_of_row: np.ndarray

    @classmethod
    def of(cls, x: np.ndarray, ok: np.ndarray, step: int, row_offset: int) -> Decimated:
        n = len(x)
        first = (-row_offset) % step
        edges = np.unique(np.r_[0, np.arange(first, n, step), n])
        starts = edges[:-1]
        counts = np.diff(edges)
        sums = np.add.reduceat(np.where(ok[:, None], x, 0.0), starts, axis=0)
        bad = np.add.reduceat((~ok).astype(np.int64), starts)
        block_of_row = np.repeat(np.arange(len(starts)), counts)
        return cls(sums / counts[:, None], bad == 0, starts + (counts - 1) / 2.0, block_of_row)


def misfit_scale(chi1: np.ndarray, dof: int) -> float:
    """How much the block's typical one-load misfit exceeds the noise: median χ²₁ over the
    median of χ²(dof) (Wilson–Hilferty), at least 1.

    A model error (EI or k a few % off, a misplaced support) leaves a misfit on every row that a
    second load would partly explain; it is persistent along the run while a second wire is a
    zone, so the evidence is judged against the block's median misfit (robust while the zones
    cover less than half the block)."""
    if chi1.size < 16 or dof < 1:
        return 1.0
    expected = dof * (1 - 2 / (9 * dof)) ** 3
    return float(max(1.0, np.median(chi1) / expected))


def _two_loads_where(vb: np.ndarray, rows: np.ndarray, table: GreenTable, a_range_m) -> TwoLoadFit:
    """:func:`~.twoload.fit_two_loads` on ``rows`` of ``vb`` (m, L); NaN on the other rows."""
    m = len(vb)
    full = [np.full(m, np.nan) for _ in range(5)]
    if rows.size:
        fit = fit_two_loads(vb[rows], table, a_range_m=a_range_m)
        for arr, val in zip(full, dataclasses.astuple(fit), strict=True):
            arr[rows] = val
    return TwoLoadFit(*full)


def _zones(evidence: np.ndarray, judged: np.ndarray, step_s: float) -> np.ndarray:
    """Hysteresis on the judged rows' evidence: runs above EVIDENCE_OFF holding a row above
    EVIDENCE_ON; rows not judged (a dropout's filter margin) between two zone rows hold the zone
    for up to :data:`HOLD_S`; zones shorter than MIN_ZONE_S are dropped, then the rest joined
    across gaps < JOIN_S; shape (m,) bool."""
    m = len(evidence)
    zone = np.zeros(m, dtype=bool)
    j = np.flatnonzero(judged)
    if not j.size:
        return zone
    e = evidence[j]  # the judged rows, one after the other: a gap in judging does not end a run
    starts, ends = true_runs(e > EVIDENCE_OFF)
    for s, t in zip(starts.tolist(), ends.tolist(), strict=True):
        if (e[s:t] > EVIDENCE_ON).any():
            zone[j[s:t]] = True
    hold = max(1, round(HOLD_S / step_s))
    starts, ends = true_runs(~judged)
    for s, t in zip(starts.tolist(), ends.tolist(), strict=True):
        if 0 < s and t < m and t - s <= hold and zone[s - 1] and zone[t]:
            zone[s:t] = True
    starts, ends = true_runs(zone)  # short blips first (noise, a model error's peaks) ...
    for s, t in zip(starts.tolist(), ends.tolist(), strict=True):
        if (t - s) * step_s < MIN_ZONE_S:
            zone[s:t] = False
    gap = max(1, round(JOIN_S / step_s))  # ... then the pieces of one zone are joined
    starts, ends = true_runs(~zone)
    for s, t in zip(starts.tolist(), ends.tolist(), strict=True):
        if 0 < s and t < m and t - s < gap:
            zone[s:t] = True
    return zone


def analyse_two_contacts(
    vs_m: np.ndarray,
    deflection_m: np.ndarray,
    table: GreenTable,
    fs_hz: float,
    cfg: Config,
    *,
    with_offset: bool,
    a_range_m: tuple[float, float],
    row_offset: int = 0,
) -> TwoContact:
    """Decide the two-contact zones and fit both loads there (see the module docstring).

    Parameters
    ----------
    vs_m : ndarray, shape (n, n_lasers)
        Static-equivalent deflection of the one-load fit's last pass (m, down; NaN = unusable).
    deflection_m : ndarray, shape (n, n_lasers)
        The deflection before the inertia and damping terms (the noise is estimated on it).
    row_offset : int
        Run row of the first row (the judged blocks are aligned to the run's rows, so a streamed
        block judges the rows as the whole run does).
    """
    n, n_l = vs_m.shape
    mode = two_contact_mode(n_l, with_offset)
    est = cfg.estimation
    band = min(est.stats_band_hz, 0.45 * fs_hz)
    ok = all_finite_rows(vs_m)
    if mode == "off" or ok.sum() < 8:
        return TwoContact.none(n, mode)
    step = max(1, int(fs_hz / (10 * band)))
    dec = Decimated.of(vs_m, ok, step, row_offset)
    if len(dec.centres) < 8:
        return TwoContact.none(n, mode)
    fs_d = fs_hz / step
    vb = lowpass(fill_rows(dec.mean_m, dec.ok), fs_d, band, est.filter_order)
    margin = margin_rows(fs_d, band)
    m = len(dec.centres)
    judged = ~dilate(~dec.ok, margin) & (np.arange(m) >= margin) & (np.arange(m) < m - margin)  # not at edges
    gain = _band_gain(float(fs_d), float(band), int(est.filter_order)) / math.sqrt(step)
    sigma_b = white_noise_m(deflection_m) * gain
    if not np.isfinite(sigma_b) or sigma_b <= 0:
        return TwoContact.none(n, mode)
    idx = dec.centres
    start = "grid" if with_offset else "linear"
    n_grid, n_iter = (41, 6) if with_offset else (11, 3)
    one = fit_point_load(vb, table, with_offset=with_offset, a_range_m=a_range_m, n_grid=n_grid, n_iter=n_iter,
                         start=start)  # fmt: skip
    chi1 = n_l * one.residual_rms_m**2 / sigma_b**2
    dof1 = n_l - (3 if with_offset else 2)
    scale = misfit_scale(chi1[judged & (one.force_N > MIN_CONTACT_N)], dof1)
    chi1 = chi1 / scale
    if mode == "fit":
        # only where two loads could win: E <= χ²₁ − 2·ln(L), so below the off level nothing is fitted
        need = np.flatnonzero(chi1 - 2 * math.log(n_l) > EVIDENCE_OFF)
        two = _two_loads_where(vb, need, table, a_range_m)
        chi2 = two.rss_m2 / sigma_b**2 / scale
        total = two.force_1_N + two.force_2_N
        with np.errstate(invalid="ignore", divide="ignore"):
            weak = np.minimum(two.force_1_N, two.force_2_N) / total
        plausible = (weak >= MIN_SHARE) & (two.position_2_m - two.position_1_m >= MIN_SEPARATION_M)
        plausible &= chi2 < EVIDENCE_ON  # the two loads must explain the readings themselves
        one_laser = one_laser_fits(vb, need, table, with_offset, a_range_m)[0] / sigma_b**2 / scale
        bound = chi1 - 2 * math.log(n_l)  # rows not fitted: the evidence's upper bound (below the off level)
        # BIC against the better of one load (2 parameters) and one load with one laser off (3):
        # a one-laser pattern (a sensor's matter) is no second wire
        best_other = np.fmin(bound, one_laser - math.log(n_l))
        fitted = np.zeros(len(chi1), dtype=bool)
        fitted[need] = True
        evidence = np.where(fitted, np.where(plausible, best_other - np.nan_to_num(chi2), -np.inf), bound)
    else:
        evidence = chi1 - dof1
    zone = _zones(np.nan_to_num(evidence, nan=-np.inf), judged & np.isfinite(chi1), step / fs_hz)
    if mode == "detect" and zone.any() and n_l >= 5:  # frame free: a one-laser matter is no second wire
        zone = one_laser_zones(zone, vb, judged & np.isfinite(chi1), table, (with_offset, a_range_m),
                               (sigma_b**2 * scale, dof1 - 1, EVIDENCE_OFF))  # fmt: skip
    rows = zone[dec.block_of_row]
    out_ev = np.where(np.isfinite(evidence) & judged, evidence, np.nan)[dec.block_of_row]
    diag = {"mode": mode, "band_noise_um": sigma_b * 1e6, "judged_every_rows": step, "misfit_scale": scale}
    if mode != "fit" or not rows.any():
        nan = np.full(n, np.nan)
        return TwoContact(mode, rows, nan, nan.copy(), nan.copy(), nan.copy(), out_ev, diag)
    width = max(1, round(POSITION_MEDIAN_S * fs_hz / step)) | 1
    return _fitted_outputs(
        vs_m, vb, table, (idx, zone, rows), two, out_ev, diag, (with_offset, width, dec.block_of_row)
    )


def _fitted_outputs(vs_m, vb, table, zones, two, evidence, diag, options) -> TwoContact:
    """The fitted zones: positions median-filtered over :data:`POSITION_MEDIAN_S` (an isolated
    local minimum of a weak wire is dropped), the forces solved again at them; the second wire is
    reported where it carries at least :data:`MIN_SHARE` (elsewhere in the zone the row keeps the
    one-load fit and NaN for the second wire). Positions interpolated to full rate, the forces
    solved at full rate there (2 × 2 least squares per row). ``zones`` = (judged rows (m,),
    zone at them (m,), zone rows (n,)); ``options`` = (with_offset, median width in judged rows)."""
    idx, zone, zone_rows = zones
    with_offset, width, block_of_row = options
    n = len(vs_m)
    a1d, a2d = np.full(len(idx), np.nan), np.full(len(idx), np.nan)
    starts, ends = true_runs(zone)
    for s, e in zip(starts.tolist(), ends.tolist(), strict=True):
        ok = np.isfinite(two.position_1_m[s:e])
        if not ok.any():
            continue
        for src, dst in ((two.position_1_m, a1d), (two.position_2_m, a2d)):
            seg = fill_rows(src[s:e], ok)
            dst[s:e] = running_median_nearest(np.ascontiguousarray(seg, dtype=float), int(width))
    zi = np.flatnonzero(zone & np.isfinite(a1d))
    reported = np.zeros(len(idx), dtype=bool)
    if zi.size:
        f1, f2, _ = forces_at(vb[zi], table(a1d[zi]), table(a2d[zi]), with_offset)
        with np.errstate(invalid="ignore", divide="ignore"):
            weak = np.minimum(f1, f2) / (f1 + f2)
        reported[zi] = (weak >= MIN_SHARE) & (a2d[zi] - a1d[zi] >= MIN_SEPARATION_M)
    finite = np.isfinite(vs_m)
    rows = reported[block_of_row] & (finite.sum(axis=1) >= 3) & zone_rows
    a1, a2 = np.full(n, np.nan), np.full(n, np.nan)
    p_tot, p2 = np.full(n, np.nan), np.full(n, np.nan)
    r = np.flatnonzero(rows)
    if r.size:
        a1[r] = np.interp(r, idx[reported], a1d[reported])
        a2[r] = np.interp(r, idx[reported], a2d[reported])
        g1, g2 = table(a1[r]), table(a2[r])
        # the positions are the band's: with them fixed, two forces need only three of the lasers
        for cols, grp in pattern_groups(finite[r], 3):
            sel = slice(None) if grp is None else grp
            f1, f2, _ = forces_at(vs_m[r][sel][:, cols], g1[sel][:, cols], g2[sel][:, cols], with_offset)
            p_tot[r[sel]], p2[r[sel]] = f1 + f2, f2
    return TwoContact("fit", zone_rows, p_tot, p2, a1, a2, evidence, diag)


def widest_stagger(position_m: np.ndarray, position_2_m: np.ndarray) -> np.ndarray:
    """Per row the wire further from the strip centre (stagger limits apply to each wire), m,
    shape (n,): ``position_m`` where there is no second wire."""
    with np.errstate(invalid="ignore"):
        second = np.isfinite(position_2_m) & ~(np.abs(position_2_m) <= np.abs(position_m))
    return np.where(second, position_2_m, position_m)


def two_contacts(
    estimator: str,
    vs_m: np.ndarray,
    deflection_m: np.ndarray,
    table: GreenTable,
    fs_hz: float,
    cfg: Config,
    with_offset: bool,
    row_offset: int = 0,
) -> TwoContact:
    """:func:`analyse_two_contacts` for the point-load estimator over the whole strip (the paper's
    transfer matrix has no residual to judge: ``off``)."""
    if estimator != "point_load":
        return TwoContact.none(len(vs_m), "off")
    half = cfg.slider.length_m / 2
    return analyse_two_contacts(vs_m, deflection_m, table, fs_hz, cfg, with_offset=with_offset,
                                a_range_m=(-half, half), row_offset=row_offset)  # fmt: skip


def with_two_contacts(fit: PointLoadFit, tc: TwoContact) -> PointLoadFit:
    """The one-load fit with the total force P₁ + P₂ (and the force centroid as position) where
    two loads were fitted; unchanged elsewhere."""
    use = np.isfinite(tc.force_raw_N)
    if not use.any():
        return fit
    with np.errstate(invalid="ignore", divide="ignore"):
        centroid = (tc.force_raw_N - tc.force_2_raw_N) * tc.position_1_m + tc.force_2_raw_N * tc.position_2_m
        centroid = centroid / tc.force_raw_N
    return dataclasses.replace(
        fit,
        force_N=np.where(use, tc.force_raw_N, fit.force_N),
        position_m=np.where(use & np.isfinite(centroid), centroid, fit.position_m),
    )


def second_wire_outputs(tc: TwoContact, fs_hz: float, cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    """``contact_force_2_N`` (the wide force band) and ``contact_position_2_m`` per row, NaN
    outside the fitted zones, shape (n,) each."""
    use = np.isfinite(tc.force_2_raw_N)
    if not use.any():
        return np.full(len(use), np.nan), np.full(len(use), np.nan)
    est = cfg.estimation
    p2 = lowpass(fill_rows(tc.force_2_raw_N, use), fs_hz, min(est.force_band_hz, 0.45 * fs_hz), est.filter_order)
    return np.where(use, p2, np.nan), np.where(use, tc.position_2_m, np.nan)
