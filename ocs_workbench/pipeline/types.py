"""The typed values that flow between the pipeline's stages and out of it.

A :class:`Window` (read) becomes an :class:`EstimatedWindow` (estimate), is cut back to a
:class:`Block` (its own rows, handed to every :class:`BlockSink`), and the finished run is an
:class:`AnalysisResult`. Every one is frozen; the provenance each carries is the input file and
row offset of its rows (``Run.path``, ``Run.sha256``, ``Run.row_offset``) and, for an estimate,
the estimator's diagnostics and the seconds it took.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ..config import Config
from ..detect.events import SEVERITIES, Event, RawRun
from ..estimate.estimator import Estimate
from ..io.masts import Masts
from ..io.run import Run, RunHeader

__all__ = [
    "AnalysisContext",
    "AnalysisResult",
    "Block",
    "BlockSink",
    "Detected",
    "EstimatedWindow",
    "Progress",
    "Source",
    "Window",
    "frame_source",
]

#: ``progress(stage, rows_done, rows_total)``.
Progress = Callable[[str, int, int], None]


@dataclass(frozen=True, eq=False)
class Window:
    """A block of rows as read (``core``) and the rows it is estimated with (``ext``: ``core``
    with up to ``overlap`` rows of each neighbour); ``core`` starts at row ``start`` of ``ext``."""

    ext: Run
    core: Run
    start: int

    @property
    def core_rows(self) -> slice:
        """The rows of ``ext`` that are ``core``."""
        return slice(self.start, self.start + self.core.n_samples)


@dataclass(frozen=True, eq=False)
class EstimatedWindow:
    """A window and the estimate of its ``ext`` rows (``seconds``: estimation time, one thread)."""

    window: Window
    estimate: Estimate
    seconds: float


@dataclass(frozen=True)
class Detected:
    """What the detectors found on one block: raw runs (alarms, then data quality) and the rows
    on which contact loss was judged."""

    raw: list[RawRun]
    loss_judged_rows: int


def frame_source(frame_free: np.ndarray, frame_mode: str) -> np.ndarray:
    """The ``frame_source`` column (n,) str: ``free`` where the rows were estimated with the frame
    free (``frame_free`` (n,) bool), else the run's mode (``measured`` or ``fixed``)."""
    other = "fixed" if frame_mode == "fixed" else "measured"
    return np.where(frame_free, "free", other)


@dataclass(frozen=True)
class Block:
    """One block of an analysed run: its rows of the input and of the estimate."""

    row_offset: int
    run: Run
    estimate: Estimate
    moving: np.ndarray
    #: (time_s, exceedance ratio) of the peaks of the block's raw alarm runs, as the pipeline's
    #: detection found them (:func:`~ocs_workbench.detect.events.alarm_peaks`); None before detection.
    alarm_peaks: tuple[tuple[float, float], ...] | None = None

    def results_columns(self) -> dict[str, np.ndarray]:
        """The ``results.parquet`` columns for these rows (docs/data-format.md order first, then extras)."""
        e, r = self.estimate, self.run
        return {
            "time_s": r.time_s,
            "chainage_m": r.chainage_m,
            "contact_force_N": e.contact_force_N,
            "contact_position_m": e.contact_position_m,
            "wire_height_m": e.wire_height_m,
            "accel_max_m_s2": e.accel_max_m_s2,
            "valid": e.valid,
            "contact_force_2_N": e.contact_force_2_N,
            "contact_position_2_m": e.contact_position_2_m,
            "contact_force_stats_N": e.contact_force_stats_N,
            "speed_kmh": r.speed_kmh,
            "fit_residual_um": e.residual_rms_m * 1e6,
            "lasers_used": e.n_lasers_used.astype(np.int8),
            "segment": r.segment.astype(np.int32, copy=False),
            "frame_source": frame_source(e.frame_free, e.diagnostics.get("frame_mode", "measured")),
        }


class BlockSink(Protocol):
    """Receives every block of a streamed analysis, then the finished result; ``abort`` when the
    analysis fails or is interrupted (remove what was started)."""

    def add_block(self, block: Block, context: AnalysisContext) -> None: ...

    def close(self, result: AnalysisResult) -> None: ...

    def abort(self) -> None: ...


@dataclass(frozen=True)
class AnalysisContext:
    """What sinks may need beside the rows: config, model, run header."""

    config: Config
    model: Any
    n_rows: int
    fs_hz: float
    run_path: str
    masts: Masts | None
    #: ``(time_start_s, direction)`` of each segment of monotonic chainage (empty: one segment).
    segments: tuple[tuple[float, int], ...] = ()


@dataclass(frozen=True, eq=False)
class AnalysisResult:
    """One analysed run: events (ranked), statistics and the summary; with ``keep_rows`` also
    the per-row ``run`` and ``estimate`` (else ``None``)."""

    config: Config
    events: list[Event]
    sections: list[dict[str, Any]]
    spans: list[dict[str, Any]]
    summary: dict[str, Any]
    masts: Masts | None = None
    run: Run | None = None
    estimate: Estimate | None = None
    moving: np.ndarray | None = None

    def results_columns(self) -> dict[str, np.ndarray]:
        """The ``results.parquet`` columns of the whole run (needs ``keep_rows``)."""
        if self.run is None or self.estimate is None or self.moving is None:
            raise ValueError("this result was streamed without keeping its rows")
        return Block(0, self.run, self.estimate, self.moving).results_columns()

    def exit_code(self, fail_on: str) -> int:
        """1 when an event at or above ``fail_on`` (a severity, or ``never``) was found."""
        if fail_on == "never":
            return 0
        level = SEVERITIES.index(fail_on)
        return int(any(SEVERITIES.index(ev.severity) >= level for ev in self.events))


@dataclass(frozen=True)
class Source:
    """Where the rows came from: the file, its SHA-256 and ``ocsw.*`` metadata (without the
    prefix), and its header (rows, extent, sampling rate)."""

    path: str
    sha256: str
    metadata: dict[str, str]
    header: RunHeader
