"""The fit path's kernels (LAPACK-order small solves, the load-and-line Gauss–Newton) against the
numpy formulation they replace, bit for bit, on dirty data (noise, outliers, small loads, contact
points at the strip's ends)."""

from __future__ import annotations

import numpy as np
import pytest
from fit_reference import grid_pick_loop

from ocs_workbench.estimate.pointload import GreenTable
from ocs_workbench.kernels.linsolve import solve_rows
from ocs_workbench.kernels.roll import load_and_line_rows
from ocs_workbench.model.response import build_model


def reference_load_and_line(table, v, p, a, b0, b1, x, a_range_m, ridge=1e-9, n_iter=3):
    """The numpy formulation: Jacobian [G, P·∂G/∂a, 1, x], column-scaled normal equations with a
    ridge, LAPACK's solve; P ≥ 0, the step in a within ±5 cm, a within the range."""
    for _ in range(n_iter):
        g, dg = table.with_slope(a)
        jac = np.stack([g, p[:, None] * dg, np.ones_like(g), np.ones_like(g) * x[None, :]], axis=-1)
        r = v - p[:, None] * g - b0[:, None] - b1[:, None] * x[None, :]
        jtj = np.einsum("mlk,mlj->mkj", jac, jac)
        rhs = np.einsum("mlk,ml->mk", jac, r)
        d = np.sqrt(np.maximum(np.einsum("mkk->mk", jtj), 1e-300))
        s = jtj / (d[:, :, None] * d[:, None, :]) + ridge * np.eye(4)
        step = np.linalg.solve(s, (rhs / d)[..., None])[..., 0] / d
        p = np.maximum(p + step[:, 0], 0.0)
        a = np.clip(a + np.clip(step[:, 1], -0.05, 0.05), a_range_m[0], a_range_m[1])
        b0, b1 = b0 + step[:, 2], b1 + step[:, 3]
    return p, a, b0, b1


def _dirty_rows(cfg, m, seed):
    table = GreenTable(build_model(cfg), cfg.sensors.laser_x_m)
    x = table.laser_x_m
    rng = np.random.default_rng(seed)
    a = rng.uniform(-0.6, 0.6, m)  # past the outer lasers too (the roll is not identifiable there)
    p = np.where(rng.random(m) < 0.1, rng.uniform(0.0, 2.0, m), rng.uniform(20.0, 250.0, m))
    v = p[:, None] * table(a) + rng.normal(0, 2e-4, (m, 1)) + rng.normal(0, 3e-4, (m, 1)) * x[None, :]
    v += rng.normal(0, 5e-6, v.shape)
    spikes = rng.random(v.shape) < 0.01
    v[spikes] += rng.normal(0, 2e-3, spikes.sum())  # outliers
    p_start = np.maximum(p + rng.normal(0, 10.0, m), 0.0)
    a_start = np.clip(a + rng.normal(0, 0.02, m), -0.6, 0.6)
    return table, x, v, p_start, a_start


def lapack_order_here() -> bool:
    """Whether ``np.linalg.solve`` sums in the order :mod:`ocs_workbench.kernels.linsolve` follows
    (OpenBLAS ``gesv`` with its Haswell kernels, as on the machine the kernels were written on):
    then the compiled solves equal numpy's bit for bit. Other OpenBLAS kernel sets (e.g.
    ``OPENBLAS_CORETYPE=Zen``) order their sums differently; the two then agree to rounding."""
    rng = np.random.default_rng(0)
    mat = rng.normal(size=(500, 4, 4)) + 4 * np.eye(4)
    rhs = rng.normal(size=(500, 4))
    return bool(np.array_equal(solve_rows(mat, rhs), np.linalg.solve(mat, rhs[..., None])[..., 0]))


def test_load_and_line_equals_numpy(default_config):
    """Bit for bit where numpy's LAPACK sums in the kernels' order; to 1e-5 relative elsewhere
    (three Gauss–Newton steps amplify the solves' rounding: 6e-7 of the forces and 2e-9 m of the
    positions measured with ``OPENBLAS_CORETYPE=Zen``)."""
    table, x, v, p, a = _dirty_rows(default_config, 3000, 7)
    zero = np.zeros(len(p))
    ref = reference_load_and_line(table, v, p, a, zero, zero.copy(), x, (-0.6, 0.6))
    got = load_and_line_rows(v, table.coefficients(np.arange(len(x))), table.nodes_m, table.inv_h_per_m,
                             p, a, zero, zero.copy(), x, 1e-9, -0.6, 0.6, 3)  # fmt: skip
    exact = lapack_order_here()
    for r, k, atol in zip(ref, got, (1e-6, 1e-8, 1e-8, 1e-8), strict=True):  # N, m, m, m/m (10 nm)
        if exact:
            np.testing.assert_array_equal(k, r)
        else:
            np.testing.assert_allclose(k, r, rtol=1e-5, atol=atol)


def test_small_solve_equals_lapack():
    """Scaled normal systems (near-singular ones too, the ridge keeping them regular) and general
    ones: the compiled solve's backward error is at rounding level, and it equals
    ``np.linalg.solve`` to 1e-10 relative on the well-conditioned general systems and bit for bit
    (99.9 % of rows) where numpy's LAPACK sums in the kernels' order (:func:`lapack_order_here`).
    The near-singular ones differ by up to 1.3e-5 relative between OpenBLAS kernel sets: that is
    their conditioning, not an error of either solve."""
    rng = np.random.default_rng(3)
    m = 5000
    j = rng.normal(size=(m, 5, 4)) * np.array([1.0, 1e-3, 1.0, 0.2])
    j[: m // 10, :, 3] = j[: m // 10, :, 2] * 0.3 + 1e-7 * j[: m // 10, :, 3]  # nearly dependent columns
    s = np.einsum("mlk,mlj->mkj", j, j)
    d = np.sqrt(np.einsum("mkk->mk", s))
    s = s / (d[:, :, None] * d[:, None, :]) + 1e-9 * np.eye(4)
    b = rng.normal(size=(m, 4))
    general = rng.normal(size=(m, 3, 3))
    for mat, rhs in ((s, b), (general, b[:, :3])):
        ref = np.linalg.solve(mat, rhs[..., None])[..., 0]
        got = solve_rows(np.ascontiguousarray(mat), np.ascontiguousarray(rhs))
        backward = np.abs(np.einsum("mkj,mj->mk", mat, got) - rhs).max(axis=1)
        scale = np.einsum("mkj,mj->mk", np.abs(mat), np.abs(got)).max(axis=1) + np.abs(rhs).max(axis=1)
        assert np.max(backward / scale) < 1e-13
        if mat.shape[-1] == 3:
            np.testing.assert_allclose(got, ref, rtol=1e-10, atol=0)
        if lapack_order_here():
            assert np.mean(got == ref) > 0.999, np.mean(got == ref)


def test_abs_max_second_difference_equals_numpy():
    """The strip acceleration's largest |·| per row: against the (n, L) differences, masked, with
    NaN readings, excluded samples and rows with nothing left."""
    from ocs_workbench.estimate.filters import second_difference
    from ocs_workbench.kernels.tables import abs_max_second_difference

    rng = np.random.default_rng(11)
    n, n_l = 4001, 5
    y = np.cumsum(rng.normal(0, 1e-5, (n, n_l)), axis=0)
    y[rng.random(y.shape) < 0.005] = np.nan
    excluded = rng.random(y.shape) < 0.2
    excluded[100:120] = True  # rows with no laser left
    accel = second_difference(y, 5000.0)
    accel[excluded] = np.nan
    ref = np.where(np.isfinite(accel), np.abs(accel), -1.0).max(axis=1)
    ref[ref < 0] = np.nan
    got = abs_max_second_difference(np.ascontiguousarray(y.T), 5000.0**2, excluded)
    np.testing.assert_array_equal(got, ref)


def test_line_minus_and_free_line_at_equal_numpy():
    """The relative deflection from a line, and the free frame's line on some rows only: against
    the numpy expressions they replace (NaN lines and heights, unsolved rows)."""
    from ocs_workbench.estimate.frames import free_line, free_line_at
    from ocs_workbench.estimate.pointload import PointLoadFit
    from ocs_workbench.kernels.frame import line_minus

    rng = np.random.default_rng(5)
    n = 3000
    x = np.array([-0.4, -0.2, 0.0, 0.2, 0.4])
    line = rng.normal(0, 1e-3, (n, 2))
    line[rng.random(n) < 0.02] = np.nan
    y = rng.normal(1.2, 1e-3, (n, 5))
    y[rng.random(y.shape) < 0.02] = np.nan
    np.testing.assert_array_equal(line_minus(line, x, y), line[:, :1] + line[:, 1:] * x[None, :] - y)
    force = rng.uniform(0, 200, n)
    rows = rng.random(n) < 0.1
    slope = rng.normal(0, 1e-3, n)
    for unsolved in (0.0, 0.3, 1.0):
        f = np.where(rng.random(n) < unsolved, np.nan, force)
        fit = PointLoadFit(f, f, rng.normal(0, 1e-3, n), f, np.zeros(n, dtype=int))
        np.testing.assert_array_equal(free_line_at(fit, slope, rows), free_line(fit, slope)[rows])


def test_two_load_grid_pick_equals_numpy(default_config):
    """The two-load grid search: the compiled pick, numpy's on the rows it leaves unsure, equals
    numpy's pick on every row (two loads, one load, no load (all ties), pulled-down readings,
    noise, with and without the heave offset); and few rows are left unsure."""
    from ocs_workbench.estimate import twoload
    from ocs_workbench.kernels.twoload import two_load_grid_rows

    table = GreenTable(build_model(default_config), default_config.sensors.laser_x_m)
    rng = np.random.default_rng(13)
    m = 3000
    a1, a2 = rng.uniform(-0.6, 0.0, m), rng.uniform(0.0, 0.6, m)
    p1, p2 = rng.uniform(0, 120, (m, 1)), np.where(rng.random((m, 1)) < 0.3, 0.0, rng.uniform(0, 80, (m, 1)))
    v = p1 * table(a1) + p2 * table(a2) + rng.normal(0, 5e-6, (m, 5)) + rng.normal(0, 1e-3, (m, 1))
    v[:30] = 0.0  # every pair fits: ties
    v[30:60] *= -1.0  # no pair with both forces >= 0
    grid, gi, gj = twoload._grid_pairs((-0.6, 0.6), 21)
    g = table(grid)
    for with_offset in (False, True):
        ref_k, ref_found = grid_pick_loop(v, g, gi, gj, with_offset)
        k, found, unsure = two_load_grid_rows(v, np.ascontiguousarray(g), gi.astype(np.int64), gj.astype(np.int64),
                                              with_offset, 1e-12)  # fmt: skip
        np.testing.assert_array_equal(k[~unsure], ref_k[~unsure])
        np.testing.assert_array_equal(found[~unsure], ref_found[~unsure])
        sub_k, sub_found = grid_pick_loop(v[unsure], g, gi, gj, with_offset)  # numpy on those rows alone
        np.testing.assert_array_equal(sub_k, ref_k[unsure])
        np.testing.assert_array_equal(sub_found, ref_found[unsure])
        assert unsure[:30].all()  # exact ties are left to numpy
        assert unsure[60:].mean() < 0.15, unsure[60:].mean()  # (one-load rows: a force near 0)


@pytest.mark.parametrize("batch", [1, 700, 1 << 15])
def test_two_load_grid_pick_batched_equals_pair_by_pair(default_config, monkeypatch, batch):
    """The grid pick of the unsure rows (all pairs' forces from stacked arrays, in batches of
    pairs) equals the pair-by-pair numpy loop bit for bit: the pick, and every pair's forces and
    residual, on dirty rows (two loads, one, none, ties, readings pulled down, noise, a heave)."""
    from ocs_workbench.estimate import twoload

    monkeypatch.setattr(twoload, "PICK_BATCH_ROWS", batch)
    table = GreenTable(build_model(default_config), default_config.sensors.laser_x_m)
    rng = np.random.default_rng(29)
    m = 400
    a1, a2 = rng.uniform(-0.6, 0.0, m), rng.uniform(0.0, 0.6, m)
    p1, p2 = rng.uniform(0, 120, (m, 1)), np.where(rng.random((m, 1)) < 0.3, 0.0, rng.uniform(0, 80, (m, 1)))
    v = p1 * table(a1) + p2 * table(a2) + rng.normal(0, 5e-6, (m, 5)) + rng.normal(0, 1e-3, (m, 1))
    v[:20] = 0.0
    v[20:40] *= -1.0
    v[40:60] = v[40]  # repeated rows: the same pick
    v[60:80] += rng.standard_cauchy((20, 5)) * 1e-5  # spikes
    grid, gi, gj = twoload._grid_pairs((-0.6, 0.6), 21)
    g = table(grid)
    for with_offset in (False, True):
        for rows in (slice(None), slice(0, 1), slice(37, 39)):
            k, found = twoload._grid_pick(v[rows], g, gi, gj, with_offset)
            ref_k, ref_found = grid_pick_loop(v[rows], g, gi, gj, with_offset)
            np.testing.assert_array_equal(k, ref_k)
            np.testing.assert_array_equal(found, ref_found)
        n_p = len(gi)  # every pair's forces and residual, stacked as the pick stacks them
        vb = np.broadcast_to(v, (n_p, m, 5)).reshape(-1, 5)
        stacked = twoload.forces_at(vb, np.repeat(g[gi], m, axis=0), np.repeat(g[gj], m, axis=0), with_offset)
        for k in range(0, n_p, 17):
            one = twoload.forces_at(
                v, np.broadcast_to(g[gi[k]], v.shape), np.broadcast_to(g[gj[k]], v.shape), with_offset
            )
            for x, y in zip(stacked, one, strict=True):
                np.testing.assert_array_equal(x[k * m : (k + 1) * m], y)


def test_cache_directory_follows_every_kernel_source(tmp_path):
    """numba checks a cached kernel against its own file only: an edit of a kernel that others
    call (``linsolve`` in ``roll``) must start a fresh cache directory, and the stale one goes."""
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    pkg = tmp_path / "pkg"
    shutil.copytree(Path(__file__).resolve().parents[1] / "ocs_workbench", pkg / "ocs_workbench",
                    ignore=shutil.ignore_patterns("__pycache__"))  # fmt: skip
    env = {k: v for k, v in __import__("os").environ.items() if k != "NUMBA_CACHE_DIR"}
    init = pkg / "ocs_workbench" / "kernels" / "__init__.py"  # by path: not the checkout's (the cwd)
    code = (
        f"import importlib.util, os; s = importlib.util.spec_from_file_location('k', {str(init)!r}); "
        "s.loader.exec_module(importlib.util.module_from_spec(s)); print(os.environ['NUMBA_CACHE_DIR'])"
    )

    def cache() -> Path:
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
        return Path(out.stdout.strip())

    first = cache()
    assert first.is_dir() and first.parent == pkg / "ocs_workbench" / "kernels" / "__pycache__" / "numba"
    assert cache() == first  # the same sources: the same cache
    with open(pkg / "ocs_workbench" / "kernels" / "linsolve.py", "a", encoding="utf-8") as f:
        f.write("\n# an edit of a called kernel\n")
    second = cache()
    assert second != first and second.is_dir() and not first.exists()


def test_free_rows_on_their_own_equal_the_scattered_ones():
    """The fallback's free rows handled on their own (their line, the merge into the measured
    fit) equal the same on the whole run's arrays (odd row counts, none/some/all rows unsolved,
    all rows free)."""
    from ocs_workbench.estimate.fallback import merge_fits, merged, scattered
    from ocs_workbench.estimate.frames import free_line_at, free_line_rows
    from ocs_workbench.estimate.pointload import PointLoadFit

    rng = np.random.default_rng(6)
    for n, share in ((2999, 0.1), (501, 1.0), (7, 0.5)):
        rows = rng.random(n) < share
        idx = np.flatnonzero(rows)
        k = len(idx)
        slope = rng.normal(0, 1e-3, k)
        full_slope = np.zeros(n)
        full_slope[idx] = slope
        for unsolved in (0.0, 0.3, 1.0):
            f = np.where(rng.random(k) < unsolved, np.nan, rng.uniform(0, 200, k))
            fit = PointLoadFit(f, f + 1, rng.normal(0, 1e-3, k), f * 2, rng.integers(0, 6, k))
            np.testing.assert_array_equal(
                free_line_rows(fit, slope, idx, n), free_line_at(scattered(fit, rows), full_slope, rows)
            )
            g = rng.normal(0, 1, n)
            other = PointLoadFit(g, g, g, g, rng.integers(0, 6, n))
            want, got = merge_fits(other, scattered(fit, rows), rows), merged(other, fit, idx)
            for a, b in zip(want.__dict__.values(), got.__dict__.values(), strict=True):
                assert a.dtype == b.dtype
                np.testing.assert_array_equal(a, b)


def test_row_reductions_equal_numpy():
    """The per-row reductions against numpy's (NaN, ±inf, odd row counts, 1 to 8 columns, any
    layout, no rows)."""
    from ocs_workbench.kernels.rowmask import all_finite_rows, any_rows

    rng = np.random.default_rng(9)
    for n, m in ((1001, 5), (7, 1), (333, 8), (0, 3)):
        x = rng.normal(size=(n, m))
        x[rng.random(x.shape) < 0.05] = np.nan
        x[rng.random(x.shape) < 0.01] = np.inf
        x[rng.random(x.shape) < 0.01] = -np.inf
        for a in (x, np.asfortranarray(x), x[::2]):
            np.testing.assert_array_equal(all_finite_rows(a), np.isfinite(a).all(axis=1))
            mask = np.isnan(a)
            np.testing.assert_array_equal(any_rows(mask), mask.any(axis=1))
