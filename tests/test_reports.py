"""Tests of ``ocsw report`` and ``ocsw compare`` (issue 7) on short simulated runs of one line.

Runs (800 m at 160 km/h, 5 kHz, one line: ``line_seed`` fixed, 200 m sections, masts):

- ``baseline``: seed 1, a hard spot at 300 m;
- ``repeat``: the same line again with another seed (new force, noise and dirt realisation);
- ``changed``: the repeat plus a new hard spot at 700 m and +30 % contact force over 400–600 m
  (two simulations with the same seed, the second with every force term × 1.3, blended in
  chainage with 15 m raised-cosine ramps — the simulator has no "raise the force between A and B"
  knob);
- ``opposite``: seed 1 in decreasing chainage.
"""

from __future__ import annotations

import json
import re
import shutil
from html.parser import HTMLParser
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from ocs_workbench.cli.compare_cmd import compare
from ocs_workbench.cli.report_cmd import report
from ocs_workbench.compare import LEVELS, compare_files
from ocs_workbench.config import load_config
from ocs_workbench.detect.events import SEVERITIES
from ocs_workbench.pipeline import analyze
from ocs_workbench.report import Binned
from ocs_workbench.simulate import ForceModel, simulate_run
from ocs_workbench.sinks.outputs import write_outputs

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
LENGTH_M, SPEED_KMH, LINE_SEED = 800.0, 160.0, 7
SECTION_M = 200.0
HARD_SPOT = (300.0, 800.0, 0.006)
NEW_HARD_SPOT = (700.0, 800.0, 0.006)
RAISED_M, RAISE, RAMP_M = (400.0, 600.0), 1.3, 15.0
OFFSET_M = 30.0
# mean 87 N (mid-window at 160 km/h), sigma 20 %: no random contact losses on these seeds
FORCE = ForceModel(b=75.0, sigma_ratio=0.2)


def _app() -> typer.Typer:
    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    app.command("report")(report)
    app.command("compare")(compare)
    return app


APP = _app()


@pytest.fixture(scope="session")
def cfg_path(tmp_path_factory) -> Path:
    text = (CONFIGS / "default.toml").read_text(encoding="utf-8")
    new, n = re.subn(r"(?m)^(\[sections\][^\n]*\n(?:#[^\n]*\n)*)length_m\s*=.*$", rf"\g<1>length_m = {SECTION_M}", text)
    if n == 0:
        assert "[sections]" not in text
        new = text + f"\n[sections]\nlength_m = {SECTION_M}\n"
    path = tmp_path_factory.mktemp("cfg") / "sections200.toml"
    path.write_text(new, encoding="utf-8")
    return path


def _sim(cfg, seed: int, run_id: str, *, direction: int = 1, hard_spots=(HARD_SPOT,), force=FORCE):
    return simulate_run(
        cfg,
        length_m=LENGTH_M,
        speed_kmh=SPEED_KMH,
        seed=seed,
        direction=direction,
        hard_spots=list(hard_spots),
        contact_losses=[],
        line_seed=LINE_SEED,
        force=force,
        run_id=run_id,
    )


def _raised_weight(c: np.ndarray) -> np.ndarray:
    a, b = RAISED_M
    w = np.clip((c - a) / RAMP_M, 0.0, 1.0) * np.clip((b - c) / RAMP_M, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * w)


def _analyse(sim, cfg, out_dir: Path, stem: str) -> Path:
    paths = sim.write(out_dir / f"{stem}.parquet")
    result = analyze(paths["run"], cfg, masts=paths["masts"])
    write_outputs(result, out_dir, stem, recording=False)
    return out_dir / f"{stem}.summary.json"


@pytest.fixture(scope="session")
def runs(cfg_path, tmp_path_factory) -> dict[str, Path]:
    cfg = load_config(cfg_path)
    out = tmp_path_factory.mktemp("runs")
    summaries = {
        "baseline": _analyse(_sim(cfg, 1, "baseline"), cfg, out, "baseline"),
        "repeat": _analyse(_sim(cfg, 2, "repeat"), cfg, out, "repeat"),
        "opposite": _analyse(_sim(cfg, 1, "opposite", direction=-1), cfg, out, "opposite"),
    }
    spots = (HARD_SPOT, NEW_HARD_SPOT)
    low = _sim(cfg, 2, "changed", hard_spots=spots)
    f = FORCE
    high_force = ForceModel(a=f.a * RAISE, b=f.b * RAISE, min_mean_N=f.min_mean_N * RAISE, sigma_ratio=f.sigma_ratio)
    high = _sim(cfg, 2, "changed", hard_spots=spots, force=high_force)
    w = _raised_weight(low.columns["chainage_m"])
    for name, col in low.columns.items():
        if name.endswith("_mm"):
            low.columns[name] = ((1.0 - w) * col + w * high.columns[name]).astype(col.dtype)
    summaries["changed"] = _analyse(low, cfg, out, "changed")
    # the same line with an odometer offset: every chainage (masts, the hard spot) +30 m
    shifted = simulate_run(
        cfg,
        length_m=LENGTH_M,
        speed_kmh=SPEED_KMH,
        seed=1,
        hard_spots=[(HARD_SPOT[0] + OFFSET_M, *HARD_SPOT[1:])],
        contact_losses=[],
        line_seed=LINE_SEED,
        force=FORCE,
        run_id="shifted",
        start_chainage_m=OFFSET_M,
    )
    summaries["shifted"] = _analyse(shifted, cfg, out, "shifted")
    return summaries


def _compare(*args: str):
    return CliRunner().invoke(APP, ["compare", *map(str, args)])


def _json(res) -> dict:
    return json.loads(res.stdout)


def _at_least(findings: list[dict], level: str) -> list[dict]:
    return [f for f in findings if LEVELS.index(f["level"]) >= LEVELS.index(level)]


def _units(comparison: dict, group: str, lo: float, hi: float) -> list[dict]:
    """Sections/spans lying within [lo, hi] m."""
    return [u for u in comparison[group] if u["chainage_start_m"] >= lo - 1e-6 and u["chainage_end_m"] <= hi + 1e-6]


def _bad_stats(unit: dict) -> set[str]:
    return {s["stat"] for s in unit["stats"] if LEVELS.index(s["level"]) >= LEVELS.index("regression")}


# --------------------------------------------------------------------------- compare


def test_same_run_twice_is_no_change(runs):
    res = _compare(runs["baseline"], runs["baseline"], "--json")
    assert res.exit_code == 0, res.output
    cmp = _json(res)
    assert cmp["findings"] == [] and cmp["verdict"]["level"] == "ok"
    assert all(e["status"] == "matched" and e["change_pct"] == 0 for e in cmp["events"])
    assert len(cmp["sections"]) == LENGTH_M / SECTION_M and cmp["spans"]


def test_repeat_run_of_the_same_line_has_no_regression(runs):
    res = _compare(runs["baseline"], runs["repeat"], "--json")
    assert res.exit_code == 0, res.output
    cmp = _json(res)
    assert _at_least(cmp["findings"], "warning") == [], cmp["findings"]
    # one line: the same masts bound the spans of both runs, and all of them are common
    masts = [{m for s in json.loads(runs[k].read_text())["spans"] for m in s["span"].split("-")}
             for k in ("baseline", "repeat")]  # fmt: skip
    assert masts[0] == masts[1] and cmp["alignment"]["common_masts"] == len(masts[0]) >= 10
    assert not cmp["alignment"]["stagger_mirrored"]
    hs = [e for e in cmp["events"] if e["kind"] == "hard_spot"]
    assert len(hs) == 1 and hs[0]["status"] == "matched" and abs(hs[0]["chainage_m"] - 300.0) < 1.0
    # the readable table (no --json) names every section and ends with the verdict
    text = _compare(runs["baseline"], runs["repeat"])
    assert text.exit_code == 0
    assert "NO REGRESSION" in text.stdout.splitlines()[-1] or "NO CHANGE" in text.stdout.splitlines()[-1]
    assert "400–600" in text.stdout


def test_new_hard_spot_and_raised_force_are_regressions_at_their_place(runs):
    res = _compare(runs["baseline"], runs["changed"], "--json")
    assert res.exit_code == 1, res.output
    cmp = _json(res)
    assert cmp["verdict"]["failed"] and cmp["verdict"]["level"] in ("regression", "critical")
    new = [e for e in cmp["events"] if e["status"] == "new" and e["kind"] == "hard_spot"]
    assert len(new) == 1 and abs(new[0]["chainage_m"] - NEW_HARD_SPOT[0]) < 1.0
    assert new[0]["level"] in ("regression", "critical") and new[0]["current"]["span"]
    old = [e for e in cmp["events"] if e["kind"] == "hard_spot" and e["status"] == "matched"]
    assert len(old) == 1 and abs(old[0]["chainage_m"] - HARD_SPOT[0]) < 1.0
    # raised force: the section 400-600 m, and every span inside it, regress in the mean force
    (raised,) = [s for s in cmp["sections"] if s["chainage_start_m"] == RAISED_M[0]]
    assert {"mean_N", "stat_max_N"} <= _bad_stats(raised)
    mean = next(s for s in raised["stats"] if s["stat"] == "mean_N")
    assert 20.0 < mean["delta_pct"] < 40.0
    inner = _units(cmp, "spans", RAISED_M[0] + RAMP_M, RAISED_M[1] - RAMP_M)
    assert inner and all("mean_N" in _bad_stats(u) for u in inner)
    # nothing before the raised stretch regresses; the section with the new hard spot does
    for group in ("sections", "spans"):
        for u in _units(cmp, group, 0.0, RAISED_M[0]):
            assert not _bad_stats(u), (u["id"], u["reason"])
    (last,) = [s for s in cmp["sections"] if s["chainage_start_m"] == 600.0]
    assert {"accel_max_m_s2", "force_max_wide_N"} & _bad_stats(last)
    assert "mean_N" not in _bad_stats(last)
    # spans between the raised stretch and the new hard spot (outside both) stay clean
    for u in _units(cmp, "spans", RAISED_M[1], NEW_HARD_SPOT[0] - 10.0):
        assert "mean_N" not in _bad_stats(u), (u["id"], u["reason"])


def test_opposite_direction_aligns_without_spurious_changes(runs):
    res = _compare(runs["baseline"], runs["opposite"], "--json")
    assert res.exit_code == 0, res.output
    cmp = _json(res)
    al = cmp["alignment"]
    assert al["stagger_mirrored"] and al["direction_baseline"] == 1 and al["direction_current"] == -1
    assert "|stagger|" in al["stagger_convention"]
    assert _at_least(cmp["findings"], "warning") == [], cmp["findings"]
    profile = [s for u in cmp["sections"] for s in u["stats"] if s["stat"] == "stagger_profile_m"]
    assert profile and all(s["delta"] is not None and s["delta"] < 0.01 for s in profile)
    hs = [e for e in cmp["events"] if e["kind"] == "hard_spot"]
    assert [e["status"] for e in hs] == ["matched"] and abs(hs[0]["offset_m"]) < 1.0
    # without mirroring, the profile would be off by twice the stagger: the convention matters
    base = compare_files(runs["baseline"], runs["opposite"])
    assert base["alignment"]["stagger_mirrored"]


def test_mast_ids_align_an_odometer_offset(runs):
    res = _compare(runs["baseline"], runs["shifted"], "--json")
    assert res.exit_code == 0, res.output
    cmp = _json(res)
    al = cmp["alignment"]
    assert al["by"] == "masts" and al["max_mast_offset_m"] == pytest.approx(OFFSET_M, abs=0.01)
    hs = [e for e in cmp["events"] if e["kind"] == "hard_spot"]
    assert [e["status"] for e in hs] == ["matched"] and abs(hs[0]["offset_m"]) < 1.0  # 30 m > 10 m tolerance
    assert _at_least(cmp["findings"], "regression") == []
    # spans are matched by mast id, i.e. the same place: statistics and stagger profile agree
    for u in cmp["spans"]:
        prof = next(s for s in u["stats"] if s["stat"] == "stagger_profile_m")
        assert prof["delta"] is None or prof["delta"] < 0.01, u["id"]
    assert not _at_least([{"level": u["level"]} for u in cmp["spans"]], "warning")
    # without the masts the same hard spot would be "resolved" here and "new" 30 m on
    off = compare_files(runs["baseline"], runs["shifted"], chainage_tol_m=10.0)
    assert off["alignment"]["by"] == "masts"


def test_fail_on_levels_and_exit_codes(runs):
    cmp = _json(_compare(runs["baseline"], runs["changed"], "--json"))
    worst = LEVELS.index(cmp["verdict"]["level"])
    for level in ("never", "info", "warning", "regression", "critical"):
        res = _compare(runs["baseline"], runs["changed"], "--fail-on", level)
        expected = 0 if level == "never" else int(worst >= LEVELS.index(level))
        assert res.exit_code == expected, (level, res.output)
    assert _compare(runs["baseline"], runs["repeat"], "--fail-on", "regression").exit_code == 0
    bad = _compare(runs["baseline"], runs["repeat"], "--fail-on", "sometimes")
    assert bad.exit_code == 2 and "never, info, warning, regression, critical" in bad.stderr
    assert _compare(runs["baseline"], runs["repeat"], "--tolerance", "mean=0.1").exit_code == 2


def test_junit_failures_are_exactly_the_regressions(runs, tmp_path):
    junit = tmp_path / "ci" / "compare.xml"
    res = _compare(runs["baseline"], runs["changed"], "--json", "--junit", junit)
    assert res.exit_code == 1
    cmp = _json(res)
    root = ET.parse(junit).getroot()
    assert root.tag == "testsuites"
    cases = root.findall(".//testcase")
    failures = root.findall(".//testcase/failure")
    regressions = _at_least(cmp["findings"], "regression")
    assert len(failures) == len(regressions) > 0
    assert int(root.get("failures")) == len(failures) and int(root.get("tests")) == len(cases)
    assert {f.get("type") for f in failures} <= {"regression", "critical"}
    n_checks = sum(len(u["stats"]) for g in ("sections", "spans") for u in cmp[g]) + len(cmp["events"])
    assert len(cases) >= n_checks
    failing_names = {tc.get("name") for tc in root.findall(".//testcase") if tc.find("failure") is not None}
    assert any(name.startswith("new hard_spot") for name in failing_names)
    # the repeat run: same testcases, no failures
    res = _compare(runs["baseline"], runs["repeat"], "--junit", junit)
    assert res.exit_code == 0
    assert ET.parse(junit).getroot().findall(".//failure") == []


def test_mismatched_inputs_exit_3(runs, tmp_path):
    # a summary without its siblings
    lonely = tmp_path / "lonely"
    lonely.mkdir()
    shutil.copy(runs["repeat"], lonely / "repeat.summary.json")
    res = _compare(runs["baseline"], lonely / "repeat.summary.json")
    assert res.exit_code == 3 and "missing" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert CliRunner().invoke(APP, ["report", str(lonely / "repeat.summary.json")]).exit_code == 3
    assert _compare(runs["baseline"], tmp_path / "nope.summary.json").exit_code == 3
    # another line (ocsw.line metadata) is an error unless allowed
    other = tmp_path / "other"
    other.mkdir()
    src = runs["repeat"].parent
    summary = json.loads(runs["repeat"].read_text())
    summary["header"]["metadata"]["ocsw.line"] = "ANOTHER-LINE"
    (other / "repeat.summary.json").write_text(json.dumps(summary))
    for name in summary["outputs"].values():
        if not name.endswith(".summary.json"):
            shutil.copy(src / name, other / name)
    res = _compare(runs["baseline"], other / "repeat.summary.json")
    assert res.exit_code == 3 and "--allow-different-lines" in res.stderr
    res = _compare(runs["baseline"], other / "repeat.summary.json", "--allow-different-lines", "--json")
    assert res.exit_code == 0
    assert any(f["where"] == "line" and f["level"] == "warning" for f in _json(res)["findings"])
    # results.parquet of another analysis beside the summary
    swapped = tmp_path / "swapped"
    shutil.copytree(src, swapped)
    shutil.copy(src / "baseline.results.parquet", swapped / "repeat.results.parquet")
    res = _compare(runs["baseline"], swapped / "repeat.summary.json")
    assert res.exit_code == 3 and "repeat.results.parquet" in res.stderr


# --------------------------------------------------------------------------- report


class _Doc(HTMLParser):
    """Collects what the report tests look at: svg elements, table rows by table id, links."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.svgs = 0
        self.svg_shapes = 0
        self.tables: dict[str, list[dict]] = {}
        self._table: list[str] = []
        self._row: dict | None = None
        self._cell: list[str] | None = None
        self.external: list[str] = []
        self.title = ""
        self._in_title = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag not in ("meta", "br", "line", "rect", "polygon", "clippath", "input"):
            self.stack.append(tag)
        for key in ("src", "href"):
            if a.get(key) and re.match(r"(https?:)?//", a[key]):
                self.external.append(a[key])
        if tag == "link" or tag == "script":
            self.external.append(tag)
        if tag == "svg":
            self.svgs += 1
        if tag in ("polygon", "line", "rect"):
            self.svg_shapes += 1
        if tag == "title" and "svg" not in self.stack[:-1]:
            self._in_title = True
        if tag == "table":
            self._table.append(a.get("id", ""))
            self.tables.setdefault(a.get("id", ""), [])
        if tag == "tr" and self._table:
            self._row = {"attrs": a, "cells": []}
        if tag in ("td", "th") and self._row is not None:
            self._cell = []
            self._row.setdefault("cell_attrs", []).append(a)

    def handle_endtag(self, tag):
        if tag in ("line", "rect", "polygon", "clippath"):
            return
        while self.stack:
            if self.stack.pop() == tag:
                break
        if tag == "title":
            self._in_title = False
        if tag in ("td", "th") and self._row is not None and self._cell is not None:
            self._row["cells"].append("".join(self._cell).strip())
            self._cell = None
        if tag == "tr" and self._row is not None and self._table:
            self.tables[self._table[-1]].append(self._row)
            self._row = None
        if tag == "table" and self._table:
            self._table.pop()

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)
        if self._in_title:
            self.title += data


@pytest.fixture(scope="module")
def html_report(runs, tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "line7.html"
    res = CliRunner().invoke(APP, ["report", str(runs["baseline"]), str(runs["changed"]), "--out", str(out)])
    assert res.exit_code == 0, res.output
    return out


def test_report_is_a_complete_offline_document(runs, html_report):
    text = html_report.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>") and text.rstrip().endswith("</html>")
    doc = _Doc()
    doc.feed(text)
    doc.close()
    assert "baseline" in doc.title and "changed" in doc.title
    assert doc.external == []  # no network: no scripts, stylesheets or remote images
    assert doc.svgs >= 5 and doc.svg_shapes > 100  # force, stagger, height, accel, event map
    summaries = [json.loads(runs[k].read_text()) for k in ("baseline", "changed")]
    for i, summary in enumerate(summaries):
        # header: input hash, thresholds with their standards, software version
        header = {r["cells"][0]: r["cells"][1] for r in doc.tables[f"header-{i}"] if len(r["cells"]) == 2}
        assert header["input sha256"] == summary["header"]["input_sha256"]
        assert summary["header"]["software"]["ocs_workbench"] in header["software (analysis)"]
        th_rows = doc.tables[f"thresholds-{i}"]
        names = {r["cells"][1]: r for r in th_rows[1:]}
        assert names["hard_spot_accel_m_s2"]["cells"][3] == summary["thresholds"]["detection"]["standard"]
        assert names["accel_filter"]["cells"][2] == summary["thresholds"]["accel_filter"]
        assert doc.tables[f"coverage-{i}"]
        # section table: one row per section, a pass/fail cell per check
        rows = [r for r in doc.tables[f"sections-{i}"] if r["attrs"].get("class", "").startswith("section-row")]
        assert [r["attrs"]["data-section"] for r in rows] == [str(s["section"]) for s in summary["sections"]]
        n_checks = len(summary["sections"][0]["checks"])
        for r, s in zip(rows, summary["sections"], strict=True):
            checks = [c for c in r["cell_attrs"] if "check" in c.get("class", "")]
            assert len(checks) == n_checks
            assert r["cells"][-1] == ("pass" if s["pass"] else "FAIL")
        spans = [r for r in doc.tables[f"spans-{i}"] if r["attrs"].get("class", "").startswith("span-row")]
        assert len(spans) == len(summary["spans"])
        # events: all of them, ranked (severity, then peak/threshold)
        events = [r["attrs"] for r in doc.tables[f"events-{i}"] if "data-rank" in r["attrs"]]
        assert len(events) == sum(summary["event_counts"]["by_kind"].values())
        assert [int(e["data-rank"]) for e in events] == list(range(1, len(events) + 1))
        keys = [(-SEVERITIES.index(e["data-severity"]), -float(e["data-ratio"] or 0)) for e in events]
        assert keys == sorted(keys)
        assert events[0]["data-severity"] == "critical"
    # the changed run shows its new hard spot on the map and in its event list
    changed_kinds = [(r["attrs"]["data-kind"], float(r["attrs"]["data-chainage"])) for r in doc.tables["events-1"][1:]]
    assert any(k == "hard_spot" and abs(c - NEW_HARD_SPOT[0]) < 1 for k, c in changed_kinds)
    assert re.search(r'class="marker" data-kind="hard_spot" data-severity="\w+" data-chainage="7\d\d\.', text)


def test_report_json_matches_the_html(runs, html_report):
    data = json.loads(html_report.with_suffix(".json").read_text(encoding="utf-8"))
    assert data["report_version"] == 1 and [r["label"] for r in data["runs"]] == ["baseline", "changed"]
    for run, key in zip(data["runs"], ("baseline", "changed"), strict=True):
        summary = json.loads(runs[key].read_text())
        assert run["header"]["input_sha256"] == summary["header"]["input_sha256"]
        assert len(run["files"]["results"]["sha256"]) == 64
        assert run["sections"] == summary["sections"]
        assert [e["rank"] for e in run["events"]] == list(range(1, len(run["events"]) + 1))
        force = run["series"]["force_stats_N"]
        assert 500 < len(force["chainage_m"]) <= 2000 and len(force["min"]) == len(force["max"])
        assert max(run["series"]["force_wide_N"]["max"]) > 500  # the hard-spot peak survives downsampling
        assert run["thresholds"]["detection"]["standard"]


def test_report_default_out_and_usage(runs, cfg_path, tmp_path, monkeypatch):
    # a run analysed without a mast table: no spans, the report and compare still work
    out = tmp_path / "nomasts"
    result = analyze(runs["baseline"].with_name("baseline.parquet"), load_config(cfg_path))
    write_outputs(result, out, "baseline", recording=False)
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(APP, ["report", str(out / "baseline.summary.json")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "report.html").is_file() and (tmp_path / "report.json").is_file()
    doc = _Doc()
    doc.feed((tmp_path / "report.html").read_text(encoding="utf-8"))
    assert "sections-0" in doc.tables and "spans-0" not in doc.tables and doc.svgs >= 5
    cmp = _json(_compare(runs["baseline"], out / "baseline.summary.json", "--json"))
    assert cmp["spans"] == [] and any(f["where"] == "spans" for f in cmp["findings"])
    assert cmp["alignment"]["by"] == "chainage" and cmp["verdict"]["exit_code"] == 0
    assert CliRunner().invoke(APP, ["report", str(runs["opposite"]), "--out", "r.json"]).exit_code == 2
    assert CliRunner().invoke(APP, ["report"]).exit_code == 2


def test_binned_envelope_streams_like_one_pass():
    rng = np.random.default_rng(0)
    x = np.sort(rng.uniform(0, 100, 5000))[::-1]  # decreasing chainage
    y = rng.normal(size=x.size)
    y[::97] = np.nan
    one = Binned(0.0, 1.0, 100)
    one.add(x, y)
    parts = Binned(0.0, 1.0, 100)
    for a in range(0, x.size, 333):
        parts.add(x[a : a + 333], y[a : a + 333])
    for key in ("min", "max", "count"):
        np.testing.assert_array_equal(getattr(one, key), getattr(parts, key))
    np.testing.assert_allclose(one.sum, parts.sum)
    k = np.floor(x).astype(int)
    ok = np.isfinite(y)
    for b in (0, 37, 99):
        sel = ok & (k == b)
        assert one.max[b] == y[sel].max() and one.min[b] == y[sel].min()
    env = one.envelope()
    assert len(env["x"]) == 100 and env["x"][0] == 0.5
