"""The pipeline's stages around the estimator: plan the blocks, read windows, cut estimates back
to blocks, detect raw runs, hand blocks to the sinks, keep rows.

Each stage is a function or a small class over the frozen values of
:mod:`ocs_workbench.pipeline.types`; :func:`ocs_workbench.pipeline.analyze` chains them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..config import Config
from ..detect.contact_loss import BRIDGE_S, MIN_READ_LASERS, judged_rows
from ..detect.events import SelfCheckRows, detect_alarms_block, loss_runs_block, quality_runs_block
from ..errors import OutputError, raise_if_terminated
from ..estimate.estimator import Estimate, check_identifiable
from ..estimate.filters import margin_rows
from ..estimate.outputs import valid_rows
from ..estimate.preprocess import dilate
from ..io.reader import STANDSTILL_KMH, Run
from ..io.validate import rate_by_segment
from ..model.response import build_model, response_matrices
from ..rows import segment_pieces
from .judged import judged_by_band
from .types import AnalysisContext, AnalysisResult, Block, BlockSink, Detected, EstimatedWindow, Window

#: Rows per block when streaming (a multiple of the spike detector's noise chunk).
DEFAULT_BLOCK_ROWS = 1 << 17
#: Runs up to this many rows are analysed in one block.
ONE_BLOCK_ROWS = 1 << 20
#: Overlap on each side, in seconds of the lowest band's filter memory (rounded up to 8192 rows).
OVERLAP_S = 1.5
#: Block sizes and overlaps are multiples of this many rows (the spike detector's noise chunk).
CHUNK_ROWS = 8192


@dataclass(frozen=True)
class BlockPlan:
    """How a run of ``n_rows`` is cut: ``block_rows`` per block, ``overlap`` rows of each
    neighbour estimated with a block (0 for one block), ``keep`` the per-row results."""

    n_rows: int
    block_rows: int
    overlap: int
    keep: bool

    @classmethod
    def for_run(cls, n_rows: int, fs_hz: float, block_rows: int | None, keep_rows: bool | None) -> BlockPlan:
        """One block up to :data:`ONE_BLOCK_ROWS` rows, else :data:`DEFAULT_BLOCK_ROWS`; a given
        ``block_rows`` is rounded up to a multiple of :data:`CHUNK_ROWS`. Rows are kept by
        default when the run is one block."""
        if block_rows is None:
            block_rows = n_rows if n_rows <= ONE_BLOCK_ROWS else DEFAULT_BLOCK_ROWS
        block_rows = max(CHUNK_ROWS, math.ceil(block_rows / CHUNK_ROWS) * CHUNK_ROWS)
        one = block_rows >= n_rows
        overlap = 0 if one else min(block_rows, math.ceil(OVERLAP_S * fs_hz / CHUNK_ROWS) * CHUNK_ROWS)
        return cls(n_rows, block_rows, overlap, one if keep_rows is None else keep_rows)


@dataclass(frozen=True)
class ModelSetup:
    """The strip model of a config, checked identifiable, and its response matrices."""

    model: Any
    response: Any

    @classmethod
    def build(cls, cfg: Config) -> ModelSetup:
        model = build_model(cfg)
        check_identifiable(cfg, model)
        return cls(model, response_matrices(model, cfg.sensors.laser_x_m))


# --------------------------------------------------------------------------- read


def concat_runs(parts: Sequence[Run]) -> Run:
    """One Run from consecutive blocks (quality and provenance of the first)."""
    if len(parts) == 1:
        return parts[0]
    first = parts[0]
    cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
    return dataclasses.replace(
        first, time_s=cat("time_s"), chainage_m=cat("chainage_m"), speed_kmh=cat("speed_kmh"),
        laser_range_m=cat("laser_range_m"), frame_range_m=cat("frame_range_m"), extra={}, segment=cat("segment"),
    )  # fmt: skip


def _rows(run: Run, start: int, stop: int | None = None) -> Run:
    """Rows ``start:stop`` of a block (``row_offset`` moved with them; quality of the block)."""
    sl = slice(start, stop)
    return dataclasses.replace(
        run, time_s=run.time_s[sl], chainage_m=run.chainage_m[sl], speed_kmh=run.speed_kmh[sl],
        laser_range_m=run.laser_range_m[sl], frame_range_m=run.frame_range_m[sl], extra={},
        row_offset=run.row_offset + start, segment=run.segment[sl],
    )  # fmt: skip


def windows(blocks: Iterator[Run], overlap: int) -> Iterator[Window]:
    """Each block with ``overlap`` rows of its neighbours on both sides (fewer at the ends)."""
    prev: Run | None = None
    cur = next(blocks, None)
    nxt = next(blocks, None)
    while cur is not None:
        parts, start = [], 0
        if prev is not None and overlap:
            tail = _rows(prev, max(prev.n_samples - overlap, 0))
            parts.append(tail)
            start = tail.n_samples
        parts.append(cur)
        if nxt is not None and overlap:
            parts.append(_rows(nxt, 0, overlap))
        yield Window(concat_runs(parts), cur, start)
        prev, cur, nxt = cur, nxt, next(blocks, None)


# --------------------------------------------------------------------------- cut, detect


def cut_block(est: EstimatedWindow, cfg: Config) -> Block:
    """The estimate cut back to the window's own rows, with a derived speed taken over the whole
    window (centred at the block's edges) and the moving rows (all, for a lab rig's fixed frame)."""
    win = est.window
    core, sl = win.core, win.core_rows
    if core.speed_derived:
        speed = rate_by_segment(win.ext.time_s, win.ext.chainage_m, win.ext.segment)[sl]
        core = dataclasses.replace(core, speed_kmh=speed)
    if cfg.sensors.frame_mode == "fixed":
        moving = np.ones(core.n_samples, bool)
    else:
        moving = core.speed_kmh >= STANDSTILL_KMH
    return Block(core.row_offset, core, est.estimate.slice(sl), moving)


def segment_breaks(est: EstimatedWindow, cfg: Config) -> EstimatedWindow:
    """The estimate with the rows around each segment boundary treated like a time gap: not
    ``valid`` within the statistics band's filter margin, no acceleration within the acceleration
    band's (docs/method.md#segments). Unchanged when the window lies in one segment."""
    seg = est.window.ext.segment
    cuts = np.flatnonzero(seg[1:] != seg[:-1])
    if not cuts.size:
        return est
    e = est.estimate
    fs = float(e.diagnostics["fs_hz"])
    at = np.zeros(len(seg), dtype=bool)
    at[cuts] = at[cuts + 1] = True
    valid = e.valid & ~dilate(at, margin_rows(fs, float(e.diagnostics["stats_band_hz"])))
    accel = np.where(dilate(at, margin_rows(fs, float(e.diagnostics["accel_band_hz"]))), np.nan, e.accel_max_m_s2)
    return dataclasses.replace(est, estimate=dataclasses.replace(e, valid=valid, accel_max_m_s2=accel))


def loss_judged(est: EstimatedWindow, cfg: Config, n_rows: int) -> np.ndarray:
    """Rows of the window a contact loss may be decided on, shape (n,) bool: solved, and outside
    the *inertia band's* filter margin of unsolved rows, time gaps and segment cuts (the full-rate
    load is filtered there, not at 20 Hz: a 2 ms gap costs ±7 ms, not ±0.1 s), ±1 ms
    (``BRIDGE_S``) from rows with fewer than ``MIN_READ_LASERS`` strip lasers read (the others
    bridged: the fit's phantom load stays in those rows), and
    outside the statistics band's settling margin at the run's ends (:func:`settle_rows`)."""
    e, ext = est.estimate, est.window.ext
    fs = float(e.diagnostics["fs_hz"])
    band = min(cfg.estimation.inertia_band_hz, 0.45 * fs)
    ok, _, _ = valid_rows(np.isfinite(e.force_raw_N), ext.time_s, fs, band)
    cuts = np.flatnonzero(ext.segment[1:] != ext.segment[:-1])
    if cuts.size:
        at = np.zeros(len(ok), dtype=bool)
        at[cuts] = at[cuts + 1] = True
        ok &= ~dilate(at, margin_rows(fs, band))
    # rows read by fewer strip lasers than a fit needs, the rest bridged: the bridged readings
    # do not follow the free strip, so the fit there is no evidence of load (nor of none)
    read = (~(e.dropout_mask | e.spike_mask)).sum(axis=1)
    ok &= ~dilate(read < MIN_READ_LASERS, max(1, round(BRIDGE_S * fs)))  # the fit's error stays there
    return judged_rows(ok, ext.row_offset, n_rows, settle_rows(cfg, fs))


def laser_columns(run: Run, cfg: Config) -> tuple[str, ...]:
    """Strip-laser then frame-laser column names: the order of the per-column counts."""
    return (*(run.laser_columns or tuple(las.column for las in cfg.sensors.laser)),
            *(run.frame_columns or tuple(las.column for las in cfg.sensors.frame_laser)))  # fmt: skip


def settle_rows(cfg: Config, fs_hz: float) -> int:
    """Rows the zero-phase filters need at the run's ends before a row is judged for contact loss:
    the margin of the statistics band, as around an unusable row (docs/method.md#contact-loss)."""
    return margin_rows(fs_hz, min(cfg.estimation.stats_band_hz, 0.45 * fs_hz))


def two_contact_detail(diagnostics: dict) -> str:
    """The ``detail`` of a block's two-contact zones: what the lasers could tell there."""
    mode = (diagnostics.get("two_contact") or {}).get("mode")
    if mode == "fit":
        return "two wires: both loads fitted (peak_value: largest separation, m)"
    if diagnostics.get("frame_mode") == "free":
        return "two wires, not identifiable with the frame free: the one-load force is biased here (valid = false)"
    return "two wires, not identifiable with these lasers: total force kept, contact position and height NaN"


def detect_block(block: Block, est: EstimatedWindow, cfg: Config, n_rows: int) -> Detected:
    """The block's raw alarm runs, its contact losses (judged on the whole window, each loss kept
    by the block it starts in) and its raw data-quality runs (strip and frame lasers)."""
    e, r = block.estimate, block.run
    raw = []
    pieces = segment_pieces(r.segment)  # no raw run crosses a segment boundary
    by_band = {key: ok[est.window.core_rows] for key, ok in judged_by_band(est, cfg).items()}
    for p in pieces:
        raw += detect_alarms_block(
            cfg, row_offset=r.row_offset + p.start, chainage_m=r.chainage_m[p], time_s=r.time_s[p], valid=e.valid[p],
            contact_force_N=e.contact_force_N[p], force_raw_N=e.force_raw_N[p],
            contact_position_m=e.contact_position_m[p], wire_height_m=e.wire_height_m[p],
            accel_max_m_s2=e.accel_max_m_s2[p], losses=False, contact_position_2_m=e.contact_position_2_m[p],
            band_valid={key: ok[p] for key, ok in by_band.items()},
        )  # fmt: skip
    ext, fs = est.window.ext, float(est.estimate.diagnostics["fs_hz"])
    judged = loss_judged(est, cfg, n_rows)
    raw += loss_runs_block(cfg, row_offset=ext.row_offset, chainage_m=ext.chainage_m, time_s=ext.time_s,
                           force_raw_N=est.estimate.force_raw_N, judged=judged, fs_hz=fs,
                           own=est.window.core_rows)  # fmt: skip
    dropout = np.concatenate([e.dropout_mask, np.isnan(r.frame_range_m)], axis=1)
    spike = np.concatenate([e.spike_mask, e.frame_spike_mask], axis=1)
    separation_m = e.contact_position_2_m - e.contact_position_m
    detail = two_contact_detail(est.estimate.diagnostics)
    for p in pieces:
        raw += quality_runs_block(
            row_offset=r.row_offset + p.start, chainage_m=r.chainage_m[p], time_s=r.time_s[p],
            laser_columns=list(laser_columns(r, cfg)), dropout=dropout[p], spike=spike[p], valid=e.valid[p],
            standstill=~block.moving[p], two_contact=e.two_contact[p], separation_m=separation_m[p],
            two_contact_detail=detail,
            checks=SelfCheckRows(e.fault_mask[p], np.concatenate([e.laser_offset_m, e.frame_offset_m], axis=1)[p],
                                 e.misfit[p], e.misfit_ratio[p]),
        )  # fmt: skip
    return Detected(raw, int(judged[est.window.core_rows].sum()))


# --------------------------------------------------------------------------- sinks, rows


class SinkFeed:
    """The sinks of one analysis, as a context: every block goes to each sink; when the analysis
    fails or is interrupted, every sink is aborted (before anything else is cleaned up).

    With ``threaded``, the sinks are called on a thread of their own (one: the sinks see the
    blocks in order, and the recording is written from one thread), one block behind the caller,
    so writing block k overlaps with detecting block k + 1 (pyarrow's writer and rerun's encoder
    release the GIL). A sink's error is raised in the caller at the next block or at :meth:`close`.
    """

    def __init__(self, sinks: Sequence[BlockSink], context: AnalysisContext, threaded: bool = False) -> None:
        self.sinks = tuple(sinks)
        self.context = context
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="ocsw-sinks") if threaded else None
        self._pending: Future[None] | None = None

    def _call(self, fn: Any, *args: Any) -> None:
        """``fn(*args)`` now, or on the sinks' thread once the previous call there is done."""
        if self._pool is None:
            fn(*args)
            return
        self._wait()
        self._pending = self._pool.submit(fn, *args)

    def _wait(self) -> None:
        pending, self._pending = self._pending, None
        if pending is not None:
            pending.result()

    def _add(self, block: Block) -> None:
        for sink in self.sinks:
            _deliver(sink.add_block, sink, block, self.context)

    def _close(self, result: AnalysisResult) -> None:
        for sink in self.sinks:
            _deliver(sink.close, sink, result)

    def add_block(self, block: Block) -> None:
        raise_if_terminated()  # a SIGTERM whose exception was lost ends the analysis here
        self._call(self._add, block)

    def close(self, result: AnalysisResult) -> None:
        raise_if_terminated()
        self._call(self._close, result)
        self._wait()

    def __enter__(self) -> SinkFeed:
        return self

    def __exit__(self, exc_type: object, *_: object) -> None:
        if self._pool is not None:  # the sinks' thread idle before anything is aborted
            self._pool.shutdown(wait=True, cancel_futures=True)
        if exc_type is not None:  # a second Ctrl-C while the pool drains must not leave files
            for sink in self.sinks:
                sink.abort()


def _deliver(call, sink, *args) -> None:
    """Call a sink; a failing write (disk full, permissions) is an OutputError naming the file."""
    try:
        call(*args)
    except OSError as exc:
        where = getattr(sink, "path", "output")
        raise OutputError(f"{where}: cannot write ({getattr(exc, 'strerror', None) or exc})") from None


class RowKeeper:
    """Keeps every block's rows when ``keep`` (for :attr:`AnalysisResult.run` and ``estimate``)."""

    def __init__(self, keep: bool) -> None:
        self.keep = keep
        self.blocks: list[Block] = []

    def add(self, block: Block) -> None:
        if self.keep:
            self.blocks.append(block)

    def into(self, result: AnalysisResult) -> AnalysisResult:
        """``result`` with the kept rows (unchanged when none are kept)."""
        if not self.keep or not self.blocks:
            return result
        parts = self.blocks
        return dataclasses.replace(
            result, run=concat_runs([b.run for b in parts]), estimate=concat_estimates([b.estimate for b in parts]),
            moving=np.concatenate([b.moving for b in parts]),
        )  # fmt: skip


def concat_estimates(parts: Sequence[Estimate]) -> Estimate:
    """One Estimate from consecutive blocks' (non-array fields of the first)."""
    if len(parts) == 1:
        return parts[0]
    kw = {}
    for f in dataclasses.fields(Estimate):
        v = getattr(parts[0], f.name)
        kw[f.name] = np.concatenate([getattr(p, f.name) for p in parts]) if isinstance(v, np.ndarray) else v
    return Estimate(**kw)
