"""``ocsw compare``: a regression report between two analysed runs of the same line.

Works from the files alone (``summary.json``, ``events.csv``, ``results.parquet``). The two runs
are aligned by chainage — and, when both were analysed with a mast table, by mast id: the current
run's chainage is mapped piecewise-linearly onto the baseline's through the masts both know, so an
odometer offset does not move defects. A run in the opposite direction aligns the same way
(chainage is absolute); only the sign convention of the lateral position differs, so section and
span statistics compare |stagger| and the stagger profile is mirrored into the line frame
(positive to the right looking towards increasing chainage).

What is compared
----------------
- every section (matched by its chainage bounds) and every span (matched by its mast ids): each
  statistic of :data:`DEFAULT_TOLERANCES` with a tolerance ``max(rel·|baseline|, abs,
  limit_frac·|limit|, k·noise)``, where *noise* is the sampling standard error of the statistic
  for both runs (0–20 Hz force: N_eff = 2·band·duration independent samples; σ/√N for the mean,
  σ/√(2N) for σ, their combination for mean ± 3σ, 0.6·σ for extremes), ``k`` = ``noise_k``
  (default 4). Each statistic has a bad direction (σ up, height min down, mean force away from the
  centre of the configured mean-force window, ...);
- the stagger profile (line frame, 2 m bins): 95th percentile of |Δ| per section/span;
- events: matched per kind within ``chainage_tol_m`` (default 10 m, nearest first); a matched
  event has *worsened* when its magnitude (|peak|; depth below the limit for ``height_low``) grew
  by more than ``worsen_pct`` (default 10 %); unmatched events are *new* (current only) or
  *resolved* (baseline only).

Levels (:data:`LEVELS`, lowest first) — every finding gets one:

- ``info``: a change that is not a deterioration: improvements beyond tolerance, resolved
  events, new data-quality (severity info) events, statistics evaluable in one run only;
- ``warning``: a deterioration below regression grade: a new or worsened warning-severity event,
  a matched event whose severity tier rose while its peak stayed within tolerance, a limit
  crossed from pass to fail by a change within tolerance, coverage down beyond tolerance, the
  stagger profile moved beyond tolerance, differing thresholds, filters or lines;
- ``regression``: a new alarm-kind event of severity alarm, a worsened alarm-kind event now of
  severity alarm, a section/span statistic beyond tolerance in the bad direction (whether or not
  it now fails its limit);
- ``critical``: a new or worsened alarm-kind event of severity critical.

``--fail-on LEVEL`` (``never`` | ``info`` | ``warning`` | ``regression`` | ``critical``): exit 1
when any finding is at or above LEVEL (``never``: always 0).
"""

from __future__ import annotations

import bisect
import json
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

import numpy as np

from .. import __version__
from ..detect.events import ALARM_KINDS, SEVERITIES
from ..errors import InputDataError, UsageError
from .files import jsonable
from .report import STATISTICS, AnalysedRun, load_run, scan_results, write_text_atomic

COMPARISON_VERSION = 1
LEVELS = ("ok", "info", "warning", "regression", "critical")
FAIL_LEVELS = ("never", "info", "warning", "regression", "critical")
#: Event kinds whose peak is a minimum (worse = further below the threshold).
BELOW_KINDS = ("height_low",)
#: Section/span check that belongs to each statistic (``checks`` in the summary).
STAT_CHECK = {
    "mean_N": "mean_force",
    "std_N": "std_force",
    "stat_min_N": "stat_min_force",
    "force_max_wide_N": "max_force",
    "contact_loss_pct": "contact_loss",
    "height_min_m": "height",
    "height_max_m": "height_max",
    "stagger_max_abs_m": "stagger",
    "accel_max_m_s2": "hard_spot",
    "coverage_pct": "coverage",
}
PROFILE_BIN_M = 2.0
EXTREME_SE_RATIO = 0.6


@dataclass(frozen=True)
class Tolerance:
    """How much a statistic may change before it counts, and which way is bad.

    The tolerance is ``max(rel·|baseline|, abs, limit_frac·|limit|, noise_k·noise)``; ``noise``
    names the sampling-error model (``mean``, ``std``, ``stat``, ``extreme`` or None); ``bad`` is
    ``up``, ``down`` or ``away`` (from the centre of the mean-force window); ``level`` is the
    level of a bad change beyond tolerance.
    """

    rel: float = 0.0
    abs: float = 0.0
    limit_frac: float = 0.0
    noise: str | None = None
    bad: str = "up"
    level: str = "regression"


DEFAULT_TOLERANCES: dict[str, Tolerance] = {
    "mean_N": Tolerance(rel=0.05, abs=2.0, noise="mean", bad="away"),
    "std_N": Tolerance(rel=0.10, abs=2.0, noise="std"),
    "max_N": Tolerance(rel=0.10, abs=10.0, noise="extreme"),
    "min_N": Tolerance(rel=0.10, abs=10.0, noise="extreme", bad="down"),
    "stat_max_N": Tolerance(rel=0.05, abs=5.0, noise="stat"),
    "stat_min_N": Tolerance(rel=0.05, abs=5.0, noise="stat", bad="down"),
    "contact_loss_pct": Tolerance(abs=0.1),
    "force_max_wide_N": Tolerance(rel=0.10, abs=20.0, noise="extreme"),
    "height_min_m": Tolerance(abs=0.05, bad="down"),
    "height_max_m": Tolerance(abs=0.05),
    "stagger_max_abs_m": Tolerance(abs=0.02),
    "accel_max_m_s2": Tolerance(rel=0.25, limit_frac=0.3),
    "coverage_pct": Tolerance(abs=5.0, bad="down", level="warning"),
    "stagger_profile_m": Tolerance(abs=0.02, level="warning"),
}
_UNITS = {key: unit for key, _, unit in STATISTICS} | {"stagger_profile_m": "m"}


def level_index(level: str) -> int:
    return LEVELS.index(level)


def parse_tolerances(specs: list[str] | None) -> dict[str, Tolerance]:
    """``STAT=REL[,ABS]`` overrides (REL a fraction, e.g. ``mean_N=0.08,3``) onto the defaults."""
    out = dict(DEFAULT_TOLERANCES)
    for spec in specs or []:
        name, sep, value = spec.partition("=")
        name = name.strip()
        if not sep or name not in out:
            from ..errors import suggest

            hint = suggest(name, list(out)) if name else ""
            raise UsageError(f"--tolerance {spec!r}: expected STAT=REL[,ABS] with STAT one of the statistics{hint}")
        parts = [p.strip() for p in value.split(",")]
        try:
            nums = [float(p) for p in parts if p]
        except ValueError:
            raise UsageError(f"--tolerance {spec!r}: REL and ABS must be numbers") from None
        if not 1 <= len(nums) <= 2 or any(not (math.isfinite(v) and v >= 0) for v in nums):
            raise UsageError(f"--tolerance {spec!r}: expected one or two numbers >= 0")
        out[name] = replace(out[name], rel=nums[0], **({"abs": nums[1]} if len(nums) == 2 else {}))
    return out


# --------------------------------------------------------------------------- alignment


@dataclass
class Alignment:
    """Maps current-run chainage onto the baseline's (identity, or piecewise linear by masts)."""

    by: str
    common_masts: int
    max_mast_offset_m: float
    _xc: np.ndarray | None = None
    _xb: np.ndarray | None = None

    def __call__(self, c: np.ndarray | float) -> np.ndarray | float:
        if self._xc is None:
            return c
        x = np.asarray(c, dtype=float)
        xc, xb = self._xc, self._xb
        assert xb is not None
        out = np.interp(x, xc, xb)
        out = np.where(x < xc[0], x + (xb[0] - xc[0]), out)
        out = np.where(x > xc[-1], x + (xb[-1] - xc[-1]), out)
        return float(out) if np.ndim(c) == 0 else out


def align(base: AnalysedRun, cur: AnalysedRun, notes: list[dict]) -> Alignment:
    bm, cm = dict(base.masts), dict(cur.masts)
    if not bm or not cm:
        return Alignment("chainage", 0, 0.0)
    common = sorted(set(bm) & set(cm), key=lambda k: cm[k])
    if len(common) < 2:
        notes.append(
            _note(
                "warning",
                "alignment",
                "both runs have masts but fewer than two mast ids in common: aligned by chainage only",
            )
        )
        return Alignment("chainage", len(common), 0.0)
    xc = np.array([cm[k] for k in common])
    xb = np.array([bm[k] for k in common])
    if np.any(np.diff(xb) <= 0) or np.any(np.diff(xc) <= 0):
        notes.append(
            _note(
                "warning",
                "alignment",
                "the common masts are not in the same order in both runs: aligned by chainage only",
            )
        )
        return Alignment("chainage", len(common), 0.0)
    offset = float(np.max(np.abs(xb - xc)))
    if offset < 1e-6:
        return Alignment("chainage (mast positions agree)", len(common), offset)
    notes.append(
        _note(
            "info",
            "alignment",
            f"current chainage mapped onto the baseline's through {len(common)} common masts "
            f"(largest mast offset {offset:.2f} m)",
        )
    )
    return Alignment("masts", len(common), offset, xc, xb)


# --------------------------------------------------------------------------- statistics


def _note(level: str, where: str, message: str) -> dict[str, Any]:
    return {"level": level, "group": "inputs", "where": where, "what": "note", "message": message}


def _se(stat: dict[str, Any], model: str | None, band_hz: float, fs_hz: float) -> float:
    """Sampling standard error of a force statistic of one section/span (0 when unknown)."""
    sd = stat.get("std_N")
    if model is None or sd is None or not math.isfinite(sd):
        return 0.0
    if model == "extreme":
        return EXTREME_SE_RATIO * sd
    n_rows, cov = stat.get("n_rows") or 0, stat.get("coverage_pct") or 0.0
    if fs_hz <= 0 or n_rows <= 0:
        return 0.0
    n_eff = max(2.0 * band_hz * n_rows * cov / 100.0 / fs_hz, 1.0)
    se_mean, se_std = sd / math.sqrt(n_eff), sd / math.sqrt(2.0 * n_eff)
    return {"mean": se_mean, "std": se_std, "stat": math.hypot(se_mean, 3.0 * se_std)}.get(model, 0.0)


def _limit(stat: dict[str, Any], check: str | None) -> float | None:
    chk = (stat.get("checks") or {}).get(check or "") or {}
    for key in ("max", "min"):
        if chk.get(key) is not None:
            return float(chk[key])
    return None


def _check_pass(stat: dict[str, Any], check: str | None) -> bool | None:
    chk = (stat.get("checks") or {}).get(check or "") or {}
    return chk.get("pass")


def _mean_centre(limits: dict[str, Any], speed: float | None) -> float | None:
    try:
        a, lo, hi = limits["mean_force_a"], limits["mean_force_lower_N"], limits["mean_force_upper_N"]
    except (KeyError, TypeError):
        return None
    if speed is None or not math.isfinite(speed):
        return None
    return a * speed * speed + (lo + hi) / 2.0


def _f(v: Any) -> float | None:
    if v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def compare_stat(
    key: str,
    b: dict[str, Any],
    c: dict[str, Any],
    tol: Tolerance,
    ctx: dict[str, Any],
) -> dict[str, Any]:
    """One statistic of one section/span: values, change, tolerance, level and reason."""
    vb, vc = _f(b.get(key)), _f(c.get(key))
    check = STAT_CHECK.get(key)
    pb, pc = _check_pass(b, check), _check_pass(c, check)
    out: dict[str, Any] = {
        "stat": key,
        "unit": _UNITS.get(key, ""),
        "baseline": vb,
        "current": vc,
        "delta": None,
        "delta_pct": None,
        "tolerance": None,
        "bad_direction": tol.bad,
        "check": check,
        "baseline_pass": pb,
        "current_pass": pc,
        "level": "ok",
        "reason": "",
    }
    if vb is None or vc is None:
        if (vb is None) != (vc is None):
            out["level"] = "info"
            out["reason"] = f"evaluable in the {'current' if vb is None else 'baseline'} run only"
        return out
    d = vc - vb
    se_b = _se(b, tol.noise, ctx["band_hz"], ctx["fs_b"])
    se_c = _se(c, tol.noise, ctx["band_hz"], ctx["fs_c"])
    limit = _limit(c, check)
    if limit is None:
        limit = _limit(b, check)
    parts = {
        "rel": tol.rel * abs(vb),
        "abs": tol.abs,
        "limit": tol.limit_frac * abs(limit) if limit is not None else 0.0,
        "noise": ctx["noise_k"] * math.hypot(se_b, se_c),
    }
    t = max(parts.values())
    out.update(delta=d, delta_pct=100.0 * d / abs(vb) if vb else None, tolerance=t)
    out["tolerance_from"] = max(parts, key=lambda k: parts[k])
    if tol.bad == "away":
        centre = _mean_centre(ctx["limits"], _f(c.get("speed_kmh")) or _f(b.get("speed_kmh")))
        bad = abs(vc - centre) > abs(vb - centre) if centre is not None else True
        if centre is not None:
            out["reference"] = centre
    else:
        bad = d > 0 if tol.bad == "up" else d < 0
    beyond = abs(d) > t
    flip = pb is True and pc is False
    unit = out["unit"]
    change = f"{_fmt(vb, unit)} → {_fmt(vc, unit)} ({_signed(d, unit)}, tolerance ±{_fmt(t, unit)})"
    if beyond and bad:
        out["level"] = tol.level
        out["reason"] = f"worse beyond tolerance: {change}" + (f"; now fails '{check}'" if flip else "")
    elif flip:
        out["level"] = "warning"
        out["reason"] = f"crossed its limit '{check}' by a change within tolerance: {change}"
    elif beyond:
        out["level"] = "info"
        out["reason"] = f"changed beyond tolerance in the good direction: {change}"
    elif pb is False and pc is True:
        out["level"] = "info"
        out["reason"] = f"now passes '{check}': {change}"
    return out


def _fmt(v: float | None, unit: str) -> str:
    if v is None:
        return "–"
    if unit == "m":
        return f"{v * 1000:.0f} mm" if abs(v) < 1.0 else f"{v:.3f} m"
    if unit == "%":
        return f"{v:.2f} %"
    return f"{v:.1f} {unit}"


def _signed(v: float, unit: str) -> str:
    return ("+" if v >= 0 else "−") + _fmt(abs(v), unit)


def _profile(run: AnalysedRun, mapping: Alignment | None) -> dict[int, float]:
    """Line-frame stagger: mean per 2 m bin of (mapped) chainage, valid rows only."""
    return scan_results(run, profile_bin_m=PROFILE_BIN_M, mapping=mapping)["profile"]


def _profile_stat(pb: dict[int, float], pc: dict[int, float], lo: float, hi: float, tol: Tolerance) -> dict:
    k0, k1 = math.floor(lo / PROFILE_BIN_M), math.ceil(hi / PROFILE_BIN_M)
    diffs = [abs(pc[k] - pb[k]) for k in range(k0, k1) if k in pb and k in pc]
    out: dict[str, Any] = {
        "stat": "stagger_profile_m",
        "unit": "m",
        "baseline": None,
        "current": None,
        "delta": None,
        "delta_pct": None,
        "tolerance": tol.abs,
        "bad_direction": "up",
        "check": None,
        "baseline_pass": None,
        "current_pass": None,
        "level": "ok",
        "reason": "",
        "bins_compared": len(diffs),
    }
    if not diffs:
        return out
    p95 = float(np.percentile(diffs, 95))
    out["delta"] = p95
    if p95 > tol.abs:
        out["level"] = tol.level
        out["reason"] = (
            f"stagger profile moved: 95th percentile of |Δ| over {PROFILE_BIN_M:g} m bins is "
            f"{_fmt(p95, 'm')} (tolerance {_fmt(tol.abs, 'm')})"
        )
    return out


def _compare_units(
    kind: str,
    base_rows: list[dict],
    cur_rows: list[dict],
    tolerances: dict[str, Tolerance],
    ctx: dict[str, Any],
    profiles: tuple[dict, dict] | None,
) -> list[dict[str, Any]]:
    def key(row: dict) -> Any:
        if kind == "span":
            return str(row.get("span"))
        return (round(float(row["chainage_start_m"]), 3), round(float(row["chainage_end_m"]), 3))

    cur_by = {key(r): r for r in cur_rows}
    base_by = {key(r): r for r in base_rows}
    out = []
    for k in sorted(set(base_by) | set(cur_by), key=lambda k: _start(base_by.get(k) or cur_by[k])):
        b, c = base_by.get(k), cur_by.get(k)
        row = b or c
        assert row is not None
        entry: dict[str, Any] = {
            "kind": kind,
            "id": str(row.get(kind)),
            "chainage_start_m": float(row["chainage_start_m"]),
            "chainage_end_m": float(row["chainage_end_m"]),
            "baseline_pass": b.get("pass") if b else None,
            "current_pass": c.get("pass") if c else None,
            "stats": [],
        }
        if b is None or c is None:
            entry["level"] = "info"
            entry["reason"] = f"covered by the {'current' if b is None else 'baseline'} run only"
            out.append(entry)
            continue
        for stat in tolerances:
            if stat == "stagger_profile_m":
                continue
            if stat in b or stat in c:
                entry["stats"].append(compare_stat(stat, b, c, tolerances[stat], ctx))
        if profiles is not None and "stagger_profile_m" in tolerances:
            entry["stats"].append(
                _profile_stat(
                    profiles[0],
                    profiles[1],
                    entry["chainage_start_m"],
                    entry["chainage_end_m"],
                    tolerances["stagger_profile_m"],
                )
            )
        entry["level"] = max((s["level"] for s in entry["stats"]), key=level_index, default="ok")
        entry["reason"] = "; ".join(f"{s['stat']}: {s['reason']}" for s in entry["stats"] if s["level"] != "ok")
        out.append(entry)
    return out


def _start(row: dict) -> float:
    return float(row["chainage_start_m"])


# --------------------------------------------------------------------------- events


def _magnitude(ev: dict[str, Any]) -> float:
    peak, thr = ev["peak_value"], ev["threshold"]
    if ev["kind"] in BELOW_KINDS and math.isfinite(thr):
        return thr - peak
    return abs(peak)


def _event_brief(ev: dict[str, Any], mapping: Alignment | None = None) -> dict[str, Any]:
    m = mapping or (lambda c: c)
    return {
        "chainage_peak_m": float(m(ev["chainage_peak_m"])),
        "chainage_start_m": float(m(ev["chainage_start_m"])) if math.isfinite(ev["chainage_start_m"]) else None,
        "chainage_end_m": float(m(ev["chainage_end_m"])) if math.isfinite(ev["chainage_end_m"]) else None,
        "peak_value": ev["peak_value"],
        "unit": ev.get("unit", ""),
        "threshold": ev["threshold"],
        "severity": ev["severity"],
        "span": ev.get("span", ""),
        "detail": ev.get("detail", ""),
    }


def _new_level(kind: str, severity: str) -> str:
    if kind in ALARM_KINDS:
        return {"critical": "critical", "alarm": "regression", "warning": "warning"}.get(severity, "info")
    return "warning" if SEVERITIES.index(severity) >= SEVERITIES.index("warning") else "info"


def _near_pairs(
    base: list[dict[str, Any]], cur: list[dict[str, Any]], cur_c: list[float], tol: float
) -> list[tuple[float, int, int]]:
    """(distance, baseline index, current index) of same-kind events within ``tol``, nearest first."""
    by_kind: dict[str, list[tuple[float, int]]] = {}
    for j, ec in enumerate(cur):
        by_kind.setdefault(ec["kind"], []).append((cur_c[j], j))
    for lst in by_kind.values():
        lst.sort()
    pairs = []
    for i, eb in enumerate(base):
        lst = by_kind.get(eb["kind"])
        if not lst:
            continue
        c = eb["chainage_peak_m"]
        k = bisect.bisect_left(lst, (c - tol, -1))
        while k < len(lst) and lst[k][0] <= c + tol:
            pairs.append((abs(lst[k][0] - c), i, lst[k][1]))
            k += 1
    pairs.sort()
    return pairs


def compare_events(
    base: list[dict[str, Any]],
    cur: list[dict[str, Any]],
    mapping: Alignment,
    chainage_tol_m: float,
    worsen_pct: float,
) -> list[dict[str, Any]]:
    """Match events per kind within ``chainage_tol_m`` (nearest pairs first); classify each."""
    base = [e for e in base if math.isfinite(e["chainage_peak_m"])]
    cur = [e for e in cur if math.isfinite(e["chainage_peak_m"])]
    cur_c = [float(mapping(e["chainage_peak_m"])) for e in cur]
    out: list[dict[str, Any]] = []
    used_b: set[int] = set()
    used_c: set[int] = set()
    pairs = _near_pairs(base, cur, cur_c, chainage_tol_m)
    for _dist, i, j in pairs:
        if i in used_b or j in used_c:
            continue
        used_b.add(i)
        used_c.add(j)
        eb, ec = base[i], cur[j]
        mb, mc = _magnitude(eb), _magnitude(ec)
        sb, sc = SEVERITIES.index(eb["severity"]), SEVERITIES.index(ec["severity"])
        change = 100.0 * (mc - mb) / abs(mb) if mb else None
        worse = (change is not None and change > worsen_pct) or (mb <= 0 < mc)
        better = change is not None and change < -worsen_pct
        entry = {
            "status": "matched",
            "kind": eb["kind"],
            "chainage_m": eb["chainage_peak_m"],
            "offset_m": cur_c[j] - eb["chainage_peak_m"],
            "baseline": _event_brief(eb),
            "current": _event_brief(ec, mapping),
            "change_pct": change,
            "worsened": bool(worse),
            "level": "ok",
            "reason": "",
        }
        what = f"{eb['kind']} at {eb['chainage_peak_m']:.1f} m"
        vals = f"{eb['peak_value']:.4g} → {ec['peak_value']:.4g} {ec.get('unit', '')}"
        sev = f"{eb['severity']} → {ec['severity']}"
        if worse:
            if eb["kind"] in ALARM_KINDS:
                entry["level"] = {"critical": "critical", "alarm": "regression"}.get(ec["severity"], "warning")
                if ec["severity"] == "info":
                    entry["level"] = "info"
            else:
                entry["level"] = "warning" if sc >= SEVERITIES.index("warning") else "info"
            pct = "" if change is None else f" ({change:+.1f} %, tolerance {worsen_pct:g} %)"
            entry["reason"] = f"worsened {what}: {vals}{pct}, severity {sev}"
        elif sc > sb:
            entry["level"] = "warning" if sc >= SEVERITIES.index("warning") else "info"
            entry["reason"] = f"severity of {what} rose ({sev}) with the peak within tolerance: {vals}"
        elif better or sc < sb:
            entry["level"] = "info"
            entry["reason"] = f"improved {what}: {vals}, severity {sev}"
        out.append(entry)
    for j, ec in enumerate(cur):
        if j in used_c:
            continue
        out.append(
            {
                "status": "new",
                "kind": ec["kind"],
                "chainage_m": cur_c[j],
                "baseline": None,
                "current": _event_brief(ec, mapping),
                "change_pct": None,
                "worsened": False,
                "level": _new_level(ec["kind"], ec["severity"]),
                "reason": f"new {ec['kind']} ({ec['severity']}) at {cur_c[j]:.1f} m"
                + (f" in span {ec['span']}" if ec.get("span") else "")
                + f": {ec['peak_value']:.4g} {ec.get('unit', '')} (threshold {ec['threshold']:.4g})",
            }
        )
    for i, eb in enumerate(base):
        if i in used_b:
            continue
        out.append(
            {
                "status": "resolved",
                "kind": eb["kind"],
                "chainage_m": eb["chainage_peak_m"],
                "baseline": _event_brief(eb),
                "current": None,
                "change_pct": None,
                "worsened": False,
                "level": "info",
                "reason": f"resolved {eb['kind']} ({eb['severity']}) at {eb['chainage_peak_m']:.1f} m",
            }
        )
    out.sort(key=lambda e: (-level_index(e["level"]), e["chainage_m"]))
    return out


# --------------------------------------------------------------------------- the comparison


def _describe(run: AnalysedRun) -> dict[str, Any]:
    h = run.header
    return {
        "summary": str(run.summary_path),
        "run_id": run.run_id,
        "line": run.line,
        "track": run.metadata.get("ocsw.track"),
        "started_at": run.metadata.get("ocsw.started_at"),
        "input_sha256": h.get("input_sha256"),
        "direction": run.direction,
        "chainage_range_m": list(run.chainage_range_m),
        "software": (h.get("software") or {}).get("ocs_workbench"),
    }


def _threshold_diffs(b: dict[str, Any], c: dict[str, Any]) -> list[str]:
    diffs = []
    for group in ("detection", "limits"):
        gb, gc = b.get(group) or {}, c.get(group) or {}
        for k in sorted(set(gb) | set(gc)):
            if gb.get(k) != gc.get(k):
                diffs.append(f"{group}.{k}: {gb.get(k)!r} → {gc.get(k)!r}")
    for k in ("accel_filter", "force_filter"):
        if b.get(k) != c.get(k):
            diffs.append(f"{k}: {b.get(k)!r} → {c.get(k)!r}")
    return diffs


def compare_runs(
    base: AnalysedRun,
    cur: AnalysedRun,
    *,
    fail_on: str = "regression",
    chainage_tol_m: float = 10.0,
    worsen_pct: float = 10.0,
    tolerances: dict[str, Tolerance] | None = None,
    noise_k: float = 4.0,
    allow_different_lines: bool = False,
    profiles: bool = True,
) -> dict[str, Any]:
    """Compare two analysed runs; returns the machine-readable comparison (see module doc)."""
    if fail_on not in FAIL_LEVELS:
        raise UsageError(f"--fail-on: must be one of {', '.join(FAIL_LEVELS)}, got {fail_on!r}")
    if not (chainage_tol_m >= 0 and worsen_pct >= 0 and noise_k >= 0):
        raise UsageError("compare: chainage tolerance, worsen percentage and noise factor must be >= 0")
    tolerances = dict(DEFAULT_TOLERANCES if tolerances is None else tolerances)
    notes: list[dict[str, Any]] = []
    if base.line and cur.line and base.line != cur.line:
        if not allow_different_lines:
            raise InputDataError(
                f"{cur.summary_path}: line {cur.line!r} is not the baseline's line {base.line!r} "
                "(ocsw.line metadata); use --allow-different-lines to compare anyway"
            )
        notes.append(_note("warning", "line", f"different lines compared: {base.line} vs {cur.line}"))
    elif not (base.line and cur.line):
        notes.append(_note("info", "line", "ocsw.line metadata missing in one or both runs: line not checked"))
    diffs = _threshold_diffs(base.summary.get("thresholds") or {}, cur.summary.get("thresholds") or {})
    if diffs:
        notes.append(_note("warning", "thresholds", "thresholds or filters differ: " + "; ".join(diffs)))
    lb = ((base.summary.get("header") or {}).get("config") or {}).get("sections", {}).get("length_m")
    lc = ((cur.summary.get("header") or {}).get("config") or {}).get("sections", {}).get("length_m")
    if lb is not None and lc is not None and lb != lc:
        notes.append(
            _note(
                "warning",
                "sections",
                f"section lengths differ ({lb} m vs {lc} m): only sections with the same bounds are compared",
            )
        )
    mapping = align(base, cur, notes)
    mirrored = base.direction != cur.direction
    if mirrored:
        notes.append(
            _note(
                "info",
                "direction",
                "runs in opposite directions: statistics compare |stagger|; the stagger "
                "profile is mirrored into the line frame",
            )
        )
    band = (base.summary.get("force") or {}).get("band_hz") or [0.0, 20.0]
    ctx = {
        "band_hz": float(band[1]),
        "fs_b": base.fs_hz,
        "fs_c": cur.fs_hz,
        "noise_k": noise_k,
        "limits": (base.summary.get("thresholds") or {}).get("limits") or {},
    }
    prof = (_profile(base, None), _profile(cur, mapping)) if profiles else None
    if prof is not None and (not prof[0] or not prof[1]):
        prof = None
    sections = _compare_units("section", base.sections, cur.sections, tolerances, ctx, prof)
    spans = _compare_units("span", base.spans, cur.spans, tolerances, ctx, prof) if base.spans and cur.spans else []
    if bool(base.spans) != bool(cur.spans):
        notes.append(_note("info", "spans", "only one run was analysed with a mast table: spans not compared"))
    if not any(s["stats"] for s in sections) and not any(s["stats"] for s in spans):
        rb, rc = base.chainage_range_m, cur.chainage_range_m
        raise InputDataError(
            f"{cur.summary_path}: the runs share no section or span (baseline {rb[0]:.0f}–{rb[1]:.0f} m, "
            f"current {rc[0]:.0f}–{rc[1]:.0f} m)"
        )
    events = compare_events(base.events, cur.events, mapping, chainage_tol_m, worsen_pct)
    findings = list(notes)
    for group, units in (("sections", sections), ("spans", spans)):
        for u in units:
            where = f"{u['kind']} {u['id']} ({u['chainage_start_m']:.0f}–{u['chainage_end_m']:.0f} m)"
            if not u["stats"] and u["level"] != "ok":
                findings.append(
                    {"level": u["level"], "group": group, "where": where, "what": "coverage", "message": u["reason"]}
                )
            for s in u["stats"]:
                if s["level"] != "ok":
                    findings.append(
                        {"level": s["level"], "group": group, "where": where, "what": s["stat"], "message": s["reason"]}
                    )
    for e in events:
        if e["level"] != "ok":
            findings.append(
                {
                    "level": e["level"],
                    "group": "events",
                    "where": f"{e['chainage_m']:.1f} m",
                    "what": f"{e['status']} {e['kind']}",
                    "message": e["reason"],
                }
            )
    findings.sort(key=lambda f: -level_index(f["level"]))
    counts = {lev: sum(f["level"] == lev for f in findings) for lev in LEVELS[1:]}
    worst = max((f["level"] for f in findings), key=level_index, default="ok")
    failed = fail_on != "never" and level_index(worst) >= level_index(fail_on) if findings else False
    ev_counts = {st: sum(e["status"] == st for e in events) for st in ("new", "resolved", "matched")}
    ev_counts["worsened"] = sum(e["worsened"] for e in events)
    return {
        "comparison_version": COMPARISON_VERSION,
        "generated_by": {"ocs_workbench": __version__},
        "baseline": _describe(base),
        "current": _describe(cur),
        "alignment": {
            "by": mapping.by,
            "common_masts": mapping.common_masts,
            "max_mast_offset_m": mapping.max_mast_offset_m,
            "direction_baseline": base.direction,
            "direction_current": cur.direction,
            "stagger_mirrored": mirrored,
            "stagger_convention": "section/span statistics compare |stagger| (direction-independent); the "
            "stagger profile is compared in the line frame (positive to the right looking towards increasing "
            "chainage), i.e. a run in decreasing chainage is mirrored",
        },
        "settings": {
            "fail_on": fail_on,
            "chainage_tol_m": chainage_tol_m,
            "worsen_pct": worsen_pct,
            "noise_k": noise_k,
            "tolerances": {k: asdict(v) for k, v in tolerances.items()},
            "levels": list(LEVELS[1:]),
        },
        "sections": sections,
        "spans": spans,
        "events": events,
        "event_counts": ev_counts,
        "findings": findings,
        "counts": counts,
        "verdict": {
            "level": worst,
            "fail_on": fail_on,
            "failed": bool(failed),
            "exit_code": 1 if failed else 0,
            "text": _verdict_text(worst, counts, fail_on, failed),
        },
    }


def _verdict_text(worst: str, counts: dict[str, int], fail_on: str, failed: bool) -> str:
    found = ", ".join(f"{n} {lev}" for lev, n in reversed(list(counts.items())) if n) or "no changes"
    head = {"critical": "CRITICAL", "regression": "REGRESSION", "warning": "WARNINGS", "info": "NO REGRESSION"}.get(
        worst, "NO CHANGE"
    )
    return f"{head}: {found} (fail-on {fail_on}: {'FAIL, exit 1' if failed else 'pass, exit 0'})"


def exit_code(comparison: dict[str, Any]) -> int:
    return int(comparison["verdict"]["exit_code"])


def compare_files(baseline: str | Path, current: str | Path, **kwargs: Any) -> dict[str, Any]:
    """:func:`compare_runs` on two ``<stem>.summary.json`` files."""
    fail_on = kwargs.get("fail_on", "regression")
    if fail_on not in FAIL_LEVELS:
        raise UsageError(f"--fail-on: must be one of {', '.join(FAIL_LEVELS)}, got {fail_on!r}")
    return compare_runs(load_run(baseline), load_run(current), **kwargs)


# --------------------------------------------------------------------------- outputs


def comparison_json(comparison: dict[str, Any]) -> str:
    return json.dumps(jsonable(comparison), indent=1, allow_nan=False)


def junit_threshold(fail_on: str) -> str:
    """The level from which a JUnit testcase fails: ``--fail-on``, or ``regression`` with ``never``."""
    return "regression" if fail_on == "never" else fail_on


def junit_xml(comparison: dict[str, Any]) -> str:
    """JUnit XML: one testcase per section/span statistic, per event and per input note.

    A testcase fails when its level is at or above :func:`junit_threshold`; lower non-ok levels
    are reported in ``<system-out>``.
    """
    threshold = level_index(junit_threshold(comparison["verdict"]["fail_on"]))
    root = ET.Element("testsuites", name="ocsw compare")
    suites: dict[str, ET.Element] = {}
    tally: dict[str, list[int]] = {}

    def case(suite: str, classname: str, name: str, level: str, message: str, detail: str = "") -> None:
        if suite not in suites:
            suites[suite] = ET.SubElement(root, "testsuite", name=f"ocsw.compare.{suite}")
            tally[suite] = [0, 0]
        tc = ET.SubElement(suites[suite], "testcase", classname=f"ocsw.compare.{suite}.{classname}", name=name)
        tc.set("time", "0")
        tally[suite][0] += 1
        if level_index(level) >= threshold and level != "ok":
            fail = ET.SubElement(tc, "failure", message=message, type=level)
            fail.text = detail or message
            tally[suite][1] += 1
        elif level != "ok":
            ET.SubElement(tc, "system-out").text = f"[{level}] {message}"

    b, c = comparison["baseline"], comparison["current"]
    case("inputs", "runs", "baseline vs current", "ok", f"{b['run_id']} vs {c['run_id']}")
    for f in comparison["findings"]:
        if f["group"] == "inputs":
            case("inputs", f["where"], f["where"], f["level"], f["message"])
    for group in ("sections", "spans"):
        for u in comparison[group]:
            cls = f"{u['kind']}_{u['id']}".replace(".", "_").replace(" ", "_")
            if not u["stats"]:
                case(group, cls, "coverage", u.get("level", "info"), u.get("reason", ""))
            for s in u["stats"]:
                case(group, cls, s["stat"], s["level"], s["reason"] or "within tolerance", json.dumps(jsonable(s)))
    for e in comparison["events"]:
        cls = e["kind"]
        name = f"{e['status']} {e['kind']} at {e['chainage_m']:.1f} m"
        case("events", cls, name, e["level"], e["reason"] or "unchanged", json.dumps(jsonable(e)))
    total = [0, 0]
    for name, suite in suites.items():
        suite.set("tests", str(tally[name][0]))
        suite.set("failures", str(tally[name][1]))
        suite.set("errors", "0")
        total[0] += tally[name][0]
        total[1] += tally[name][1]
    root.set("tests", str(total[0]))
    root.set("failures", str(total[1]))
    root.set("errors", "0")
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def write_junit(comparison: dict[str, Any], path: str | Path) -> Path:
    from ..io.atomic import ensure_out_dir

    path = Path(path)
    ensure_out_dir(path.parent if str(path.parent) else ".")
    return write_text_atomic(path, junit_xml(comparison))


_TABLE_STATS = (
    ("mean_N", "mean N"),
    ("std_N", "σ N"),
    ("stat_max_N", "stat max N"),
    ("force_max_wide_N", "max wide N"),
    ("contact_loss_pct", "loss %"),
    ("height_min_m", "h min mm"),
    ("stagger_max_abs_m", "|stag| mm"),
    ("accel_max_m_s2", "accel m/s²"),
    ("coverage_pct", "cover %"),
)
_MARK = {"ok": "", "info": "i", "warning": "W", "regression": "R", "critical": "C"}


def _cell(s: dict[str, Any] | None) -> str:
    if s is None or s["baseline"] is None or s["current"] is None:
        return "–"
    scale = 1000.0 if s["unit"] == "m" and not s["stat"].startswith("height") else 1.0
    scale = 1000.0 if s["stat"].startswith("height") else scale
    vb, vc = s["baseline"] * scale, s["current"] * scale
    digits = 2 if s["stat"] == "contact_loss_pct" else 0 if scale > 1 or abs(vb) >= 100 else 1
    return f"{vb:.{digits}f}→{vc:.{digits}f}{_MARK[s['level']]}"


def format_table(comparison: dict[str, Any]) -> str:
    """A readable report of the comparison for a terminal."""
    b, c, al = comparison["baseline"], comparison["current"], comparison["alignment"]

    def run(d: dict) -> str:
        a, z = d["chainage_range_m"]
        arrow = "increasing" if d["direction"] > 0 else "decreasing"
        return f"{d['run_id']} (line {d['line'] or '?'}, {a:.0f}–{z:.0f} m, {arrow} chainage)"

    lines = [
        f"baseline: {run(b)}",
        f"current:  {run(c)}",
        f"aligned by {al['by']}"
        + (f", {al['common_masts']} common masts" if al["common_masts"] else "")
        + (
            "; stagger: |stagger| in statistics, profile mirrored into the line frame"
            if al["stagger_mirrored"]
            else "; stagger: same direction, compared as measured"
        ),
        "",
    ]
    for group in ("sections", "spans"):
        units = comparison[group]
        if not units:
            continue
        head = [group[:-1], "chainage m", *(label for _, label in _TABLE_STATS), "profile", "level"]
        rows = []
        for u in units:
            by = {s["stat"]: s for s in u["stats"]}
            prof = by.get("stagger_profile_m")
            pcell = "–" if not prof or prof["delta"] is None else f"{prof['delta'] * 1000:.0f} mm{_MARK[prof['level']]}"
            rows.append(
                [
                    u["id"],
                    f"{u['chainage_start_m']:.0f}–{u['chainage_end_m']:.0f}",
                    *(_cell(by.get(k)) for k, _ in _TABLE_STATS),
                    pcell,
                    u.get("level", "ok"),
                ]
            )
        widths = [max(len(str(r[i])) for r in [head, *rows]) for i in range(len(head))]
        lines.append(f"{group} (baseline→current; marks: i info, W warning, R regression, C critical)")
        lines.append("  ".join(str(h).ljust(w) for h, w in zip(head, widths, strict=True)))
        for r in rows:
            lines.append("  ".join(str(v).ljust(w) for v, w in zip(r, widths, strict=True)))
        lines.append("")
    ec = comparison["event_counts"]
    lines.append(
        f"events: {ec['new']} new, {ec['resolved']} resolved, {ec['worsened']} worsened, {ec['matched']} matched"
    )
    lines.append("")
    shown = [f for f in comparison["findings"] if level_index(f["level"]) >= level_index("warning")]
    if shown:
        lines.append("findings (warning and above):")
        for f in shown:
            lines.append(f"  [{f['level']}] {f['where']}: {f['what']}: {f['message']}")
        lines.append("")
    lines.append(comparison["verdict"]["text"])
    return "\n".join(lines)
