"""The per-laser counts of a block's masks (kernels/rowmask.py ``column_counts``,
``column_nan_counts``; pipeline/accumulate.py's coverage) against numpy's reductions: exact."""

from __future__ import annotations

import numpy as np
import pytest

from ocs_workbench.kernels.rowmask import column_counts, column_nan_counts


@pytest.mark.parametrize("shape", [(50_000, 5), (1000, 2), (1000, 0), (0, 5), (1, 1)])
def test_column_counts_are_numpys(shape):
    rng = np.random.default_rng(sum(shape))
    mask = rng.random(shape) < 0.03
    x = rng.normal(0.0, 1.0, shape)
    x[rng.random(shape) < 0.02] = np.nan
    x[rng.random(shape) < 0.05] = 0.0
    x[rng.random(shape) < 0.01] = -0.0
    assert np.array_equal(column_counts(mask), mask.sum(axis=0))
    assert np.array_equal(column_counts(x), np.count_nonzero(x, axis=0))  # NaN counts, ±0 does not
    assert np.array_equal(column_nan_counts(x), np.isnan(x).sum(axis=0))
    if shape[0] > 1:  # a strided view
        assert np.array_equal(column_counts(mask[::3]), mask[::3].sum(axis=0))
        assert np.array_equal(column_nan_counts(x[1::2]), np.isnan(x[1::2]).sum(axis=0))
