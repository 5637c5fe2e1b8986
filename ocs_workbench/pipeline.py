"""read → preprocess → estimate → detect → statistics: the analysis of one run, pure (no output).

:func:`analyze` returns an :class:`AnalysisResult` holding the same content as the output files;
:mod:`ocs_workbench.sinks` writes them. Each step records its name and parameters (provenance).
"""

from __future__ import annotations

import dataclasses
import platform
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .config import Config, load_config
from .detect.events import ALARM_KINDS, SEVERITIES, Event, assign_spans, detect_alarms, quality_events, rank
from .detect.sections import SectionInputs, force_statistics, section_index, section_statistics, span_statistics
from .estimate.estimator import Estimate, estimate_run
from .io.masts import Masts, read_masts
from .io.reader import STANDSTILL_KMH, Run, read_run
from .model.response import build_model, response_matrices

Progress = Callable[[str], None]


@dataclass(frozen=True, eq=False)
class AnalysisResult:
    """One analysed run: the run, its estimate, events (ranked), statistics and the summary."""

    run: Run
    config: Config
    estimate: Estimate
    events: list[Event]
    sections: list[dict[str, Any]]
    spans: list[dict[str, Any]]
    summary: dict[str, Any]
    masts: Masts | None = None
    contact_loss: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))

    def results_columns(self) -> dict[str, np.ndarray]:
        """The ``results.parquet`` columns (contract §4 first, then extras), one row per input row."""
        e = self.estimate
        return {
            "time_s": self.run.time_s,
            "chainage_m": self.run.chainage_m,
            "contact_force_N": e.contact_force_N,
            "contact_position_m": e.contact_position_m,
            "wire_height_m": e.wire_height_m,
            "accel_max_m_s2": e.accel_max_m_s2,
            "valid": e.valid,
            "contact_force_stats_N": e.contact_force_stats_N,
            "speed_kmh": self.run.speed_kmh,
            "contact_loss": self.contact_loss,
            "fit_residual_um": e.residual_rms_m * 1e6,
            "lasers_used": e.n_lasers_used.astype(np.int8),
        }

    def exit_code(self, fail_on: str) -> int:
        """1 when an event at or above ``fail_on`` (a severity, or ``never``) was found."""
        if fail_on == "never":
            return 0
        level = SEVERITIES.index(fail_on)
        return int(any(SEVERITIES.index(ev.severity) >= level for ev in self.events))


def _versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {"ocs_workbench": __version__, "python": platform.python_version()}
    for pkg in ("numpy", "scipy", "pyarrow", "pandas", "rerun-sdk", "typer"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def analyze(
    run_path: str | Path,
    config: Config | str | Path,
    *,
    masts: str | Path | Masts | None = None,
    progress: Progress | None = None,
) -> AnalysisResult:
    """Analyse one track run.

    Parameters
    ----------
    run_path : path
        Track-run Parquet (contract §1).
    config : Config or path to TOML
    masts : path or Masts, optional
        Mast table; events then name their span and statistics are also given per span.
    progress : callable(str), optional
        Told the name of each step as it starts.

    Returns
    -------
    AnalysisResult
    """
    say = progress or (lambda _msg: None)
    cfg = config if isinstance(config, Config) else load_config(config)
    steps: list[dict[str, Any]] = []
    t0 = time.perf_counter()

    def done(name: str, **params: Any) -> None:
        nonlocal t0
        now = time.perf_counter()
        steps.append({"step": name, "seconds": round(now - t0, 4), **params})
        t0 = now

    mast_table = masts if isinstance(masts, Masts) or masts is None else read_masts(masts)
    say("reading run")
    run = read_run(run_path, cfg)
    done("read", path=str(run_path), rows=run.n_samples, fs_hz=run.fs_hz)
    say("building strip model")
    model = build_model(cfg)
    rm = response_matrices(model, cfg.sensors.laser_x_m)
    done("model", kind=cfg.model.kind, n_elements=cfg.model.n_elements)
    say(f"estimating ({cfg.sensors.frame_mode} frame, {run.n_samples} rows)")
    est = estimate_run(run.time_s, run.laser_range_m, run.frame_range_m, cfg, model=model)
    done("estimate", **est.diagnostics)
    say("detecting events")
    moving = run.speed_kmh >= STANDSTILL_KMH
    alarms, loss = detect_alarms(
        cfg,
        chainage_m=run.chainage_m,
        time_s=run.time_s,
        valid=est.valid,
        contact_force_N=est.contact_force_N,
        force_raw_N=est.force_raw_N,
        contact_position_m=est.contact_position_m,
        wire_height_m=est.wire_height_m,
        accel_max_m_s2=est.accel_max_m_s2,
    )
    quality = quality_events(
        chainage_m=run.chainage_m,
        time_s=run.time_s,
        laser_columns=run.laser_columns or [las.column for las in cfg.sensors.laser],
        dropout=est.dropout_mask,
        spike=est.spike_mask,
        valid=est.valid,
        time_gaps=run.quality.time_gaps,
        standstill=~moving,
    )
    done("detect", detection=dataclasses.asdict(cfg.detection))
    say("section statistics")
    inputs = SectionInputs(
        chainage_m=run.chainage_m,
        speed_kmh=run.speed_kmh,
        force_stats_N=est.contact_force_stats_N,
        force_wide_N=est.contact_force_N,
        contact_position_m=est.contact_position_m,
        wire_height_m=est.wire_height_m,
        accel_max_m_s2=est.accel_max_m_s2,
        valid=est.valid,
        contact_loss=loss,
        moving=moving,
    )
    sections = section_statistics(inputs, cfg)
    spans = span_statistics(inputs, cfg, list(mast_table.ids), mast_table.chainage_m) if mast_table else []
    for sec in sections:
        if sec["coverage_pct"] < cfg.limits.coverage_min_pct and sec["n_rows"]:
            rows = np.flatnonzero(section_index(run.chainage_m, cfg.sections.length_m) == sec["section"])
            k = int(rows[len(rows) // 2])
            quality.append(
                Event(
                    "low_coverage",
                    sec["chainage_start_m"],
                    sec["chainage_end_m"],
                    float(run.chainage_m[k]),
                    float(run.time_s[k]),
                    sec["coverage_pct"],
                    "%",
                    cfg.limits.coverage_min_pct,
                    "warning",
                    time_start_s=float(run.time_s[rows[0]]),
                    time_end_s=float(run.time_s[rows[-1]]),
                    detail=f"section {sec['section']}",
                )
            )
    events = alarms + quality
    if mast_table:
        events = assign_spans(events, list(mast_table.ids), mast_table.chainage_m)
    events = rank(events)
    done("statistics", section_length_m=cfg.sections.length_m, spans=len(spans))

    use = est.valid & moving
    unsolved = ~np.isfinite(est.force_raw_N)
    summary = {
        "header": {
            "input": str(run_path),
            "input_sha256": run.sha256,
            "rows": run.n_samples,
            "fs_hz": run.fs_hz,
            "direction": run.direction,
            "chainage_start_m": float(run.chainage_m[0]),
            "chainage_end_m": float(run.chainage_m[-1]),
            "duration_s": float(run.time_s[-1] - run.time_s[0]),
            "metadata": {f"ocsw.{k}": v for k, v in run.metadata.items()},
            "config_path": cfg.source,
            "config": cfg.to_dict(),
            "software": _versions(),
            "masts": mast_table.path if mast_table else None,
        },
        "model": {
            "kind": cfg.model.kind,
            "frequencies_hz": [float(f) for f in model.frequencies_hz[:6]],
            "cond_D": rm.cond,
            "force_noise_N_per_um": rm.noise_gain_N_per_um,
        },
        "estimator": est.diagnostics,
        "force": {
            "band_hz": [0.0, est.diagnostics["stats_band_hz"]],
            **force_statistics(est.contact_force_stats_N[use], loss[use]),
        },
        "sections": sections,
        "spans": spans,
        "event_counts": {
            "by_kind": dict(Counter(ev.kind for ev in events)),
            "by_severity": dict(Counter(ev.severity for ev in events)),
            "alarms": sum(ev.kind in ALARM_KINDS for ev in events),
        },
        "thresholds": {
            "detection": dataclasses.asdict(cfg.detection),
            "limits": dataclasses.asdict(cfg.limits),
            "accel_filter": f"{est.diagnostics['filter']}, low-pass {est.diagnostics['accel_band_hz']:g} Hz",
            "force_filter": f"{est.diagnostics['filter']}, low-pass {est.diagnostics['force_band_hz']:g} Hz",
        },
        "coverage": {
            "rows": run.n_samples,
            "valid_pct": float(100.0 * est.valid.mean()),
            "used_for_statistics_pct": float(100.0 * use.mean()),
            "unusable_rows_by_reason": {
                "too_few_lasers_or_frame": int(unsolved.sum()),
                "filter_margin_of_unusable": int((~est.valid & ~unsolved).sum()),
                "standstill": int((~moving).sum()),
            },
            "laser_dropout_samples": dict(zip(run.laser_columns, est.dropouts.tolist(), strict=False)),
            "laser_spikes_removed": dict(zip(run.laser_columns, est.spikes.tolist(), strict=False)),
            "time_gaps": run.quality.n_time_gaps,
            "quality_messages": run.quality.messages(),
        },
        "provenance": steps,
    }
    return AnalysisResult(run, cfg, est, events, sections, spans, summary, mast_table, loss)
