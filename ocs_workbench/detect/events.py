"""Alarms and data-quality events along chainage: one event per physical place, not per sample.

Detection is split so that it streams: on each block of rows every detector returns its raw
runs (:class:`RawRun`: contiguous rows where its condition holds, with the peak); once all
blocks are seen, :func:`finalize` joins runs cut by block boundaries, merges runs closer than
``merge_gap_m`` along the line, drops runs shorter than a kind's minimum duration and builds the
:class:`Event` rows with their severity. A whole run is simply one block.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace

import numpy as np

from ..config import Config

#: Severity tiers, lowest first. ``info`` is data quality, never an alarm.
SEVERITIES = ("info", "warning", "alarm", "critical")
ALARM_KINDS = ("hard_spot", "contact_loss", "force_high", "stagger_high", "height_low", "height_high")
QUALITY_GAP_M = {"sensor_spike": 10.0}  # data-quality kinds merged over this gap (others: contiguous only)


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
    row_peak: int = -1

    @property
    def duration_s(self) -> float:
        return self.time_end_s - self.time_start_s

    def to_row(self) -> dict:
        row = asdict(self)
        row["duration_s"] = self.duration_s
        return row


@dataclass(frozen=True)
class RawRun:
    """Contiguous rows (global ``row_start`` … ``row_end`` exclusive) where a detector fired."""

    kind: str
    row_start: int
    row_end: int
    c_start: float
    c_end: float
    t_start: float
    t_end: float
    peak_row: int
    peak_c: float
    peak_t: float
    peak_value: float
    peak_key: float  # larger is worse
    unit: str
    threshold: float
    detail: str = ""
    count: int = 0  # flagged samples (spikes)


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


def block_runs(
    kind: str,
    hit: np.ndarray,
    key: np.ndarray,
    values: np.ndarray,
    *,
    chainage_m: np.ndarray,
    time_s: np.ndarray,
    row_offset: int,
    unit: str,
    threshold: float,
    detail: str = "",
) -> list[RawRun]:
    """Raw runs of ``hit`` in one block; the peak is where ``key`` is largest (``values`` kept)."""
    out = []
    starts, ends = runs(hit)
    for s, e in zip(starts.tolist(), ends.tolist(), strict=True):
        k = s + int(np.argmax(np.where(hit[s:e], key[s:e], -np.inf)))
        out.append(
            RawRun(kind, row_offset + s, row_offset + e, float(chainage_m[s]), float(chainage_m[e - 1]),
                   float(time_s[s]), float(time_s[e - 1]), row_offset + k, float(chainage_m[k]), float(time_s[k]),
                   float(values[k]), float(key[k]), unit, float(threshold), detail, int(hit[s:e].sum()))
        )  # fmt: skip
    return out


def detect_alarms_block(
    cfg: Config,
    *,
    row_offset: int,
    chainage_m: np.ndarray,
    time_s: np.ndarray,
    valid: np.ndarray,
    contact_force_N: np.ndarray,
    force_raw_N: np.ndarray,
    contact_position_m: np.ndarray,
    wire_height_m: np.ndarray,
    accel_max_m_s2: np.ndarray,
) -> list[RawRun]:
    """Raw runs of every alarm detector of ``[detection]`` on one block."""
    det = cfg.detection
    common = {"chainage_m": chainage_m, "time_s": time_s, "row_offset": row_offset}
    out: list[RawRun] = []

    def over(kind: str, x: np.ndarray, thr: float, unit: str, values: np.ndarray | None = None) -> None:
        with np.errstate(invalid="ignore"):
            hit = valid & np.isfinite(x) & (x > thr)
        out.extend(block_runs(kind, hit, x, x if values is None else values, unit=unit, threshold=thr, **common))

    over("hard_spot", accel_max_m_s2, det.hard_spot_accel_m_s2, "m/s^2")
    over("force_high", contact_force_N, det.force_high_N, "N")
    over("stagger_high", np.abs(contact_position_m), det.stagger_max_m, "m", contact_position_m)
    over("height_high", wire_height_m, det.height_max_m, "m")
    with np.errstate(invalid="ignore"):
        low = valid & np.isfinite(wire_height_m) & (wire_height_m < det.height_min_m)
        loss = valid & np.isfinite(force_raw_N) & (force_raw_N <= det.contact_loss_force_N)
    out.extend(
        block_runs("height_low", low, -wire_height_m, wire_height_m, unit="m", threshold=det.height_min_m, **common)
    )
    out.extend(
        block_runs(
            "contact_loss",
            loss,
            -force_raw_N,
            force_raw_N,
            unit="s",
            threshold=det.contact_loss_min_s,
            detail=f"force <= {det.contact_loss_force_N:g} N",
            **common,
        )
    )
    return out


def quality_runs_block(
    *,
    row_offset: int,
    chainage_m: np.ndarray,
    time_s: np.ndarray,
    laser_columns: Sequence[str],
    dropout: np.ndarray,
    spike: np.ndarray,
    valid: np.ndarray,
    standstill: np.ndarray,
) -> list[RawRun]:
    """Raw data-quality runs on one block: dropouts and spikes per laser, unusable rows, standstills."""
    common = {"chainage_m": chainage_m, "time_s": time_s, "row_offset": row_offset, "threshold": 0.0}
    zero = np.zeros(len(time_s))
    out: list[RawRun] = []
    for j, col in enumerate(laser_columns):
        out.extend(block_runs("sensor_dropout", dropout[:, j], zero, zero, unit="s", detail=col, **common))
        out.extend(block_runs("sensor_spike", spike[:, j], zero, zero, unit="samples", detail=col, **common))
    out.extend(block_runs("estimate_invalid", ~valid, zero, zero, unit="s", **common))
    out.extend(block_runs("standstill", standstill, zero, zero, unit="s", **common))
    return out


def time_gap_events(
    time_gaps: Sequence[tuple[int, float]], chainage_of_row: dict[int, float], time_of_row: dict[int, float]
) -> list[Event]:
    """``time_gap`` events from the reader's quality report ((row, gap_s) pairs)."""
    out = []
    for row, gap in time_gaps:
        c, t = chainage_of_row.get(int(row), float("nan")), time_of_row.get(int(row), float("nan"))
        out.append(
            Event(
                "time_gap",
                c,
                c,
                c,
                t,
                float(gap),
                "s",
                0.0,
                "info",
                time_start_s=t - float(gap),
                time_end_s=t,
                row_peak=int(row),
            )
        )
    return out


def _join(runs_: list[RawRun], gap_m: float) -> list[RawRun]:
    """Join runs of one kind and detail that touch across blocks or lie within ``gap_m``."""
    out: list[RawRun] = []
    for r in sorted(runs_, key=lambda r: r.row_start):
        if out:
            p = out[-1]
            touching = r.row_start <= p.row_end
            if touching or abs(r.c_start - p.c_end) < gap_m:
                best = r if r.peak_key > p.peak_key else p
                out[-1] = replace(
                    p, row_end=max(p.row_end, r.row_end), c_end=r.c_end, t_end=r.t_end, peak_row=best.peak_row,
                    peak_c=best.peak_c, peak_t=best.peak_t, peak_value=best.peak_value, peak_key=best.peak_key,
                    count=p.count + r.count,
                )  # fmt: skip
                continue
        out.append(r)
    return out


def finalize(raw: list[RawRun], cfg: Config, dt_s: float) -> list[Event]:
    """Events from all blocks' raw runs: joined, merged along the line, filtered, with severity."""
    det = cfg.detection
    groups: dict[tuple[str, str], list[RawRun]] = {}
    for r in raw:
        groups.setdefault((r.kind, r.detail), []).append(r)
    events: list[Event] = []
    for (kind, _detail), group in groups.items():
        gap = det.merge_gap_m if kind in ALARM_KINDS and kind != "contact_loss" else QUALITY_GAP_M.get(kind, 0.0)
        for r in _join(group, gap):
            duration = r.t_end - r.t_start + dt_s
            value, unit, threshold, severity, detail = r.peak_value, r.unit, r.threshold, "info", r.detail
            if kind == "contact_loss":
                if duration + 1e-12 < det.contact_loss_min_s:
                    continue
                value = duration
                severity = "warning" if duration < 0.010 else "alarm" if duration < 0.050 else "critical"
                detail = f"{r.detail} for {duration * 1000:.1f} ms"
            elif kind in ("height_low",):
                severity = _tier(threshold / value if value > 0 else 2.0)
            elif kind in ALARM_KINDS:
                severity = _tier(abs(r.peak_key) / threshold if threshold > 0 else 2.0)
            elif kind == "sensor_spike":
                value = float(r.count)
            else:  # dropouts, invalid rows, standstill: their duration
                value = duration
            events.append(
                Event(kind, min(r.c_start, r.c_end), max(r.c_start, r.c_end), r.peak_c, r.peak_t, value, unit,
                      threshold, severity, time_start_s=r.t_start, time_end_s=r.t_end, detail=detail,
                      row_peak=r.peak_row)
            )  # fmt: skip
    return events


def loss_rows(raw: list[RawRun], events: list[Event]) -> list[tuple[int, int, int]]:
    """(row_start, row_end exclusive, peak_row) of the contact losses that survived :func:`finalize`."""
    kept = {ev.row_peak for ev in events if ev.kind == "contact_loss"}
    return [(r.row_start, r.row_end, r.peak_row) for r in _join([r for r in raw if r.kind == "contact_loss"], 0.0)
            if r.peak_row in kept]  # fmt: skip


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
        out.append(replace(ev, span=span))
    return out


def rank(events: list[Event]) -> list[Event]:
    """Most severe first, then by how far past the threshold, then along the line."""

    def key(ev: Event) -> tuple:
        ratio = abs(ev.peak_value) / ev.threshold if ev.threshold else 0.0
        return (-severity_rank(ev.severity), -ratio, ev.chainage_peak_m)

    return sorted(events, key=key)
