"""The analysis of one run, pure (no files): a chain of typed stages.

::

    RunReader ──blocks──▶ windows ──▶ EstimationAhead ──▶ cut_block ──▶ detect_block
    (io.reader)           (read:      (estimate: clean,   (Block: own    (raw alarm and
                          + overlap)   fit, filter;        rows, speed,   quality runs)
                                       threads)            moving)              │
                                                              │                 ▼
                                                   SinkFeed ◀─┴────────▶ RunTally (Coverage,
                                                   (sinks)                EstimatorTally, stats)
                                                      ▲                         │
                                                      └──── AnalysisResult ◀── summarise

The run streams in blocks of rows (:class:`~ocs_workbench.pipeline.stages.BlockPlan`). Each
block is estimated together with ``overlap`` rows of its neighbours on both sides (enough for
every zero-phase filter to forget the block's edges), then cut back to its own rows, so the
results are the same as for the whole run at once. Cleaning the lasers (spikes, dropouts) is the
estimator's first step (:mod:`ocs_workbench.estimate.preprocess`). Detection keeps only raw runs
per block and statistics only sums and extremes per section, so memory does not grow with the
run's length. Sinks (:mod:`ocs_workbench.sinks`) receive every block (with more than one
thread, on a thread of their own, one block behind detection: :class:`~.stages.SinkFeed`).

Modules: :mod:`.types` (the frozen values between stages), :mod:`.stages`, :mod:`.ahead`
(estimation on threads), :mod:`.accumulate` (what is summed over blocks), :mod:`.summary`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterable, Iterator, Sequence
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path

from ..config import Config, load_config
from ..detect.events import alarm_peaks
from ..io.masts import Masts, read_masts
from ..io.reader import RunReader, open_run
from .accumulate import Coverage, EstimatorTally, RunTally
from .ahead import EstimationAhead, ReadAhead, default_threads
from .stages import (
    DEFAULT_BLOCK_ROWS,
    ONE_BLOCK_ROWS,
    BlockPlan,
    ModelSetup,
    RowKeeper,
    SinkFeed,
    cut_block,
    detect_block,
    segment_breaks,
    windows,
)
from .summary import estimation_step, summarise
from .types import AnalysisContext, AnalysisResult, Block, BlockSink, EstimatedWindow, Progress, Source, Window

__all__ = [
    "DEFAULT_BLOCK_ROWS",
    "ONE_BLOCK_ROWS",
    "AnalysisContext",
    "AnalysisResult",
    "Block",
    "BlockSink",
    "Coverage",
    "EstimatedWindow",
    "EstimatorTally",
    "Progress",
    "Source",
    "Window",
    "analyze",
    "default_threads",
]


def analyze(
    run_path: str | Path | RunReader,
    config: Config | str | Path,
    *,
    masts: str | Path | Masts | None = None,
    progress: Progress | None = None,
    block_rows: int | None = None,
    keep_rows: bool | None = None,
    sinks: Sequence[BlockSink] = (),
    threads: int | None = None,
) -> AnalysisResult:
    """Analyse one track run.

    Parameters
    ----------
    run_path : path or RunReader
        Track-run Parquet (docs/data-format.md), or a reader already open on it (left open; its
        config must name the same lasers).
    config : Config or path to TOML
    masts : path or Masts, optional
        Mast table; events then name their span and statistics are also given per span.
    progress : callable(stage, rows_done, rows_total), optional
    block_rows : int, optional
        Rows per streamed block (rounded up to a multiple of 8192); default: one block for runs
        up to 2^20 rows, else 2^17.
    keep_rows : bool, optional
        Keep the per-row run and estimate in the result (default: when the run is one block).
    sinks : sequence of BlockSink
        Told every block, then the result (e.g. the results-file and recording writers); aborted
        first when the analysis fails or is interrupted.
    threads : int, optional
        Blocks estimated concurrently (threads: the kernels and numpy release the GIL); default
        :func:`default_threads`. With more than one, the blocks are also read on a thread of
        their own, ahead (:class:`~.ahead.ReadAhead`). The results do not depend on it.
    """
    say = progress or (lambda *_: None)
    cfg = config if isinstance(config, Config) else load_config(config)
    mast_table = masts if isinstance(masts, Masts) or masts is None else read_masts(masts)
    with _reader(run_path, cfg) as reader:
        n, fs = reader.n_rows, reader.fs_hz
        plan = BlockPlan.for_run(n, fs, block_rows, keep_rows)
        setup = ModelSetup.build(cfg)
        segments = reader.segments  # one pass over time, chainage and speed: refused input fails here
        tally, kept = RunTally(cfg, reader.header, mast_table, segments), RowKeeper(plan.keep)
        t_start = time.perf_counter()
        marks = tuple((s.time_start_s, s.direction) for s in segments.segments) if not segments.single else ()
        context = AnalysisContext(cfg, setup.model, n, fs, reader.path, mast_table, marks)
        wins = windows(reader.blocks(plan.block_rows), plan.overlap)
        with (
            EstimationAhead(cfg, setup.model, fs, threads) as ahead,
            _read_ahead(wins, ahead.threads) as read,
            SinkFeed(sinks, context, threaded=ahead.threads > 1) as feed,
        ):
            for est in ahead.estimates(iter(read)):
                est = segment_breaks(est, cfg)
                block = cut_block(est, cfg)
                detected = detect_block(block, est, cfg, n)
                tally.add(block, est, detected)
                feed.add_block(dataclasses.replace(block, alarm_peaks=tuple(alarm_peaks(detected.raw))))
                kept.add(block)
                say("analysing", block.row_offset + block.run.n_samples, n)
            step = estimation_step(time.perf_counter() - t_start, ahead.seconds, ahead.threads, plan,
                                   tally.estimator.diagnostics())  # fmt: skip
            source = Source(reader.path, reader.sha256, reader.metadata, reader.header)
            result = kept.into(summarise(source, cfg, setup, tally, mast_table, [step]))
            feed.close(result)
    return result


def _read_ahead(wins: Iterator[Window], threads: int) -> AbstractContextManager[Iterable[Window]]:
    """The windows read on a thread of their own (one ahead: reading is fast, and a window is
    ~15 MB) when estimating on threads; in line with one thread (the reference path: everything
    in order on the caller's thread)."""
    return ReadAhead(wins, depth=1) if threads > 1 else nullcontext(wins)


def _reader(run: str | Path | RunReader, cfg: Config) -> AbstractContextManager[RunReader]:
    """Open ``run`` (closed after the analysis), or a reader given open (left open)."""
    if not isinstance(run, RunReader):
        return open_run(run, cfg)
    if (run.config.sensors.laser, run.config.sensors.frame_laser) != (cfg.sensors.laser, cfg.sensors.frame_laser):
        raise ValueError(f"{run.path}: the reader was opened with other laser columns than the analysis config")
    return nullcontext(run)
