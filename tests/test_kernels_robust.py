"""The self-checks' kernels (ocs_workbench.kernels.robust) against the numpy formulation they
replace, on data with NaN, empty chunks and rows without load."""

from __future__ import annotations

import numpy as np
import pytest

from ocs_workbench.estimate.pointload import GreenTable, PointLoadFit
from ocs_workbench.estimate.selfcheck import laser_noise
from ocs_workbench.kernels.robust import (
    chunk_nanmedian,
    leverage_at,
    leverage_rows,
    median_and_mad,
    median_finite,
    median_in_place,
    running_median_nearest,
)
from ocs_workbench.model.response import build_model


def reference_leverage(g, dg, p, with_offset):
    cols = [g, p[:, None] * dg] + ([np.ones_like(g)] if with_offset else [])
    jac = np.stack(cols, axis=2)  # (n, L, k)
    norm = np.sqrt((jac**2).sum(axis=1, keepdims=True))
    jac = jac / np.where(norm > 0, norm, 1.0)
    jtj = np.matmul(jac.transpose(0, 2, 1), jac)
    jtj += 1e-9 * np.eye(jac.shape[2])
    return (np.matmul(jac, np.linalg.inv(jtj)) * jac).sum(axis=2)


def reference_chunk_median(x):
    empty = ~np.isfinite(x).any(axis=1)
    filled = np.where(empty[:, None, :], 0.0, x)
    with np.errstate(invalid="ignore"):
        out = np.nanmedian(filled, axis=1)
    out[empty] = np.nan
    return out


def reference_noise(residual_m, use):
    out = np.full(residual_m.shape[1], np.nan)
    for j in range(residual_m.shape[1]):
        col = np.where(use, residual_m[:, j], np.nan)
        d = np.diff(col)
        d, col = d[np.isfinite(d)], col[np.isfinite(col)]
        if d.size >= 64:
            white = 1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0)
            typical = 1.4826 * np.median(np.abs(col - np.median(col)))
            out[j] = max(white, typical)
    return out


@pytest.mark.parametrize("with_offset", [False, True])
def test_leverage_equals_numpy(default_config, with_offset):
    model = build_model(default_config)
    table = GreenTable(model, default_config.sensors.laser_x_m)
    rng = np.random.default_rng(4)
    half = default_config.slider.length_m / 2
    a = rng.uniform(-half, half, 5000)
    g, dg = table.with_slope(a)
    p = rng.uniform(0, 200, len(a))
    p[::7] = 0.0  # rows without load: the slope column vanishes
    got = leverage_rows(g, dg, p, with_offset, 1e-9)
    np.testing.assert_allclose(got, reference_leverage(g, dg, p, with_offset), rtol=1e-9, atol=1e-12)
    assert np.allclose(got.sum(axis=1)[1::7], 3 if with_offset else 2)  # trace = the unknowns
    from selfcheck_reference import leverage_generic

    np.testing.assert_array_equal(got, leverage_generic(g, dg, p, with_offset, 1e-9))  # bit for bit


@pytest.mark.parametrize("with_offset", [False, True])
@pytest.mark.parametrize("laser_x", [None, (-0.5, -0.1, 0.3), (-0.48, -0.35, -0.2, 0.0, 0.1, 0.25, 0.4, 0.47)])
def test_leverage_at_equals_leverage_rows(default_config, with_offset, laser_x):
    """The fused leverage (G and dG/da per row inside the pass) equals the leverage on the whole
    run's G and dG/da, as the self-check computed it, bit for bit: positions NaN, infinite and
    beyond the strip, forces NaN, infinite and 0, odd row counts, any number of lasers."""
    from ocs_workbench.estimate.selfcheck import leverage

    model = build_model(default_config)
    table = GreenTable(model, default_config.sensors.laser_x_m if laser_x is None else laser_x)
    rng = np.random.default_rng(7)
    n = 4001
    a = rng.uniform(-1.0, 1.0, n)
    a[rng.random(n) < 0.03] = np.nan
    a[5], a[6] = np.inf, -np.inf
    p = rng.uniform(0, 200, n)
    p[rng.random(n) < 0.03] = np.nan
    p[::11] = 0.0
    p[7], p[8] = np.inf, -np.inf
    g, dg = table.with_slope(np.where(np.isfinite(a), a, 0.0))
    want = leverage_rows(g, dg, np.nan_to_num(p), with_offset, 1e-9)
    coef = table.coefficients(np.arange(len(table.laser_x_m)))
    got = leverage_at(coef, table.nodes_m, table.inv_h_per_m, a, p, with_offset, 1e-9)
    np.testing.assert_array_equal(got, want)
    fit = PointLoadFit(p, a, np.zeros(n), np.zeros(n), np.full(n, 3))
    np.testing.assert_array_equal(leverage(fit, table, with_offset), want)


def test_chunk_median_equals_numpy():
    rng = np.random.default_rng(5)
    x = np.round(rng.normal(0, 1, (40, 25, 4)), 1)
    x[rng.random(x.shape) < 0.3] = np.nan
    x[3, :, 1] = np.nan  # an empty chunk
    x[4, :-1, 2] = np.nan  # one value
    np.testing.assert_array_equal(chunk_nanmedian(x), reference_chunk_median(x))


def test_robust_noise_equals_numpy():
    rng = np.random.default_rng(6)
    r = rng.normal(0, 1e-5, (20000, 5)) + 1e-5 * np.sin(np.arange(20000) / 300)[:, None]
    r[rng.random(r.shape) < 0.05] = np.nan
    use = rng.random(20000) < 0.8
    r[:, 4] = np.nan
    r[:50, 3] = 0.0
    got, ref = laser_noise(r, use), reference_noise(r, use)
    np.testing.assert_array_equal(laser_noise(np.asfortranarray(r), use), got)  # any layout
    np.testing.assert_array_equal(np.isnan(got), np.isnan(ref))
    np.testing.assert_allclose(got, ref, rtol=1e-12)


@pytest.mark.parametrize("size", [1, 2, 3, 4, 7, 11, 12, 41])
def test_running_median_equals_scipy_median_filter(size):
    import scipy.ndimage

    rng = np.random.default_rng(size)
    for n in (1, 3, size + 1, 500):
        x = np.round(rng.normal(0, 1, n), 1)  # ties
        ref = scipy.ndimage.median_filter(x, size=size, mode="nearest")
        np.testing.assert_array_equal(running_median_nearest(x, size), ref)


@pytest.mark.parametrize("n", [1, 2, 3, 10, 11, 4096, 100001, 100000])
def test_median_finite_equals_numpy(n):
    """Exactly numpy's median (value and type), odd and even counts, ties, sorted and drifting data."""
    rng = np.random.default_rng(n)
    for x in (rng.standard_normal(n) * 1e-6, np.round(rng.standard_normal(n), 1), np.sort(rng.standard_normal(n)),
              np.cumsum(rng.standard_normal(n)), np.full(n, 3.0)):  # fmt: skip
        got = median_finite(x)
        assert got == float(np.median(x))
        assert isinstance(got, float)
    assert np.isnan(median_finite(np.empty(0)))


@pytest.mark.parametrize("n", [1, 2, 3, 64, 4096, 100001, 100000])
def test_median_and_mad_equal_numpy(n):
    """The median and the MAD on one array partitioned in place: exactly numpy's."""
    rng = np.random.default_rng(n + 1)
    for x in (rng.standard_normal(n) * 1e-6, np.round(rng.standard_normal(n), 1), np.cumsum(rng.standard_normal(n))):
        med = float(np.median(x))
        expected = (med, float(np.median(np.abs(x - med))))
        assert median_and_mad(x) == expected
        y = x.copy()
        assert median_and_mad(y, overwrite=True) == expected
        y = x.copy()
        assert median_in_place(y) == med
    assert all(np.isnan(median_and_mad(np.empty(0))))


def test_line_normal_equations_equal_numpy(default_config):
    """The frame-line fit's scaled normal equations: the compiled rows against the einsum
    formulation they replace (Jacobian [G, P·∂G/∂a, 1, x], column scaling, ridge), and the step."""
    from ocs_workbench.kernels.roll import line_normal_rows

    model = build_model(default_config)
    table = GreenTable(model, default_config.sensors.laser_x_m)
    x = table.laser_x_m
    rng = np.random.default_rng(4)
    m = 2000
    a, p = rng.uniform(-0.3, 0.3, m), rng.uniform(20.0, 250.0, m)
    c0, c1 = rng.normal(0, 1e-4, m), rng.normal(0, 1e-4, m)
    g, dg = table.with_slope(a)
    v = p[:, None] * g + 2e-4 + 1e-4 * x[None, :] + rng.normal(0, 5e-6, g.shape)
    jac = np.stack([g, p[:, None] * dg, np.ones_like(g), np.ones_like(g) * x[None, :]], axis=-1)
    jtj = np.einsum("mlk,mlj->mkj", jac, jac)
    r = v - p[:, None] * g - c0[:, None] - c1[:, None] * x[None, :]
    rhs = np.einsum("mlk,ml->mk", jac, r)
    d = np.sqrt(np.maximum(np.einsum("mkk->mk", jtj), 1e-300))
    s_ref = jtj / (d[:, :, None] * d[:, None, :]) + 1e-9 * np.eye(4)
    step_ref = np.linalg.solve(s_ref, (rhs / d)[..., None])[..., 0] / d
    s, b, d_k = line_normal_rows(v, g, dg, p, c0, c1, x, 1e-9)
    np.testing.assert_allclose(s, s_ref, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(d_k, d, rtol=1e-14)
    step = np.linalg.solve(s, b[..., None])[..., 0] / d_k
    for k in range(4):  # each unknown to 1e-9 of its own scale
        np.testing.assert_allclose(step[:, k], step_ref[:, k], rtol=1e-9, atol=1e-9 * np.abs(step_ref[:, k]).max())


def test_column_mad_and_white_noise_equal_numpy():
    """The roll's and the two-contact check's noise from the exact medians equal numpy's
    nanmedian/median formulation (odd and even row counts, ties, 1 to 8 lasers)."""
    import math

    from ocs_workbench.estimate.twocontact import white_noise_m

    rng = np.random.default_rng(10)
    for n, m in ((600, 5), (1001, 1), (4000, 8), (777, 3)):
        d2 = np.round(rng.normal(0, 1e-6, (n, m)), 9)
        want = np.nanmedian(np.abs(d2 - np.nanmedian(d2, axis=0)), axis=0)
        np.testing.assert_array_equal([median_and_mad(d2[:, j])[1] for j in range(m)], want)
        v = rng.normal(0, 1e-3, (n, m))
        v[rng.random(v.shape) < 0.05] = np.nan
        d = v[2:] - 2 * v[1:-1] + v[:-2]
        sig = [1.4826 * np.median(np.abs(c[np.isfinite(c)])) / math.sqrt(6.0) for c in d.T]
        assert white_noise_m(v) == float(np.sqrt(np.mean(np.square(sig))))


@pytest.mark.parametrize("with_offset", [False, True])
def test_leverage_equals_generic_on_dirty_rows(with_offset):
    """The leverage kernel (2×2 inverse unrolled, 3×3 generic) equals the generic formulation bit
    for bit on rows with NaN, infinite, zero and huge or tiny G, dG/da and P (pivoting both ways)."""
    from selfcheck_reference import leverage_generic

    rng = np.random.default_rng(11)
    for n, n_l in ((2001, 5), (31, 3), (501, 8)):
        g = rng.normal(0, 1, (n, n_l)) * 10.0 ** rng.integers(-8, 3, (n, 1))
        dg = rng.normal(0, 1, (n, n_l)) * 10.0 ** rng.integers(-8, 3, (n, 1))
        g[::13] = 0.0
        dg[::17] = g[::17] * 3.0  # collinear columns: a singular normal matrix but for the ridge
        g[rng.random(g.shape) < 0.01] = np.nan
        dg[rng.random(dg.shape) < 0.01] = np.inf
        p = rng.uniform(0, 200, n)
        p[::7] = 0.0
        p[rng.random(n) < 0.01] = np.nan
        got = leverage_rows(g, dg, p, with_offset, 1e-9)
        np.testing.assert_array_equal(got, leverage_generic(g, dg, p, with_offset, 1e-9))
