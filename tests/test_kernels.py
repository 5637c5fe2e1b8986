"""Fast kernels of the estimators against their obvious definitions (exact, or to rounding)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.ndimage
import scipy.signal
from cleaner_reference import running_median

from ocs_workbench.estimate.patterns import pattern_codes, pattern_groups
from ocs_workbench.estimate.pointload import FIT_CHUNK_ROWS, GreenTable, fit_point_load
from ocs_workbench.estimate.preprocess import MEDIAN7_NETWORK, dilate
from ocs_workbench.model.response import build_model
from ocs_workbench.model.tables import mode_shape_table, self_flexibility_table


@pytest.fixture(scope="module")
def model_and_x(default_config):
    return build_model(default_config), np.asarray(default_config.sensors.laser_x_m)


@pytest.mark.parametrize("n_lasers", [1, 5, 8, 11])
def test_pattern_codes_are_the_bit_sums(n_lasers):
    ok = np.random.default_rng(n_lasers).random((1000, n_lasers)) > 0.3
    np.testing.assert_array_equal(pattern_codes(ok), (ok * (1 << np.arange(n_lasers))).sum(axis=1))


def test_pattern_groups_cover_each_row_once():
    rng = np.random.default_rng(0)
    ok = rng.random((2000, 5)) > 0.1
    seen = np.zeros(2000, dtype=int)
    for cols, rows in pattern_groups(ok, 3):
        assert rows is not None and len(cols) >= 3
        assert (ok[rows][:, cols]).all() and not ok[rows][:, np.setdiff1d(np.arange(5), cols)].any()
        seen[rows] += 1
    np.testing.assert_array_equal(seen, (ok.sum(axis=1) >= 3).astype(int))
    (cols, rows), *rest = list(pattern_groups(np.ones((10, 5), bool)))
    assert rows is None and not rest and cols.tolist() == [0, 1, 2, 3, 4]


def test_tables_equal_the_model(model_and_x):
    model, _ = model_and_x
    x = np.concatenate([np.linspace(-0.5, 0.5, 777), model.nodes_x_m])  # nodes are element edges
    g = model.self_flexibility(x)
    np.testing.assert_allclose(self_flexibility_table(model)(x)[:, 0], g, rtol=1e-10, atol=1e-12 * g.max())
    psi = model.at_points(x, model.modes[:, :3])
    np.testing.assert_allclose(mode_shape_table(model, 3)(x), psi, rtol=1e-10, atol=1e-12 * np.abs(psi).max())


def _loads(model, x, n, noise_m, seed):
    rng = np.random.default_rng(seed)
    a = rng.uniform(-0.49, 0.49, n)
    p = rng.uniform(5, 400, n)
    v = p[:, None] * model.flexibility(x, a).T + rng.normal(0, noise_m, (n, len(x)))
    v[rng.random((n, len(x))) < 0.03] = np.nan  # every dropout pattern
    return a, p, v


def test_linear_start_converges_to_the_grid_fit(model_and_x):
    model, x = model_and_x
    table = GreenTable(model, x)
    _, _, v = _loads(model, x, 3000, 10e-6, 1)
    v[:5] = -np.abs(v[:5])  # no positive force anywhere: the linear start hands these to the grid
    kw = {"with_offset": False, "a_range_m": (-0.5, 0.5), "n_grid": 41, "n_iter": 8}
    grid = fit_point_load(v, table, start="grid", **kw)
    lin = fit_point_load(v, table, start="linear", **{**kw, "n_iter": 2})
    np.testing.assert_array_equal(np.isnan(lin.force_N), np.isnan(grid.force_N))
    ok = np.isfinite(grid.force_N) & (grid.force_N > 1.0)
    np.testing.assert_allclose(lin.force_N[ok], grid.force_N[ok], rtol=1e-7)
    np.testing.assert_allclose(lin.position_m[ok], grid.position_m[ok], atol=1e-7)
    np.testing.assert_allclose(lin.residual_rms_m[ok], grid.residual_rms_m[ok], rtol=1e-5, atol=1e-12)


def test_linear_start_recovers_noiseless_loads(model_and_x):
    model, x = model_and_x
    a, p, v = _loads(model, x, 2000, 0.0, 2)
    fit = fit_point_load(v, GreenTable(model, x), with_offset=False, a_range_m=(-0.5, 0.5), n_iter=2, start="linear")
    ok = np.isfinite(fit.force_N)
    assert ok.mean() > 0.99
    np.testing.assert_allclose(fit.force_N[ok], p[ok], rtol=1e-9)
    np.testing.assert_allclose(fit.position_m[ok], a[ok], atol=1e-9)


def test_fit_chunks_do_not_change_rows(model_and_x):
    model, x = model_and_x
    table = GreenTable(model, x)
    _, _, v = _loads(model, x, FIT_CHUNK_ROWS + 1234, 10e-6, 3)
    whole = fit_point_load(v, table, with_offset=False, a_range_m=(-0.5, 0.5), n_iter=2, start="linear")
    cut = 777  # a different chunk alignment
    parts = [fit_point_load(v[s], table, with_offset=False, a_range_m=(-0.5, 0.5), n_iter=2, start="linear")
             for s in (slice(0, cut), slice(cut, None))]  # fmt: skip
    # the residual comes from a difference of squares: compared to 1e-5 of the 10 µm noise
    for name, atol in (("force_N", 1e-12), ("position_m", 1e-13), ("residual_rms_m", 1e-10)):
        joined = np.concatenate([getattr(f, name) for f in parts])
        np.testing.assert_allclose(joined, getattr(whole, name), rtol=1e-10, atol=atol, err_msg=name)


def test_median_network_selects_the_median_of_every_0_1_input():
    # the 0-1 principle: a comparator network that selects the median of all 2^7 binary inputs
    # selects it for every input
    for bits in itertools.product([0, 1], repeat=7):
        a = list(bits)
        for i, j in MEDIAN7_NETWORK:
            a[i], a[j] = min(a[i], a[j]), max(a[i], a[j])
        assert a[3] == sorted(bits)[3], bits


@pytest.mark.parametrize("n", [1, 5, 20000, 40001])
def test_running_median_equals_scipy(n):
    rng = np.random.default_rng(n)
    x = np.round(rng.normal(0, 1, (n, 3)), 1)  # ties included
    ref = scipy.ndimage.median_filter(x, size=(7, 1), mode="nearest")
    np.testing.assert_array_equal(running_median(x, 7), ref)


def test_dilate_one_dimensional_and_at_the_ends():
    mask = np.zeros(50, dtype=bool)
    mask[[0, 10, 11, 49]] = True
    ref = scipy.ndimage.binary_dilation(mask, structure=np.ones(7, bool))
    np.testing.assert_array_equal(dilate(mask, 3), ref)


def test_linear_start_needs_an_iteration(model_and_x):
    model, x = model_and_x
    v = np.full((3, len(x)), 1e-4)
    with pytest.raises(ValueError, match="n_iter"):
        fit_point_load(v, GreenTable(model, x), with_offset=False, a_range_m=[-0.5, 0.5], n_iter=0, start="linear")
    fit = fit_point_load(v, GreenTable(model, x), with_offset=False, a_range_m=[-0.5, 0.5], n_iter=2, start="linear")
    assert np.isfinite(fit.force_N).all()  # a list for the range works too


def test_section_sums_take_an_empty_block():
    from ocs_workbench.detect.sections import StatsAccumulator

    acc = StatsAccumulator()
    empty = np.zeros(0)
    acc.add(np.zeros(0, dtype=np.int64), speed_kmh=empty, force_stats_N=empty, force_wide_N=empty,
            contact_position_m=empty, wire_height_m=empty, accel_max_m_s2=empty, valid=empty.astype(bool),
            moving=empty.astype(bool))  # fmt: skip
    assert acc.accs == {}


def test_linear_start_finds_the_global_minimum_near_contact_loss(model_and_x):
    # review finding: at ~1 N with noise and a spring-base line error the misfit is flat in a and
    # a local minimum caught the linear start (26-62 rows per 100 k); such rows start from the grid
    model, x = model_and_x
    table = GreenTable(model, x)
    rng = np.random.default_rng(7)
    n = 20000
    a = rng.uniform(-0.4, 0.4, n)
    trend = 200e-6 * (rng.normal(size=(n, 1)) + rng.normal(size=(n, 1)) * x / 0.4)
    v = 1.0 * model.flexibility(x, a).T + rng.normal(0, 20e-6, (n, len(x))) + trend
    kw = {"with_offset": False, "a_range_m": (-0.5, 0.5)}
    lin = fit_point_load(v, table, start="linear", n_grid=11, n_iter=2, **kw)
    best = fit_point_load(v, table, start="grid", n_grid=401, n_iter=40, **kw)
    assert np.count_nonzero(np.abs(lin.position_m - best.position_m) > 5e-3) == 0


@pytest.mark.parametrize(("given", "expected"), [(None, "1"), ("3", "3")])
def test_import_sets_single_threaded_blas_unless_told(given, expected):
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if given is not None:
        env["OPENBLAS_NUM_THREADS"] = given
    code = "import ocs_workbench, os; print(os.environ['OPENBLAS_NUM_THREADS'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == expected


@pytest.mark.parametrize(("order", "band_hz", "shape", "axis"), [
    (4, 20.0, (20000, 5), 0), (1, 150.0, (3001,), 0), (3, 200.0, (7, 4000), 1), (8, 40.0, (5000, 2, 3), 0),
    (4, 20.0, (2, 3), 0), (4, 20.0, (29, 1), 0), (2, 1000.0, (0, 3), 0),
])  # fmt: skip
def test_lowpass_kernel_equals_scipy_sosfiltfilt(order, band_hz, shape, axis):
    from ocs_workbench.estimate.filters import butter_sos, lowpass

    rng = np.random.default_rng(order)
    x = np.cumsum(rng.normal(0, 1e-4, shape), axis=axis) + 1.2  # a drifting height with noise
    x[rng.random(shape) < 0.01] += 5e-3  # spikes: dirty data
    n = shape[axis]
    got = lowpass(x, 5000.0, band_hz, order, axis=axis)
    if n < 2:
        np.testing.assert_array_equal(got, x)
        return
    sos = butter_sos(band_hz, 5000.0, order)
    ref = scipy.signal.sosfiltfilt(sos, x, axis=axis, padtype="odd", padlen=min(12 * (2 * len(sos) + 1), n - 1))
    assert got.shape == ref.shape and got.dtype == np.float64
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=0)
    x32 = x.astype(np.float32)  # float32 input is filtered in float64
    np.testing.assert_array_equal(
        lowpass(x32, 5000.0, band_hz, order, axis), lowpass(x32.astype(float), 5000.0, band_hz, order, axis)
    )


@pytest.mark.parametrize(("shape", "axis"), [((20000, 3), 0), ((20000, 5), 0), ((4, 3001), 1), ((3000, 2, 3), 0)])
def test_filters_read_strided_inputs_as_their_contiguous_copies(shape, axis):
    """The filter and second-difference kernels read the channels in place (strided, e.g. the
    (n, k) modal coordinates down axis 0): equal bit for bit to filtering the transposed
    contiguous copy (the way before), on dirty data (spikes, steps, a NaN-free drift)."""
    from ocs_workbench.estimate.filters import butter_sos, lowpass, second_difference, sosfilt_zi
    from ocs_workbench.kernels.filters import sosfiltfilt_rows
    from ocs_workbench.kernels.tables import second_difference_rows

    rng = np.random.default_rng(len(shape) + shape[-1])
    x = np.cumsum(rng.normal(0, 1e-4, shape), axis=axis) + 1.2
    x[rng.random(shape) < 0.01] += 5e-3
    n = shape[axis]
    sos = butter_sos(300.0, 5000.0, 4)
    zi = sosfilt_zi(sos)
    moved = np.moveaxis(x, axis, -1).reshape(-1, n)
    pad = min(12 * (2 * len(sos) + 1), n - 1)
    np.testing.assert_array_equal(sosfiltfilt_rows(sos, zi, moved, pad),
                                  sosfiltfilt_rows(sos, zi, np.ascontiguousarray(moved), pad))  # fmt: skip
    got = lowpass(x, 5000.0, 300.0, 4, axis=axis)
    np.testing.assert_array_equal(got, np.moveaxis(sosfiltfilt_rows(sos, zi, np.ascontiguousarray(moved), pad).reshape(
        np.moveaxis(x, axis, -1).shape), -1, axis))  # fmt: skip
    y = np.moveaxis(got, axis, 0)
    rows = y.reshape(len(y), -1)
    ref = second_difference_rows(np.ascontiguousarray(rows), 2.5e7)
    np.testing.assert_array_equal(second_difference_rows(rows, 2.5e7), ref)
    np.testing.assert_array_equal(second_difference(got, 5000.0, axis=axis), np.moveaxis(ref.reshape(y.shape), 0, axis))


def _dot(x, y):
    return np.einsum("ml,ml->m", x, y)


def reference_with_slope(table, a):
    """G and dG/da at ``a`` (n,), each (n, n_lasers): the numpy Horner the kernels replaced."""
    nodes, inv_h = table.nodes_m, table.inv_h_per_m
    e = np.clip(np.searchsorted(nodes, a, side="right") - 1, 0, len(nodes) - 2)
    s = ((a - nodes[e]) * inv_h[e])[:, None]
    c0, c1, c2, c3 = (table.coefficients(np.arange(len(table.laser_x_m)))[e, k, :] for k in range(4))
    g = ((c3 * s + c2) * s + c1) * s + c0
    return g, ((c2 * 2 + c3 * (3 * s)) * s + c1) * inv_h[e][:, None]


def reference_gauss_newton(v, table, cols, a, p, with_offset, h, a_range, n_iter):
    """The vectorised numpy iteration the compiled kernel replaced (the reference of its test)."""
    if with_offset:
        v = v - v.mean(axis=1, keepdims=True)
    step = np.zeros_like(a)
    for _ in range(n_iter):
        g, dg = reference_with_slope(table, a)
        g, dg = g[:, cols], dg[:, cols]
        if with_offset:
            g = g - g.mean(axis=1, keepdims=True)
            dg = dg - dg.mean(axis=1, keepdims=True)
        r = v - p[:, None] * g
        gg, gd, dd, gr, dr = _dot(g, g), _dot(g, dg), _dot(dg, dg), _dot(g, r), _dot(dg, r)
        det = gg * dd - gd * gd
        det = np.where(det > 1e-30 * gg * dd, det, np.inf)
        dp = (dd * gr - gd * dr) / det
        with np.errstate(divide="ignore", invalid="ignore"):
            da = np.where(p > 0, (gg * dr - gd * gr) / (det * p), 0.0)
        p = np.maximum(p + dp, 0.0)
        a_new = np.clip(a + np.clip(np.nan_to_num(da), -h, h), a_range[0], a_range[1])
        step = a_new - a
        a = a_new
    return a, p, np.abs(step), g + step[:, None] * dg


def reference_grid_start(v, g, with_offset):
    """Numpy twin of the grid start: misfit with P eliminated for rows v (m, L), G rows g (k, L)."""
    if with_offset:
        v = v - v.mean(axis=-1, keepdims=True)
        g = g - g.mean(axis=-1, keepdims=True)
    gv = np.maximum(v @ g.T, 0.0)
    gg = np.einsum("kl,kl->k", g, g)[None, :]
    f = (v * v).sum(axis=1)[:, None] - gv * gv / gg
    k = np.argmin(f, axis=1)
    return k, (gv / gg)[np.arange(len(v)), k]


def reference_final_fit(v, g, with_offset):
    """Numpy twin of the last step of the fit: P, β and the RMS misfit at the fitted G (m, L)."""
    vc, gc = (v - v.mean(axis=1, keepdims=True), g - g.mean(axis=1, keepdims=True)) if with_offset else (v, g)
    gv = np.maximum(_dot(gc, vc), 0.0)
    p = gv / _dot(gc, gc)
    off = (v - p[:, None] * g).mean(axis=1) if with_offset else np.zeros(len(v))
    return p, off, np.sqrt(np.maximum(_dot(vc, vc) - gv * p, 0.0) / v.shape[1])


@pytest.mark.parametrize("with_offset", [False, True])
@pytest.mark.parametrize("cols", [[0, 1, 2, 3, 4], [0, 2, 3, 4], [1, 2, 3]])
def test_point_load_kernels_equal_numpy(model_and_x, with_offset, cols):
    from ocs_workbench.kernels.pointload import final_fit_at, final_fit_rows, gauss_newton_rows, grid_start_rows

    model, x = model_and_x
    table = GreenTable(model, x)
    cols = np.asarray(cols)
    a_true, p_true, v = _loads(model, x, 4000, 10e-6, 11)
    v = v[:, cols]
    v[np.isnan(v)] = 1e-5  # dirty but finite: a laser pattern is chosen before the fit
    v[:50] *= -1.0  # no positive force: P clamps to 0
    if with_offset:
        v += np.random.default_rng(5).normal(0, 2e-3, (len(v), 1))  # frame heave
    grid = np.linspace(-0.5, 0.5, 41)
    g_grid = np.ascontiguousarray(table(grid)[:, cols])
    gc = g_grid - g_grid.mean(axis=1, keepdims=True) if with_offset else g_grid
    a0, p0 = grid_start_rows(v, np.ascontiguousarray(gc), _dot(gc, gc), grid, with_offset)
    k_ref, p_ref = reference_grid_start(v, g_grid, with_offset)
    np.testing.assert_array_equal(a0, grid[k_ref])
    np.testing.assert_allclose(p0, p_ref, rtol=1e-12, atol=1e-12)
    h = grid[1] - grid[0]
    for start_a, start_p in ((a0, p0), (a_true + 0.01, p_true)):
        got = gauss_newton_rows(v, table.coefficients(cols), table.nodes_m, table.inv_h_per_m, start_a, start_p,
                                with_offset, h, -0.5, 0.5, 3)  # fmt: skip
        ref = reference_gauss_newton(v, table, cols, start_a, start_p, with_offset, h, (-0.5, 0.5), 3)
        for name, g, r in zip(("a", "p", "step", "g"), got, ref, strict=True):
            np.testing.assert_allclose(g, r, rtol=1e-9, atol=1e-9 * np.abs(r).max(), err_msg=name)
    g = np.ascontiguousarray(table(got[0])[:, cols])
    for name, k, r in zip(("P", "offset", "residual"), final_fit_rows(v, g, with_offset),
                          reference_final_fit(v, g, with_offset), strict=True):  # fmt: skip
        # the residual is a difference of squares, √(vᵀv − P·gᵀv): whatever the order of the sums its
        # rounding is ~√(ε·vᵀv) (1e-11 to 1e-10 m here, an exact 3-laser fit included)
        floor = 20 * np.sqrt(np.finfo(float).eps * (v * v).sum(axis=1).max())
        atol = floor if name == "residual" else 1e-12 * np.abs(r).max()
        np.testing.assert_allclose(k, r, rtol=1e-9, atol=atol, err_msg=name)
    a_dirty = got[0].copy()
    a_dirty[::97] = np.nan  # (not given by the fit, but held to horner_rows's NaN all the same)
    a_dirty[1::97] = 2.0  # beyond the strip: the end elements' cubics
    at = final_fit_at(v, table.coefficients(cols), table.nodes_m, table.inv_h_per_m, a_dirty, with_offset)
    want = final_fit_rows(v, np.ascontiguousarray(table(a_dirty)[:, cols]), with_offset)
    for k, r in zip(at, want, strict=True):  # G per row inside the pass: bit for bit
        np.testing.assert_array_equal(k, r)


def test_table_kernels_equal_numpy(model_and_x):
    from ocs_workbench.estimate.filters import second_difference

    model, x = model_and_x
    table = GreenTable(model, x)
    a = np.concatenate([np.random.default_rng(3).uniform(-0.6, 0.6, 5000), model.nodes_x_m])  # off the strip too
    g_ref, dg_ref = reference_with_slope(table, a)
    np.testing.assert_allclose(table(a), g_ref, rtol=1e-12, atol=0)
    g, dg = table.with_slope(a)
    np.testing.assert_allclose(g, g_ref, rtol=1e-12, atol=0)
    np.testing.assert_allclose(dg, dg_ref, rtol=1e-12, atol=1e-15 * np.abs(dg_ref).max())
    psi = mode_shape_table(model, 3)
    assert psi(a[:7]).shape == (7, 3) and psi(np.zeros(0)).shape == (0, 3)
    y = np.random.default_rng(4).normal(size=(1000, 3))
    ref = np.empty_like(y)
    ref[1:-1] = (y[2:] - 2 * y[1:-1] + y[:-2]) * 25e6
    ref[0], ref[-1] = ref[1], ref[-2]
    np.testing.assert_allclose(second_difference(y, 5000.0), ref, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(second_difference(y.T, 5000.0, axis=1), ref.T, rtol=1e-12, atol=1e-9)
    assert not second_difference(y[:2], 5000.0).any()


def test_kernel_cache_falls_back_to_the_user_cache_when_the_package_is_read_only():
    # a real read-only package: this tree run by an unprivileged user (as root), or a copy whose
    # kernels directory is made read-only (otherwise); the kernels must compile, run and cache
    import os
    import shutil
    import stat
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:  # not pytest's tmp_path: its parents are private to the user
        _run_read_only(Path(tmp), Path(__file__).resolve().parents[1], os, shutil, stat, subprocess, sys)


def _run_read_only(tmp_path, root, os, shutil, stat, subprocess, sys):
    cache = tmp_path / "home" / ".cache"
    cache.parent.mkdir()
    tmp_path.chmod(0o755)
    cache.parent.chmod(0o777)
    code = ("import numpy as np, scipy.signal; from ocs_workbench.estimate.filters import butter_sos, lowpass; "
            "x = np.sin(np.arange(1000.0)); ref = scipy.signal.sosfiltfilt(butter_sos(20.0, 5000.0), x, padlen=60); "
            "print(np.abs(lowpass(x, 5000.0, 20.0) - ref).max())")  # fmt: skip
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(HOME=str(cache.parent), XDG_CACHE_HOME=str(cache))
    if os.geteuid() == 0:
        if shutil.which("setpriv") is None:
            pytest.skip("root without setpriv: no user to whom the package is read-only")
        cmd = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", sys.executable, "-c", code]
        env["PYTHONPATH"] = str(root)
    else:
        shutil.copytree(
            root / "ocs_workbench", tmp_path / "pkg" / "ocs_workbench", ignore=shutil.ignore_patterns("__pycache__")
        )
        kernels = tmp_path / "pkg" / "ocs_workbench" / "kernels"
        kernels.chmod(stat.S_IRUSR | stat.S_IXUSR)
        cmd, env["PYTHONPATH"] = [sys.executable, "-c", code], str(tmp_path / "pkg")
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=tmp_path, check=False)
    assert out.returncode == 0, out.stderr
    assert float(out.stdout) < 1e-15
    assert list((cache / "ocs_workbench" / "numba").rglob("*.nbi")), "nothing cached in the user cache"


@pytest.mark.parametrize("order", [1, 2, 3, 4, 6, 8])
def test_butterworth_design_equals_scipy(order):
    from ocs_workbench.estimate.filters import butter_sos, sosfilt_zi

    for band_hz, fs_hz in ((0.5, 5000.0), (20.0, 5000.0), (200.0, 5000.0), (2200.0, 5000.0), (20.0, 500.0)):
        sos = butter_sos(band_hz, fs_hz, order)
        np.testing.assert_array_equal(sos, scipy.signal.butter(order, band_hz, fs=fs_hz, output="sos"))
        np.testing.assert_array_equal(sosfilt_zi(sos), scipy.signal.sosfilt_zi(sos))


def test_analysis_imports_neither_scipy_signal_nor_optimize():
    import subprocess
    import sys

    code = ("import sys, ocs_workbench.services, ocs_workbench.cli.main; "
            "print(sorted(m for m in ('scipy.signal', 'scipy.optimize') if m in sys.modules))")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
