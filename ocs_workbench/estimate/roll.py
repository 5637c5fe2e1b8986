"""The free frame's roll: estimated from the rows that can tell it, smoothed over time.

With the frame free, the strip's rigid motion on its springs (heave, pitch) reads the same as the
frame's (heave, roll): only the strip's bending tells the load apart from the frame line. Per
row, (P, a, β₀, β₁) with β₀ + β₁·x the frame line seen from the lasers is identifiable when the
contact point lies well inside the laser span (at a = 0 the columns are orthogonal), and not at
all when it lies beyond the outer lasers (the bending inside the span then depends only on the
resultant force and moment). The roll is slow (a frame's rotation, ≲ 3 Hz), the load is not, so:

1. from the heave-only fit, a few Gauss–Newton steps on (P, a, β₀, β₁) per row with all lasers;
2. the inverse variance of β₁ (from JᵀJ, J = [G, P·∂G/∂a, 1, x]) as the row's weight;
3. β₁ smoothed with a Gaussian kernel in time, weighted, and shrunk towards 0 by a prior of
   :data:`ROLL_PRIOR_RAD` rms: Σ w β₁ / (Σ w + σ²/(N·s²)) (σ the lasers' noise from the data, N the
   kernel's effective rows) — where few rows can tell the roll it falls back to the heave-only
   fit; a second pass down-weights rows more than :data:`ROLL_HUBER` of their σ off (Huber);

the caller then fits (P, a, β₀) with that roll known. See ``docs/method.md`` (frame roll).
"""

from __future__ import annotations

import numpy as np

from ..kernels.robust import median_and_mad
from ..kernels.roll import load_and_line_rows
from ..kernels.rowmask import all_finite_rows
from .pointload import GreenTable, PointLoadFit

__all__ = ["ROLL_SMOOTH_S", "line_error", "roll_identifiable", "roll_slope"]

#: σ of the Gaussian time kernel, s: its response at 3 Hz is exp(−(2π·3·σ)²/2) = 0.98
ROLL_SMOOTH_S = 0.01
#: rows with less force are not used for the roll (the bending is too small to tell it)
ROLL_MIN_FORCE_N = 20.0
ROLL_ITERATIONS = 3
#: prior rms of the roll, rad: where few rows tell it, the estimate shrinks to 0 (the heave-only fit)
ROLL_PRIOR_RAD = 0.003
#: rows further than this many of their own σ from the smoothed roll are down-weighted (Huber)
ROLL_HUBER = 3.0
ROLL_PASSES = 2


def _noise_m(v: np.ndarray) -> np.ndarray:
    """Robust noise σ per laser (L,), m: 1.4826·MAD of the second difference / √6."""
    d2 = np.diff(v, 2, axis=0)
    if d2.shape[0] >= 600 and np.isfinite(d2).all():  # numpy's nanmedian is then np.median per column:
        mad = np.array([median_and_mad(d2[:, j])[1] for j in range(d2.shape[1])])  # the same, exactly
        return 1.4826 * mad / np.sqrt(6.0)
    return 1.4826 * np.nanmedian(np.abs(d2 - np.nanmedian(d2, axis=0)), axis=0) / np.sqrt(6.0)


def _load_and_line(table: GreenTable, v, p, a, b0, b1, x, a_range_m):
    """Gauss–Newton steps of one load (P, a) with a line b0 + b1·x under the lasers, per row.

    ``v`` (m, L) deflection, m; ``p``, ``a``, ``b0``, ``b1`` (m,) the start; ``x`` (L,) laser
    positions, m. Returns the fitted (p N, a m, b0 m, b1) after :data:`ROLL_ITERATIONS` steps
    (one compiled pass: :func:`~ocs_workbench.kernels.roll.load_and_line_rows`).
    """
    f = np.ascontiguousarray
    return load_and_line_rows(f(v, dtype=float), table.coefficients(np.arange(len(x))), table.nodes_m,
                              table.inv_h_per_m, f(p, dtype=float), f(a, dtype=float), f(b0, dtype=float),
                              f(b1, dtype=float), f(x, dtype=float), RIDGE, float(a_range_m[0]),
                              float(a_range_m[1]), ROLL_ITERATIONS)  # fmt: skip


def roll_slope(
    vs_m: np.ndarray, fit: PointLoadFit, table: GreenTable, fs_hz: float, a_range_m: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """The frame line's slope as the lasers see it, β₁ (m/m) per row, smoothed; and each row's weight.

    Parameters
    ----------
    vs_m : ndarray, shape (n, n_lasers)
        Static-equivalent deflection of the heave-only fit (m, down; NaN = laser not usable).
    fit : PointLoadFit
        The heave-only fit of ``vs_m`` (its P, a, β₀ start the four-unknown steps).
    table : GreenTable
    fs_hz : float
    a_range_m : (float, float)

    Returns
    -------
    slope : ndarray, shape (n,)
        β₁ smoothed (0 where no row near tells it); the spring-base line's slope is −β₁.
    weight : ndarray, shape (n,)
        1 / var(β₁) per row in units of the laser noise variance, m⁻²; 0 where not used.
    """
    n, n_l = vs_m.shape
    x = table.laser_x_m
    use = all_finite_rows(vs_m) & (fit.force_N > ROLL_MIN_FORCE_N) & (n_l >= 5)
    slope = np.zeros(n)
    weight = np.zeros(n)
    rows = np.flatnonzero(use)
    if rows.size:
        v = vs_m[rows]
        p, a, b0 = fit.force_N[rows].copy(), fit.position_m[rows].copy(), fit.offset_m[rows].copy()
        p, a, b0, b1 = _load_and_line(table, v, p, a, b0, np.zeros(len(rows)), x, a_range_m)
        jtj, _, _ = _normal(table, p, a, x)
        var = _variance_b1(jtj)
        good = np.isfinite(var) & (var > 0) & np.isfinite(b1)
        weight[rows[good]] = 1.0 / var[good]
        slope[rows[good]] = b1[good]
    if not rows.size:
        return slope, weight
    noise2 = float(np.nanmedian(_noise_m(vs_m[rows]))) ** 2
    sigma = ROLL_SMOOTH_S * fs_hz
    n_eff = 2 * np.sqrt(np.pi) * sigma  # rows a Gaussian kernel of σ samples averages (1 / Σ K²)
    smooth = np.zeros(n)
    from scipy.ndimage import gaussian_filter1d  # here: only runs that fit the roll pay its import

    for _ in range(ROLL_PASSES):  # the second pass down-weights rows far from the first's estimate
        den = gaussian_filter1d(weight, sigma, mode="nearest")
        num = gaussian_filter1d(weight * slope, sigma, mode="nearest")
        smooth = num / (den + noise2 / (n_eff * ROLL_PRIOR_RAD**2))  # shrunk to 0 where few rows tell it
        z = np.abs(slope - smooth) * np.sqrt(weight / max(noise2, 1e-30))
        weight = weight * np.minimum(1.0, ROLL_HUBER / np.maximum(z, 1e-12))
    return smooth, weight


#: rows whose (P, a, β₀, β₁) fit leaves more than this many σ² (sum over the lasers; one degree
#: of freedom with five lasers) do not inform :func:`line_error`
LINE_FIT_MAX_RSS = 16.0
#: ridge on the column-scaled normal equations (keeps rows that cannot tell the roll solvable)
RIDGE = 1e-9


def _scaled(jtj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = np.sqrt(np.maximum(np.einsum("mkk->mk", jtj), 1e-300))
    return jtj / (d[:, :, None] * d[:, None, :]) + RIDGE * np.eye(jtj.shape[-1]), d


def _variance_b1(jtj: np.ndarray) -> np.ndarray:
    """var(β₁) per row in units of the noise variance (the ridge bounds it for rows that cannot tell it)."""
    s, d = _scaled(jtj)
    return np.linalg.inv(s)[:, 3, 3] / d[:, 3] ** 2


def roll_identifiable(table: GreenTable, a_m: np.ndarray, min_independence: float = 1e-3) -> np.ndarray:
    """Where the free frame's roll is identifiable with the load: for contact points ``a_m`` (k,),
    whether the normalised columns [G, ∂G/∂a, 1, x] have a smallest-to-largest singular value of
    at least ``min_independence`` (k,) bool (all False with fewer than 5 lasers)."""
    x = table.laser_x_m
    if len(x) < 5:
        return np.zeros(len(a_m), dtype=bool)
    g, dg = table.with_slope(np.asarray(a_m, dtype=float))
    cols = np.stack([g, dg, np.ones_like(g), np.ones_like(g) * x[None, :]], axis=-1)
    cols = cols / np.linalg.norm(cols, axis=1, keepdims=True)
    sv = np.linalg.svd(cols, compute_uv=False)
    return sv[:, -1] / sv[:, 0] >= min_independence


def _jacobian(table: GreenTable, p: np.ndarray, a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """J (m, L, 4) of v = P·G(x, a) + β₀ + β₁·x in (P, a, β₀, β₁)."""
    g, dg = table.with_slope(a)
    ones = np.ones_like(g)
    return np.stack([g, p[:, None] * dg, ones, ones * x[None, :]], axis=-1)


def _normal(table: GreenTable, p: np.ndarray, a: np.ndarray, x: np.ndarray):
    """JᵀJ (m, 4, 4), G (m, L) and J at (P, a)."""
    jac = _jacobian(table, p, a, x)
    return np.einsum("mlk,mlj->mkj", jac, jac), jac[..., 0], jac


def line_error(
    vs_m: np.ndarray, fit: PointLoadFit, table: GreenTable, a_range_m: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """The line β₀ + β₁·x (m, m/m) per row that the strip lasers see beyond the load, with the
    spring bases known (frame measured): :data:`ROLL_ITERATIONS` Gauss–Newton steps on
    (P, a, β₀, β₁) from the one-load fit (P, a, 0, 0); NaN on rows that cannot tell it (a laser
    missing, little load, the contact point where the four columns are not independent, or a
    residual sum of squares past :data:`LINE_FIT_MAX_RSS` σ²: the line does not explain the row).
    A frame laser's offset error δ reads as δ·(x − x_other)/(x_f − x_other): β₀ + β₁·x_f = δ."""
    n, n_l = vs_m.shape
    x = table.laser_x_m
    b0, b1 = np.full(n, np.nan), np.full(n, np.nan)
    use = all_finite_rows(vs_m) & (np.nan_to_num(fit.force_N) > ROLL_MIN_FORCE_N) & (n_l >= 5)
    use &= np.isfinite(fit.position_m)
    rows = np.flatnonzero(use)
    if not rows.size:
        return b0, b1
    grid = np.linspace(a_range_m[0], a_range_m[1], 401)  # the independence depends on a alone
    ok_grid = roll_identifiable(table, grid, 1e-3)
    at = np.clip(np.rint((fit.position_m[rows] - grid[0]) / (grid[1] - grid[0])).astype(int), 0, len(grid) - 1)
    rows = rows[ok_grid[at]]
    v = vs_m[rows]
    p, a = fit.force_N[rows].copy(), fit.position_m[rows].copy()
    p, a, c0, c1 = _load_and_line(table, v, p, a, np.zeros(len(rows)), np.zeros(len(rows)), x, a_range_m)
    g = table(a)
    rss = np.sum((v - p[:, None] * g - c0[:, None] - c1[:, None] * x[None, :]) ** 2, axis=1)
    sigma2 = float(np.nanmedian(_noise_m(vs_m[rows]))) ** 2
    fits = rss < LINE_FIT_MAX_RSS * sigma2  # the line and one load explain the row (not a swap, a second wire)
    b0[rows[fits]], b1[rows[fits]] = c0[fits], c1[fits]
    return b0, b1
