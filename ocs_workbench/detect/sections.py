"""Statistics per section (fixed length along the line) and per span (between masts), each
checked against the configured limits (EN 50367 mean-force band at the section's speed,
σ ≤ 0.3·Fm, EN 50318 statistical minimum, contact loss NQ, coverage).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..config import Config


@dataclass(frozen=True)
class SectionInputs:
    """Per-row columns the statistics need (all shape (n,))."""

    chainage_m: np.ndarray
    speed_kmh: np.ndarray
    force_stats_N: np.ndarray  # 0–20 Hz band
    force_wide_N: np.ndarray
    contact_position_m: np.ndarray
    wire_height_m: np.ndarray
    accel_max_m_s2: np.ndarray
    valid: np.ndarray
    contact_loss: np.ndarray
    moving: np.ndarray  # not at standstill


def force_statistics(force_N: np.ndarray, loss: np.ndarray) -> dict[str, float | None]:
    """Mean, σ, max, min, mean ± 3σ and the contact-loss share of a force series (N, %)."""
    f = force_N[np.isfinite(force_N)]
    if len(f) == 0:
        return {k: None for k in ("mean_N", "std_N", "max_N", "min_N", "stat_max_N", "stat_min_N", "contact_loss_pct")}
    mean, std = float(f.mean()), float(f.std())
    return {
        "mean_N": mean,
        "std_N": std,
        "max_N": float(f.max()),
        "min_N": float(f.min()),
        "stat_max_N": mean + 3 * std,
        "stat_min_N": mean - 3 * std,
        "contact_loss_pct": float(100.0 * loss.mean()) if len(loss) else 0.0,
    }


def mean_force_band_N(cfg: Config, speed_kmh: float) -> tuple[float, float]:
    """The configured mean-force window at a speed (EN 50367:2012 AC: 0.00047 v² + 60 … + 90 N)."""
    lim = cfg.limits
    base = lim.mean_force_a * speed_kmh**2
    return base + lim.mean_force_lower_N, base + lim.mean_force_upper_N


def _stats(sel: np.ndarray, d: SectionInputs, cfg: Config) -> dict[str, Any]:
    n_rows = int(sel.sum())
    use = sel & d.valid & d.moving
    st = force_statistics(d.force_stats_N[use], d.contact_loss[use])
    speed = float(np.nanmean(d.speed_kmh[sel])) if n_rows else float("nan")
    height = d.wire_height_m[use]
    height = height[np.isfinite(height)]
    stag = d.contact_position_m[use]
    stag = stag[np.isfinite(stag)]
    acc = d.accel_max_m_s2[use]
    acc = acc[np.isfinite(acc)]
    moving = int((sel & d.moving).sum())
    out: dict[str, Any] = {
        "n_rows": n_rows,
        "speed_kmh": speed,
        "coverage_pct": float(100.0 * use.sum() / moving) if moving else 0.0,
        **st,
        "force_max_wide_N": float(np.nanmax(d.force_wide_N[use])) if use.any() else None,
        "height_min_m": float(height.min()) if len(height) else None,
        "height_max_m": float(height.max()) if len(height) else None,
        "stagger_max_abs_m": float(np.abs(stag).max()) if len(stag) else None,
        "accel_max_m_s2": float(acc.max()) if len(acc) else None,
    }
    out["checks"] = _checks(out, cfg)
    out["pass"] = all(c["pass"] for c in out["checks"].values() if c["pass"] is not None)
    return out


def _checks(s: dict[str, Any], cfg: Config) -> dict[str, dict[str, Any]]:
    lim, det = cfg.limits, cfg.detection
    checks: dict[str, dict[str, Any]] = {}

    def add(name: str, value: float | None, lo: float | None, hi: float | None, standard: str) -> None:
        ok = (
            None
            if value is None or (isinstance(value, float) and math.isnan(value))
            else ((lo is None or value >= lo) and (hi is None or value <= hi))
        )
        checks[name] = {"value": value, "min": lo, "max": hi, "pass": ok, "standard": standard}

    if s["mean_N"] is not None and not math.isnan(s["speed_kmh"]):
        if s["speed_kmh"] >= lim.mean_force_min_speed_kmh:
            lo, hi = mean_force_band_N(cfg, s["speed_kmh"])
            add("mean_force", s["mean_N"], lo, hi, lim.standard)
        else:  # not applicable below the band's speed range: reported, not judged
            checks["mean_force"] = {
                "value": s["mean_N"],
                "min": None,
                "max": None,
                "pass": None,
                "standard": f"{lim.standard} (defined >= {lim.mean_force_min_speed_kmh:g} km/h)",
            }
        add("std_force", s["std_N"], None, lim.sigma_max_ratio * s["mean_N"], lim.standard)
        add("stat_min_force", s["stat_min_N"], 0.0, None, lim.standard)
    add("max_force", s["force_max_wide_N"], None, det.force_high_N, det.standard)
    add("contact_loss", s["contact_loss_pct"], None, lim.contact_loss_max_pct, lim.standard)
    add("height", s["height_min_m"], det.height_min_m, None, det.standard)
    add("height_max", s["height_max_m"], None, det.height_max_m, det.standard)
    add("stagger", s["stagger_max_abs_m"], None, det.stagger_max_m, det.standard)
    add("hard_spot", s["accel_max_m_s2"], None, det.hard_spot_accel_m_s2, det.standard)
    add("coverage", s["coverage_pct"], lim.coverage_min_pct, None, "ocsw data quality")
    return checks


def section_index(chainage_m: np.ndarray, length_m: float) -> np.ndarray:
    """Section number of each row: floor(chainage / length), except that a run ending exactly on a
    section boundary does not open a section of one row there."""
    c = np.asarray(chainage_m, dtype=float)
    lo = math.floor(float(np.min(c)) / length_m)
    hi = max(lo, math.ceil(float(np.max(c)) / length_m) - 1)
    return np.clip(np.floor(c / length_m), lo, hi).astype(np.int64)


def section_statistics(d: SectionInputs, cfg: Config) -> list[dict[str, Any]]:
    """Statistics per ``[sections] length_m`` of line, numbered from the section holding the
    run's lowest chainage; sections are listed in increasing chainage whatever the direction."""
    idx = section_index(d.chainage_m, cfg.sections.length_m)
    length = cfg.sections.length_m
    out = []
    for k in np.unique(idx):
        sel = idx == k
        out.append(
            {
                "section": int(k),
                "chainage_start_m": float(k * length),
                "chainage_end_m": float((k + 1) * length),
                **_stats(sel, d, cfg),
            }
        )
    return out


def span_statistics(d: SectionInputs, cfg: Config, mast_ids: list[str], mast_chainage_m: np.ndarray) -> list[dict]:
    """Statistics per span between consecutive masts (sorted by chainage)."""
    if len(mast_chainage_m) < 2:
        return []
    order = np.argsort(mast_chainage_m)
    ch = np.asarray(mast_chainage_m, dtype=float)[order]
    ids = [str(mast_ids[i]) for i in order]
    k = np.searchsorted(ch, d.chainage_m, side="right") - 1
    out = []
    for i in np.unique(k):
        if i < 0 or i >= len(ch) - 1:
            continue
        sel = k == i
        out.append(
            {
                "span": f"{ids[i]}-{ids[i + 1]}",
                "chainage_start_m": float(ch[i]),
                "chainage_end_m": float(ch[i + 1]),
                **_stats(sel, d, cfg),
            }
        )
    return out
