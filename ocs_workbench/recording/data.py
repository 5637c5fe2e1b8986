"""What the recording shows of an analysed run, and at which rate (pure numpy; rerun is not imported here).

The results Parquet keeps every row; the recording does not need to. :mod:`.recording` sends what
this module selects and reduces, block by block as a streamed analysis delivers them:

- **envelopes** (wide-band force min and max, 0–20 Hz force mean, acceleration max) over cells of
  ``series_step_m`` of chainage;
- **band-limited series** (stagger, wire height: 0–20 Hz) as means over cells of ``smooth_step_m``;
  the speed and the plan view's vehicle at ``vehicle_hz``;
- every cell also closes after ``series_max_dt_s``, so standstill and slow running still advance;
- **the strip** (fitted shape, frame line, lasers, contact point, force arrow) at ``shape_hz``
  frames per second;
- **full rate around alarms**: the wide-band force and the acceleration within ``alarm_window_s``
  of each alarm's peak, the strip within ``shape_window_s``. Alarms are only final when the run is
  complete, so while the blocks pass, the rows around every *candidate* peak (a row past a
  ``[detection]`` threshold, the extreme of its run) are kept in a :class:`WindowBuffer` (only
  the fields each view needs, in an unnamed temporary file beside the recording, not in memory);
  when the events arrive, the windows of the ranked alarms are sent from it, capped at
  ``series_full_fraction`` / ``shape_full_fraction`` of the run's rows (but at least
  ``full_rate_min_s`` of run), most severe first. This bounds the recording's size (and the
  buffer's size) whatever the number of alarms.

Every estimated quantity is masked to NaN on rows whose estimate is not valid.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Config
from ..detect.events import Event
from ..detect.kinds import KINDS, kind
from ..estimate.estimator import fitted_shape
from ..kernels.drawing import strip_drawing
from ..rows import true_runs

__all__ = [
    "BLOCK_FIELDS",
    "LEVELS",
    "MARKER_PLOT",
    "Ragged",
    "RecordingBlock",
    "RecordingHeader",
    "RecordingOptions",
    "StripFrames",
    "event_text",
    "flatten",
    "marker_value",
    "split_finite",
    "strip_frames",
]


@dataclass(frozen=True)
class RecordingOptions:
    """Rates, windows and display scales of the recording.

    Attributes
    ----------
    shape_hz : float
        Strip frames per second outside alarm windows, Hz.
    series_step_m : float
        Chainage step of the envelope cells (force, acceleration), m.
    smooth_step_m : float
        Chainage step of the band-limited series (stagger, wire height) and of the plan view, m.
    series_max_dt_s : float
        A cell also closes after this long, s (standstill, slow running).
    alarm_window_s : float
        Wide-band force and acceleration at full rate within this of each alarm's peak time, s.
    shape_window_s : float
        Strip at full rate within this of each alarm's peak time, s.
    series_full_fraction, shape_full_fraction : float
        At most this fraction of the run's rows is sent at full rate in the series / the strip...
    full_rate_min_s : float
        ...but always at least this many seconds of run (short runs keep all their windows), s...
    full_rate_max_s : float
        ...and never more than this many seconds (keeps the buffer bounded on long runs: the
        windows wait, on disk, until the events are final; the most severe alarms keep theirs), s.
    deflection_scale : float
        Vertical exaggeration of the strip view: heights relative to the head frame's centre are
        multiplied by this (x is true scale, m).
    force_scale_m_per_N : float
        Length of the force arrow in the strip view, display metres per newton.
    plan_scale : float
        Lateral exaggeration of the plan view (stagger × this; chainage is true scale, m).
    vehicle_hz : float
        Rate of the speed series and of the plan view's vehicle marker, Hz.
    strip_chunk_rows : int
        Rows per chunk of the strip entities (``rrd verify`` time grows with the square of the rows
        per line-strip chunk).
    scalar_chunk_rows : int
        Rows per chunk of the scalar series.
    """

    shape_hz: float = 100.0
    series_step_m: float = 0.5
    smooth_step_m: float = 1.0
    series_max_dt_s: float = 0.1
    alarm_window_s: float = 0.5
    shape_window_s: float = 0.1
    series_full_fraction: float = 0.01
    shape_full_fraction: float = 0.005
    full_rate_min_s: float = 10.0
    full_rate_max_s: float = 40.0
    deflection_scale: float = 10.0
    force_scale_m_per_N: float = 0.0005
    plan_scale: float = 100.0
    vehicle_hz: float = 10.0
    strip_chunk_rows: int = 128
    scalar_chunk_rows: int = 16_384

    def full_rate_budgets(self, n_rows: int, fs_hz: float) -> tuple[int, int]:
        """Full-rate row budgets (series, strip) for a run of ``n_rows`` rows at ``fs_hz``."""
        fs = fs_hz if np.isfinite(fs_hz) else 0.0
        floor, cap = self.full_rate_min_s * fs, max(self.full_rate_max_s * fs, self.full_rate_min_s * fs)

        def budget(fraction: float) -> int:  # capped, so memory does not grow with the run's length
            return int(min(max(fraction * n_rows, floor), cap))

        return budget(self.series_full_fraction), budget(self.shape_full_fraction)


#: Per-row fields of :class:`RecordingBlock`, in the order of its constructor.
BLOCK_FIELDS = (
    "time_s", "chainage_m", "speed_kmh", "contact_force_N", "contact_force_stats_N", "contact_position_m",
    "wire_height_m", "accel_max_m_s2", "valid", "force_raw_N", "position_raw_m", "frame_line_m",
    "laser_height_m", "dynamic_modal", "contact_force_2_N", "contact_position_2_m",
)  # fmt: skip
_RUN_FIELDS = ("time_s", "chainage_m", "speed_kmh")


@dataclass(frozen=True, eq=False)
class RecordingBlock:
    """Contiguous rows of an analysed run (or rows picked from it, in time order): what the
    recording needs of them, SI units.

    Attributes
    ----------
    time_s, chainage_m, speed_kmh : ndarray, shape (n,)
        s since run start, m, km/h.
    contact_force_N, contact_force_stats_N : ndarray, shape (n,)
        Contact force in its wide band and in the statistics band, N.
    contact_position_m, wire_height_m, accel_max_m_s2 : ndarray, shape (n,)
        Stagger (m), contact-wire height above rail (m), largest strip acceleration (m/s²).
    valid : ndarray of bool, shape (n,)
    force_raw_N, position_raw_m : ndarray, shape (n,)
        Full-rate point-load fit, N and m (the strip shape is drawn from it).
    frame_line_m : ndarray, shape (n, 2)
        Spring-base line b0 (m above rail), b1 (m/m).
    laser_height_m : ndarray, shape (n, n_lasers)
        Measured strip-underside heights at the lasers, m above rail (NaN: dropout).
    dynamic_modal : ndarray, shape (n, k)
        Inertia and damping correction of the fit (see :func:`~ocs_workbench.estimate.estimator.fitted_shape`).
    contact_force_2_N, contact_position_2_m : ndarray, shape (n,)
        The second wire's load (N) and position (m) where two were fitted, NaN elsewhere.
    """

    time_s: np.ndarray
    chainage_m: np.ndarray
    speed_kmh: np.ndarray
    contact_force_N: np.ndarray
    contact_force_stats_N: np.ndarray
    contact_position_m: np.ndarray
    wire_height_m: np.ndarray
    accel_max_m_s2: np.ndarray
    valid: np.ndarray
    force_raw_N: np.ndarray
    position_raw_m: np.ndarray
    frame_line_m: np.ndarray
    laser_height_m: np.ndarray
    dynamic_modal: np.ndarray
    contact_force_2_N: np.ndarray
    contact_position_2_m: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.time_s)
        for f in fields(self):
            if len(getattr(self, f.name)) != n:
                raise ValueError(f"RecordingBlock.{f.name}: {len(getattr(self, f.name))} rows, expected {n}")

    @property
    def n(self) -> int:
        """Number of rows."""
        return len(self.time_s)

    @classmethod
    def from_parts(cls, run: Any, estimate: Any) -> RecordingBlock:
        """The rows of a :class:`~ocs_workbench.io.reader.Run` (block) and its
        :class:`~ocs_workbench.estimate.estimator.Estimate` (views, no copies)."""
        return cls(**{name: getattr(run if name in _RUN_FIELDS else estimate, name) for name in BLOCK_FIELDS})

    @classmethod
    def concat(cls, parts: Sequence[RecordingBlock]) -> RecordingBlock:
        """Rows of ``parts`` one after the other."""
        return cls(**{name: np.concatenate([getattr(p, name) for p in parts]) for name in BLOCK_FIELDS})


class Ragged:
    """Rows of varying length: ``values`` (N, ...) laid end to end, ``counts`` (k,) per row."""

    def __init__(self, values: np.ndarray, counts: np.ndarray) -> None:
        self.values = values
        self.counts = np.asarray(counts, np.int32)
        self.offsets = np.concatenate([[0], np.cumsum(self.counts, dtype=np.int64)])

    def rows(self, start: int, stop: int) -> tuple[np.ndarray, np.ndarray]:
        """``(values, counts)`` of rows ``start:stop``."""
        return self.values[self.offsets[start] : self.offsets[stop]], self.counts[start:stop]


@dataclass(frozen=True)
class StripFrames:
    """The strip view for selected rows, in display coordinates: x is m across the strip, y is screen
    down (minus the exaggerated height relative to the head frame's centre b0), float32.

    Attributes
    ----------
    rows : ndarray of int, shape (k,)
        Rows of the block.
    points : Ragged
        Per row: the frame line's two points, then the fitted shape's points (each where defined).
    strip_lengths : Ragged
        Per row: the number of points of each strip in ``points`` (frame first).
    lasers : Ragged
        Per row: the measured underside at the lasers that read.
    contact : Ragged
        Per row: the contact point on the drawn shape (none without contact; two where two wires
        were fitted).
    arrow_origins, arrow_vectors : Ragged
        Per row: the force arrow ending at each contact point (pointing down for a positive force).
    """

    rows: np.ndarray
    points: Ragged
    strip_lengths: Ragged
    lasers: Ragged
    contact: Ragged
    arrow_origins: Ragged
    arrow_vectors: Ragged


def strip_frames(
    block: RecordingBlock, rows: np.ndarray, model: Any, cfg: Config, laser_x_m: Sequence[float], opts: RecordingOptions
) -> StripFrames:
    """Deformed shape, frame line, lasers, contact point and force arrow for ``rows`` of ``block``.

    The contact points are the drawn shape linearly interpolated at each contact position (uniform
    grid); two where the second wire was fitted (then the wires' band positions and loads). The
    drawing is one compiled pass (:func:`~ocs_workbench.kernels.drawing.strip_drawing`).
    """
    half = cfg.slider.length_m / 2
    x = np.linspace(-half, half, max(3, cfg.estimation.shape_points))
    line = block.frame_line_m[rows]
    shape = fitted_shape(block, model, rows, x)  # NaN where the fit did not solve
    f, f2 = block.contact_force_N[rows], block.contact_force_2_N[rows]
    p2 = block.contact_position_2_m[rows]
    two = np.isfinite(f2) & np.isfinite(p2)
    a = np.stack([np.where(two, block.contact_position_m[rows], block.position_raw_m[rows]),
                  np.where(two, p2, np.nan)], axis=1)  # fmt: skip
    force = np.stack([np.where(two, f - f2, f), np.where(two, f2, np.nan)], axis=1)
    out = strip_drawing(
        np.ascontiguousarray(shape, float), x, np.ascontiguousarray(line[:, 0]), np.ascontiguousarray(line[:, 1]),
        np.asarray(cfg.slider.spring_positions_m, float), np.asarray(laser_x_m, float),
        np.ascontiguousarray(block.laser_height_m[rows], float), a, force, np.ascontiguousarray(block.valid[rows]),
        float(opts.deflection_scale), float(half), float(opts.force_scale_m_per_N),
    )  # fmt: skip
    points, n_points, lengths, n_strips, lasers, n_lasers, contact, n_contact, origins, vectors = out
    return StripFrames(
        rows=rows,
        points=Ragged(points, n_points),
        strip_lengths=Ragged(lengths, n_strips),
        lasers=Ragged(lasers, n_lasers),
        contact=Ragged(contact, n_contact),
        arrow_origins=Ragged(origins, n_contact),
        arrow_vectors=Ragged(vectors, n_contact),
    )


#: Text-log level of each event severity.
LEVELS = {"critical": "CRITICAL", "alarm": "ERROR", "warning": "WARN", "info": "INFO"}
#: The series plot each alarm kind is marked on (``plot`` of :data:`~ocs_workbench.detect.kinds.KINDS`).
MARKER_PLOT = {name: k.plot for name, k in KINDS.items() if k.plot}


@dataclass(frozen=True)
class RecordingHeader:
    """What the recording must know of a run before its first block.

    Attributes
    ----------
    name : str
        Recording name shown in the viewer (run id, else the input's stem).
    chainage_start_m : float
        Chainage of the first row, m.
    direction : int
        +1 when chainage increases over the run, -1 when it decreases.
    laser_x_m : tuple of float
        Strip-laser positions across the strip, m.
    n_rows : int
        Rows of the whole run (sets the full-rate budgets).
    fs_hz : float
        Sampling rate, Hz.
    metadata : dict
        The run's ``ocsw.*`` metadata (recording property ``run``).
    chainage_end_m : float, optional
        Chainage of the last row, m, when known (sets the plan view's initial bounds).
    segments : tuple of (float, int)
        ``(time_start_s, direction)`` of each segment of monotonic chainage; empty for a run in
        one segment. Segment k > 0 has its own chainage timeline (:func:`chainage_timeline`).
    """

    name: str
    chainage_start_m: float
    direction: int
    laser_x_m: tuple[float, ...]
    n_rows: int
    fs_hz: float
    metadata: dict[str, str] = field(default_factory=dict)
    chainage_end_m: float | None = None
    segments: tuple[tuple[float, int], ...] = ()

    def segment_of_time(self, time_s: np.ndarray) -> np.ndarray:
        """Segment index of rows at ``time_s`` (n,) s; all 0 for a run in one segment."""
        if len(self.segments) < 2:
            return np.zeros(len(time_s), dtype=np.int64)
        starts = np.array([s[0] for s in self.segments])
        return np.maximum(np.searchsorted(starts, time_s, side="right") - 1, 0)

    @property
    def any_decreasing(self) -> bool:
        """Whether chainage decreases over the run or in any of its segments."""
        return self.direction < 0 or any(d < 0 for _, d in self.segments)

    @classmethod
    def from_run(cls, run: Any, n_rows: int, fs_hz: float, *, whole: bool = False) -> RecordingHeader:
        """The header from a :class:`~ocs_workbench.io.reader.Run` (its first block, or the whole
        run with ``whole``: then the last chainage is known too)."""
        return cls(
            name=str(run.metadata.get("run_id") or Path(run.path or "run").stem),
            chainage_start_m=float(run.chainage_m[0]),
            chainage_end_m=float(run.chainage_m[-1]) if whole else None,
            direction=int(run.direction),
            laser_x_m=tuple(float(x) for x in run.laser_x_m),
            n_rows=int(n_rows),
            fs_hz=float(fs_hz),
            metadata={f"ocsw.{k}": str(v) for k, v in run.metadata.items()},
        )


def chainage_timeline(segment: int) -> str:
    """The chainage timeline of a segment: ``chainage`` for the first (a run in one segment has
    only that one), ``chainage_seg<k>`` for segment k: a timeline never goes backwards within a pass."""
    return "chainage" if segment == 0 else f"chainage_seg{segment}"


def flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    """Flatten plain data to ``a.b.c`` keys; lists of numbers stay lists, other lists become JSON."""
    if isinstance(value, dict):
        for k, v in value.items():
            flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    elif isinstance(value, list | tuple):
        if value and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
            out[prefix] = [float(v) for v in value]
        else:
            out[prefix] = json.dumps(value, default=str)
    elif isinstance(value, bool | int | float | str):
        out[prefix] = value
    else:
        out[prefix] = "" if value is None else str(value)


def split_finite(x: np.ndarray, y: np.ndarray, max_points: int = 50_000) -> list[np.ndarray]:
    """Polylines of the finite stretches of (x, y), each at most ``max_points`` long."""
    ok = np.isfinite(x) & np.isfinite(y)
    out = []
    for a, b in zip(*true_runs(ok), strict=True):
        for s in range(a, b, max_points):
            e = min(b, s + max_points + 1)
            if e - s >= 2:
                out.append(np.column_stack([x[s:e], y[s:e]]).astype(np.float32))
    return out


def event_text(ev: Event) -> str:
    where = f"km {ev.chainage_peak_m / 1000:.4f}" + (f", span {ev.span}" if ev.span else "")
    text = (
        f"{ev.kind} ({ev.severity}): peak {ev.peak_value:.4g} {ev.unit}, threshold {ev.threshold:g} {ev.unit}; {where}"
    )
    return text + (f"; {ev.detail}" if ev.detail else "")


def marker_value(ev: Event, cfg: Config) -> float:
    """Height of an alarm's marker on its series: its peak, or the kind's ``marker_key`` level
    (contact loss: the loss force)."""
    key = kind(ev.kind).marker_key
    return float(getattr(cfg.detection, key)) if key else float(ev.peak_value)
