"""The recording as a block sink of a streamed analysis, and of a result held in memory."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from ..model.response import build_model
from ..pipeline import AnalysisContext, Block
from .data import RecordingBlock, RecordingHeader, RecordingOptions
from .writer import RecordingWriter

__all__ = ["RecordingSink", "segment_marks", "write_recording"]


def segment_marks(summary: dict[str, Any]) -> tuple[tuple[float, int], ...]:
    """``(time_start_s, direction)`` of each segment listed in a summary (empty for one segment)."""
    segs = summary.get("segments") or []
    return tuple((float(s["time_start_s"]), int(s["direction"])) for s in segs) if len(segs) > 1 else ()


class RecordingSink:
    """The recording as a block sink of a streamed analysis (:class:`~ocs_workbench.pipeline.BlockSink`).

    Opens the writer on the first block (its run gives the header), sends every block, and at
    :meth:`close` the ranked events (with their full-rate windows) and the provenance.
    """

    def __init__(self, path: str | Path, options: RecordingOptions | None = None) -> None:
        self.path = Path(path)
        self.options = options or RecordingOptions()
        self.writer: RecordingWriter | None = None

    def add_block(self, block: Any, context: Any) -> None:
        """One :class:`~ocs_workbench.pipeline.Block` with its :class:`~ocs_workbench.pipeline.AnalysisContext`."""
        if self.writer is None:
            whole = block.run.n_samples == context.n_rows
            header = RecordingHeader.from_run(block.run, context.n_rows, context.fs_hz, whole=whole)
            header = dataclasses.replace(header, segments=tuple(getattr(context, "segments", ())))
            self.writer = RecordingWriter.open(
                self.path, context.config, header, masts=context.masts, options=self.options, model=context.model
            )
        self.writer.add_block(RecordingBlock.from_parts(block.run, block.estimate), getattr(block, "alarm_peaks", None))

    def close(self, result: Any) -> None:
        """Events, provenance, plan view; the file is renamed into place."""
        if self.writer is None:
            raise RuntimeError(f"{self.path}: no block was recorded")
        self.writer.add_events(result.events)
        self.writer.add_provenance(result.summary.get("header", {}))
        self.writer.close()

    def abort(self) -> None:
        """Remove the temporary file (nothing after a successful close)."""
        if self.writer is not None:
            self.writer.abort()

    @property
    def stats(self) -> dict[str, int]:
        """What was written (see :attr:`RecordingWriter.stats`)."""
        return dict(self.writer.stats) if self.writer is not None else {}


def write_recording(result: Any, path: str | Path, *, options: RecordingOptions | None = None) -> dict[str, int]:
    """Write the recording of an analysed run held in memory (``analyze(..., keep_rows=True)``).

    Returns
    -------
    dict
        Counts of what was written: ``rows``, ``series_cells``, ``strip_frames``, ``full_rate_rows``,
        ``events``, ``bytes``.
    """
    if result.run is None or result.estimate is None:
        raise ValueError("write_recording needs a result with its rows (analyze(..., keep_rows=True))")
    run, cfg = result.run, result.config
    context = AnalysisContext(cfg, build_model(cfg), run.n_samples, run.fs_hz, run.path, result.masts,
                              segment_marks(result.summary))  # fmt: skip
    moving = result.moving if result.moving is not None else np.ones(run.n_samples, bool)
    sink = RecordingSink(path, options)
    try:
        sink.add_block(Block(0, run, result.estimate, moving), context)
        sink.close(result)
    except BaseException:
        sink.abort()
        raise
    return sink.stats
