"""``ocsw analyze`` end to end on simulated runs with injected events (contract §3–4)."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

import ocs_workbench
from ocs_workbench.cli.main import app
from ocs_workbench.detect.events import ALARM_KINDS
from ocs_workbench.estimate.filters import lowpass
from ocs_workbench.model.response import build_model, response_matrices


@pytest.fixture
def run_files(dirty_run):
    """The dirty 800 m run of conftest (two hard spots, a contact loss, dropouts and spikes)."""
    return dirty_run


@pytest.fixture
def analysed(dirty_outputs):
    return dirty_outputs


def test_outputs_follow_the_contract(analysed, run_files, default_config):
    out_dir, _ = analysed
    results = pq.read_table(out_dir / "line7.results.parquet")
    assert results.column_names[:7] == [
        "time_s",
        "chainage_m",
        "contact_force_N",
        "contact_position_m",
        "wire_height_m",
        "accel_max_m_s2",
        "valid",
    ]
    run = pq.read_table(run_files["run"], columns=["time_s", "chainage_m"])
    np.testing.assert_array_equal(results.column("time_s").to_numpy(), run.column("time_s").to_numpy())
    assert results.schema.field("contact_force_N").metadata[b"unit"] == b"N"
    events = pd.read_csv(out_dir / "line7.events.csv")
    assert list(events.columns[:10]) == [
        "kind",
        "chainage_start_m",
        "chainage_end_m",
        "chainage_peak_m",
        "time_peak_s",
        "peak_value",
        "unit",
        "threshold",
        "severity",
        "span",
    ]
    summary = json.loads((out_dir / "line7.summary.json").read_text())
    f = summary["force"]
    assert f["stat_max_N"] == pytest.approx(f["mean_N"] + 3 * f["std_N"], rel=1e-12)
    assert f["stat_min_N"] == pytest.approx(f["mean_N"] - 3 * f["std_N"], rel=1e-12)
    truth = pq.read_table(run_files["truth"], columns=["contact_force_N"]).column(0).to_numpy()
    assert f["contact_loss_pct"] == pytest.approx(100 * np.mean(truth == 0.0), rel=0.2)  # the one 20 ms loss
    assert summary["header"]["input_sha256"] == hashlib.sha256(run_files["run"].read_bytes()).hexdigest()
    assert summary["header"]["software"]["ocs_workbench"] == ocs_workbench.__version__
    model = build_model(default_config)
    assert summary["model"]["cond_D"] == pytest.approx(response_matrices(model, default_config.sensors.laser_x_m).cond)
    np.testing.assert_allclose(summary["model"]["frequencies_hz"], model.frequencies_hz[:6], rtol=1e-12)
    assert summary["thresholds"]["detection"]["accel_band_hz"] == 200.0
    assert summary["coverage"]["valid_pct"] == 100.0  # dropouts hit one laser at a time: every row solvable
    assert summary["outputs"]["results"] == "line7.results.parquet"
    assert (
        summary["header"]["metadata"]["ocsw.run_id"]
        == pq.read_schema(run_files["run"]).metadata[b"ocsw.run_id"].decode()
    )
    masts = pd.read_csv(run_files["masts"]).sort_values("chainage_m")
    ids, at = masts.mast_id.tolist(), masts.chainage_m.tolist()
    end_m = run.column("chainage_m")[-1].as_py()
    spans = [f"{a}-{b}" for a, b, lo, hi in zip(ids, ids[1:], at, at[1:], strict=False) if hi > 0.0 and lo < end_m]
    assert [s["span"] for s in summary["spans"]] == spans
    assert [(s["chainage_start_m"], s["chainage_end_m"]) for s in summary["sections"]] == [(0.0, 1000.0)]


def test_every_injected_event_found_and_no_false_alarm(analysed, run_files):
    out_dir, _ = analysed
    events = pd.read_csv(out_dir / "line7.events.csv", keep_default_na=False)
    alarms = events[events.kind.isin(ALARM_KINDS)]
    for chainage, *_ in run_files["hard_spots"]:
        hits = alarms[(alarms.kind == "hard_spot") & ((alarms.chainage_peak_m - chainage).abs() < 10)]
        assert len(hits) == 1, (chainage, alarms)
        assert hits.span.iloc[0].startswith("M")
    for chainage, *_ in run_files["losses"]:
        assert ((alarms.kind == "contact_loss") & ((alarms.chainage_peak_m - chainage).abs() < 10)).sum() == 1
    injected = [c for c, *_ in run_files["hard_spots"] + run_files["losses"]]
    for _, ev in alarms.iterrows():  # every alarm is at an injected event (force_high at a hard spot's pulse)
        assert min(abs(ev.chainage_peak_m - c) for c in injected) < 10, ev.to_dict()
    # two hard spots (each with the force_high of its pulse) and the contact loss, nothing else
    assert sorted(alarms.kind) == ["contact_loss", "force_high", "force_high", "hard_spot", "hard_spot"]
    # every injected dropout is one sensor_dropout event of its laser, from its first to its last NaN sample
    truth_events = json.loads(run_files["events"].read_text())
    drops = sorted((e["column"], e["time_start_s"], e["time_end_s"]) for e in truth_events if e["kind"] == "dropout")
    assert len(drops) > 10
    found = events[events.kind == "sensor_dropout"]
    assert (found.severity == "info").all()
    summary = json.loads((out_dir / "line7.summary.json").read_text())
    times = pq.read_table(out_dir / "line7.results.parquet", columns=["time_s"]).column(0).to_numpy()
    dt = np.median(np.diff(times))
    rows = np.searchsorted(times, found.time_peak_s.to_numpy())  # a dropout's peak is its first sample
    n_samples = np.rint(found.peak_value.to_numpy() / dt).astype(int)  # its value: its duration, n * dt
    got = sorted(zip(found.detail, times[rows], times[rows + n_samples - 1], strict=True))
    assert len(got) == len(drops)
    for (col, t0, t1), (gcol, g0, g1) in zip(drops, got, strict=True):
        assert col == gcol and g0 == pytest.approx(t0, abs=1e-9) and g1 == pytest.approx(t1, abs=1e-9), (col, t0, t1)
    for col in summary["coverage"]["laser_dropout_samples"]:
        samples = sum(round((e[2] - e[1]) / dt) + 1 for e in drops if e[0] == col)
        assert summary["coverage"]["laser_dropout_samples"][col] == samples, col


def test_frame_laser_spikes_are_reported_like_strip_laser_spikes(analysed, run_files, default_config):
    out_dir, _ = analysed
    events = pd.read_csv(out_dir / "line7.events.csv", keep_default_na=False)
    summary = json.loads((out_dir / "line7.summary.json").read_text())
    truth = json.loads(run_files["events"].read_text())
    drops = [e for e in truth if e["kind"] == "dropout"]

    def visible(spike):  # a spike inside a dropout of its laser is NaN in the file: nothing to see
        return not any(d["column"] == spike["column"] and d["time_start_s"] - 1e-3 <= spike["time_s"] <= d["time_end_s"]
                       + 1e-3 for d in drops)  # fmt: skip

    spikes = [e for e in truth if e["kind"] == "spike" and visible(e)]
    frames = [las.column for las in default_config.sensors.frame_laser]
    columns = [las.column for las in default_config.sensors.laser] + frames
    injected = {col: sum(e["column"] == col for e in spikes) for col in columns}
    assert sum(injected[col] for col in frames) > 0, "the simulated run should put spikes on the frame lasers"
    for col in frames:  # spikes close together are one event; its value is their number
        found = events[(events.kind == "sensor_spike") & (events.detail == col)]
        assert found.peak_value.sum() == injected[col], (col, found.peak_value.sum(), injected[col])
        for e in spikes:
            if e["column"] == col:
                within = (found.time_start_s - 1e-9 <= e["time_s"]) & (e["time_s"] <= found.time_end_s + 1e-9)
                assert within.sum() == 1, (col, e)
    for col in columns:  # every visible spike removed, on the strip and on the frame lasers, and nothing else
        assert summary["coverage"]["laser_spikes_removed"][col] == injected[col], col
    assert summary["estimator"]["frame_spikes_removed"] == sum(
        summary["coverage"]["laser_spikes_removed"][col] for col in frames
    )


def test_statistics_within_one_percent_of_truth(analysed, run_files):
    out_dir, _ = analysed
    summary = json.loads((out_dir / "line7.summary.json").read_text())
    truth = pq.read_table(run_files["truth"]).to_pandas()
    fs = 1.0 / np.median(np.diff(truth.time_s))
    p20 = lowpass(truth.contact_force_N.to_numpy(), fs, 20.0)
    f = summary["force"]
    assert f["mean_N"] == pytest.approx(p20.mean(), rel=0.01)
    assert f["std_N"] == pytest.approx(p20.std(), rel=0.01)
    assert f["max_N"] == pytest.approx(p20.max(), rel=0.01)
    assert f["min_N"] == pytest.approx(p20.min(), rel=0.01, abs=1.0)


def test_python_api_matches_the_files(analysed, run_files, dirty_analysed):
    out_dir, _ = analysed
    result = dirty_analysed
    files = pq.read_table(out_dir / "line7.results.parquet").to_pandas()
    np.testing.assert_allclose(result.estimate.contact_force_N, files.contact_force_N, rtol=1e-12)
    events = pd.read_csv(out_dir / "line7.events.csv", keep_default_na=False)
    assert [(e.kind, e.detail, e.severity) for e in result.events] == list(
        zip(events.kind, events.detail, events.severity, strict=True)
    )
    np.testing.assert_allclose([e.chainage_peak_m for e in result.events], events.chainage_peak_m, rtol=1e-9)
    np.testing.assert_allclose([e.peak_value for e in result.events], events.peak_value, rtol=1e-9)


def test_fail_on_alarm_exits_1(run_files, tmp_path):
    res = CliRunner().invoke(
        app, ["-q", "analyze", str(run_files["run"]), "-o", str(tmp_path), "--no-recording", "--fail-on", "alarm"]
    )
    assert res.exit_code == 1
    res = CliRunner().invoke(app, ["analyze", str(run_files["run"]), "-o", str(tmp_path), "--fail-on", "alrm"])
    assert res.exit_code == 2 and "did you mean 'alarm'?" in res.stderr


def _one_line_error(res, code, text):
    assert res.exit_code == code, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and text in lines[0], res.stderr
    assert "Traceback" not in res.output


def test_bad_inputs_through_the_cli(run_files, tmp_path, default_toml):
    runner = CliRunner()
    res = runner.invoke(app, ["analyze", str(tmp_path / "nope.parquet"), "-o", str(tmp_path / "o")])
    _one_line_error(res, 3, "file not found")
    text = tmp_path / "text.parquet"
    text.write_text("not parquet")
    _one_line_error(
        runner.invoke(app, ["analyze", str(text), "-o", str(tmp_path / "o")]), 3, "not a readable Parquet file"
    )
    empty = tmp_path / "empty.parquet"
    pq.write_table(pq.read_table(run_files["run"]).slice(0, 0), empty)
    _one_line_error(runner.invoke(app, ["analyze", str(empty), "-o", str(tmp_path / "o")]), 3, "the run has no rows")
    zero = tmp_path / "zero.parquet"
    zero.write_bytes(b"")
    _one_line_error(runner.invoke(app, ["analyze", str(zero), "-o", str(tmp_path / "o")]), 3, "not a readable Parquet")
    half = tmp_path / "half.parquet"
    data = run_files["run"].read_bytes()
    half.write_bytes(data[: len(data) // 2])
    _one_line_error(runner.invoke(app, ["analyze", str(half), "-o", str(tmp_path / "o")]), 3, "not a readable Parquet")
    # a config that does not match the file's columns: the nearest column is suggested
    cfg_text = default_toml.read_text().replace('column = "laser_3_mm"', 'column = "laser_03_mm"')
    cfg = tmp_path / "other.toml"
    cfg.write_text(cfg_text)
    res = runner.invoke(app, ["analyze", str(run_files["run"]), "-c", str(cfg), "-o", str(tmp_path / "o")])
    _one_line_error(res, 3, "missing laser column 'laser_03_mm'; did you mean 'laser_3_mm'?")
    assert not (tmp_path / "o" / "line7.summary.json").exists()
    bad_cfg = tmp_path / "bad.toml"
    bad_cfg.write_text(cfg_text.replace("[slider]", "[slidr]"))
    _one_line_error(runner.invoke(app, ["analyze", str(run_files["run"]), "-c", str(bad_cfg)]), 2, "did you mean")


def test_unwritable_output_directory(run_files):
    """/proc refuses new entries even for root: a real unwritable location."""
    res = CliRunner().invoke(app, ["analyze", str(run_files["run"]), "-o", "/proc/ocsw-out", "--no-recording"])
    _one_line_error(res, 3, "cannot create output directory")


def test_output_directory_that_is_a_file_leaves_nothing_behind(run_files, tmp_path):
    target = tmp_path / "file"
    target.write_text("x")
    res = CliRunner().invoke(app, ["analyze", str(run_files["run"]), "-o", str(target), "--no-recording"])
    _one_line_error(res, 3, "output")
    assert target.read_text() == "x"


def test_failed_rerun_keeps_earlier_outputs(run_files, tmp_path):
    runner = CliRunner()
    ok = runner.invoke(app, ["analyze", str(run_files["run"]), "-o", str(tmp_path), "--no-recording"])
    assert ok.exit_code == 0
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    bad = runner.invoke(
        app,
        ["analyze", str(run_files["run"]), "-o", str(tmp_path), "--no-recording", "-c", str(tmp_path / "missing.toml")],
    )
    assert bad.exit_code == 2
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_console_script_runs(tmp_path):
    ocsw = os.path.join(os.path.dirname(sys.executable), "ocsw")
    out = subprocess.run([ocsw, "--help"], capture_output=True, text=True, check=False)
    assert out.returncode == 0
    for command in ("analyze", "demo", "simulate", "model"):
        assert command in out.stdout
    bad = subprocess.run([ocsw, "analyze", str(tmp_path / "none.parquet")], capture_output=True, text=True, check=False)
    assert bad.returncode == 3 and bad.stderr.count("\n") == 1


def test_lab_run_through_the_cli(tmp_path, paper_toml):
    """``ocsw simulate --holds`` makes a lab-rig run; ``analyze`` recovers the held weights."""
    holds = tmp_path / "holds.csv"
    holds.write_text("start_s,end_s,force_N,x_m\n1.0,3.0,110,-0.25\n4.0,6.0,150,0.2\n")
    run = tmp_path / "lab.parquet"
    runner = CliRunner()
    res = runner.invoke(app, ["simulate", str(run), "-c", str(paper_toml), "--holds", str(holds),
                              "--noise-um", "1", "--no-dirt"])  # fmt: skip
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["analyze", str(run), "-c", str(paper_toml), "-o", str(tmp_path / "o"),
                              "--no-recording"])  # fmt: skip
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "o" / "lab.summary.json").read_text())
    assert summary["force"]["max_N"] == pytest.approx(150.0, rel=0.005)
    assert summary["force"]["min_N"] == pytest.approx(0.0, abs=1.0)  # the tare window and the ends: no load
    bad = runner.invoke(app, ["simulate", str(tmp_path / "x.parquet"), "--holds", str(holds)])
    assert bad.exit_code == 2 and "needs frame = 'fixed'" in bad.stderr
