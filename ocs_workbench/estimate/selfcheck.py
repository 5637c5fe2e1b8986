"""Self-checks of one estimate: sensor faults that are not NaN, laser offset shifts and rows the
model cannot explain (issue 17; ``docs/method.md`` "Self-checks").

Everything here works on the point-load fit's per-laser residual r = v − (P·G(x_L, a) + β):

* **stuck readings** (a frozen laser, or one saturated at its range limit): a run of exactly
  repeated values no noisy sensor gives; those samples are removed before the fit, like a dropout;
* **noise**: per laser, from the MAD of the residual's first difference (the model error is slow,
  the noise white), per block;
* **model misfit**: Σ r²/σ² over the lasers, divided by the degrees of freedom the fit leaves, on
  the 0–20 Hz time scale (a 50 ms moving mean), with hysteresis and a minimum duration;
* **offset shifts**: the deleted residual d = r/(1 − h) (h the fit's leverage at the laser) is the
  offset a laser shows against the others; its median per 50 ms chunk, a running median over
  :data:`OFFSET_WINDOW_S`, flagged where it stays past :data:`OFFSET_MIN_M` for
  :data:`OFFSET_PERSIST_S`. The laser explaining the residual best (largest r/√(1−h)) is the one.
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..kernels.checks import (
    misfit_rows,
    nan_running_median,
    offset_chunk_medians,
    residual_at,
    studentised_chunk_medians,
)
from ..kernels.faults import hysteresis_rows, second_differences, stuck_rows
from ..kernels.robust import leverage_at, median_and_mad, noise_samples
from .pointload import GreenTable, PointLoadFit
from .preprocess import dilate

#: A reading repeated exactly for this long (s) is stuck (frozen, or saturated at its range limit).
STUCK_MIN_S = 0.01
#: …unless the laser repeats values this often anyway outside such runs (a coarsely quantised
#: sensor): then not judged.
STUCK_MAX_REPEAT_FRACTION = 0.2
#: The model-misfit evidence's time scale (s): the 20 Hz statistics band.
MISFIT_WINDOW_S = 0.05
#: …as a running median of 5 ms means (an impulse shorter than half the window, a hard spot's
#: ring of the higher modes, does not move it).
MISFIT_CHUNK_S = 0.005
#: Normalised residual (χ²/dof) at which a misfit stretch starts / ends, and its minimum length.
MISFIT_ON, MISFIT_OFF, MISFIT_MIN_S = 50.0, 15.0, 0.02
#: Misfit is not judged this close (s) to rows known to be off (:func:`judged_rows`), nor where
#: the strip acceleration passes this fraction of the hard-spot level.
JUDGE_MARGIN_S = 0.05
JUDGE_ACCEL_FRACTION = 0.2
#: …nor this close (s) to a two-contact zone.
TWO_CONTACT_MARGIN_S = 0.5
#: Rows not judged between two misfit rows this close (s) are misfit too (the model does not hold
#: on either side: a dropout's margin between is no reason to trust it).
MISFIT_HOLD_S = 0.5
#: Offset tracking: chunk length, running-median window, level and persistence.
OFFSET_CHUNK_S = 0.05
OFFSET_WINDOW_S = 2.0
OFFSET_MIN_M = 0.1e-3
OFFSET_PERSIST_S = 2.0
#: A stretch found is compensated (and its event starts) as far as the level stays past this
#: fraction of :data:`OFFSET_MIN_M` (a drift is caught where it starts, not where it passes 0.1 mm).
OFFSET_EXTEND_RATIO = 0.25
#: Readings varying less than this (m) sample to sample, on every laser, are not millimetres of
#: a strip (a real laser's noise is ~1 µm; readings written in metres look 1000x quieter).
PLAUSIBLE_NOISE_MIN_M = 1e-8
PLAUSIBLE_SPREAD_MAX_M = 1e-3
#: The typical residual counts as the residual scale up to 3 × the white noise + 5 µm (the start
#: check's level).
TYPICAL_MAX_WHITE, TYPICAL_MAX_M = 3.0, 5e-6
#: Rows with less load than this do not inform the offsets (the contact point is then unknown).
OFFSET_MIN_FORCE_N = 20.0


def stuck_mask(values: np.ndarray, fs_hz: float) -> np.ndarray:
    """Samples of each laser inside a run of exactly repeated readings ≥ :data:`STUCK_MIN_S`.

    Parameters
    ----------
    values : ndarray, shape (n, L)
        Laser readings (any unit); NaN = missing.

    Returns
    -------
    ndarray of bool, shape (n, L)
    """
    n, n_l = values.shape
    if n < 3:
        return np.zeros((n, n_l), dtype=bool)
    min_rows = max(8, round(STUCK_MIN_S * fs_hz))
    return stuck_rows(np.ascontiguousarray(values, dtype=float), min_rows, STUCK_MAX_REPEAT_FRACTION)  # compiled


def laser_residuals(vs_m: np.ndarray, fit: PointLoadFit, table: GreenTable, with_offset: bool) -> np.ndarray:
    """Per-laser residual r = v − (P·G(x_L, a) + β), m, shape (n, L) (column-major); NaN where not fitted."""
    a, vs = np.ascontiguousarray(fit.position_m, dtype=float), np.ascontiguousarray(vs_m, dtype=float)
    p = np.ascontiguousarray(fit.force_N, dtype=float)
    off = np.ascontiguousarray(fit.offset_m, dtype=float) if with_offset else p
    coef = table.coefficients(np.arange(len(table.laser_x_m)))  # G per row inside the pass
    return residual_at(vs, coef, table.nodes_m, table.inv_h_per_m, a, p, off, bool(with_offset))  # compiled


def leverage(fit: PointLoadFit, table: GreenTable, with_offset: bool) -> np.ndarray:
    """The fit's leverage h at each laser (diagonal of the linearised hat matrix), shape (n, L)."""
    a, p = (np.ascontiguousarray(v, dtype=float) for v in (fit.position_m, fit.force_N))
    coef = table.coefficients(np.arange(len(table.laser_x_m)))  # G, dG/da per row inside the pass:
    return leverage_at(coef, table.nodes_m, table.inv_h_per_m, a, p, bool(with_offset), 1e-9)  # compiled


def laser_noise(residual_m: np.ndarray, use: np.ndarray) -> np.ndarray:
    """Each laser's residual scale σ, m, shape (L,), over the rows ``use`` (n,) bool: the larger of
    its white noise (1.4826·MAD of the residual's first difference / √2) and its typical residual
    (1.4826·MAD: the noise plus the model's own slow error, so that a low-noise run is not judged
    against a noise its model error exceeds) — capped at :data:`TYPICAL_MAX_WHITE` × the white noise
    + :data:`TYPICAL_MAX_M` (a run the model does not explain anywhere, e.g. swapped columns, is
    not its own yardstick); NaN when too few rows."""
    out = np.full(residual_m.shape[1], np.nan)
    r, u = np.asarray(residual_m, dtype=float), np.ascontiguousarray(use, dtype=bool)  # r: any layout
    for j in range(residual_m.shape[1]):
        col, d = noise_samples(r, u, j)  # compiled: the samples in one pass; exact medians, one partition
        if d.size >= 64:
            white = 1.4826 * median_and_mad(d, overwrite=True)[1] / np.sqrt(2.0)
            typical = 1.4826 * median_and_mad(col, overwrite=True)[1]  # noise and the model's own error
            out[j] = max(white, min(typical, TYPICAL_MAX_WHITE * white + TYPICAL_MAX_M))
    return out


def hysteresis(x: np.ndarray, on: float, off: float, min_rows: int) -> np.ndarray:
    """Rows in stretches where ``x`` rises past ``on``, extended while above ``off``, kept when at
    least ``min_rows`` long; shape (n,) bool (NaN counts as below)."""
    return hysteresis_rows(np.asarray(x, dtype=float), float(on), float(off), int(min_rows))  # compiled


def misfit_ratio(
    residual_m: np.ndarray, sigma_m: np.ndarray, fs_hz: float, skip: np.ndarray | None = None
) -> np.ndarray:
    """Normalised residual: the mean over the lasers of (r/σ)², a running median
    over :data:`MISFIT_WINDOW_S` (the 20 Hz statistics band's time scale) of 5 ms means, shape (n,); NaN where the
    row was not fitted (or is in ``skip`` (n,) bool). σ is the laser noise (:func:`laser_noise`, which measures
    σ·√(1−h), so no degrees-of-freedom factor is needed): near 1 where the model explains the readings."""
    c = max(1, round(MISFIT_CHUNK_S * fs_hz))
    w = max(1, round(MISFIT_WINDOW_S / MISFIT_CHUNK_S)) | 1
    r = np.asarray(residual_m, dtype=float)  # any layout
    skip = np.zeros(len(r), dtype=bool) if skip is None else np.ascontiguousarray(skip, dtype=bool)
    return misfit_rows(r, np.ascontiguousarray(sigma_m, dtype=float), skip, c, w)  # compiled, one pass


@dataclass(frozen=True)
class OffsetStretch:
    """A laser offset shift found: laser index, rows [start, stop), the shift in m (of the reading:
    positive = the laser reads a longer range than the model explains)."""

    laser: int
    start: int
    stop: int
    shift_m: float


def laser_offsets(
    residual_m: np.ndarray, lev: np.ndarray, use: np.ndarray, fs_hz: float
) -> tuple[np.ndarray, list[OffsetStretch]]:
    """Track each laser's offset against the others.

    Parameters
    ----------
    residual_m, lev : ndarray, shape (n, L)
        Per-laser residual and leverage.
    use : ndarray of bool, shape (n,)
        Rows that inform the offsets (in contact, one load, no misfit).

    Returns
    -------
    offset_m : ndarray, shape (n, L)
        The reading's offset (m) where a stretch was flagged, 0 elsewhere (subtract it).
    stretches : list of OffsetStretch
    """
    n, n_l = residual_m.shape
    chunk = max(16, round(OFFSET_CHUNK_S * fs_hz))
    n_c = n // chunk
    offset = np.zeros((n, n_l))
    if n_c < 4:
        return offset, []
    r, h, u = (np.asarray(v, dtype=t) for v, t in ((residual_m, float), (lev, float), (use, bool)))  # any layout
    dc = offset_chunk_medians(r, h, u, chunk, n_c)  # compiled, (n_c, L)
    win = max(3, round(OFFSET_WINDOW_S / OFFSET_CHUNK_S) | 1)
    smooth = _nan_running_median(dc, win)
    wanted = (np.abs(np.nan_to_num(smooth)) > OFFSET_MIN_M).any(axis=1)  # chunks where ``worst`` decides
    zc = studentised_chunk_medians(r, h, u, chunk, wanted)  # compiled, (n_c, L)
    worst = np.argmax(np.nan_to_num(zc, nan=-1.0), axis=1)  # the laser explaining the residual best
    persist = max(2, round(OFFSET_PERSIST_S / OFFSET_CHUNK_S))
    stretches: list[OffsetStretch] = []
    for j in range(n_l):
        level_j = np.abs(np.nan_to_num(smooth[:, j]))
        flag = _close_gaps((level_j > OFFSET_MIN_M) & (worst == j), persist)
        around = level_j > OFFSET_MIN_M * OFFSET_EXTEND_RATIO  # compensated as far as it is seen
        for a, b in _runs(flag):
            if b - a < persist:
                continue
            while a > 0 and around[a - 1]:
                a -= 1
            while b < n_c and around[b]:
                b += 1
            if stretches and stretches[-1].laser == j and stretches[-1].stop >= a * chunk:
                continue  # already covered by the previous stretch's extension
            stop = n if b == n_c else b * chunk
            fin = dc[a:b, j][np.isfinite(dc[a:b, j])]
            shift = float(np.median(fin)) if fin.size else float(np.nan_to_num(smooth[a, j]))
            stretches.append(OffsetStretch(j, int(a * chunk), int(stop), shift))
            level = np.repeat(np.nan_to_num(smooth[a:b, j]), chunk)
            if b == n_c:  # the rows after the last whole chunk keep its level
                level = np.concatenate([level, np.full(n - n_c * chunk, level[-1])])
            offset[a * chunk : stop, j] = level[: stop - a * chunk]
    return offset, stretches


def _may_hold(passed: FitPass) -> np.ndarray:
    """Rows that may inherit a misfit from both sides (n,): solved and outside two-contact zones."""
    return np.isfinite(passed.fit.force_N) & ~passed.tc.rows


def _held(flag: np.ndarray, hold: np.ndarray, max_rows: int) -> np.ndarray:
    """``flag`` (n,) with runs of ``hold`` rows (n,) no longer than ``max_rows`` between two flagged
    rows set too."""
    out = flag.copy()
    for a, b in _runs(~flag):
        if 0 < a and b < len(flag) and b - a <= max_rows and hold[a:b].all():
            out[a:b] = True
    return out


def _runs(flag: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of each run of True."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], flag.view(np.int8), [0]])))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def _close_gaps(flag: np.ndarray, max_gap: int) -> np.ndarray:
    """``flag`` with gaps of False shorter than ``max_gap`` between two runs filled."""
    out = flag.copy()
    runs = _runs(flag)
    for (_, b), (a, _) in itertools.pairwise(runs):
        if a - b < max_gap:
            out[b:a] = True
    return out


def _nan_running_median(x: np.ndarray, win: int) -> np.ndarray:
    """Centred running median along axis 0 ignoring NaN (filled from neighbours), shape of x."""
    out = np.empty_like(x)
    for j in range(x.shape[1]):  # compiled: np.interp's filling, scipy.ndimage.median_filter (mode nearest)
        out[:, j] = nan_running_median(np.ascontiguousarray(x[:, j], dtype=float), win)
    return out


@dataclass(frozen=True)
class FitPass:
    """One fit of a run (:func:`~.estimator.estimate_run`): the fit with the two-contact rows
    replaced, q_dyn (n, k), the spring-base line (n, 2), the two-contact result, the spring bases,
    the modal loads, the deflection fitted (n, L) and the one-load fit before the replacement."""

    fit: PointLoadFit
    q_dyn: np.ndarray
    line: np.ndarray
    tc: Any
    bases: Any
    loads: Any
    vs: np.ndarray
    one_load: PointLoadFit
    #: what the self-checks derived from this fit (:func:`fit_checks`), computed once
    derived: dict = field(default_factory=dict, init=False, compare=False, repr=False)


@dataclass(frozen=True)
class SelfCheck:
    """The self-checks' result for one run: per-row flags and what was found.

    Attributes
    ----------
    offset_m : ndarray, shape (n, L)
        Offset compensated per strip laser, m (0 where none).
    offsets : list of OffsetStretch
    misfit : ndarray of bool, shape (n,)
    ratio : ndarray, shape (n,)
        Normalised residual (χ²/dof, 20 Hz time scale).
    noise_m : ndarray, shape (L,)
    """

    offset_m: np.ndarray
    offsets: list[OffsetStretch]
    misfit: np.ndarray
    ratio: np.ndarray
    noise_m: np.ndarray
    #: the frame lasers' offsets (n, F), m, and their stretches (:mod:`.frameoffset`)
    frame_offset_m: np.ndarray | None = None
    frame_offsets: tuple = ()
    #: the strip lasers (indices) of the column swaps refused as offsets (:func:`~.onelaser.swaps_refused`)
    swapped: tuple[int, ...] = ()

    @classmethod
    def none(cls, n: int, n_lasers: int) -> SelfCheck:
        return cls(np.zeros((n, n_lasers)), [], np.zeros(n, dtype=bool), np.full(n, np.nan), np.full(n_lasers, np.nan))

    def any_offset(self) -> bool:
        """Whether a strip- or frame-laser offset shift was found."""
        return bool(self.offset_m.any() or (self.frame_offset_m is not None and self.frame_offset_m.any()))

    def frame_ranges(self, frame_range_m: np.ndarray) -> np.ndarray:
        """The frame lasers' ranges (n, F), m, with the offsets found compensated."""
        return frame_range_m if self.frame_offset_m is None else frame_range_m - self.frame_offset_m

    def with_offsets(self, other: SelfCheck) -> SelfCheck:
        """These checks with ``other``'s offsets (found before they were compensated)."""
        return dataclasses.replace(self, offset_m=other.offset_m, offsets=other.offsets, swapped=other.swapped,
                                   frame_offset_m=other.frame_offset_m, frame_offsets=other.frame_offsets)  # fmt: skip

    def rows(self, fault: np.ndarray) -> dict[str, np.ndarray]:
        """The per-row fields of :class:`~.estimator.Estimate` (with the stuck mask ``fault``)."""
        frame = self.frame_offset_m if self.frame_offset_m is not None else np.zeros((len(fault), 0))
        return {"fault_mask": fault, "laser_offset_m": self.offset_m, "misfit": self.misfit, "misfit_ratio": self.ratio,
                "frame_offset_m": frame}  # fmt: skip

    def diagnostics(self, lasers: Any) -> dict[str, Any]:
        """For the summary: the noise per laser (µm), the offsets found and what was done
        (``lasers``: the config's strip lasers)."""
        columns = [las.column for las in lasers]
        fin = np.isfinite(self.ratio)
        return {
            "noise_um": {c: (round(float(s) * 1e6, 3) if np.isfinite(s) else None)
                         for c, s in zip(columns, self.noise_m, strict=False)},
            "misfit_ratio_median": float(np.median(self.ratio[fin])) if fin.any() else None,
            "misfit_rows": int(self.misfit.sum()),
            "swaps_refused": [columns[j] for j in self.swapped],
            "laser_offsets": [
                {"column": columns[o.laser], "start_row": o.start, "stop_row": o.stop,
                 "shift_mm": round(o.shift_m * 1000.0, 4), "action": "compensated"}
                for o in self.offsets
            ],
        }  # fmt: skip


def plausibility_error(values_m: np.ndarray) -> str | None:
    """One line saying why the strip lasers' readings (n, L), m, cannot be millimetres of this
    strip, or None: every laser's sample-to-sample noise (1.4826·MAD of the second difference /
    √6) below :data:`PLAUSIBLE_NOISE_MIN_M` and their spread over the block (1-99 %) below
    :data:`PLAUSIBLE_SPREAD_MAX_M` (a noiseless simulation still moves by millimetres)."""
    x = np.ascontiguousarray(values_m, dtype=float)
    noise = []
    for j in range(x.shape[1]):
        col = second_differences(x, j)  # compiled: the finite ones; exact medians by one partition
        if col.size >= 64:
            noise.append(1.4826 * median_and_mad(col, overwrite=True)[1] / np.sqrt(6.0))
            if noise[-1] >= PLAUSIBLE_NOISE_MIN_M:  # a laser with a laser's noise: plausible (the rest unread)
                return None
    cols = [c[np.isfinite(c)] for c in values_m.T]
    spread = [float(np.percentile(c, 99) - np.percentile(c, 1)) for c in cols if c.size]
    if noise and max(noise) < PLAUSIBLE_NOISE_MIN_M and max(spread) < PLAUSIBLE_SPREAD_MAX_M:
        return (
            f"the strip lasers' readings vary by at most {max(noise) * 1e9:.3g} nm sample to sample "
            f"(a laser's noise is ~1 µm): they cannot be millimetres of this strip - written in metres?"
        )
    return None


def judged_rows(valid: np.ndarray, touched: np.ndarray, accel_max: np.ndarray, force_N: np.ndarray, cfg: Any,
                fs_hz: float) -> np.ndarray:  # fmt: skip
    """Rows model misfit is judged on, shape (n,) bool: ``valid`` ones not within
    :data:`JUDGE_MARGIN_S` of a sample the preprocessing ``touched`` (n,), of the block's ends, of
    a strip acceleration past :data:`JUDGE_ACCEL_FRACTION` of the hard-spot level or of a row
    with next to no load (no contact point to fit): the inertia correction (three modes,
    filtered) is off there by more than the noise, and known to be."""
    m = round(JUDGE_MARGIN_S * fs_hz)
    known = touched | (accel_max > JUDGE_ACCEL_FRACTION * cfg.detection.hard_spot_accel_m_s2)
    known |= ~(np.nan_to_num(force_N) > OFFSET_MIN_FORCE_N)
    judged = valid & ~dilate(known, m)
    judged[:m] = False
    judged[len(judged) - m :] = False
    return judged


@dataclass(frozen=True)
class FitChecks:
    """What the self-checks take from one fit whatever rows they judge (:func:`fit_checks`): the
    one-load fit's residual (n, L), m (NaN where not fitted), the rows informing the offsets (n,)
    (loaded, not two contacts), the lasers' noise (L,), m, and the misfit ratio on every row (n,)."""

    residual_m: np.ndarray
    use: np.ndarray
    noise_m: np.ndarray
    ratio: np.ndarray


def fit_checks(passed: FitPass, table: GreenTable, with_offset: bool, fs_hz: float) -> FitChecks:
    """The :class:`FitChecks` of ``passed``, computed on the first call and kept with it: the two
    self-checks of a pass (offsets, then misfit on the judged rows) and the one-laser check share it.
    Misfit and noise leave out the two-contact zones and :data:`TWO_CONTACT_MARGIN_S` around them
    (the second wire's share is still small at the edges), the offsets the zones."""
    kept = passed.derived.get("checks")  # (table, with_offset, fs_hz, FitChecks)
    if kept is not None and kept[0] is table and kept[1:3] == (bool(with_offset), float(fs_hz)):
        return kept[3]
    one, tc = passed.one_load, passed.tc
    r = laser_residuals(passed.vs, one, table, with_offset)
    near = dilate(tc.rows, round(TWO_CONTACT_MARGIN_S * fs_hz))
    sigma = laser_noise(r, ~near)  # noise: loaded or not
    use = (np.nan_to_num(one.force_N) > OFFSET_MIN_FORCE_N) & ~tc.rows
    got = FitChecks(r, use, sigma, misfit_ratio(r, sigma, fs_hz, near))
    passed.derived["checks"] = (table, bool(with_offset), float(fs_hz), got)
    return got


def self_check(passed: FitPass, table: GreenTable, options: Any, fs_hz: float, *, track: bool = True,
               judged: np.ndarray | None = None) -> SelfCheck:  # fmt: skip
    """Noise, misfit and (``track``) offset shifts of one fit (see the module docstring); misfit
    is judged on the rows ``judged`` (n,) bool only (default all: the caller passes the rows
    otherwise valid)."""
    with_offset = bool(options.with_offset)
    fc = fit_checks(passed, table, with_offset, fs_hz)
    ratio = fc.ratio.copy()
    if judged is not None:
        ratio[~judged] = np.nan
    misfit = hysteresis(ratio, MISFIT_ON, MISFIT_OFF, max(1, round(MISFIT_MIN_S * fs_hz)))
    if judged is not None:  # rows not judged (a dropout's margin) between misfit rows are misfit too
        misfit = _held(misfit, ~np.isfinite(ratio) & _may_hold(passed), round(MISFIT_HOLD_S * fs_hz))
    offset, stretches = np.zeros(fc.residual_m.shape), []
    if track:
        lev = leverage(passed.one_load, table, with_offset)
        offset, stretches = laser_offsets(fc.residual_m, lev, fc.use, fs_hz)
    return SelfCheck(offset, stretches, misfit, ratio, fc.noise_m.copy())
