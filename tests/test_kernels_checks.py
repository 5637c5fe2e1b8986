"""The self-checks' kernels (ocs_workbench.kernels.checks) against the numpy formulation they
replace (tests/selfcheck_reference.py), on dirty data: NaN, rows not used, ties, offset steps,
stuck and frozen stretches, a coarsely quantised laser."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.ndimage
import selfcheck_reference as ref

from ocs_workbench.estimate.frozen import frozen_mask
from ocs_workbench.estimate.preprocess import dilate
from ocs_workbench.estimate.selfcheck import laser_offsets, misfit_ratio, plausibility_error, stuck_mask
from ocs_workbench.kernels.checks import (
    median_of,
    nan_running_median,
    pairwise_sum,
    running_median_finite,
    select_kth,
)
from ocs_workbench.kernels.faults import second_differences
from ocs_workbench.kernels.robust import median_finite

FS = 5000.0


def _residuals(n: int, n_l: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residuals (n, L) with noise, a slow model error, NaN, rows without load, an offset step on
    laser 1 and a drift on the last laser; a leverage (n, L) and the rows used (n,)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    r = rng.normal(0, 3e-6, (n, n_l)) + 2e-6 * np.sin(2 * np.pi * 0.7 * t)[:, None]
    r[n // 3 : 2 * n // 3, 1] += 0.4e-3
    r[n // 2 :, n_l - 1] += np.linspace(0, 0.3e-3, n - n // 2)
    r[rng.random(r.shape) < 0.05] = np.nan
    r[1000:1400, :] = np.nan  # a dropout on every laser
    r[5000:5300, 2] = np.round(r[5000:5300, 2], 7)  # ties
    lev = rng.uniform(0.1, 0.99, (n, n_l))
    lev[::17, 0] = 1.2  # past the clip
    use = rng.random(n) < 0.9
    use[20000:21000] = False
    return r, lev, use


@pytest.mark.parametrize("n", [0, 1, 7, 8, 9, 25, 100, 128, 129, 150, 1000, 4097, 100003])
def test_pairwise_sum_equals_numpy_reduce(n):
    rng = np.random.default_rng(n)
    x = rng.standard_normal(n) * 10.0 ** rng.uniform(-6, 6, n)
    assert pairwise_sum(x, 0, n) == np.add.reduce(x)
    if n > 5:
        assert pairwise_sum(x, 3, n - 5) == np.add.reduce(x[3:-2])


def test_median_and_selection_equal_numpy():
    rng = np.random.default_rng(2)
    for n in [*range(1, 70), 249, 250, 251, 1000]:
        x0 = rng.standard_normal(n)
        for x in (x0, np.round(x0, 1), np.sort(x0), np.sort(x0)[::-1], np.full(n, 2.5), np.repeat(x0, 4)[:n]):
            buf = x.copy()
            assert median_of(buf, n) == np.median(x)
            buf = x.copy()
            k = int(rng.integers(0, n))
            v = select_kth(buf, n, k)
            assert v == np.sort(x)[k] and (buf[:k] <= v).all() and (buf[k + 1 :] >= v).all()
    assert np.isnan(median_of(np.empty(3), 0))


def test_residual_rows_equal_numpy():
    rng = np.random.default_rng(3)
    vs, g = rng.normal(0, 1e-3, (500, 5)), rng.uniform(0, 1e-5, (500, 5))
    p, off = rng.uniform(0, 200, 500), rng.normal(0, 1e-4, 500)
    p[::9] = np.nan
    vs[::11, 2] = np.nan
    got = ref.residual_rows(vs, g, p, off, True)
    assert got.flags.f_contiguous
    np.testing.assert_array_equal(got, vs - (p[:, None] * g + off[:, None]))
    np.testing.assert_array_equal(ref.residual_rows(vs, g, p, off, False), vs - p[:, None] * g)


@pytest.mark.parametrize("laser_x", [None, (-0.45, 0.0, 0.3), (-0.48, -0.35, -0.2, 0.0, 0.1, 0.25, 0.4, 0.47)])
def test_residual_at_equals_residual_rows(default_config, laser_x):
    """The fused residual (G per row inside the pass) equals the residual on the whole run's G as
    the self-check computed it, bit for bit: positions NaN, infinite and beyond the strip, NaN
    forces and readings, odd row counts, any number of lasers, with and without the offset."""
    from ocs_workbench.estimate.pointload import GreenTable, PointLoadFit
    from ocs_workbench.estimate.selfcheck import laser_residuals
    from ocs_workbench.kernels.checks import residual_at
    from ocs_workbench.model.response import build_model

    table = GreenTable(build_model(default_config), default_config.sensors.laser_x_m if laser_x is None else laser_x)
    rng = np.random.default_rng(8)
    n, n_l = 3001, len(table.laser_x_m)
    vs = rng.normal(0, 1e-3, (n, n_l))
    vs[rng.random(vs.shape) < 0.05] = np.nan
    a = rng.uniform(-1.0, 1.0, n)
    a[rng.random(n) < 0.03] = np.nan
    a[3], a[4] = np.inf, -np.inf
    p, off = rng.uniform(0, 200, n), rng.normal(0, 1e-4, n)
    p[::9] = np.nan
    g = table(np.where(np.isfinite(a), a, 0.0))
    coef = table.coefficients(np.arange(n_l))
    fit = PointLoadFit(p, a, off, np.zeros(n), np.full(n, 3))
    for with_offset in (False, True):
        want = ref.residual_rows(vs, g, p, off if with_offset else p, with_offset)
        got = residual_at(vs, coef, table.nodes_m, table.inv_h_per_m, a, p, off if with_offset else p, with_offset)
        assert got.flags.f_contiguous
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(laser_residuals(vs, fit, table, with_offset), want)


@pytest.mark.parametrize("size", [1, 3, 11, 41])
def test_running_median_finite_equals_scipy(size):
    rng = np.random.default_rng(size)
    for n in (1, 2, size, size + 1, 3000):
        for x in (np.round(rng.normal(0, 1, n), 1), rng.normal(0, 1, n), np.sort(rng.normal(0, 1, n))):
            np.testing.assert_array_equal(
                running_median_finite(x, size), scipy.ndimage.median_filter(x, size, mode="nearest")
            )


def test_nan_running_median_equals_interp_and_scipy():
    rng = np.random.default_rng(4)
    x = np.round(rng.normal(0, 1, (3000, 1)), 2)
    x[rng.random(x.shape) < 0.2] = np.nan
    x[:40], x[-25:], x[700:900] = np.nan, np.nan, np.nan
    np.testing.assert_array_equal(nan_running_median(x[:, 0].copy(), 41), ref.nan_running_median(x, 41)[:, 0])
    assert np.isnan(nan_running_median(np.full(10, np.nan), 5)).all()
    assert nan_running_median(np.empty(0), 5).size == 0


@pytest.mark.parametrize(("n", "n_l", "seed"), [(50_000, 5, 1), (37_777, 7, 2), (600, 5, 3)])
def test_laser_offsets_equal_numpy(n, n_l, seed):
    r, lev, use = _residuals(n, n_l, seed)
    got, found = laser_offsets(r, lev, use, FS)
    expected, found_ref = ref.laser_offsets(r, lev, use, FS)
    np.testing.assert_array_equal(got, expected)
    assert found == found_ref
    got_f, found_f = laser_offsets(np.asfortranarray(r), lev, use, FS)  # the residual as computed: column-major
    np.testing.assert_array_equal(got_f, expected)
    assert found_f == found_ref
    if n > 10_000:
        assert any(o.laser == 1 for o in found)  # the step is found
    zeros = np.zeros((n, 2))  # the frame lasers' call: no leverage
    err = np.nan_to_num(r[:, :2])
    got, found = laser_offsets(err, zeros, use, FS)
    expected, found_ref = ref.laser_offsets(err, zeros, use, FS)
    np.testing.assert_array_equal(got, expected)
    assert found == found_ref


@pytest.mark.parametrize("fs", [5000.0, 1000.0, 30000.0])
def test_misfit_ratio_equals_numpy(fs):
    r, _, use = _residuals(40_001, 9 if fs == 1000.0 else 5, int(fs))
    r[3000:3400] *= 30.0  # a misfit stretch
    sigma = np.full(r.shape[1], 3e-6)
    sigma[-1] = np.nan  # a laser without noise estimate
    skip = ~use
    got = misfit_ratio(r, sigma, fs, skip)
    expected = ref.misfit_ratio(np.where(skip[:, None], np.nan, r), sigma, fs)
    np.testing.assert_array_equal(got, expected)
    np.testing.assert_array_equal(misfit_ratio(np.asfortranarray(r), sigma, fs, skip), expected)
    np.testing.assert_array_equal(misfit_ratio(r, sigma, fs), ref.misfit_ratio(r, sigma, fs))
    assert np.nanmax(got) > 100 and np.isfinite(got).mean() > 0.5


def _readings(n: int, n_l: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = 0.1 + np.cumsum(rng.normal(0, 2e-6, (n, n_l)), axis=0) + rng.normal(0, 1e-6, (n, n_l))
    x[2000:2300, 0] = x[2000, 0]  # stuck
    x[5000:5006, 1] = x[5000, 1]  # a short repeat (not stuck)
    x[8000:8600, 2] = x[8000, 2] + np.round(rng.normal(0, 1e-7, 600), 8)  # frozen with jitter
    x[:, 3] = np.round(x[:, 3], 5)  # coarsely quantised: repeats anyway
    x[12000:12200, :] = x[12000, :]  # every laser still: a strip at rest
    x[rng.random(x.shape) < 0.01] = np.nan
    x[-3:, n_l - 1] = np.inf
    return x


@pytest.mark.parametrize(("n", "n_l"), [(20_000, 5), (15_000, 7), (300, 5)])
def test_stuck_and_frozen_masks_equal_numpy(n, n_l):
    x = _readings(max(n, 13_000), n_l, n)[-n:]  # a short block: its end
    got, expected = stuck_mask(x, FS), ref.stuck_mask(x, FS)
    np.testing.assert_array_equal(got, expected)
    got_f, expected_f = frozen_mask(x, FS), ref.frozen_mask(x, FS)
    np.testing.assert_array_equal(got_f, expected_f)
    if n > 10_000:
        assert got[2100, 0] and not got[5003, 1] and not got[:, 3].any() and not got[12100].any()
        assert got_f[8300, 2]


def test_dilate_equals_numpy():
    rng = np.random.default_rng(8)
    for shape in ((5000,), (5000, 3), (7, 2)):
        mask = rng.random(shape) < 0.01
        mask[:2] = True
        mask[-1] = True
        for margin in (0, 1, 25, 300):
            np.testing.assert_array_equal(dilate(mask, margin), ref.dilate(mask, margin))
    assert dilate(np.zeros(0, dtype=bool), 3).shape == (0,)


def test_plausibility_noise_equals_numpy():
    """The readings-in-metres check's noise by the compiled second differences and exact medians."""
    x = _readings(20_000, 5, 9) / 1000.0  # metres read as millimetres: quiet
    x[:, :4] = 0.1 + np.round(x[:, :4] - 0.1, 12)
    x[~np.isfinite(x)] = np.nan  # cleaned readings: no inf
    got = [1.4826 * median_finite(np.abs(d - median_finite(d))) / np.sqrt(6.0)
           for d in (second_differences(np.ascontiguousarray(x), j) for j in range(5))]  # fmt: skip
    assert got == ref.plausibility_noise(x)
    assert plausibility_error(x) is not None and plausibility_error(x * 1000.0) is None


def test_sqrt_below_is_the_root_threshold():
    from ocs_workbench.kernels.faults import sqrt_below

    rng = np.random.default_rng(10)
    for limit in np.concatenate([10.0 ** rng.uniform(-12, 3, 300), [1.0, 0.5, 2.0**-20, 5e-324]]):
        t = sqrt_below(limit)
        assert np.sqrt(t) >= limit and np.sqrt(np.nextafter(t, 0.0)) < limit
        v = t * (1 + rng.uniform(-1e-12, 1e-12, 50))
        np.testing.assert_array_equal(np.sqrt(v) < limit, v < t)


def test_hysteresis_equals_numpy():
    from ocs_workbench.estimate.selfcheck import hysteresis

    rng = np.random.default_rng(11)
    x = np.abs(rng.standard_cauchy(20000)) * 5
    x[rng.random(x.size) < 0.05] = np.nan
    x[100:130], x[-5:] = 60.0, np.inf
    for on, off, m in ((50.0, 15.0, 100), (50.0, 15.0, 1), (3.0, 1.0, 7)):
        np.testing.assert_array_equal(hysteresis(x, on, off, m), ref.hysteresis(x, on, off, m))
    assert hysteresis(np.empty(0), 1.0, 0.5, 3).size == 0
