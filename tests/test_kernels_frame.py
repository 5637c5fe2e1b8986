"""The measured frame's line and deflection kernel (ocs_workbench.kernels.frame) against the numpy
formulation it replaced, with frame lasers missing (one left, none) and strip lasers missing; the
validity-pattern groups (ocs_workbench.kernels.patterns) against one pass per pattern."""

from __future__ import annotations

import numpy as np
import pytest

from ocs_workbench.kernels.frame import frame_deflection


def reference_frame_deflection(frame_h, xf, x_l, laser_h):
    ok = np.isfinite(frame_h)
    line = np.full((len(frame_h), 2), np.nan)
    line[:, 1] = 0.0
    if len(xf) >= 2:
        both = ok[:, 0] & ok[:, 1]
        slope = (frame_h[:, 1] - frame_h[:, 0]) / (xf[1] - xf[0])
        line[both, 1] = slope[both]
        line[both, 0] = frame_h[both, 0] - slope[both] * xf[0]
    for j in range(len(xf)):
        alone = ok[:, j] & np.isnan(line[:, 0])
        line[alone, 0] = frame_h[alone, j]
    v = line[:, :1] + line[:, 1:] * x_l[None, :] - laser_h
    return line, np.isfinite(line[:, 0]), v


@pytest.mark.parametrize("n_frame", [1, 2, 3])
def test_frame_kernel_equals_numpy(n_frame):
    rng = np.random.default_rng(n_frame)
    n = 5000
    frame_h = 1.2 + rng.normal(0, 1e-3, (n, n_frame))
    frame_h[rng.random(frame_h.shape) < 0.1] = np.nan  # one left, none left
    laser_h = 1.25 + rng.normal(0, 1e-3, (n, 5))
    laser_h[rng.random(laser_h.shape) < 0.05] = np.nan
    xf = np.array([-0.6, 0.6, 0.0][:n_frame])
    x_l = np.array([-0.5, -0.25, 0.0, 0.25, 0.5])
    got = frame_deflection(frame_h, xf, x_l, laser_h)
    ref = reference_frame_deflection(frame_h, xf, x_l, laser_h)
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("n_lasers", [3, 5, 20])
def test_pattern_groups_equal_one_pass_per_pattern(n_lasers):
    from ocs_workbench.estimate.patterns import pattern_codes, pattern_groups

    ok = np.random.default_rng(n_lasers).random((3000, n_lasers)) > 0.05
    codes = pattern_codes(ok)
    groups = list(pattern_groups(ok, 2))
    expect = [c for c in np.unique(codes).tolist() if bin(c).count("1") >= 2]
    assert len(groups) == len(expect)
    for (cols, rows), code in zip(groups, expect, strict=True):
        assert cols.tolist() == [j for j in range(n_lasers) if code >> j & 1]
        np.testing.assert_array_equal(rows, np.flatnonzero(codes == code))


@pytest.mark.parametrize("n_lasers", [1, 5, 20])
def test_finite_codes_equal_the_mask_codes_and_counts(n_lasers):
    """The one-pass codes and counts of the finite columns equal the mask's (NaN, ±inf, finite,
    a strided view) and their groups equal the mask's groups."""
    from ocs_workbench.estimate.patterns import code_groups, finite_codes, pattern_codes, pattern_groups

    rng = np.random.default_rng(n_lasers)
    v = rng.normal(size=(2000, n_lasers + 1))
    r = rng.random(v.shape)
    v[r < 0.05] = np.nan
    v[(r >= 0.05) & (r < 0.07)] = np.inf
    v[(r >= 0.07) & (r < 0.08)] = -np.inf
    v = v[::2, 1:]  # a strided view
    ok = np.isfinite(v)
    codes, counts = finite_codes(v)
    np.testing.assert_array_equal(codes, pattern_codes(ok))
    np.testing.assert_array_equal(counts, ok.sum(axis=1))
    assert counts.dtype == ok.sum(axis=1).dtype
    for (c1, r1), (c2, r2) in zip(code_groups(codes, n_lasers, 2), pattern_groups(ok, 2), strict=True):
        np.testing.assert_array_equal(c1, c2)
        np.testing.assert_array_equal(r1, r2)
