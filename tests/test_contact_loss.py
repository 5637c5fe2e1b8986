"""Contact loss (docs/method.md#contact-loss): every loss found once, with the time without load.

Unit tests of the detector on constructed load series, then round trips through ``analyze`` on
simulated runs with losses of 5–40 ms, dirty lasers, both moving frame modes, streamed in blocks.
Targets: every loss ≥ 5 ms is exactly one event, none elsewhere; duration within ±1 ms for losses
≥ 8 ms; the run's contact-loss percentage (NQ) within 10 % of the truth.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from ocs_workbench.detect.contact_loss import judged_rows, loss_runs
from ocs_workbench.estimate.filters import lowpass
from ocs_workbench.pipeline import analyze
from ocs_workbench.rows import true_runs
from ocs_workbench.simulate import simulate_run

FS = 5000.0
DURATIONS_S = (0.005, 0.006, 0.008, 0.012, 0.020, 0.040)


def _smeared(force_N: np.ndarray) -> np.ndarray:
    """A load as the estimator sees it: smeared by the inertia band, never below zero."""
    return np.maximum(lowpass(force_N, FS, 300.0, 4), 0.0)


def _loss(n: int, rows: slice, level_N: float = 100.0) -> np.ndarray:
    p = np.full(n, level_N)
    p[rows] = 0.0
    return p


def test_the_edges_of_a_smeared_break_are_the_true_edges():
    p = _smeared(_loss(2000, slice(1000, 1041)))  # 8.2 ms without load
    (run,) = loss_runs(p, np.ones(2000, bool), FS, 5.0)
    assert abs(run.start - 1000) <= 1 and abs(run.end - 1041) <= 1 and not run.censored


def test_a_break_in_a_falling_load_starts_where_the_load_breaks():
    # the load falls 120 -> 40 N over 30 ms, then breaks: half its level *at the break* is the
    # edge, not half of the load 3-20 ms earlier (that starts the loss ~0.5 ms early)
    p = np.r_[np.full(500, 120.0), np.linspace(120.0, 40.0, 500), np.zeros(60), np.full(940, 60.0)]
    (run,) = loss_runs(_smeared(p), np.ones(2000, bool), FS, 5.0)
    assert abs(run.start - 1000) <= 1 and abs(run.end - 1060) <= 1


def test_a_load_that_fades_to_zero_is_a_loss_from_where_it_reaches_zero():
    # no break to undo: the load fades 100 -> 0 N at 5 N/ms, stays at 0 for 8 ms, comes back;
    # the loss is where the fade's straight line reaches zero, not where it is half of 100 N
    # (~10 ms early) nor where it crosses 5 N (1 ms early)
    fade = np.linspace(100.0, 0.0, 101)
    p = np.r_[np.full(900, 100.0), fade, np.zeros(40), fade[::-1], np.full(858, 100.0)]
    (run,) = loss_runs(_smeared(p), np.ones(2000, bool), FS, 5.0)
    assert abs(run.start - 1000) <= 1 and abs(run.end - 1042) <= 1


def test_a_loss_split_by_one_recrossing_sample_is_one_loss():
    p = _smeared(_loss(2000, slice(1000, 1100)))
    p[1050] = 30.0  # one sample back above 5 N (noise, an arc)
    runs = loss_runs(p, np.ones(2000, bool), FS, 5.0)
    assert len(runs) == 1 and abs(runs[0].end - runs[0].start - 100) <= 2


def test_ringing_of_the_free_strip_does_not_split_a_long_loss():
    p = _smeared(_loss(3000, slice(1000, 1200)))  # 40 ms
    ring = 12.0 * np.maximum(np.sin(2 * np.pi * 94.0 * np.arange(185) / FS), 0.0)  # the bending mode, 94 Hz
    p[1015:1200] += ring  # after the release: the fitted load back above 5 N for ~5 ms at a time
    runs = loss_runs(p, np.ones(3000, bool), FS, 5.0)
    assert len(runs) == 1 and abs(runs[0].start - 1000) <= 1 and abs(runs[0].end - 1200) <= 1


def test_a_slow_dip_to_near_zero_is_not_stretched_into_a_loss():
    t = np.arange(4000) / FS
    p = 100.0 - 96.0 * np.exp(-(((t - 0.4) / 0.01) ** 2))  # down to 4 N over ~20 ms, in contact
    runs = loss_runs(p, np.ones(4000, bool), FS, 5.0)
    assert all((r.end - r.start) / FS < 0.005 for r in runs), runs  # only the rows below 5 N, < 5 ms


def test_unjudged_rows_neither_start_nor_extend_a_loss():
    p = _smeared(_loss(2000, slice(1000, 1300)))  # 60 ms
    judged = np.ones(2000, bool)
    judged[1050:1160] = False  # 22 ms (> HOLE_S): e.g. a time gap with its filter margin
    runs = loss_runs(p, judged, FS, 5.0)
    assert [(r.start, r.end, r.censored) for r in runs] == [(runs[0].start, 1050, True), (1160, runs[1].end, True)]
    judged[1050:1160] = True
    judged[1140:1160] = False  # 4 ms (< HOLE_S) inside the loss: one loss, censored, not two
    (run,) = loss_runs(p, judged, FS, 5.0)
    assert abs(run.start - 1000) <= 1 and abs(run.end - 1300) <= 1 and run.censored
    assert loss_runs(p, np.zeros(2000, bool), FS, 5.0) == []
    edges = judged_rows(np.ones(100, bool), row_offset=0, n_rows=100, settle_rows=10)
    assert edges.sum() == 80 and not edges[:10].any() and not edges[-10:].any()


@pytest.fixture(scope="module")
def loss_runs_sim(default_config, tmp_path_factory):
    """Measured frame at 10 µm and free frame at 3 µm: six losses each, dropouts and spikes."""
    d = tmp_path_factory.mktemp("losses")
    out = {}
    for mode, noise in (("measured", 10.0), ("free", 3.0)):
        losses = [(100 + 50 * i, None, dur) for i, dur in enumerate(DURATIONS_S)]
        sim = simulate_run(default_config, length_m=450, speed_kmh=160, seed=3, noise_um=noise, hard_spots=[],
                           contact_losses=losses, dropout_rate_hz=2.0, spike_rate_hz=5.0)  # fmt: skip
        path = d / f"{mode}.parquet"
        sim.write(path)
        out[mode] = (path, sim)
    return out


@pytest.mark.parametrize("mode", ["measured", "free"])
def test_every_loss_found_once_with_its_duration(loss_runs_sim, default_config, free_config, mode):
    path, sim = loss_runs_sim[mode]
    cfg = default_config if mode == "measured" else free_config
    res = analyze(path, cfg, block_rows=8192, keep_rows=False)  # blocks of 1.6 s: losses near their edges
    found = sorted((e for e in res.events if e.kind == "contact_loss"), key=lambda e: e.time_start_s)
    truth = sim.truth["contact_force_N"] <= 0
    starts, ends = true_runs(truth)
    assert len(starts) == len(DURATIONS_S) == len(found), [(e.time_start_s, e.duration_s) for e in found]
    t = sim.truth["time_s"]
    for s, e, ev in zip(starts, ends, found, strict=True):
        true_s = (e - s) / sim.fs_hz
        assert t[s] - 0.002 <= ev.time_start_s <= t[e - 1] + 0.002
        if true_s >= 0.008:
            assert abs(ev.duration_s + 1 / sim.fs_hz - true_s) <= 0.001, (true_s, ev.duration_s)
        assert ev.severity == ("critical" if true_s >= 0.05 else "alarm" if true_s >= 0.01 else "warning")
    nq_true = 100.0 * truth.sum() / len(truth)
    assert res.summary["force"]["contact_loss_pct"] == pytest.approx(nq_true, rel=0.10)
    # the run's first and last 0.1 s are not judged (and rows near dropouts and spikes' gaps)
    assert 97.0 < res.summary["coverage"]["contact_loss_judged_pct"] <= 100.0 * (1 - 0.2 / t[-1])


def test_a_run_in_contact_has_no_loss_and_its_start_is_not_judged(clean_run, default_config):
    path, _ = clean_run
    res = analyze(path, default_config)
    assert not [e for e in res.events if e.kind == "contact_loss"]
    n = res.summary["coverage"]["rows"]
    settle = int(np.ceil(2 * 5000.0 / 20.0))
    judged = res.summary["coverage"]["contact_loss_judged_pct"]
    assert 100.0 * (n - 2 * settle - 10) / n <= judged <= 100.0 * (n - 2 * settle) / n


def test_a_short_time_gap_inside_a_loss_costs_neither_the_loss_nor_its_duration(
    loss_runs_sim, default_config, tmp_path
):
    # the full-rate load is judged outside the inertia band's margin of a gap (±7 ms), not the
    # 20 Hz outputs' (±0.1 s, which hid the whole loss); the gap inside is bridged, censored
    path, sim = loss_runs_sim["measured"]
    table = pq.read_table(path)
    t = sim.truth["time_s"]
    starts, ends = true_runs(sim.truth["contact_force_N"] <= 0)
    s, e = starts[-1], ends[-1]  # the 40 ms loss
    mid = (s + e) // 2
    keep = np.ones(table.num_rows, bool)
    keep[mid : mid + 10] = False  # 2 ms without data
    gapped = tmp_path / "gap.parquet"
    pq.write_table(table.filter(pa.array(keep)), gapped)
    res = analyze(gapped, default_config, block_rows=8192, keep_rows=False)
    near = [ev for ev in res.events if ev.kind == "contact_loss" and ev.time_start_s < t[e] and ev.time_end_s > t[s]]
    assert len(near) == 1, [(ev.time_start_s, ev.duration_s) for ev in near]
    assert abs(near[0].duration_s + 1 / sim.fs_hz - (e - s) / sim.fs_hz) <= 0.001 and "unjudged" in near[0].detail


def test_a_fast_fade_to_zero_is_a_loss_from_where_the_load_reaches_zero():
    # the coupled model's losses: the load falls at 40 N/ms from 370 N to zero (no break), stays at
    # zero 5 ms, comes back at 20 N/ms; the loss is the 5 ms at zero, not from half of 370 N
    # (~5 ms early); frame-laser-like noise, smeared by the inertia band like the load
    rng = np.random.default_rng(7)
    fall, rise = np.linspace(370.0, 0.0, 47)[:-1], np.linspace(0.0, 200.0, 51)[1:]
    p = np.r_[np.full(900, 370.0), fall, np.zeros(25), rise, np.full(978, 200.0)]
    p = np.maximum(lowpass(p + lowpass(rng.normal(0.0, 6.0, len(p)), FS, 500.0), FS, 300.0, 4), 0.0)
    (run,) = loss_runs(p, np.ones(len(p), bool), FS, 5.0, (300.0, 4))
    assert abs(run.start - 946) <= 3 and abs(run.end - 971) <= 3, run  # within ±0.6 ms each


def test_a_coupled_run_loss_has_its_true_duration(default_config, free_config, tmp_path):  # ~20 s
    """A loss from the physics: the EN 50318 reference line with linear droppers at 300 km/h loses
    contact for 10 ms at 116 m (and for 1.2 ms, under the minimum, at 56 m); the load fades to zero
    at ~50 N/ms and comes back, no step. Found once, duration within ±1 ms; no event where the
    wire never left the strip."""
    from ocs_workbench.simulate.catenary import load_line
    from ocs_workbench.simulate.catenary.run import write_catenary_simulation

    ref = (Path(__file__).resolve().parents[1] / "configs" / "catenary" / "en50318-2002.toml").read_text()
    line = tmp_path / "linear.toml"
    line.write_text(ref.replace("slack = true", "slack = false"))
    out = tmp_path / "free.parquet"  # the free frame at 3 µm (frame lasers at 10 µm: ±1.2 ms here, method.md)
    write_catenary_simulation(out, default_config, load_line(str(line)), length_m=130.0, speed_kmh=300.0, seed=3,
                              noise_um=3.0)  # fmt: skip
    tr = pq.read_table(out.with_name("free.truth.parquet"))
    total = tr["contact_force_1_N"].to_numpy() + np.nan_to_num(tr["contact_force_2_N"].to_numpy())
    starts, ends = true_runs(total <= 0)
    durations = (ends - starts) / FS
    (k,) = np.flatnonzero(durations >= 0.005)
    res = analyze(out, free_config, block_rows=8192, keep_rows=False)
    found = [e for e in res.events if e.kind == "contact_loss"]
    t = tr["time_s"].to_numpy()
    over = [[ev.time_start_s <= t[e - 1] and ev.time_end_s >= t[s] for s, e in zip(starts, ends, strict=True)]
            for ev in found]  # fmt: skip
    near = [ev for ev, o in zip(found, over, strict=True) if o[k]]
    assert len(near) == 1, [(e.time_start_s, e.duration_s) for e in found]
    assert abs(near[0].duration_s + 1 / FS - durations[k]) <= 0.001, (near[0].duration_s, durations[k])
    assert all(any(o) for o in over)  # none where the wire never left the strip


def test_lasers_dropped_inside_a_loss_give_no_load_there(loss_runs_sim, default_config, tmp_path):
    # four of five strip lasers out for 2 ms in the middle of each loss >= 10 ms: their readings
    # are bridged, which does not follow the free strip, and the fit read a phantom load (~40 N)
    # there that split the 20 ms loss; those rows are not judged (one loss through them, censored)
    path, sim = loss_runs_sim["measured"]
    table = pq.read_table(path)
    starts, ends = true_runs(sim.truth["contact_force_N"] <= 0)
    cols = {name: table[name].to_numpy().copy() for name in table.schema.names}
    for s, e in zip(starts, ends, strict=True):
        if e - s >= 50:
            for name in ("laser_1_mm", "laser_2_mm", "laser_3_mm", "laser_4_mm"):
                cols[name][(s + e) // 2 : (s + e) // 2 + 10] = np.nan
    dropped = tmp_path / "dropped.parquet"
    pq.write_table(pa.table(cols, schema=table.schema), dropped)
    res = analyze(dropped, default_config, block_rows=8192, keep_rows=False)
    t = sim.truth["time_s"]
    found = [ev for ev in res.events if ev.kind == "contact_loss"]
    assert len(found) == len(starts), [(ev.time_start_s, ev.duration_s) for ev in found]
    for s, e in zip(starts, ends, strict=True):
        (ev,) = [ev for ev in found if ev.time_start_s < t[e] and ev.time_end_s > t[s]]
        if e - s >= 50:
            assert abs(ev.duration_s + 1 / sim.fs_hz - (e - s) / sim.fs_hz) <= 0.001 and "unjudged" in ev.detail


def test_losses_at_10_khz_are_found_with_their_duration(default_config, tmp_path):
    """Above ~8 kHz the edge model's window reaches beyond ±48 rows: its response table grows
    with the rate (main before raised IndexError at 10 kHz on the first loss)."""
    losses = [(60.0, None, 0.008), (100.0, None, 0.012), (140.0, None, 0.020)]
    sim = simulate_run(default_config, length_m=200, speed_kmh=160, fs_hz=10000.0, seed=1, hard_spots=[],
                       contact_losses=losses)  # fmt: skip
    path = tmp_path / "fast.parquet"
    sim.write(path)
    found = sorted((e for e in analyze(path, default_config, keep_rows=False).events if e.kind == "contact_loss"),
                   key=lambda e: e.time_start_s)  # fmt: skip
    starts, ends = true_runs(sim.truth["contact_force_N"] <= 0)
    assert len(found) == len(starts) == 3
    for s, e, ev in zip(starts, ends, found, strict=True):
        assert abs(ev.duration_s + 1 / sim.fs_hz - (e - s) / sim.fs_hz) <= 0.001
