"""``ocsw report``: one offline HTML file (plus the same content as JSON) over analysed runs.

Works from the files ``analyze`` wrote — ``<stem>.summary.json`` and the siblings it names in
``summary["outputs"]`` (``<stem>.events.csv``, ``<stem>.results.parquet``) — so a report can be
made long after the analysis, on another machine, without the estimators.

The HTML has no external references: plots are inline SVG (min/max envelopes over ~2000 chainage
bins, so no peak is lost), styles are inline. Content per run: header (input file and sha256, the
output files' sha256, config, software versions), thresholds and filters with their standards,
coverage, run force statistics, force / stagger / height / acceleration along chainage with their
limits, the hard-spot and contact-loss map, the section and span tables with pass/fail per limit,
and the ranked event list.

:func:`load_run` is shared with :mod:`ocs_workbench.sinks.compare`.
"""

from __future__ import annotations

import csv
import datetime as _dt
import hashlib
import json
import math
import os
from dataclasses import dataclass
from html import escape
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from .. import __version__
from ..detect.events import ALARM_KINDS, SEVERITIES
from ..errors import InputDataError, UsageError
from ..io.atomic import atomic_path, ensure_out_dir
from . import report_plots as plots
from .files import EVENT_COLUMNS, jsonable

REPORT_VERSION = 1
_ARROW_ERRORS = (OSError, ValueError, TypeError, KeyError, pa.ArrowException)
#: Columns of ``events.csv`` a report needs (contract §4).
REQUIRED_EVENT_COLUMNS = EVENT_COLUMNS[:10]
_EVENT_FLOATS = (
    "chainage_start_m", "chainage_end_m", "chainage_peak_m", "time_peak_s", "peak_value", "threshold",
    "time_start_s", "time_end_s", "duration_s",
)  # fmt: skip
#: ``results.parquet`` columns read for plots and profiles (the first five are required).
RESULT_COLUMNS = (
    "chainage_m", "contact_force_N", "contact_position_m", "wire_height_m", "accel_max_m_s2", "valid",
    "contact_force_stats_N", "contact_loss",
)  # fmt: skip
#: Section/span statistics shown in tables and compared by ``ocsw compare``: key, label, unit.
STATISTICS = (
    ("mean_N", "mean", "N"),
    ("std_N", "σ", "N"),
    ("max_N", "max", "N"),
    ("min_N", "min", "N"),
    ("stat_max_N", "stat max", "N"),
    ("stat_min_N", "stat min", "N"),
    ("contact_loss_pct", "contact loss", "%"),
    ("force_max_wide_N", "max (wide band)", "N"),
    ("height_min_m", "height min", "m"),
    ("height_max_m", "height max", "m"),
    ("stagger_max_abs_m", "|stagger| max", "m"),
    ("accel_max_m_s2", "accel max", "m/s²"),
    ("coverage_pct", "coverage", "%"),
)


# --------------------------------------------------------------------------- loading


@dataclass
class AnalysedRun:
    """One analysed run, read back from its output files.

    Attributes
    ----------
    summary_path, events_path, results_path : Path
    summary : dict
        The parsed ``summary.json``.
    events : list of dict
        ``events.csv`` rows, numeric fields as floats (NaN when empty), in file order.
    """

    summary_path: Path
    events_path: Path
    results_path: Path
    summary: dict[str, Any]
    events: list[dict[str, Any]]

    @property
    def header(self) -> dict[str, Any]:
        return self.summary.get("header", {})

    @property
    def metadata(self) -> dict[str, str]:
        return self.header.get("metadata") or {}

    @property
    def run_id(self) -> str:
        return str(self.metadata.get("ocsw.run_id") or self.summary_path.name.removesuffix(".summary.json"))

    @property
    def line(self) -> str | None:
        line = self.metadata.get("ocsw.line")
        return str(line) if line else None

    @property
    def label(self) -> str:
        return self.run_id

    @property
    def direction(self) -> int:
        d = self.header.get("direction")
        if d in (1, -1):
            return int(d)
        a, b = self.header.get("chainage_start_m"), self.header.get("chainage_end_m")
        return -1 if (a is not None and b is not None and b < a) else 1

    @property
    def fs_hz(self) -> float:
        return float(self.header.get("fs_hz") or 0.0)

    @property
    def sections(self) -> list[dict[str, Any]]:
        return list(self.summary.get("sections") or [])

    @property
    def spans(self) -> list[dict[str, Any]]:
        return list(self.summary.get("spans") or [])

    @property
    def masts(self) -> list[tuple[str, float]]:
        """Mast ids and chainages recovered from the span table (sorted by chainage)."""
        out: dict[str, float] = {}
        for sp in self.spans:
            parts = str(sp.get("span", "")).split("-")
            if len(parts) == 2:
                out.setdefault(parts[0], float(sp["chainage_start_m"]))
                out.setdefault(parts[1], float(sp["chainage_end_m"]))
        return sorted(out.items(), key=lambda kv: kv[1])

    @property
    def chainage_range_m(self) -> tuple[float, float]:
        a = _num_or_none(self.header.get("chainage_start_m"))
        b = _num_or_none(self.header.get("chainage_end_m"))
        if a is None or b is None:
            a, b = self._scanned_range()
        return (min(a, b), max(a, b))

    def _scanned_range(self) -> tuple[float, float]:
        lo, hi = math.inf, -math.inf
        for batch in iter_results(self.results_path, ["chainage_m"]):
            c = batch["chainage_m"]
            c = c[np.isfinite(c)]
            if len(c):
                lo, hi = min(lo, float(c.min())), max(hi, float(c.max()))
        if not math.isfinite(lo):
            raise InputDataError(f"{self.results_path}: no finite chainage")
        return lo, hi


def _num_or_none(v: Any) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def load_run(summary_path: str | Path) -> AnalysedRun:
    """Read a ``<stem>.summary.json`` and check that the outputs it names are beside it.

    Raises :class:`InputDataError` (exit 3) naming the file for anything missing or unreadable,
    and when ``results.parquet`` does not belong to the summary (row count or source sha256).
    """
    path = Path(summary_path)
    if not path.is_file():
        raise InputDataError(f"{path}: summary not found")
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputDataError(f"{path}: not a readable summary.json ({type(exc).__name__}: {exc})") from None
    if not isinstance(summary, dict) or not isinstance(summary.get("header"), dict):
        raise InputDataError(f"{path}: not an ocsw summary (no 'header' object)")
    for key in ("sections", "thresholds"):
        if key not in summary:
            raise InputDataError(f"{path}: summary has no '{key}' (not written by ocsw analyze?)")
    for key in ("sections", "spans"):
        rows = summary.get(key) or []
        if not isinstance(rows, list):
            raise InputDataError(f"{path}: summary '{key}' is not a list")
        for i, row in enumerate(rows):
            ok = isinstance(row, dict) and all(
                _num_or_none(row.get(k)) is not None for k in ("chainage_start_m", "chainage_end_m")
            )
            if not ok:
                raise InputDataError(f"{path}: summary {key}[{i}] has no numeric chainage_start_m/chainage_end_m")
    outputs = summary.get("outputs")
    stem = path.name.removesuffix(".summary.json")
    if not isinstance(outputs, dict):
        outputs = {"events": f"{stem}.events.csv", "results": f"{stem}.results.parquet"}
    paths: dict[str, Path] = {}
    for key in ("events", "results"):
        name = outputs.get(key)
        if not name:
            raise InputDataError(f"{path}: summary 'outputs' names no '{key}' file")
        sibling = path.parent / Path(str(name)).name
        if not sibling.is_file():
            raise InputDataError(f"{path}: its {key} file {sibling.name} is missing (expected beside the summary)")
        paths[key] = sibling
    events = _read_events(paths["events"])
    run = AnalysedRun(path, paths["events"], paths["results"], summary, events)
    _check_results(run)
    return run


def _read_events(path: Path) -> list[dict[str, Any]]:
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            rows = list(reader)
            names = reader.fieldnames or []
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputDataError(f"{path}: not a readable events.csv ({type(exc).__name__}: {exc})") from None
    missing = [c for c in REQUIRED_EVENT_COLUMNS if c not in names]
    if missing:
        raise InputDataError(f"{path}: events.csv has no column '{missing[0]}'")
    out = []
    for i, row in enumerate(rows):
        ev: dict[str, Any] = {k: (v if v is not None else "") for k, v in row.items() if k is not None}
        for key in _EVENT_FLOATS:
            text = str(ev.get(key, "") or "").strip()
            try:
                ev[key] = float(text) if text else math.nan
            except ValueError:
                raise InputDataError(f"{path}: row {i + 2}: {key} is not a number ({text!r})") from None
        if ev.get("severity") not in SEVERITIES:
            raise InputDataError(f"{path}: row {i + 2}: unknown severity {ev.get('severity')!r}")
        out.append(ev)
    return out


def _check_results(run: AnalysedRun) -> None:
    import pyarrow.parquet as pq

    path = run.results_path
    try:
        pf = pq.ParquetFile(path)
    except _ARROW_ERRORS as exc:
        raise InputDataError(f"{path}: not a readable results.parquet ({type(exc).__name__}: {exc})") from None
    names = set(pf.schema_arrow.names)
    for col in RESULT_COLUMNS[:6]:
        if col not in names:
            raise InputDataError(f"{path}: results.parquet has no column '{col}'")
    rows = run.header.get("rows")
    if rows is not None and int(rows) != pf.metadata.num_rows:
        raise InputDataError(
            f"{path}: {pf.metadata.num_rows} rows but {run.summary_path.name} describes {rows}: "
            "the files come from different analyses"
        )
    meta = {k.decode(errors="replace"): v.decode(errors="replace") for k, v in (pf.metadata.metadata or {}).items()}
    sha = meta.get("ocsw.source_sha256")
    if sha and run.header.get("input_sha256") and sha != run.header["input_sha256"]:
        raise InputDataError(f"{path}: analysed another input than {run.summary_path.name} (source sha256 differs)")


def iter_results(path: Path, columns: list[str], batch_rows: int = 262_144):
    """Yield ``{column: ndarray}`` batches of ``results.parquet`` (bounded memory, file order)."""
    import pyarrow.parquet as pq

    try:
        pf = pq.ParquetFile(path)
        names = set(pf.schema_arrow.names)
        cols = [c for c in columns if c in names]
        for batch in pf.iter_batches(batch_size=batch_rows, columns=cols):
            out = {}
            for name, col in zip(batch.schema.names, batch.columns, strict=True):
                arr = col.to_numpy(zero_copy_only=False)
                out[name] = arr.astype(bool) if name in ("valid", "contact_loss") else arr.astype(np.float64)
            yield out
    except _ARROW_ERRORS as exc:
        raise InputDataError(f"{path}: not a readable results.parquet ({type(exc).__name__}: {exc})") from None


class Binned:
    """Min, max, sum and count of ``y`` per equal-width bin of ``x``, accumulated batch by batch.

    Bin ``k`` covers ``[lo + k·width, lo + (k+1)·width)``; values outside go to the end bins.
    """

    def __init__(self, lo: float, width: float, n: int) -> None:
        self.lo, self.width, self.n = float(lo), float(width), int(max(n, 1))
        self.min = np.full(self.n, np.inf)
        self.max = np.full(self.n, -np.inf)
        self.sum = np.zeros(self.n)
        self.count = np.zeros(self.n, np.int64)

    def add(self, x: np.ndarray, y: np.ndarray) -> None:
        ok = np.isfinite(x) & np.isfinite(y)
        if not ok.all():
            x, y = x[ok], y[ok]
        if len(x) == 0:
            return
        idx = np.clip(np.floor((x - self.lo) / self.width), 0, self.n - 1).astype(np.int64)
        # rows of one bin are contiguous for a monotonic chainage: reduce runs, then scatter
        starts = np.flatnonzero(np.r_[True, idx[1:] != idx[:-1]])
        bins = idx[starts]
        np.minimum.at(self.min, bins, np.minimum.reduceat(y, starts))
        np.maximum.at(self.max, bins, np.maximum.reduceat(y, starts))
        np.add.at(self.sum, bins, np.add.reduceat(y, starts))
        np.add.at(self.count, bins, np.diff(np.r_[starts, len(idx)]))

    def envelope(self) -> dict[str, Any]:
        """Non-empty bins: centres ``x``, ``min``, ``max`` and ``bin_m`` (for plots)."""
        k = np.flatnonzero(self.count > 0)
        return {"x": self.lo + (k + 0.5) * self.width, "min": self.min[k], "max": self.max[k], "bin_m": self.width}

    def means(self, min_count: int = 1) -> dict[int, float]:
        """Mean per bin with at least ``min_count`` values, keyed by ``round(lo/width) + k``."""
        base = round(self.lo / self.width)
        k = np.flatnonzero(self.count >= min_count)
        return {int(base + i): float(v) for i, v in zip(k, self.sum[k] / self.count[k], strict=True)}


def _masked(values: np.ndarray, valid: np.ndarray | None) -> np.ndarray:
    return values if valid is None else np.where(valid, values, np.nan)


def scan_results(
    run: AnalysedRun,
    *,
    envelope_range: tuple[float, float] | None = None,
    n_bins: int = 2000,
    profile_bin_m: float | None = None,
    mapping: Any = None,
) -> dict[str, Any]:
    """One pass over ``results.parquet``: plot envelopes and/or the line-frame stagger profile.

    Only valid rows count. ``series`` holds min/max envelopes over ``n_bins`` bins of
    ``envelope_range``; ``profile`` the mean line-frame stagger (``contact_position_m`` ×
    direction) per ``profile_bin_m`` bin of chainage, mapped through ``mapping`` when given.
    """
    series_cols = {
        "force_wide_N": "contact_force_N",
        "force_stats_N": "contact_force_stats_N",
        "stagger_line_frame_m": "contact_position_m",
        "wire_height_m": "wire_height_m",
        "accel_max_m_s2": "accel_max_m_s2",
    }
    env: dict[str, Binned] = {}
    if envelope_range is not None:
        lo, hi = envelope_range
        width = (hi - lo) / n_bins if hi > lo else 1.0
        env = {name: Binned(lo, width, n_bins) for name in series_cols}
    prof = None
    if profile_bin_m is not None:
        a, b = run.chainage_range_m
        if mapping is not None:
            a, b = sorted((float(mapping(a)), float(mapping(b))))
        start = (math.floor(a / profile_bin_m) - 2) * profile_bin_m
        prof = Binned(start, profile_bin_m, math.ceil((b - start) / profile_bin_m) + 3)
    seen: set[str] = set()
    for batch in iter_results(run.results_path, list(RESULT_COLUMNS)):
        seen.update(batch)
        c = batch["chainage_m"]
        valid = batch.get("valid")
        for name, binned in env.items():
            col = series_cols[name]
            if col in batch:
                y = batch[col] * run.direction if name == "stagger_line_frame_m" else batch[col]
                binned.add(c, _masked(y, valid))
        if prof is not None:
            x = c if mapping is None else np.asarray(mapping(c), dtype=float)
            prof.add(x, _masked(batch["contact_position_m"] * run.direction, valid))
    out: dict[str, Any] = {}
    if env:
        out["series"] = {name: (b.envelope() if series_cols[name] in seen else None) for name, b in env.items()}
    if prof is not None:
        out["profile"] = prof.means(min_count=5)
    return out


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def ranked_events(events: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Events most severe first, then by peak/threshold, then along the line (the order of
    :func:`ocs_workbench.detect.events.rank`); each gets ``rank`` (1-based) and ``ratio`` =
    |peak| / threshold (None without a threshold)."""

    def ratio(ev: dict[str, Any]) -> float | None:
        thr, peak = ev["threshold"], ev["peak_value"]
        if not (math.isfinite(thr) and thr != 0 and math.isfinite(peak)):
            return None
        return abs(peak) / thr

    def key(ev: dict[str, Any]) -> tuple:
        r = ratio(ev)
        c = ev["chainage_peak_m"]
        return (-SEVERITIES.index(ev["severity"]), -(r or 0.0), c if math.isfinite(c) else math.inf)

    out = []
    for k, ev in enumerate(sorted(events, key=key), start=1):
        row = dict(ev)
        row["rank"] = k
        row["ratio"] = ratio(ev)
        out.append(row)
    return out


# --------------------------------------------------------------------------- content


def _now_iso() -> str:
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    when = (
        _dt.datetime.fromtimestamp(int(epoch), tz=_dt.UTC) if epoch and epoch.isdigit() else _dt.datetime.now(_dt.UTC)
    )
    return when.replace(microsecond=0).isoformat()


def _round_env(env: dict | None) -> dict | None:
    if env is None:
        return None
    return {
        "chainage_m": [round(float(v), 3) for v in env["x"]],
        "min": [float(f"{v:.6g}") for v in env["min"]],
        "max": [float(f"{v:.6g}") for v in env["max"]],
        "bin_m": float(env.get("bin_m", 0.0)),
    }


def _unique_labels(labels: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for lab in labels:
        seen[lab] = seen.get(lab, 0) + 1
        out.append(lab if seen[lab] == 1 else f"{lab} #{seen[lab]}")
    return out


def build_report(runs: list[AnalysedRun], *, n_bins: int = 2000) -> dict[str, Any]:
    """The report's content (what ``REPORT.json`` holds and the HTML shows)."""
    if not runs:
        raise UsageError("report: give at least one <stem>.summary.json")
    lo = min(r.chainage_range_m[0] for r in runs)
    hi = max(r.chainage_range_m[1] for r in runs)
    entries = []
    labels = _unique_labels([r.label for r in runs])
    for r, label in zip(runs, labels, strict=True):
        s = r.summary
        files = {
            "summary": {"path": str(r.summary_path), "sha256": file_sha256(r.summary_path)},
            "events": {"path": str(r.events_path), "sha256": file_sha256(r.events_path)},
            "results": {"path": str(r.results_path), "sha256": file_sha256(r.results_path)},
        }
        series = scan_results(r, envelope_range=(lo, hi), n_bins=n_bins)["series"]
        events = ranked_events(r.events)
        entries.append(
            {
                "label": label,
                "run_id": r.run_id,
                "line": r.line,
                "direction": r.direction,
                "chainage_range_m": list(r.chainage_range_m),
                "files": files,
                "header": s.get("header", {}),
                "model": s.get("model", {}),
                "estimator": s.get("estimator", {}),
                "thresholds": s.get("thresholds", {}),
                "coverage": s.get("coverage", {}),
                "force": s.get("force", {}),
                "event_counts": s.get("event_counts", {}),
                "sections": r.sections,
                "spans": r.spans,
                "masts": [{"mast_id": m, "chainage_m": c} for m, c in r.masts],
                "events": events,
                "alarms": [ev for ev in events if ev["kind"] in ALARM_KINDS],
                "series": {k: _round_env(v) for k, v in series.items()},
                "_series": series,
            }
        )
    return {
        "report_version": REPORT_VERSION,
        "generated_at": _now_iso(),
        "generated_by": {"ocs_workbench": __version__},
        "chainage_range_m": [lo, hi],
        "stagger_convention": "stagger plotted in the line frame: positive to the right looking towards increasing "
        "chainage (runs in decreasing chainage are mirrored); section tables give |stagger|",
        "runs": entries,
    }


def report_json(report: dict[str, Any]) -> dict[str, Any]:
    """The JSON form: the report without the internal numpy series."""
    out = dict(report)
    out["runs"] = [{k: v for k, v in run.items() if not k.startswith("_")} for run in report["runs"]]
    return jsonable(out)


# --------------------------------------------------------------------------- HTML

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",sans-serif;margin:1.5em auto;max-width:1100px;color:#222;
font-size:14px;padding:0 1em}
h1{font-size:1.6em;margin-bottom:0.2em}h2{border-bottom:2px solid #0072B2;padding-bottom:2px;margin-top:1.8em}
h3{margin-top:1.4em}
table{border-collapse:collapse;margin:0.5em 0;font-size:12.5px}
th,td{border:1px solid #ccc;padding:2px 6px;text-align:right;vertical-align:top}
th{background:#f0f3f7;text-align:center}td.t,th.t{text-align:left}
table.kv td:first-child{text-align:left;font-weight:600;background:#fafafa}table.kv td{text-align:left}
td.pass{background:#e3f4e3;color:#174}td.fail{background:#fbe0e0;color:#900;font-weight:bold}
td.na{color:#999}tr.sev-critical td.sev{background:#900;color:#fff}tr.sev-alarm td.sev{background:#e04040;color:#fff}
tr.sev-warning td.sev{background:#ffd966}tr.sev-info td.sev{background:#eee}
.meta{color:#555}figure{margin:0.8em 0}figcaption{color:#555;font-size:12px}code,pre{font-size:12px}
pre{background:#f6f6f6;padding:0.6em;overflow:auto;max-height:30em}.mono{font-family:monospace;font-size:11.5px}
.scroll{overflow-x:auto}
@media print{.scroll{overflow:visible}details{display:block}}
"""


def _num(v: Any, digits: int = 4) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    try:
        f = float(v)
    except (TypeError, ValueError):
        return escape(str(v))
    if not math.isfinite(f):
        return "–"
    if f != 0 and (abs(f) >= 1e5 or abs(f) < 1e-3):
        return f"{f:.{digits}g}"
    return f"{f:.{digits}g}" if abs(f) < 10 else f"{f:.{max(digits - 2, 1)}f}".rstrip("0").rstrip(".")


def _stat_cell(key: str, v: Any) -> str:
    if v is None:
        return '<td class="na">–</td>'
    if key.endswith("_m") and "height" in key:
        return f"<td>{float(v):.3f}</td>"
    if key.endswith("_m"):
        return f"<td>{float(v) * 1000:.0f}</td>"
    if key.endswith("_pct"):
        return f"<td>{float(v):.2f}</td>"
    return f"<td>{float(v):.1f}</td>"


class _Raw(str):
    """HTML that is already escaped (a value of :func:`_kv_table` not to escape again)."""


def _kv_table(rows: list[tuple[str, Any]], table_id: str) -> str:
    out = [f'<table class="kv" id="{table_id}">']
    for k, v in rows:
        val = v if isinstance(v, _Raw) else escape(str(v)) if v is not None else "–"
        out.append(f"<tr><td>{escape(k)}</td><td>{val}</td></tr>")
    out.append("</table>")
    return "".join(out)


def _check_names(rows: list[dict[str, Any]]) -> list[str]:
    names: list[str] = []
    for row in rows:
        for name in row.get("checks") or {}:
            if name not in names:
                names.append(name)
    return names


def _stat_table(rows: list[dict[str, Any]], kind: str, table_id: str) -> str:
    """Section or span table: one row per section/span, statistics then pass/fail per limit."""
    checks = _check_names(rows)
    head = [
        "<th>section</th>" if kind == "section" else "<th>span</th>",
        "<th>chainage [m]</th>",
        "<th>speed km/h</th>",
    ]
    for key, label, unit in STATISTICS:
        shown = "mm" if unit == "m" and "height" not in key else unit
        head.append(f'<th title="{escape(key)}">{escape(label)} [{escape(shown)}]</th>')
    head += [f'<th class="check">{escape(c)}</th>' for c in checks] + ["<th>result</th>"]
    out = [f'<div class="scroll"><table class="{kind}s" id="{table_id}"><thead><tr>{"".join(head)}</tr></thead><tbody>']
    for row in rows:
        name = str(row.get(kind, ""))
        ok = row.get("pass")
        cls = "pass" if ok else "fail"
        cells = [
            f'<td class="t">{escape(name)}</td>',
            f"<td>{_num(row.get('chainage_start_m'), 6)}–{_num(row.get('chainage_end_m'), 6)}</td>",
            f"<td>{_num(row.get('speed_kmh'), 4)}</td>",
        ]
        cells += [_stat_cell(key, row.get(key)) for key, _, _ in STATISTICS]
        for c in checks:
            chk = (row.get("checks") or {}).get(c)
            if not chk or chk.get("pass") is None:
                cells.append(f'<td class="check na" data-check="{escape(c)}">–</td>')
                continue
            lim = []
            if chk.get("min") is not None:
                lim.append(f"≥ {_num(chk['min'], 5)}")
            if chk.get("max") is not None:
                lim.append(f"≤ {_num(chk['max'], 5)}")
            tip = f"{c}: {_num(chk.get('value'), 5)} ({' and '.join(lim) or 'no limit'}) — {chk.get('standard', '')}"
            state = "pass" if chk["pass"] else "fail"
            cells.append(
                f'<td class="check {state}" data-check="{escape(c)}" title="{escape(tip)}">'
                f"{'pass' if chk['pass'] else 'FAIL'}</td>"
            )
        cells.append(f'<td class="result {cls}">{"pass" if ok else "FAIL"}</td>')
        out.append(f'<tr class="{kind}-row {cls}" data-{kind}="{escape(name)}">{"".join(cells)}</tr>')
    out.append("</tbody></table></div>")
    return "".join(out)


def _event_table(events: list[dict[str, Any]], table_id: str, limit: int = 500) -> str:
    head = (
        "<th>#</th><th>severity</th><th>kind</th><th>peak at [m]</th><th>extent [m]</th><th>span</th>"
        "<th>peak</th><th>threshold</th><th>peak/threshold</th><th>time [s]</th><th>duration [ms]</th>"
        '<th class="t">detail</th>'
    )
    out = [f'<div class="scroll"><table class="events" id="{table_id}"><thead><tr>{head}</tr></thead><tbody>']
    for ev in events[:limit]:
        ratio = ev.get("ratio")
        sev = escape(str(ev["severity"]))
        attrs = (
            f'class="event-row sev-{sev}" data-rank="{ev["rank"]}" data-severity="{sev}" '
            f'data-kind="{escape(str(ev["kind"]))}" data-chainage="{ev["chainage_peak_m"]:.3f}" '
            f'data-ratio="{"" if ratio is None else f"{ratio:.6g}"}"'
        )
        dur = ev.get("duration_s")
        cells = [
            f"<td>{ev['rank']}</td>",
            f'<td class="sev">{sev}</td>',
            f'<td class="t">{escape(str(ev["kind"]))}</td>',
            f"<td>{ev['chainage_peak_m']:.2f}</td>",
            f"<td>{ev['chainage_start_m']:.2f}–{ev['chainage_end_m']:.2f}</td>",
            f'<td class="t">{escape(str(ev.get("span") or ""))}</td>',
            f"<td>{_num(ev['peak_value'], 4)} {escape(str(ev.get('unit') or ''))}</td>",
            f"<td>{_num(ev['threshold'], 4)}</td>",
            f"<td>{'–' if ratio is None else f'{ratio:.2f}'}</td>",
            f"<td>{_num(ev['time_peak_s'], 6)}</td>",
            f"<td>{'–' if dur is None or not math.isfinite(dur) else f'{dur * 1000:.1f}'}</td>",
            f'<td class="t">{escape(str(ev.get("detail") or ""))}</td>',
        ]
        out.append(f"<tr {attrs}>{''.join(cells)}</tr>")
    out.append("</tbody></table></div>")
    if len(events) > limit:
        out.append(f"<p class='meta'>{len(events) - limit} lower-ranked events not shown (all are in the JSON).</p>")
    return "".join(out)


def _thresholds_table(th: dict[str, Any], table_id: str) -> str:
    out = [f'<table id="{table_id}"><thead><tr><th class="t">group</th><th class="t">name</th><th>value</th>']
    out.append('<th class="t">standard / edition</th></tr></thead><tbody>')
    for group in ("detection", "limits"):
        values = th.get(group) or {}
        std = values.get("standard", "")
        for k, v in values.items():
            if k == "standard":
                continue
            out.append(
                f'<tr><td class="t">{group}</td><td class="t">{escape(k)}</td><td>{_num(v, 6)}</td>'
                f'<td class="t">{escape(str(std))}</td></tr>'
            )
    for k in ("accel_filter", "force_filter"):
        if k in th:
            out.append(
                f'<tr><td class="t">filter</td><td class="t">{k}</td><td class="t">{escape(str(th[k]))}</td>'
                "<td class='t'>threshold and filter belong together (a hard-spot limit means nothing without "
                "its band)</td></tr>"
            )
    out.append("</tbody></table>")
    return "".join(out)


def _coverage_rows(cov: dict[str, Any]) -> list[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = [
        ("rows", cov.get("rows")),
        ("valid rows [%]", _num(cov.get("valid_pct"), 5)),
        ("rows used for statistics [%]", _num(cov.get("used_for_statistics_pct"), 5)),
    ]
    for k, v in (cov.get("unusable_rows_by_reason") or {}).items():
        rows.append((f"unusable rows: {k}", v))
    drop = cov.get("laser_dropout_samples") or {}
    if drop:
        rows.append(("dropout samples per laser", ", ".join(f"{k} {v}" for k, v in drop.items())))
    spikes = cov.get("laser_spikes_removed") or {}
    if spikes:
        rows.append(("spikes removed per laser", ", ".join(f"{k} {v}" for k, v in spikes.items())))
    rows.append(("gaps in time_s", cov.get("time_gaps")))
    for msg in cov.get("quality_messages") or []:
        rows.append(("note", msg))
    return rows


def _plots_html(report: dict[str, Any]) -> str:
    runs = report["runs"]
    x_range = tuple(report["chainage_range_m"])
    masts = [(m["mast_id"], m["chainage_m"]) for m in next((r["masts"] for r in runs if r["masts"]), [])]
    first = runs[0]["thresholds"]
    det, lim = first.get("detection") or {}, first.get("limits") or {}
    colour = {r["label"]: plots.RUN_COLOURS[i % len(plots.RUN_COLOURS)] for i, r in enumerate(runs)}  # unique
    multi = len(runs) > 1

    def name(r: dict, what: str) -> str:
        return f"{r['label']}: {what}" if multi else what

    force = plots.Panel("Contact force", "force [N]", x_range, masts=masts)
    for r in runs:
        s = r["_series"]
        force.bands.append(plots.Band(s["force_wide_N"], colour[r["label"]], name(r, "wide band"), 0.22))
        if s["force_stats_N"] is not None:
            band = r["force"].get("band_hz") or [0, 20]
            force.bands.append(
                plots.Band(s["force_stats_N"], colour[r["label"]], name(r, f"0–{_num(band[1])} Hz"), 0.65)
            )
    if det.get("force_high_N") is not None:
        force.limits.append(plots.Limit(det["force_high_N"], f"local force limit {_num(det['force_high_N'])} N"))
    if det.get("contact_loss_force_N") is not None:
        force.limits.append(
            plots.Limit(det["contact_loss_force_N"], f"contact loss ≤ {_num(det['contact_loss_force_N'])} N", "#0050C0")
        )
    speeds = [s["speed_kmh"] for s in runs[0]["sections"] if s.get("speed_kmh") is not None]
    if (
        speeds
        and lim.get("mean_force_a") is not None
        and float(np.median(speeds)) >= lim.get("mean_force_min_speed_kmh", 0.0)
    ):
        v = float(np.median(speeds))
        base = lim["mean_force_a"] * v * v
        for b, what in ((lim["mean_force_lower_N"], "min"), (lim["mean_force_upper_N"], "max")):
            force.limits.append(plots.Limit(base + b, f"mean-force {what} at {v:.0f} km/h", "#666", "2,3"))
    stagger = plots.Panel("Stagger (line frame)", "stagger [mm]", x_range, masts=masts, y_scale=1000.0)
    height = plots.Panel("Contact wire height", "height [mm]", x_range, masts=masts, y_scale=1000.0)
    accel = plots.Panel("Strip acceleration (hard spots)", "accel [m/s²]", x_range, masts=masts)
    for r in runs:
        s = r["_series"]
        stagger.bands.append(plots.Band(s["stagger_line_frame_m"], colour[r["label"]], name(r, "0–20 Hz"), 0.6))
        height.bands.append(plots.Band(s["wire_height_m"], colour[r["label"]], name(r, "height"), 0.6))
        accel.bands.append(plots.Band(s["accel_max_m_s2"], colour[r["label"]], name(r, "max over lasers"), 0.6))
    if det.get("stagger_max_m") is not None:
        m = det["stagger_max_m"]
        stagger.limits += [plots.Limit(m, f"+{m * 1000:.0f} mm"), plots.Limit(-m, f"−{m * 1000:.0f} mm")]
    for key, what in (("height_min_m", "min"), ("height_max_m", "max")):
        if det.get(key) is not None:
            height.limits.append(plots.Limit(det[key], f"height {what} {det[key] * 1000:.0f} mm"))
    if det.get("hard_spot_accel_m_s2") is not None:
        th = first.get("accel_filter", "")
        accel.limits.append(
            plots.Limit(det["hard_spot_accel_m_s2"], f"hard spot {_num(det['hard_spot_accel_m_s2'])} m/s²")
        )
    else:
        th = ""
    figures = [
        (force, "Contact force along chainage: min/max envelope per chainage bin (no peak lost)."),
        (stagger, report["stagger_convention"] + "."),
        (height, "Contact wire height above rail."),
        (accel, f"Band-limited strip acceleration ({th})." if th else "Band-limited strip acceleration."),
    ]
    out = []
    for panel, caption in figures:
        out.append(f'<figure class="plot">{plots.panel_svg(panel)}<figcaption>{escape(caption)}</figcaption></figure>')
    lanes = [(r["label"], r["events"]) for r in runs]
    out.append(
        f'<figure class="plot">{plots.event_map_svg(lanes, x_range, masts)}<figcaption>Hard spots (triangles), '
        "contact losses (bars over their extent), other alarms (diamonds) and data-quality events (grey ticks); "
        "masts as vertical lines. Hover a marker for its details.</figcaption></figure>"
    )
    return "".join(out)


def render_html(report: dict[str, Any]) -> str:
    """The report as one self-contained HTML document."""
    runs = report["runs"]
    title = "OCS inspection report — " + ", ".join(r["label"] for r in runs)
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f'<meta name="generator" content="ocs_workbench {escape(__version__)}">',
        f"<title>{escape(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{escape(title)}</h1>",
        f'<p class="meta">Generated {escape(report["generated_at"])} by ocs_workbench {escape(__version__)} from '
        f"{len(runs)} analysed run(s). Offline document: every plot is inline SVG.</p>",
        '<h2 id="overview">Runs</h2>',
        '<table id="runs"><thead><tr><th class="t">run</th><th class="t">line</th><th class="t">track</th>'
        '<th class="t">started</th><th>direction</th><th>chainage [m]</th><th>valid [%]</th><th>alarms</th>'
        "<th>critical</th><th>alarm</th><th>warning</th><th>sections failing</th></tr></thead><tbody>",
    ]
    for r in runs:
        meta = r["header"].get("metadata") or {}
        sev = (r["event_counts"] or {}).get("by_severity") or {}
        failing = sum(1 for s in r["sections"] if not s.get("pass"))
        a, b = r["chainage_range_m"]
        out.append(
            f'<tr><td class="t">{escape(r["label"])}</td><td class="t">{escape(str(r["line"] or "–"))}</td>'
            f'<td class="t">{escape(str(meta.get("ocsw.track", "–")))}</td>'
            f'<td class="t">{escape(str(meta.get("ocsw.started_at", "–")))}</td>'
            f"<td>{'increasing' if r['direction'] > 0 else 'decreasing'}</td><td>{a:.1f}–{b:.1f}</td>"
            f"<td>{_num((r['coverage'] or {}).get('valid_pct'), 5)}</td><td>{len(r['alarms'])}</td>"
            f"<td>{sev.get('critical', 0)}</td><td>{sev.get('alarm', 0)}</td><td>{sev.get('warning', 0)}</td>"
            f"<td>{failing} / {len(r['sections'])}</td></tr>"
        )
    out.append("</tbody></table>")
    out.append('<h2 id="plots">Along the line</h2>')
    out.append(_plots_html(report))
    for i, r in enumerate(runs):
        out.append(_run_html(r, i))
    out.append(
        '<h2 id="about">About this report</h2><p class="meta">Force statistics use the 0–20 Hz band '
        "(EN 50317/EN 50318 practice); stat max/min = mean ± 3σ. Section limits are checked per section "
        "(pass/fail per limit, hover a cell for value, limit and standard). Events are ranked most severe "
        "first, then by peak/threshold, then along the line. The same content is in the JSON file beside "
        "this one.</p>"
    )
    out.append("</body></html>")
    return "\n".join(out)


def _duration_s(h: dict[str, Any]) -> float | None:
    if _num_or_none(h.get("duration_s")) is not None:
        return float(h["duration_s"])
    rows, fs = _num_or_none(h.get("rows")), _num_or_none(h.get("fs_hz"))
    return (rows - 1) / fs if rows and fs else None


def _run_html(r: dict[str, Any], i: int) -> str:
    h = r["header"]
    meta = h.get("metadata") or {}
    model = r["model"] or {}
    sw = h.get("software") or {}
    files = r["files"]
    rows: list[tuple[str, Any]] = [
        ("run id", r["run_id"]),
        ("line / track", f"{r['line'] or '–'} / {meta.get('ocsw.track', '–')}"),
        ("vehicle", meta.get("ocsw.vehicle", "–")),
        ("started at", meta.get("ocsw.started_at", "–")),
        ("input file", h.get("input")),
        ("input sha256", _Raw(f'<span class="mono">{escape(str(h.get("input_sha256", "–")))}</span>')),
        ("rows / sampling rate", f"{h.get('rows')} rows at {_num(h.get('fs_hz'), 6)} Hz"),
        (
            "chainage / direction",
            f"{_num(h.get('chainage_start_m'), 7)} → {_num(h.get('chainage_end_m'), 7)} m "
            f"({'increasing' if r['direction'] > 0 else 'decreasing'}), {_num(_duration_s(h), 5)} s",
        ),
        ("mast table", h.get("masts") or "–"),
        ("config file", h.get("config_path")),
        ("software (analysis)", ", ".join(f"{k} {v}" for k, v in sw.items())),
        ("strip model", f"{model.get('kind', '–')}, cond(D) = {_num(model.get('cond_D'), 4)}"),
        ("natural frequencies [Hz]", ", ".join(_num(f, 4) for f in model.get("frequencies_hz") or [])),
        ("force noise gain", f"{_num(model.get('force_noise_N_per_um'), 3)} N per µm of laser noise"),
    ]
    for key in ("summary", "events", "results"):
        rows.append(
            (f"{key} file", _Raw(f'{escape(files[key]["path"])}<br><span class="mono">{files[key]["sha256"]}</span>'))
        )
    force = r["force"] or {}
    band = force.get("band_hz") or [0, 20]
    force_rows = [(f"{label} [{unit}]", _num(force.get(key), 5)) for key, label, unit in STATISTICS[:7] if key in force]
    counts = r["event_counts"] or {}
    out = [
        f'<section class="run" id="run-{i}"><h2>Run {escape(r["label"])}</h2>',
        "<h3>Header</h3>",
        _kv_table(rows, f"header-{i}"),
        "<h3>Thresholds and filters</h3>",
        _thresholds_table(r["thresholds"] or {}, f"thresholds-{i}"),
        "<h3>Coverage</h3>",
        _kv_table(_coverage_rows(r["coverage"] or {}), f"coverage-{i}"),
        f"<h3>Force statistics over the run (0–{_num(band[1])} Hz)</h3>",
        _kv_table(force_rows, f"force-{i}"),
        "<h3>Sections</h3>",
        _stat_table(r["sections"], "section", f"sections-{i}"),
    ]
    if r["spans"]:
        out += ["<h3>Spans (between masts)</h3>", _stat_table(r["spans"], "span", f"spans-{i}")]
    by_kind = ", ".join(f"{k} {v}" for k, v in (counts.get("by_kind") or {}).items()) or "none"
    out += [
        "<h3>Events, ranked</h3>",
        f"<p class='meta'>{len(r['events'])} events ({len(r['alarms'])} alarms): {escape(by_kind)}.</p>",
        _event_table(r["events"], f"events-{i}"),
        "<details><summary>Config used</summary><pre>",
        escape(json.dumps(jsonable(h.get("config") or {}), indent=2)),
        "</pre></details></section>",
    ]
    return "".join(out)


# --------------------------------------------------------------------------- entry point


def json_path_for(html_path: Path) -> Path:
    """``REPORT.json`` beside ``REPORT.html``."""
    return html_path.with_suffix(".json")


def write_report(summaries: list[str | Path], out: str | Path = "report.html") -> dict[str, Path]:
    """Load the runs, build the report and write ``out`` (HTML) and its ``.json`` sibling.

    Returns ``{"html": Path, "json": Path}``.
    """
    out = Path(out)
    if out.suffix.lower() == ".json":
        raise UsageError(f"--out {out}: give the HTML file name; the JSON is written beside it")
    if not summaries:
        raise UsageError("report: give at least one <stem>.summary.json")
    runs = [load_run(p) for p in summaries]
    report = build_report(runs)
    ensure_out_dir(out.parent if str(out.parent) else ".")
    paths = {"html": out, "json": json_path_for(out)}
    write_text_atomic(paths["json"], json.dumps(report_json(report), separators=(",", ":"), allow_nan=False) + "\n")
    write_text_atomic(paths["html"], render_html(report))
    return paths


def write_text_atomic(path: Path, text: str) -> Path:
    """Write ``text`` atomically, readable like any file the user creates (umask applies)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
        tmp.chmod(0o666 & ~_umask())
    return path


def _umask() -> int:
    """The process umask without changing it (Linux /proc; 0o022 elsewhere)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return 0o022
