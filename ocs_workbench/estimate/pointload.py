"""Separable nonlinear least squares for one point load (P, a) on the strip's Green's function.

Given the static-equivalent deflection at the lasers ``v`` (m, positive down; inertia and
damping already moved to the load side by the caller), find for every sample

    min over a, P (and a heave offset β when the frame is not measured) of
        ‖ v − P·G(x_L, a) − β·1 ‖²

For fixed ``a`` the problem is linear, so ``P`` (and ``β``) are eliminated in closed form and
only ``a`` is searched on a coarse grid; Gauss–Newton on (P, a[, β]) then converges from the best
grid point (quadratically; a few iterations reach rounding on noiseless data).
All samples are solved at once (vectorised); samples are grouped by which lasers are valid.
:func:`fit_point_load_reference` is the slow, obviously correct twin (scipy per sample).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..kernels.pointload import final_fit_at, final_fit_rows, gauss_newton_rows, green_and_slope_rows, grid_start_rows
from ..kernels.tables import horner_rows
from ..model.fe import StripModel
from .patterns import code_groups, finite_codes


@dataclass(frozen=True)
class PointLoadFit:
    """Per-sample result of the point-load fit.

    Attributes
    ----------
    force_N : ndarray, shape (n,)
    position_m : ndarray, shape (n,)
    offset_m : ndarray, shape (n,)
        Fitted heave offset β (0 when not fitted).
    residual_rms_m : ndarray, shape (n,)
        RMS misfit over the valid lasers.
    n_lasers : ndarray of int, shape (n,)
        Lasers used; 0 where the sample could not be solved (then force/position are NaN).
    """

    force_N: np.ndarray
    position_m: np.ndarray
    offset_m: np.ndarray
    residual_rms_m: np.ndarray
    n_lasers: np.ndarray


class GreenTable:
    """Green's function G(x_L, a) of a model for fixed laser points and any load position."""

    def __init__(self, model: StripModel, laser_x_m: Sequence[float]):
        self.model = model
        self.laser_x_m = np.asarray(laser_x_m, dtype=float)
        # C_L = N(x_L) K⁻¹, transposed so rows are DOFs: shape (n_dof, n_lasers)
        clt = (model.interpolation(self.laser_x_m) @ model.compliance).T
        nodes = model.nodes_x_m
        h = np.diff(nodes)[:, None]
        w0, r0, w1, r1 = clt[0:-2:2], clt[1:-2:2], clt[2::2], clt[3::2]
        # Hermite shape functions regrouped as a cubic in the local coordinate s per element:
        # G(a) = c0 + c1·s + c2·s² + c3·s³, coefficients shape (n_elements, 4, n_lasers)
        c2 = -3 * w0 - 2 * h * r0 + 3 * w1 - h * r1
        c3 = 2 * w0 + h * r0 - 2 * w1 + h * r1
        self._coef = np.stack([w0, h * r0, c2, c3], axis=1)  # (n_elements, 4, n_lasers)
        self._nodes = nodes
        self._inv_h = 1.0 / np.diff(nodes)
        self._weights: dict[tuple, np.ndarray] = {}
        self._coef_cols: dict[tuple, np.ndarray] = {}
        self._grid_cols: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}

    @property
    def nodes_m(self) -> np.ndarray:
        """Element edges, m, shape (n_elements + 1,)."""
        return self._nodes

    @property
    def inv_h_per_m(self) -> np.ndarray:
        """Inverse element lengths, 1/m, shape (n_elements,)."""
        return self._inv_h

    def coefficients(self, cols: np.ndarray) -> np.ndarray:
        """The cubics' coefficients of lasers ``cols``, contiguous, shape (n_elements, 4, len(cols))."""
        key = tuple(int(c) for c in cols)
        c = self._coef_cols.get(key)
        if c is None:
            c = self._coef_cols[key] = np.ascontiguousarray(self._coef[:, :, list(key)])
        return c

    def __call__(self, a_m: np.ndarray) -> np.ndarray:
        """G at load positions ``a_m`` (n,), shape (n, n_lasers), m/N."""
        return horner_rows(self._coef, self._nodes, self._inv_h, np.ascontiguousarray(a_m, dtype=float).reshape(-1))

    def with_slope(self, a_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """G and dG/da at ``a_m`` (n,), each shape (n, n_lasers), m/N and 1/N."""
        return green_and_slope_rows(self._coef, self._nodes, self._inv_h, np.ascontiguousarray(a_m, dtype=float))

    def grid_columns(self, grid: np.ndarray, cols: np.ndarray, with_offset: bool) -> tuple[np.ndarray, np.ndarray]:
        """G at the positions ``grid`` (k,) for lasers ``cols``, centred over them ``with_offset``
        (contiguous, (k, len(cols))), and Σ G² per position (k,); computed once per grid and lasers."""
        key = (grid.tobytes(), tuple(int(c) for c in cols), bool(with_offset))
        got = self._grid_cols.get(key)
        if got is None:
            g = self(grid)[:, cols]
            if with_offset:
                g = g - g.mean(axis=-1, keepdims=True)
            g = np.ascontiguousarray(g)
            got = self._grid_cols[key] = (g, _dot(g, g))
        return got

    def linear_weights(self, cols: np.ndarray, a_range_m: tuple[float, float]) -> np.ndarray:
        """Weights W (len(cols), 2) with [P, P·a] ≈ v[cols] @ W for v = P·G(x_L, a), any a.

        Least squares over a fine grid of positions: exact where the lasers sit on the springs
        (statics), otherwise a start a few mm off that one Gauss–Newton step refines.
        """
        key = (tuple(int(c) for c in cols), a_range_m)
        w = self._weights.get(key)
        if w is None:
            a = np.linspace(a_range_m[0], a_range_m[1], 201)
            g = self(a)[:, cols]
            w = np.linalg.lstsq(g, np.stack([np.ones_like(a), a], axis=1), rcond=None)[0]
            self._weights[key] = w
        return w


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.einsum("ml,ml->m", x, y)


def _gauss_newton(v, table, cols, a, p, with_offset, h, a_range, n_iter):
    """Gauss–Newton on (P, a[, β]) from a start; steps in a limited to ±h.

    The offset β is eliminated by centring (variable projection), so each step solves a 2×2
    system in closed form (compiled: :func:`~ocs_workbench.kernels.pointload.gauss_newton_rows`).
    Returns (a, P, |last step in a|, G at a to first order in the last step (centred with the
    offset; ``None`` when ``n_iter`` is 0)).
    """
    a, p, step, g = gauss_newton_rows(
        np.ascontiguousarray(v, dtype=float), table.coefficients(cols), table.nodes_m, table.inv_h_per_m,
        np.ascontiguousarray(a, dtype=float), np.ascontiguousarray(p, dtype=float), bool(with_offset),
        float(h), float(a_range[0]), float(a_range[1]), int(n_iter),
    )  # fmt: skip
    return a, p, step, (g if n_iter > 0 else None)


def _grid_start(v, table, cols, grid, with_offset):
    """Best position on ``grid`` (P eliminated) and its P, per row (compiled:
    :func:`~ocs_workbench.kernels.pointload.grid_start_rows`)."""
    g, gg = table.grid_columns(grid, cols, with_offset)
    return grid_start_rows(np.ascontiguousarray(v, dtype=float), g, gg, grid, bool(with_offset))


#: a row whose last Gauss–Newton step from the linear start still moved the position by more
#: than this (after two extra steps) has not converged; it is solved again from the grid
CONVERGED_M = 1e-7
#: below this linear-start force the misfit is so flat in a that a local minimum can catch the
#: start (review: 26–62 rows per 100 k at ≤ 1 N with noise and a 50–200 µm base-line error);
#: such rows (near contact loss, rare) start from the grid
LINEAR_START_MIN_N = 5.0


def fit_point_load(
    v_m: np.ndarray,
    table: GreenTable,
    *,
    with_offset: bool,
    a_range_m: tuple[float, float],
    n_grid: int = 41,
    n_iter: int = 3,
    min_lasers: int = 3,
    start: str = "grid",
) -> PointLoadFit:
    """Fit (P, a[, β]) to every row of ``v_m``.

    Parameters
    ----------
    v_m : ndarray, shape (n, n_lasers)
        Static-equivalent deflection (m, down); NaN marks an unusable laser in that sample.
    table : GreenTable
    with_offset : bool
        Also fit a common heave offset β (frame not measured).
    a_range_m : (float, float)
        Interval searched for the contact point, m.
    min_lasers : int
        Samples with fewer valid lasers are not solved.
    start : {"grid", "linear"}
        Where Gauss–Newton starts: the best of ``n_grid`` positions, or the statics-like linear
        estimate ``[P, P·a] = v @ W`` (:meth:`GreenTable.linear_weights`; spring bases known, so
        not with an offset). Rows the linear start gives less than :data:`LINEAR_START_MIN_N`, or
        whose iteration has not converged to :data:`CONVERGED_M`, are solved again from the grid.
    """
    if start not in ("grid", "linear"):
        raise ValueError(f"start must be 'grid' or 'linear', got {start!r}")
    if start == "linear" and with_offset:
        raise ValueError("the linear start needs the spring bases (with_offset=False)")
    if start == "linear" and n_iter < 1:
        raise ValueError(f"the linear start needs n_iter >= 1 (its convergence is checked), got {n_iter}")
    a_range_m = (float(a_range_m[0]), float(a_range_m[1]))
    n = v_m.shape[0]
    force = np.full(n, np.nan)
    pos = np.full(n, np.nan)
    off = np.zeros(n)
    res = np.full(n, np.nan)
    codes, counts = finite_codes(v_m)  # the valid lasers' pattern and count per row, one pass
    grid = np.linspace(a_range_m[0], a_range_m[1], n_grid)
    for lo in range(0, n, FIT_CHUNK_ROWS):  # rows are independent; chunks keep temporaries in cache
        hi = min(lo + FIT_CHUNK_ROWS, n)
        for cols, rows in code_groups(codes[lo:hi], v_m.shape[1], min_lasers):
            v = v_m[lo:hi] if rows is None else v_m[lo:hi][np.ix_(rows, cols)]
            where = slice(lo, hi) if rows is None else rows + lo
            force[where], pos[where], off[where], res[where] = _fit_group(
                v, table, cols, grid, with_offset, a_range_m, n_iter, start
            )
    counts = np.where(np.isfinite(force), counts, 0)
    return PointLoadFit(force, pos, off, res, counts)


#: Rows solved at once, so temporaries stay in cache: measured 1.6x the speed of whole 2^17-row
#: blocks; 8192 rather than 16384 for the grid's (rows, 41) arrays (free frame: 12 % faster).
FIT_CHUNK_ROWS = 8192


def _fit_group(v, table, cols, grid, with_offset, a_range_m, n_iter, start):
    """(P, a, β, residual RMS) for rows ``v`` (m, len(cols)) that share their valid lasers."""
    h = grid[1] - grid[0]
    g = None
    if start == "linear":
        pm = v @ table.linear_weights(cols, a_range_m)
        p = np.maximum(pm[:, 0], 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            a = np.clip(np.where(p > 0, pm[:, 1] / p, 0.0), a_range_m[0], a_range_m[1])
        a, p, step, g = _gauss_newton(v, table, cols, a, p, with_offset, h, a_range_m, n_iter)
        more = np.flatnonzero(step > CONVERGED_M)  # a few rows (small P, noise) need more steps
        if more.size:
            a[more], p[more], step[more], g[more] = _gauss_newton(
                v[more], table, cols, a[more], p[more], with_offset, h, a_range_m, 2
            )
        redo = np.flatnonzero((step > CONVERGED_M) | ~(pm[:, 0] > LINEAR_START_MIN_N))
        if redo.size:
            a2, p2 = _grid_start(v[redo], table, cols, grid, with_offset)
            a[redo], p[redo], _, _ = _gauss_newton(v[redo], table, cols, a2, p2, with_offset, h, a_range_m, n_iter)
            g[redo] = table(a[redo])[:, cols]  # exact: their last step may be large
    else:
        a, p = _grid_start(v, table, cols, grid, with_offset)
        a, p, _, _ = _gauss_newton(v, table, cols, a, p, with_offset, h, a_range_m, n_iter)
    v = np.ascontiguousarray(v, dtype=float)
    if g is None or with_offset:  # the offset needs the uncentred G: evaluated exactly, per row in the pass
        a = np.ascontiguousarray(a, dtype=float)
        coef = table.coefficients(cols)
        p1, off, res = final_fit_at(v, coef, table.nodes_m, table.inv_h_per_m, a, bool(with_offset))
    else:
        p1, off, res = final_fit_rows(v, np.ascontiguousarray(g), bool(with_offset))
    return p1, a, off, res


def fit_point_load_reference(
    v_m: np.ndarray, model: StripModel, laser_x_m: Sequence[float], *, with_offset: bool, a_range_m: tuple[float, float]
) -> PointLoadFit:
    """Slow twin of :func:`fit_point_load`: bounded scalar minimisation per sample, exact G."""
    x = np.asarray(laser_x_m, dtype=float)
    n = len(v_m)
    out = [np.full(n, np.nan), np.full(n, np.nan), np.zeros(n), np.full(n, np.nan)]
    counts = np.zeros(n, dtype=int)
    for i in range(n):
        ok = np.isfinite(v_m[i])
        if ok.sum() < 3:
            continue
        v = v_m[i, ok]

        def solve(a: float, v: np.ndarray = v, ok: np.ndarray = ok) -> tuple[float, float, float]:
            g = model.flexibility(x[ok], [a])[:, 0]
            basis = np.stack([g, np.ones_like(g)], axis=1) if with_offset else g[:, None]
            coef, *_ = np.linalg.lstsq(basis, v, rcond=None)
            if coef[0] < 0:  # the wire only pushes: the best P >= 0 is then P = 0
                coef = np.array([0.0, v.mean()]) if with_offset else np.array([0.0])
            r = v - basis @ coef
            return float(r @ r), float(coef[0]), float(coef[1]) if with_offset else 0.0

        best = min(np.linspace(*a_range_m, 161), key=lambda a: solve(a)[0])
        step = (a_range_m[1] - a_range_m[0]) / 160
        lo, hi = max(a_range_m[0], best - step), min(a_range_m[1], best + step)
        import scipy.optimize  # here: a rare refinement, not worth its import at every start

        opt = scipy.optimize.minimize_scalar(
            lambda a: solve(a)[0], bounds=(lo, hi), method="bounded", options={"xatol": 1e-9}
        )
        r2, p, b = solve(opt.x)
        out[0][i], out[1][i], out[2][i], out[3][i] = p, opt.x, b, np.sqrt(r2 / ok.sum())
        counts[i] = ok.sum()
    return PointLoadFit(*out, counts)
