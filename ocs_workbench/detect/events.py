"""Alarms and data-quality events along chainage: one event per physical place, not per sample.

Every detector turns a per-row condition into runs, merges runs closer than ``merge_gap_m`` along
the line, and reports the run's extent, its peak (value, chainage, time), the threshold, the unit
and a severity tier. Thresholds come from ``[detection]``; their standard is named there.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from ..config import Config

#: Severity tiers, lowest first. ``info`` is data quality, never an alarm.
SEVERITIES = ("info", "warning", "alarm", "critical")
ALARM_KINDS = ("hard_spot", "contact_loss", "force_high", "stagger_high", "height_low", "height_high")


@dataclass(frozen=True)
class Event:
    """One alarm or data-quality event (a row of ``events.csv``)."""

    kind: str
    chainage_start_m: float
    chainage_end_m: float
    chainage_peak_m: float
    time_peak_s: float
    peak_value: float
    unit: str
    threshold: float
    severity: str
    span: str = ""
    time_start_s: float = float("nan")
    time_end_s: float = float("nan")
    detail: str = ""

    @property
    def duration_s(self) -> float:
        return self.time_end_s - self.time_start_s

    def to_row(self) -> dict:
        row = asdict(self)
        row["duration_s"] = self.duration_s
        return row


def severity_rank(severity: str) -> int:
    return SEVERITIES.index(severity)


def _tier(ratio: float) -> str:
    """Severity from how far a peak exceeds its threshold (ratio ≥ 1)."""
    if ratio >= 1.5:
        return "critical"
    if ratio >= 1.1:
        return "alarm"
    return "warning"


def runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (exclusive) of the True runs of a 1-D bool mask."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.diff(m.astype(np.int8))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def merged_runs(mask: np.ndarray, chainage_m: np.ndarray, merge_gap_m: float) -> list[tuple[int, int]]:
    """True runs, merged where the gap between them along the line is below ``merge_gap_m``."""
    starts, ends = runs(mask)
    out: list[tuple[int, int]] = []
    for s, e in zip(starts.tolist(), ends.tolist(), strict=True):
        if out and abs(chainage_m[s] - chainage_m[out[-1][1] - 1]) < merge_gap_m:
            out[-1] = (out[-1][0], e)
        else:
            out.append((s, e))
    return out


def _make(kind, s, e, peak_row, value, unit, threshold, severity, chainage, time, detail="") -> Event:
    c0, c1 = float(chainage[s]), float(chainage[e - 1])
    return Event(
        kind=kind,
        chainage_start_m=min(c0, c1),
        chainage_end_m=max(c0, c1),
        chainage_peak_m=float(chainage[peak_row]),
        time_peak_s=float(time[peak_row]),
        peak_value=float(value),
        unit=unit,
        threshold=float(threshold),
        severity=severity,
        time_start_s=float(time[s]),
        time_end_s=float(time[e - 1]),
        detail=detail,
    )


def exceedances(
    kind: str,
    values: np.ndarray,
    threshold: float,
    *,
    chainage_m: np.ndarray,
    time_s: np.ndarray,
    valid: np.ndarray,
    merge_gap_m: float,
    unit: str,
    below: bool = False,
    magnitude: bool = False,
    min_duration_s: float = 0.0,
) -> list[Event]:
    """Events where ``values`` exceed ``threshold`` (or fall below it with ``below``) on valid rows.

    ``magnitude`` compares |values|; the peak keeps its sign.
    """
    x = np.abs(values) if magnitude else values
    with np.errstate(invalid="ignore"):
        hit = (x < threshold) if below else (x > threshold)
    hit &= valid & np.isfinite(x)
    events = []
    for s, e in merged_runs(hit, chainage_m, merge_gap_m):
        if time_s[e - 1] - time_s[s] + _dt(time_s) < min_duration_s:
            continue
        seg = np.where(hit[s:e], x[s:e], np.nan)
        k = s + int(np.nanargmin(seg) if below else np.nanargmax(seg))
        if below:
            ratio = (threshold / x[k]) if x[k] > 0 else 2.0
        else:
            ratio = x[k] / threshold if threshold > 0 else 2.0
        events.append(_make(kind, s, e, k, values[k], unit, threshold, _tier(ratio), chainage_m, time_s))
    return events


def _dt(time_s: np.ndarray) -> float:
    return float(np.median(np.diff(time_s[:1000]))) if len(time_s) > 1 else 0.0


def contact_losses(
    force_N: np.ndarray,
    cfg: Config,
    *,
    chainage_m: np.ndarray,
    time_s: np.ndarray,
    valid: np.ndarray,
) -> tuple[list[Event], np.ndarray]:
    """Runs of force at or below ``contact_loss_force_N`` lasting ≥ ``contact_loss_min_s``.

    Returns the events and the per-row loss mask (for the NQ-like percentage). Severity by
    duration: < 10 ms warning, < 50 ms alarm, longer critical.
    """
    det = cfg.detection
    with np.errstate(invalid="ignore"):
        low = (force_N <= det.contact_loss_force_N) & valid
    dt = _dt(time_s)
    mask = np.zeros_like(low)
    events = []
    starts, ends = runs(low)
    for s, e in zip(starts.tolist(), ends.tolist(), strict=True):
        dur = time_s[e - 1] - time_s[s] + dt
        if dur + 1e-12 < det.contact_loss_min_s:
            continue
        mask[s:e] = True
        k = s + int(np.argmin(force_N[s:e]))
        severity = "warning" if dur < 0.010 else "alarm" if dur < 0.050 else "critical"
        ev = _make(
            "contact_loss",
            s,
            e,
            k,
            dur,
            "s",
            det.contact_loss_min_s,
            severity,
            chainage_m,
            time_s,
            detail=f"force <= {det.contact_loss_force_N:g} N for {dur * 1000:.1f} ms",
        )
        events.append(ev)
    return events, mask


def detect_alarms(
    cfg: Config,
    *,
    chainage_m: np.ndarray,
    time_s: np.ndarray,
    valid: np.ndarray,
    contact_force_N: np.ndarray,
    force_raw_N: np.ndarray,
    contact_position_m: np.ndarray,
    wire_height_m: np.ndarray,
    accel_max_m_s2: np.ndarray,
) -> tuple[list[Event], np.ndarray]:
    """All alarm detectors of ``[detection]``. Returns the events and the contact-loss mask."""
    det = cfg.detection
    common = {"chainage_m": chainage_m, "time_s": time_s, "valid": valid, "merge_gap_m": det.merge_gap_m}
    events = exceedances("hard_spot", accel_max_m_s2, det.hard_spot_accel_m_s2, unit="m/s^2", **common)
    loss_events, loss_mask = contact_losses(
        np.where(np.isfinite(force_raw_N), force_raw_N, np.inf),
        cfg,
        chainage_m=chainage_m,
        time_s=time_s,
        valid=valid,
    )
    events += loss_events
    events += exceedances("force_high", contact_force_N, det.force_high_N, unit="N", **common)
    events += exceedances("stagger_high", contact_position_m, det.stagger_max_m, unit="m", magnitude=True, **common)
    events += exceedances("height_low", wire_height_m, det.height_min_m, unit="m", below=True, **common)
    events += exceedances("height_high", wire_height_m, det.height_max_m, unit="m", **common)
    return events, loss_mask


def quality_events(
    *,
    chainage_m: np.ndarray,
    time_s: np.ndarray,
    laser_columns: Sequence[str],
    dropout: np.ndarray,
    spike: np.ndarray,
    valid: np.ndarray,
    time_gaps: Sequence[tuple[int, float]],
    standstill: np.ndarray | None,
) -> list[Event]:
    """Data-quality events (severity ``info``): dropouts and spikes per laser, unusable rows,
    gaps in ``time_s``, standstills."""
    events: list[Event] = []
    for j, col in enumerate(laser_columns):
        starts, ends = runs(dropout[:, j])
        for s, e in zip(starts.tolist(), ends.tolist(), strict=True):
            dur = float(time_s[e - 1] - time_s[s]) + _dt(time_s)
            events.append(_make("sensor_dropout", s, e, s, dur, "s", 0.0, "info", chainage_m, time_s, detail=col))
        for s, e in merged_runs(spike[:, j], chainage_m, 10.0):
            count = int(spike[s:e, j].sum())
            events.append(
                _make(
                    "sensor_spike",
                    s,
                    e,
                    s + int(np.argmax(spike[s:e, j])),
                    count,
                    "samples",
                    0.0,
                    "info",
                    chainage_m,
                    time_s,
                    detail=col,
                )
            )
    for s, e in merged_runs(~valid, chainage_m, 0.0):
        dur = float(time_s[e - 1] - time_s[s]) + _dt(time_s)
        events.append(_make("estimate_invalid", s, e, s, dur, "s", 0.0, "info", chainage_m, time_s))
    for row, gap in time_gaps:
        r = int(row)
        events.append(_make("time_gap", max(r - 1, 0), r + 1, r, float(gap), "s", 0.0, "info", chainage_m, time_s))
    if standstill is not None and standstill.any():
        for s, e in merged_runs(standstill, chainage_m, 0.0):
            dur = float(time_s[e - 1] - time_s[s]) + _dt(time_s)
            events.append(_make("standstill", s, e, s, dur, "s", 0.0, "info", chainage_m, time_s))
    return events


def assign_spans(events: list[Event], mast_ids: Sequence[str], mast_chainage_m: np.ndarray) -> list[Event]:
    """Name the span (``"M12-M13"``) each event's peak lies in; ``""`` outside the masts."""
    if len(mast_chainage_m) < 2:
        return events
    order = np.argsort(mast_chainage_m)
    ch = np.asarray(mast_chainage_m)[order]
    ids = [str(mast_ids[i]) for i in order]
    out = []
    for ev in events:
        k = int(np.searchsorted(ch, ev.chainage_peak_m, side="right")) - 1
        span = f"{ids[k]}-{ids[k + 1]}" if 0 <= k < len(ch) - 1 else ""
        out.append(Event(**{**asdict(ev), "span": span}))
    return out


def rank(events: list[Event]) -> list[Event]:
    """Most severe first, then by how far past the threshold, then along the line."""

    def key(ev: Event) -> tuple:
        ratio = abs(ev.peak_value) / ev.threshold if ev.threshold else 0.0
        return (-severity_rank(ev.severity), -ratio, ev.chainage_peak_m)

    return sorted(events, key=key)
