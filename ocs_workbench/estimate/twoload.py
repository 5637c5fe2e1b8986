"""Two point loads on the strip: the fit, and what the lasers can identify.

Where the strip carries two contact wires (overlaps, turnouts, section insulators) the
static-equivalent deflection at the lasers is ``v = P₁·G(x_L, a₁) + P₂·G(x_L, a₂) [+ β·1]``.
For fixed positions the forces are linear, so (as for one load, :mod:`.pointload`) they are
eliminated in closed form and only the positions are searched: on a grid of pairs
``a₁ < a₂`` (at least :data:`MIN_SEPARATION_M` apart), then Gauss–Newton on (P₁, a₁, P₂, a₂).

:func:`two_load_sensitivity` is the identifiability analysis: the Cramér–Rao bound of the
positions and forces from the Jacobian, per separation, at a given noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..kernels.linsolve import solve_rows
from ..kernels.rowmask import all_finite_rows
from ..kernels.twoload import two_load_grid_rows
from .pointload import GreenTable

__all__ = [
    "MIN_SEPARATION_M", "TwoLoadFit", "fit_two_loads", "forces_at", "identifiability_table", "two_load_sensitivity",
]  # fmt: skip

#: closest pair of the grid search, m (closer wires read as one load)
MIN_SEPARATION_M = 0.05


@dataclass(frozen=True)
class TwoLoadFit:
    """Per-row two-load fit (rows m,): forces (N), positions (m, ``position_1_m`` < ``position_2_m``),
    residual sum of squares over the lasers (m²); NaN where not solved (or a force came out < 0)."""

    force_1_N: np.ndarray
    position_1_m: np.ndarray
    force_2_N: np.ndarray
    position_2_m: np.ndarray
    rss_m2: np.ndarray


def _centre(x: np.ndarray, with_offset: bool) -> np.ndarray:
    return x - x.mean(axis=-1, keepdims=True) if with_offset else x


def forces_at(v_m: np.ndarray, g1: np.ndarray, g2: np.ndarray, with_offset: bool = False):
    """Least-squares (P₁, P₂) and the RSS for rows ``v_m`` (m, L) with G at both positions (m, L).

    Returns ``(p1, p2, rss)``, each shape (m,); NaN where the pair is degenerate."""
    v, a, b = (_centre(x, with_offset) for x in (v_m, g1, g2))
    aa, ab, bb = (np.einsum("ml,ml->m", x, y) for x, y in ((a, a), (a, b), (b, b)))
    av, bv, vv = (np.einsum("ml,ml->m", x, y) for x, y in ((a, v), (b, v), (v, v)))
    det = aa * bb - ab * ab
    with np.errstate(divide="ignore", invalid="ignore"):
        ok = det > 1e-12 * aa * bb
        p1 = np.where(ok, (bb * av - ab * bv) / det, np.nan)
        p2 = np.where(ok, (aa * bv - ab * av) / det, np.nan)
    rss = np.maximum(vv - p1 * av - p2 * bv, 0.0)
    return p1, p2, rss


def _grid_pairs(a_range_m: tuple[float, float], n_grid: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    grid = np.linspace(a_range_m[0], a_range_m[1], n_grid)
    i, j = np.triu_indices(n_grid, 1)
    keep = grid[j] - grid[i] >= MIN_SEPARATION_M - 1e-12
    return grid, i[keep], j[keep]


def fit_two_loads(
    v_m: np.ndarray,
    table: GreenTable,
    *,
    a_range_m: tuple[float, float],
    with_offset: bool = False,
    n_grid: int = 21,
    n_iter: int = 8,
) -> TwoLoadFit:
    """Fit (P₁, a₁, P₂, a₂) to every row of ``v_m`` (m, L; rows with a NaN are not solved).

    Grid of position pairs, forces eliminated (both ≥ 0), then damped Gauss–Newton on all four
    (the forces stay ≥ 0, the positions in ``a_range_m`` and ordered)."""
    m = len(v_m)
    out = [np.full(m, np.nan) for _ in range(5)]
    rows = np.flatnonzero(all_finite_rows(v_m))
    if not rows.size:
        return TwoLoadFit(*out)
    v = v_m[rows]
    grid, gi, gj = _grid_pairs(a_range_m, n_grid)
    g = table(grid)  # (n_grid, L)
    pairs = gi.astype(np.int64), gj.astype(np.int64)
    k_best, found, unsure = two_load_grid_rows(
        np.ascontiguousarray(v, dtype=float), np.ascontiguousarray(g), *pairs, bool(with_offset), 1e-12
    )
    if unsure.any():  # near-ties and forces at 0: picked exactly as numpy picks them
        k_best[unsure], found[unsure] = _grid_pick(v[unsure], g, gi, gj, with_offset)
    a1, a2 = grid[gi[k_best]], grid[gj[k_best]]
    a1, a2 = _gauss_newton(v, table, a1, a2, a_range_m, with_offset, n_iter, grid[1] - grid[0])
    p1, p2, rss = forces_at(v, table(a1), table(a2), with_offset)
    bad = ~found | ~(p1 >= 0) | ~(p2 >= 0)
    for arr, val in zip(out, (p1, a1, p2, a2, rss), strict=True):
        arr[rows] = np.where(bad, np.nan, val)
    return TwoLoadFit(*out)


#: rows × pairs of one batch of :func:`_grid_pick` (its temporaries: a few (batch, L) arrays)
PICK_BATCH_ROWS = 1 << 15


def _grid_pick(v, g, gi, gj, with_offset):
    """The numpy pick of the grid search (the compiled one's reference; used on its unsure rows):
    the first pair of least residual with both forces ≥ 0, and whether one is.

    The rows are repeated for a batch of pairs and every pair's forces come from one
    :func:`forces_at` of the stacked (pairs·rows, L) arrays: the same products and sums per row
    and pair as one call per pair (tests/fit_reference.py, equal bit for bit), far fewer calls."""
    u, n_l = v.shape
    best = np.full(u, np.inf)
    k_best = np.zeros(u, dtype=np.int64)
    if not u:
        return k_best, np.isfinite(best)
    step = max(1, PICK_BATCH_ROWS // u)
    cols = np.arange(u)
    for k0 in range(0, len(gi), step):
        ks = np.arange(k0, min(k0 + step, len(gi)))
        vb = np.broadcast_to(v, (len(ks), u, n_l)).reshape(-1, n_l)
        ab = np.broadcast_to(g[gi[ks]][:, None, :], (len(ks), u, n_l)).reshape(-1, n_l)
        bb = np.broadcast_to(g[gj[ks]][:, None, :], (len(ks), u, n_l)).reshape(-1, n_l)
        p1, p2, rss = forces_at(vb, ab, bb, with_offset)
        ok = (p1 >= 0) & (p2 >= 0) & ~np.isnan(rss)  # NaN is never "less" in the loop's test either
        rss = np.where(ok, rss, np.inf).reshape(len(ks), u)
        first = np.argmin(rss, axis=0)  # the first least pair of the batch
        least = rss[first, cols]
        better = least < best
        best[better], k_best[better] = least[better], ks[first[better]]
    return k_best, np.isfinite(best)


def _gauss_newton(v, table, a1, a2, a_range, with_offset, n_iter, h):
    """Gauss–Newton on the positions with the forces eliminated at each step (steps ≤ ``h``)."""
    for _ in range(n_iter):
        g1, d1 = table.with_slope(a1)
        g2, d2 = table.with_slope(a2)
        p1, p2, _ = forces_at(v, g1, g2, with_offset)
        p1, p2 = np.nan_to_num(p1), np.nan_to_num(p2)
        jac = np.stack([g1, g2, p1[:, None] * d1, p2[:, None] * d2], axis=2)  # (m, L, 4)
        r = v - p1[:, None] * g1 - p2[:, None] * g2
        jac, r = _centre(np.swapaxes(jac, 1, 2), with_offset), _centre(r, with_offset)  # (m, 4, L), (m, L)
        scale = np.sqrt(np.einsum("mil,mil->mi", jac, jac)) + 1e-300  # columns normalised: the pair is ill-conditioned
        jac = jac / scale[..., None]
        jtj = np.einsum("mil,mjl->mij", jac, jac) + 1e-12 * np.eye(4)[None]
        step = solve_rows(np.ascontiguousarray(jtj), np.einsum("mil,ml->mi", jac, r)) / scale  # LAPACK's arithmetic
        step = np.nan_to_num(step)
        a1 = np.clip(a1 + np.clip(step[:, 2], -h, h), a_range[0], a_range[1])
        a2 = np.clip(a2 + np.clip(step[:, 3], -h, h), a_range[0], a_range[1])
        swap = a2 < a1
        a1, a2 = np.where(swap, a2, a1), np.where(swap, a1, a2)
    return a1, a2


def two_load_sensitivity(
    table: GreenTable,
    separation_m: float,
    noise_m: float,
    *,
    total_N: float = 100.0,
    share_2: float = 0.5,
    with_offset: bool = False,
    centres_m: np.ndarray | None = None,
) -> dict[str, float]:
    """Cramér–Rao bounds of a two-load fit: the worst over the pair's centre positions.

    Parameters
    ----------
    separation_m : float
        a₂ − a₁, m.
    noise_m : float
        Noise of each laser's deflection (white, independent), m (for the 0–20 Hz band: the
        band's share of the full-rate noise).
    share_2 : float
        P₂ / (P₁ + P₂).

    Returns
    -------
    dict
        ``position_m`` (largest σ of a₁ or a₂), ``force_N`` (largest σ of P₁ or P₂), ``total_N``
        (σ of P₁ + P₂), ``independence`` (smallest / largest singular value of the normalised
        Jacobian; 0 when the fit has as many unknowns as lasers or more).
    """
    half = float(np.abs(table.laser_x_m).max())
    centres = np.linspace(-half + separation_m / 2, half - separation_m / 2, 9) if centres_m is None else centres_m
    worst = {"position_m": 0.0, "force_N": 0.0, "total_N": 0.0, "independence": np.inf}
    p1, p2 = total_N * (1 - share_2), total_N * share_2
    for c in np.atleast_1d(centres):
        a = np.array([c - separation_m / 2, c + separation_m / 2])
        g, d = table.with_slope(a)
        cols = [g[0], g[1], p1 * d[0], p2 * d[1]] + ([np.ones_like(g[0])] if with_offset else [])
        jac = np.stack(cols, axis=1)  # (L, n_par)
        sv = np.linalg.svd(jac / np.linalg.norm(jac, axis=0), compute_uv=False)
        indep = float(sv[-1] / sv[0]) if jac.shape[0] > jac.shape[1] else 0.0
        worst["independence"] = min(worst["independence"], indep)
        if indep < 1e-9:
            return {"position_m": np.inf, "force_N": np.inf, "total_N": np.inf, "independence": indep}
        cov = noise_m**2 * np.linalg.inv(jac.T @ jac)
        var = np.maximum(np.diag(cov), 0.0)
        worst["position_m"] = max(worst["position_m"], float(np.sqrt(max(var[2], var[3]))))
        worst["force_N"] = max(worst["force_N"], float(np.sqrt(max(var[0], var[1]))))
        worst["total_N"] = max(worst["total_N"], float(np.sqrt(max(cov[0, 0] + cov[1, 1] + 2 * cov[0, 1], 0.0))))
    return worst


#: separations tabulated by :func:`identifiability_table`, m
TABLE_SEPARATIONS_M = (0.1, 0.15, 0.2, 0.25, 0.3)


def identifiability_table(
    table: GreenTable, with_offset: bool, noise_m: float = 1e-6, separations_m: tuple[float, ...] = TABLE_SEPARATIONS_M
) -> list[dict[str, float]]:
    """Per separation: the share of pair positions across the lasers' span where both loads are
    identifiable, and the median Cramér–Rao σ of the positions there (50/50 and 20/80 splits),
    at ``noise_m`` per laser (see docs/method.md#two-contact-wires)."""
    span = float(np.abs(table.laser_x_m).max())
    rows = []
    for sep in separations_m:
        centres = np.linspace(-span + sep / 2, span - sep / 2, 41)
        row: dict[str, float] = {"separation_m": float(sep)}
        for share, key in ((0.5, "50_50"), (0.2, "20_80")):
            sig = np.array([two_load_sensitivity(table, sep, noise_m, share_2=share, with_offset=with_offset,
                                                 centres_m=np.array([c]))["position_m"] for c in centres])  # fmt: skip
            ok = np.isfinite(sig) & (sig < 1.0)
            row["identifiable_pct"] = 100.0 * float(ok.mean())
            row[f"sigma_position_mm_{key}"] = float(1000 * np.median(sig[ok])) if ok.any() else float("inf")
        rows.append(row)
    return rows
