"""Holds of known weights, the tare window's zero readings and the settled means of each hold."""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from ..config import SliderConfig
from ..errors import InputDataError
from ..model.fe import build_strip_model

__all__ = ["HoldMeans", "Holds", "TareZero", "auto_settle_s", "settled_means", "tare_zero"]

#: Minimum automatic settling skip, s, and the heave-mode decay constants skipped.
MIN_SETTLE_S = 0.3
SETTLE_DECAYS = 5.0
#: A hold needs at least this long, s, after the settling skip (else its last half is used).
MIN_AVERAGE_S = 0.2
#: Outlier rejection in a window: further than this many robust sigmas from the window median.
OUTLIER_SIGMAS = 8.0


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
