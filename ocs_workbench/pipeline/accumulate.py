"""What the pipeline accumulates over the blocks of a run, with a clear merge per block.

- :class:`Coverage`: row and sample counts (solved, valid, moving, standstill, dropouts and
  spikes per column, implausible readings, time gaps), frozen; ``merge`` adds a block's.
- :class:`EstimatorTally`: the estimator's diagnostics over all blocks, frozen; ``merge`` adds a
  block's. Counts and percentages are those of the whole run; the residual median is taken from
  a histogram of the residuals (log-spaced bins, :data:`RESIDUAL_BINS_PER_DECADE` per decade:
  within 0.6 %; the estimator's own value when the run is one block).
- :class:`SectionStats`: force and geometry statistics per section, per span and for the run.

Every count is taken on a block's own rows (the overlap estimated with it is not counted), so a
streamed run counts what the same run in one block counts.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..config import Config
from ..detect.events import Event, RawRun
from ..detect.sections import StatsAccumulator, section_index
from ..detect.startcheck import StartCheck
from ..estimate.twocontact import widest_stagger
from ..io.masts import Masts
from ..io.run import RunHeader
from ..io.segments import Segments
from ..kernels.rowmask import column_counts, column_nan_counts
from ..rows import segment_pieces, time_gaps
from .types import Block, Detected, EstimatedWindow

__all__ = [
    "MAX_GAP_EVENTS",
    "Coverage",
    "EstimatorTally",
    "GapRow",
    "RunTally",
    "SectionStats",
    "histogram_median",
    "residual_histogram",
    "span_key",
]

#: Bins per decade of the residual histogram, and its range (µm; values outside go to the end bins).
RESIDUAL_BINS_PER_DECADE = 200
RESIDUAL_RANGE_UM = (1e-4, 1e6)
_RESIDUAL_EDGES_LOG10 = np.linspace(
    np.log10(RESIDUAL_RANGE_UM[0]),
    np.log10(RESIDUAL_RANGE_UM[1]),
    round(np.log10(RESIDUAL_RANGE_UM[1] / RESIDUAL_RANGE_UM[0])) * RESIDUAL_BINS_PER_DECADE + 1,
)

#: Time gaps listed as events (the count in the summary is complete).
MAX_GAP_EVENTS = 1000

#: ``(row, chainage_m, time_s, gap_s)``: the first row after a time gap and the step before it.
GapRow = tuple[int, float, float, float]


def _add(a: tuple[int, ...], b: tuple[int, ...]) -> tuple[int, ...]:
    return tuple(x + y for x, y in zip(a, b, strict=True)) if a else b


@dataclass(frozen=True)
class Coverage:
    """Row and sample counts of the rows analysed so far.

    Attributes
    ----------
    rows, solved, valid, moving, standstill : int
        Rows; with a point-load fit; valid; valid and moving (used for statistics); at standstill.
    dropouts, spikes : tuple of int
        Per column, strip lasers then frame lasers: samples missing in the input; samples removed
        as spikes.
    implausible : dict of str to int
        Per column: readings outside the physical range, set to NaN by the reader.
    time_gaps : int
        Steps in ``time_s`` longer than ``GAP_FACTOR`` steps (reader's count).
    interference : int
        Rows removed on every strip laser as multi-laser interference.
    two_contact, second_wire : int
        Rows in a two-contact zone; rows of them with the second wire reported.
    misfit : int
        Rows the model cannot explain within the noise (``model_misfit``; not valid).
    faults, offset_compensated : tuple of int
        Per strip laser: samples removed as a sensor fault (stuck reading); samples whose offset
        shift was compensated.
    loss_judged : int
        Rows on which contact loss was judged (valid, and past the filters' settling at the
        run's ends: :func:`~ocs_workbench.detect.contact_loss.judged_rows`).
    gaps : tuple of GapRow
        The first :data:`MAX_GAP_EVENTS` of them, in row order.
    frame_free, frame_free_valid : int
        Rows estimated with the frame free (``frame_source`` = free: a free run's every row, a
        measured run's rows without their frame lasers); of them, valid.
    """

    rows: int = 0
    solved: int = 0
    valid: int = 0
    moving: int = 0
    standstill: int = 0
    dropouts: tuple[int, ...] = ()
    spikes: tuple[int, ...] = ()
    implausible: Mapping[str, int] = field(default_factory=dict)
    time_gaps: int = 0
    gaps: tuple[GapRow, ...] = ()
    loss_judged: int = 0
    interference: int = 0
    two_contact: int = 0
    second_wire: int = 0
    frame_free: int = 0
    frame_free_valid: int = 0
    misfit: int = 0
    faults: tuple[int, ...] = ()
    offset_compensated: tuple[int, ...] = ()

    @classmethod
    def of_block(cls, block: Block, loss_judged: int = 0) -> Coverage:
        e, r, moving = block.estimate, block.run, block.moving
        gaps = []
        for row, gap in r.quality.time_gaps:
            i = int(row) - r.row_offset
            if 0 <= i < r.n_samples:
                gaps.append((int(row), float(r.chainage_m[i]), float(r.time_s[i]), float(gap)))
        dropouts = np.concatenate([column_counts(e.dropout_mask), column_nan_counts(r.frame_range_m)])
        spikes = np.concatenate([column_counts(e.spike_mask), column_counts(e.frame_spike_mask)])
        return cls(
            rows=r.n_samples,
            solved=int(np.isfinite(e.force_raw_N).sum()),
            valid=int(e.valid.sum()),
            moving=int((e.valid & moving).sum()),
            standstill=int((~moving).sum()),
            dropouts=tuple(int(v) for v in dropouts),
            spikes=tuple(int(v) for v in spikes),
            implausible=dict(r.quality.implausible_count),
            time_gaps=r.quality.n_time_gaps,
            gaps=tuple(gaps[:MAX_GAP_EVENTS]),
            loss_judged=loss_judged,
            interference=int(np.count_nonzero(e.interference_rows)),
            two_contact=int(np.count_nonzero(e.two_contact)),
            second_wire=int(np.count_nonzero(np.isfinite(e.contact_position_2_m))),
            frame_free=int(np.count_nonzero(e.frame_free)),
            frame_free_valid=int(np.count_nonzero(e.frame_free & e.valid)),
            misfit=int(np.count_nonzero(e.misfit)),
            faults=tuple(int(v) for v in column_counts(e.fault_mask)),
            offset_compensated=tuple(int(v) for v in column_counts(e.laser_offset_m)),
        )

    def merge(self, other: Coverage) -> Coverage:
        """These counts and ``other``'s (the rows after these)."""
        implausible = dict(self.implausible)
        for col, k in other.implausible.items():
            implausible[col] = implausible.get(col, 0) + k
        return Coverage(
            rows=self.rows + other.rows,
            solved=self.solved + other.solved,
            valid=self.valid + other.valid,
            moving=self.moving + other.moving,
            standstill=self.standstill + other.standstill,
            dropouts=_add(self.dropouts, other.dropouts),
            spikes=_add(self.spikes, other.spikes),
            implausible=implausible,
            time_gaps=self.time_gaps + other.time_gaps,
            gaps=(self.gaps + other.gaps)[:MAX_GAP_EVENTS],
            loss_judged=self.loss_judged + other.loss_judged,
            interference=self.interference + other.interference,
            two_contact=self.two_contact + other.two_contact,
            second_wire=self.second_wire + other.second_wire,
            frame_free=self.frame_free + other.frame_free,
            frame_free_valid=self.frame_free_valid + other.frame_free_valid,
            misfit=self.misfit + other.misfit,
            faults=_add(self.faults, other.faults),
            offset_compensated=_add(self.offset_compensated, other.offset_compensated),
        )


def residual_histogram(residual_um: np.ndarray) -> np.ndarray:
    """Counts of finite residuals (µm) in the log-spaced bins; shape (n_bins,), int64."""
    r = residual_um[np.isfinite(residual_um)]
    logs = np.log10(np.clip(r, *RESIDUAL_RANGE_UM))
    return np.histogram(logs, bins=_RESIDUAL_EDGES_LOG10)[0].astype(np.int64)


def histogram_median(counts: np.ndarray) -> float | None:
    """The median of the values binned in ``counts`` (interpolated in log within its bin), µm."""
    total = int(counts.sum())
    if not total:
        return None
    cum = np.cumsum(counts)
    k = int(np.searchsorted(cum, 0.5 * total))
    before = cum[k] - counts[k]
    frac = (0.5 * total - before) / counts[k]
    lo, hi = _RESIDUAL_EDGES_LOG10[k], _RESIDUAL_EDGES_LOG10[k + 1]
    return float(10.0 ** (lo + frac * (hi - lo)))


@dataclass(frozen=True, eq=False)
class EstimatorTally:
    """The estimator's diagnostics over the blocks so far.

    ``settings`` are the first block's diagnostics (estimator, bands, filter: the same for every
    block); the counts are summed over the blocks' own rows. ``single`` is the estimator's own
    dictionary while there is one block (its window is then the whole run).
    """

    settings: Mapping[str, Any] = field(default_factory=dict)
    single: Mapping[str, Any] | None = None
    blocks: int = 0
    rows: int = 0
    solved: int = 0
    valid: int = 0
    spikes: int = 0
    frame_spikes: int = 0
    interference: int = 0
    bridged: int = 0
    missing: int = 0
    time_gaps: int = 0
    residual_um_histogram: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @classmethod
    def of_block(cls, est: EstimatedWindow, block: Block, fs_hz: float) -> EstimatorTally:
        """One block's counts. Missing samples are those still NaN in ``laser_height_m`` after
        bridging; bridged ones, the rest of the dropped-out or spiked samples; a time gap is
        counted by the block holding the row before it (the estimator's 1.5 / fs rule)."""
        e, win = block.estimate, est.window
        removed = int(np.count_nonzero(e.dropout_mask | e.spike_mask))
        missing = int(np.count_nonzero(~np.isfinite(e.laser_height_m)))
        sl = win.core_rows
        steps = win.ext.time_s[sl.start : sl.stop + 1]
        return cls(
            settings=est.estimate.diagnostics,
            single=est.estimate.diagnostics,
            blocks=1,
            rows=block.run.n_samples,
            solved=int(np.count_nonzero(np.isfinite(e.force_raw_N))),
            valid=int(np.count_nonzero(e.valid)),
            spikes=int(np.count_nonzero(e.spike_mask)),
            frame_spikes=int(np.count_nonzero(e.frame_spike_mask)),
            interference=int(np.count_nonzero(e.interference_rows)),
            bridged=removed - missing,
            missing=missing,
            time_gaps=int(time_gaps(steps, 1.0 / fs_hz).size),
            residual_um_histogram=residual_histogram(e.residual_rms_m * 1e6),
        )

    def merge(self, other: EstimatorTally) -> EstimatorTally:
        """These blocks and ``other``'s."""
        if not self.blocks:
            return other
        summed = {f.name: getattr(self, f.name) + getattr(other, f.name) for f in dataclasses.fields(self)
                  if f.name not in ("settings", "single")}  # fmt: skip
        return EstimatorTally(settings=self.settings, single=None, **summed)

    def diagnostics(self) -> dict[str, Any]:
        """The summary's ``estimator`` entry: the estimator's diagnostics, over the whole run."""
        if self.single is not None:
            return dict(self.single)
        return {
            **self.settings,
            "residual_rms_um_median": histogram_median(self.residual_um_histogram),
            "rows_solved_pct": float(100.0 * (self.solved / self.rows)),
            "rows_valid_pct": float(100.0 * (self.valid / self.rows)),
            "spikes_removed": self.spikes,
            "frame_spikes_removed": self.frame_spikes,
            "interference_rows_removed": self.interference,
            "samples_bridged": self.bridged,
            "samples_missing": self.missing,
            "time_gaps": self.time_gaps,
        }


def span_key(chainage_m: np.ndarray, span_ch: np.ndarray) -> np.ndarray:
    """Span number of each row (between masts ``k`` and ``k + 1``), -1 outside; shape (n,)."""
    if len(span_ch) < 2:
        return np.full(len(chainage_m), -1)
    k = np.searchsorted(span_ch, chainage_m, side="right") - 1
    return np.where((k >= 0) & (k < len(span_ch) - 1), k, -1)


class SectionStats:
    """Streaming force and geometry statistics per section and per span (with masts), both per
    segment of the run, and for the whole run."""

    def __init__(self, cfg: Config, header: RunHeader, masts: Masts | None, segments: Segments | None = None) -> None:
        self.cfg, self.header = cfg, header
        self.segments = segments
        self.span_ch = masts.chainage_m if masts is not None else np.zeros(0)
        self.sections: dict[int, StatsAccumulator] = {}
        self.spans: dict[int, StatsAccumulator] = {}
        self.whole = StatsAccumulator()

    def _section(self, chainage_m: np.ndarray, segment: int) -> np.ndarray:
        """Section numbers in a segment's own chainage (clipped to that segment's extent)."""
        if self.segments is None:
            lo, hi = self.header.chainage_min_m, self.header.chainage_max_m
        else:
            seg = self.segments.segments[segment]
            lo, hi = seg.chainage_min_m, seg.chainage_max_m
        return section_index(chainage_m, self.cfg.sections.length_m, lo, hi)

    def add(self, block: Block) -> None:
        e, r = block.estimate, block.run
        cols = {"speed_kmh": r.speed_kmh, "force_stats_N": e.contact_force_stats_N, "force_wide_N": e.contact_force_N,
                "contact_position_m": widest_stagger(e.contact_position_m, e.contact_position_2_m),
                "wire_height_m": e.wire_height_m,
                "accel_max_m_s2": e.accel_max_m_s2, "valid": e.valid, "moving": block.moving}  # fmt: skip
        self.whole.add(np.zeros(len(r.time_s), dtype=np.int64), **cols)
        for p in segment_pieces(r.segment):
            seg = int(r.segment[p.start])
            piece = {k: v[p] for k, v in cols.items()}
            c = r.chainage_m[p]
            sections = self.sections.setdefault(seg, StatsAccumulator(negative_is_none=False))
            sections.add(self._section(c, seg), **piece)
            self.spans.setdefault(seg, StatsAccumulator()).add(span_key(c, self.span_ch), **piece)

    def add_losses(self, ranges: list[tuple[int, int, int]], events: list[Event]) -> None:
        """Contact-loss rows ``(start, end, peak_row)`` into the run, section and span sums (by each
        loss's peak chainage, in the segment of its peak)."""
        peak = {ev.row_peak: (ev.chainage_peak_m, ev.segment) for ev in events if ev.kind == "contact_loss"}
        for a, b, row in ranges:
            c_peak, seg = peak[row]
            c = np.array([c_peak])
            self.whole.add_loss(0, b - a)
            if seg in self.sections:
                self.sections[seg].add_loss(int(self._section(c, seg)[0]), b - a)
            k = int(span_key(c, self.span_ch)[0])
            if k >= 0 and seg in self.spans:
                self.spans[seg].add_loss(k, b - a)


class RunTally:
    """Everything accumulated over a run's blocks: coverage, the estimator's diagnostics,
    section statistics and the raw detector runs (in block order)."""

    def __init__(self, cfg: Config, header: RunHeader, masts: Masts | None, segments: Segments | None = None) -> None:
        self.fs_hz = header.fs_hz
        self.segments = segments
        self.coverage = Coverage()
        self.estimator = EstimatorTally()
        self.stats = SectionStats(cfg, header, masts, segments)
        self.raw: list[RawRun] = []
        self.start = StartCheck(cfg, header.fs_hz)

    def add(self, block: Block, est: EstimatedWindow, detected: Detected) -> None:
        """One block (the next along the run), the estimate it was cut from, what was detected."""
        self.stats.add(block)
        self.start.add(block)
        self.raw += detected.raw
        self.coverage = self.coverage.merge(Coverage.of_block(block, detected.loss_judged_rows))
        self.estimator = self.estimator.merge(EstimatorTally.of_block(est, block, self.fs_hz))
