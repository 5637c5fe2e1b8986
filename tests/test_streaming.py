"""Streaming analysis: blocks with overlap give the whole-run results (issue 8: to 1e-9)."""

from __future__ import annotations

import numpy as np
import pytest

from ocs_workbench.pipeline import analyze

BLOCK = 16384


@pytest.fixture
def run(dirty_run, default_config):
    """The dirty run of conftest: events on block boundaries (a hard spot centred on one, a
    contact loss straddling another), dropouts and spikes."""
    assert dirty_run["block_rows"] == BLOCK
    return default_config, dirty_run


@pytest.mark.parametrize("mode", ["measured", "free"])
def test_blocks_equal_whole_run(run, mode, dirty_analysed, free_config):
    cfg, paths = run
    if mode == "free":
        cfg = free_config
        whole = analyze(paths["run"], cfg, masts=paths["masts"])
    else:
        whole = dirty_analysed
    streamed = analyze(paths["run"], cfg, masts=paths["masts"], block_rows=BLOCK, keep_rows=True)
    assert whole.summary["provenance"][0]["block_rows"] >= whole.run.n_samples
    assert streamed.summary["provenance"][0]["block_rows"] == BLOCK
    assert whole.run.n_samples > 5 * BLOCK
    a, b = whole.results_columns(), streamed.results_columns()
    for name in a:
        x, y = np.asarray(a[name], dtype=float), np.asarray(b[name], dtype=float)
        np.testing.assert_array_equal(np.isnan(x), np.isnan(y), err_msg=name)
        ok = np.isfinite(x)
        np.testing.assert_allclose(y[ok], x[ok], rtol=1e-9, atol=1e-9 * np.nanmax(np.abs(x)), err_msg=name)
    assert [(e.kind, e.row_peak, e.severity) for e in whole.events] == [
        (e.kind, e.row_peak, e.severity) for e in streamed.events
    ]
    hard_spots = [e.chainage_peak_m for e in whole.events if e.kind == "hard_spot"]
    assert hard_spots == pytest.approx([c for c, *_ in paths["hard_spots"]], abs=1.0)
    (loss,) = [e for e in whole.events if e.kind == "contact_loss"]
    ((start_m, _, duration_s),) = paths["losses"]
    end_m = start_m + duration_s * 160 / 3.6
    assert start_m - 0.1 < loss.chainage_start_m < loss.chainage_end_m < end_m + 0.1  # within the injected loss
    if mode == "measured":  # found whole: across the block boundary
        assert loss.chainage_start_m < whole.run.chainage_m[4 * BLOCK] < loss.chainage_end_m
    for s1, s2 in zip(whole.sections, streamed.sections, strict=True):
        for key in ("mean_N", "std_N", "max_N", "min_N", "contact_loss_pct", "coverage_pct"):
            assert s2[key] == pytest.approx(s1[key], rel=1e-9, abs=1e-12), key
    assert streamed.summary["force"]["mean_N"] == pytest.approx(whole.summary["force"]["mean_N"], rel=1e-12)


def test_streamed_result_without_rows_has_the_same_summary(run, dirty_analysed):
    cfg, paths = run
    whole = dirty_analysed
    lean = analyze(paths["run"], cfg, masts=paths["masts"], block_rows=BLOCK, keep_rows=False)
    assert lean.run is None and lean.estimate is None
    for key in ("mean_N", "std_N", "max_N", "min_N", "contact_loss_pct"):
        assert lean.summary["force"][key] == pytest.approx(whole.summary["force"][key], rel=1e-9), key
    assert lean.summary["coverage"] == whole.summary["coverage"]
    assert [(e.kind, e.row_peak, e.severity, e.detail, e.span) for e in lean.events] == [
        (e.kind, e.row_peak, e.severity, e.detail, e.span) for e in whole.events
    ]


def test_estimation_threads_do_not_change_results(run):
    cfg, paths = run
    one = analyze(paths["run"], cfg, block_rows=BLOCK, keep_rows=True, threads=1)
    two = analyze(paths["run"], cfg, block_rows=BLOCK, keep_rows=True, threads=2)
    a, b = one.results_columns(), two.results_columns()
    for name in a:
        np.testing.assert_array_equal(np.asarray(a[name]), np.asarray(b[name]), err_msg=name)
    assert [(e.kind, e.row_peak) for e in one.events] == [(e.kind, e.row_peak) for e in two.events]
