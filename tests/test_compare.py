"""Tests of ``ocsw compare`` (issue 7) on short simulated runs of one line (``line_runs``):
no change against itself, no regression on a repeat run, the new hard spot and the raised force
found where they are, alignment across directions and odometer offsets, exit codes and JUnit
output, and mismatched inputs refused. ``ocsw report``: ``test_reports``.
"""

from __future__ import annotations

import json
import shutil
from xml.etree import ElementTree as ET

import pytest
from line_runs import APP, HARD_SPOT, LENGTH_M, NEW_HARD_SPOT, OFFSET_M, RAISED_M, RAMP_M, SECTION_M
from line_runs import compare_cli as _compare
from line_runs import stdout_json as _json
from typer.testing import CliRunner

from ocs_workbench.compare import LEVELS, compare_files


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
