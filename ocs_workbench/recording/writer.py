"""The Rerun recording ``<stem>.rrd`` (``docs/data-format.md``).

Only :mod:`ocs_workbench.recording` imports rerun; :mod:`.data`, :mod:`.cells` and :mod:`.windows`
decide, in numpy, what is sent at which rate.
Everything goes through an explicit :class:`rerun.RecordingStream` in strict mode, as whole
columns (``send_columns``, one chunk per call), on two timelines: ``time`` (duration, integer ns
since run start) and ``chainage`` (sequence, integer mm).

The entities, their archetypes and rates are the table :data:`~.entities.ENTITIES`.

The strip view is in the head frame's reference: heights relative to the frame's centre b0,
multiplied by ``deflection_scale`` and drawn screen-down (2D views have y down); x is true scale.
The plan view draws ``direction × stagger × plan_scale`` against chainage (m), screen-down being
the right of increasing chainage. A blueprint laying out the views is written into the file; the
run's metadata, the config, the recording's settings and the run's provenance are recording
properties (``run``, ``config``, ``recording``, ``provenance``).

Rerun sorts the rows of each chunk by its alphabetically first timeline, ``chainage``. On a run
with decreasing chainage every chunk is therefore stored reverse-sorted in ``time`` (rows and
their time stamps stay paired); the scalar chunks are then kept within the viewer's compaction
limit for unsorted chunks (1024 rows) so that queries on ``time`` stay cheap.

Memory barely grows with the run's length. Rerun keeps, until the file is closed, one row per
chunk for the file's footer (its manifest: a column per component of the whole recording, several
kB a row here), so the scalar series (cells, limits, speed, vehicle) are queued across blocks and
sent in whole chunks of ``scalar_chunk_rows`` rather than as a few small chunks per block, and
``strip/contact`` goes one chunk per block; only ``strip/head`` stays at ``strip_chunk_rows``
(what is left: ~20 MB per hour of run at 100 frames/s). The rows kept for the full-rate windows
wait in an unnamed temporary file beside the target, not in memory.

The file is written to a temporary name beside the target and renamed when complete.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from ..config import Config
from ..detect.events import Event
from ..detect.kinds import ALARM_KINDS
from ..io.atomic import AtomicFile
from ..io.masts import Masts
from ..model.response import build_model
from ..rows import segment_pieces, time_gaps
from . import columns as col
from .cells import SERIES_FIELDS, CellStream, envelope_cells, smooth_cells
from .data import (
    LEVELS,
    MARKER_PLOT,
    RecordingBlock,
    RecordingHeader,
    RecordingOptions,
    chainage_timeline,
    event_text,
    flatten,
    marker_value,
    strip_frames,
)
from .layout import blueprint, plan_view, static_styles
from .properties import send_properties
from .windows import SERIES_WINDOW_FIELDS, SHAPE_WINDOW_FIELDS, WindowBuffer, candidate_peaks

__all__ = ["APP_ID", "RecordingWriter"]

APP_ID = "ocs_workbench"
#: The viewer compacts chunks that are unsorted on a timeline up to this many rows.
UNSORTED_CHUNK_ROWS = 1024
#: The strip frames of the alarm windows are drawn this many at a time (rounded to whole chunks).
STRIP_SLICE_ROWS = 8192


class RecordingWriter:
    """Writes one recording block by block (a streaming analysis can feed it as it goes).

    Use :meth:`open`, then :meth:`add_block` for consecutive row blocks, then :meth:`add_events`
    with the run's ranked events (this also sends the full-rate windows around the alarms, from the
    rows kept while the blocks passed), optionally :meth:`add_provenance`, then :meth:`close`. As a
    context manager it closes on success and aborts on an exception (no file is left under the
    final name). The plan view's stagger line and alarms are static and written at :meth:`close`.
    """

    def __init__(
        self, path: Path, cfg: Config, header: RecordingHeader, opts: RecordingOptions, model: Any = None
    ) -> None:
        self.path = Path(path)
        self.cfg = cfg
        self.header = header
        self.opts = opts
        self.model = build_model(cfg) if model is None else model
        self.stats = {"rows": 0, "series_cells": 0, "strip_frames": 0, "full_rate_rows": 0, "events": 0, "bytes": 0}
        #: Rows per scalar chunk: within the viewer's limit for unsorted chunks on a decreasing run.
        self._scalar_chunk = (
            min(opts.scalar_chunk_rows, UNSORTED_CHUNK_ROWS) if header.any_decreasing else opts.scalar_chunk_rows
        )
        self._envelopes = CellStream(opts.series_step_m, opts.series_max_dt_s, self._emit_envelopes)
        self._smooth = CellStream(opts.smooth_step_m, opts.series_max_dt_s, self._emit_smooth)
        self._budgets = opts.full_rate_budgets(header.n_rows, header.fs_hz)
        #: Scalar rows waiting, per entity, until they fill a chunk (see :meth:`_queue`).
        self._queued: dict[str, col.Queued] = {}
        self._windows_sent = False
        self._last_tick: float | None = None
        self._last_vehicle_tick: float | None = None
        self._plan: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._alarms: list[Event] = []
        self._rec: rr.RecordingStream | None = None
        self._closed = False
        self._file = AtomicFile(self.path)
        self._tmp = self._file.tmp
        # The rows around candidate alarms wait on disk beside the file, not in memory (their
        # budgets grow with the run's length up to their cap).
        spill = self._tmp.parent
        self._series_rows = WindowBuffer(opts.alarm_window_s, 2 * self._budgets[0], SERIES_WINDOW_FIELDS, spill)
        self._shape_rows = WindowBuffer(opts.shape_window_s, 2 * self._budgets[1], SHAPE_WINDOW_FIELDS, spill)

    # ------------------------------------------------------------------ life cycle

    @classmethod
    def open(
        cls,
        path: str | Path,
        cfg: Config,
        header: RecordingHeader,
        *,
        masts: Masts | None = None,
        options: RecordingOptions | None = None,
        model: Any = None,
    ) -> RecordingWriter:
        """Start a recording at ``path`` (written to a temporary name until :meth:`close`).

        Sends the blueprint, the recording properties, the static styles and the masts. ``model``
        is the strip model (built from ``cfg`` when not given).
        """
        self = cls(Path(path), cfg, header, options or RecordingOptions(), model)
        try:
            with col.strict():
                self._rec = rr.RecordingStream(APP_ID, send_properties=True)
                self._start(masts)
        except BaseException:
            self.abort()
            raise
        return self

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def close(self) -> Path:
        """Flush the open series cell and the plan view, finish the file and rename it into place."""
        if self._rec is None:
            raise RuntimeError("recording is not open")
        try:
            with col.strict():
                self._envelopes.push(None, final=True)
                self._smooth.push(None, final=True)
                for entity in list(self._queued):
                    self._drain(entity, final=True)
                self._send_plan()
                self._rec.flush()
                self._rec.disconnect()
            self._rec = None
        except BaseException:
            self.abort()
            raise
        self._drop_windows()
        self.stats["bytes"] = self._tmp.stat().st_size
        self._closed = True
        self._file.commit()
        return self.path

    def abort(self) -> None:
        """Stop writing and remove the temporary file; the final name is left untouched.

        Does nothing after a successful :meth:`close`.
        """
        if self._closed:
            return
        self._closed = True
        if self._rec is not None:
            with contextlib.suppress(Exception):
                self._rec.disconnect()
            self._rec = None
        with contextlib.suppress(Exception):
            self._drop_windows()
        self._file.discard()

    def _drop_windows(self) -> None:
        """Close the window buffers (and their spill files)."""
        self._series_rows.close()
        self._shape_rows.close()

    # ------------------------------------------------------------------ start

    def _start(self, masts: Masts | None) -> None:
        rec = self._rec
        assert rec is not None
        rec.save(self._tmp, default_blueprint=blueprint(self.header, self.cfg, self.opts))
        send_properties(rec, self.header, self.cfg, self.opts)
        for path, archetype in static_styles(self.cfg, masts, self.opts):
            self._log_static(path, archetype)

    def _log_static(self, path: str, archetype: Any) -> None:
        assert self._rec is not None
        self._rec.log(path, archetype, static=True, strict=True)

    # ------------------------------------------------------------------ blocks

    def _send(self, entity: str, t: np.ndarray, c: np.ndarray, columns: Callable[[int, int], Any], chunk: int) -> None:
        """``send_columns`` in chunks of at most ``chunk`` rows (one chunk per call), each segment's
        rows on its own chainage timeline (a chunk never spans two segments)."""
        assert self._rec is not None
        pieces = [slice(0, len(t))] if len(self.header.segments) < 2 else segment_pieces(self.header.segment_of_time(t))
        for p in pieces:
            timeline = chainage_timeline(int(self.header.segment_of_time(t[p.start : p.start + 1])[0]))
            for s in range(p.start, p.stop, chunk):
                e = min(p.stop, s + chunk)
                self._rec.send_columns(entity, indexes=col.indexes(t[s:e], c[s:e], timeline), columns=columns(s, e),
                                       strict=True)  # fmt: skip

    def _queue(
        self, entity: str, t: np.ndarray, c: np.ndarray, values: np.ndarray, make: Callable[[np.ndarray], Any]
    ) -> None:
        """Rows of ``values`` (columns built by ``make``) for ``entity``, sent once they fill a chunk.

        The cells and limits of one block are far fewer rows than a chunk holds; sent block by
        block they would make a few small chunks per block, and every chunk costs memory until
        the file is closed (rerun keeps a manifest row per chunk, one column per component of the
        recording, for the file's footer). Queued, an entity holds at most one chunk's rows.
        """
        q = self._queued.setdefault(entity, col.Queued(make))
        q.parts.append((t, c, values))
        q.n += len(t)
        if q.n >= self._scalar_chunk:
            self._drain(entity, final=False)

    def _drain(self, entity: str, *, final: bool) -> None:
        """Send the full chunks queued for ``entity`` (with ``final``, the rest too)."""
        q = self._queued[entity]
        if not q.parts:
            return
        t, c, v = (np.concatenate(x) for x in zip(*q.parts, strict=True))
        keep = 0 if final else len(t) % self._scalar_chunk
        cut = len(t) - keep
        if cut:
            self._send(entity, t[:cut], c[:cut], lambda s, e: q.make(v[s:e]), self._scalar_chunk)
        q.parts = [(t[cut:].copy(), c[cut:].copy(), v[cut:].copy())] if keep else []
        q.n = keep

    def add_block(self, block: RecordingBlock, peaks: Sequence[tuple[float, float]] | None = None) -> None:
        """Send one block of consecutive rows (blocks in time order, no gaps or overlaps).
        ``peaks``: (time_s, ratio) of the block's candidate alarm peaks, when the analysis found
        them already (its raw alarm runs); else the block's own detector is run again
        (:func:`~.windows.candidate_peaks`)."""
        if self._rec is None:
            raise RuntimeError("recording is closed")
        if block.n == 0:
            return
        with col.strict():
            self.stats["rows"] += block.n
            self._send_strip(block)
            peaks = candidate_peaks(block, self.cfg) if peaks is None else list(peaks)
            self._series_rows.push(block, peaks)
            self._shape_rows.push(block, peaks)
            rows = {name: getattr(block, name) for name in SERIES_FIELDS}
            self._envelopes.push(rows)
            self._smooth.push(rows)
            self._send_limits(block.time_s[[0, -1]], block.chainage_m[[0, -1]])

    def _send_strip(self, block: RecordingBlock, rows: np.ndarray | None = None) -> None:
        """Strip frames of ``rows`` of ``block``; by default one per 1/``shape_hz`` tick."""
        o = self.opts
        if rows is None:
            tick = np.floor(block.time_s * o.shape_hz)
            prev = np.concatenate([[np.nan if self._last_tick is None else self._last_tick], tick[:-1]])
            self._last_tick = float(tick[-1])
            rows = np.flatnonzero(tick != prev)
        if len(rows) == 0:
            return
        fr = strip_frames(block, rows, self.model, self.cfg, self.header.laser_x_m, o)
        self.stats["strip_frames"] += len(rows)

        t, c = block.time_s[rows], block.chainage_m[rows]
        self._send("strip/head", t, c, lambda s, e: col.head_columns(fr, s, e), o.strip_chunk_rows)
        self._send("strip/contact", t, c, lambda s, e: col.points(fr.contact, s, e), self._scalar_chunk)

    def _emit_envelopes(self, rows: dict[str, np.ndarray], starts: np.ndarray) -> None:
        cells = envelope_cells(rows, starts)
        t, c = rows["time_s"][starts], rows["chainage_m"][starts]
        self.stats["series_cells"] += len(starts)
        self._queue("series/force/contact", t, c, cells["force_N"], col.scalar_columns)
        self._queue("series/accel/max", t, c, cells["accel_m_s2"], col.scalar_columns)

    def _emit_smooth(self, rows: dict[str, np.ndarray], starts: np.ndarray) -> None:
        cells = smooth_cells(rows, starts)
        t, c = rows["time_s"][starts], rows["chainage_m"][starts]
        self._queue("series/stagger/position", t, c, cells["stagger_m"], col.scalar_columns)
        self._queue("series/height/wire", t, c, cells["height_m"], col.scalar_columns)
        self._plan.append((c, cells["stagger_m"] * self._direction(t), self.header.segment_of_time(t)))
        # Speed and the plan view's vehicle at vehicle_hz: the first cell of each tick.
        tick = np.floor(t * self.opts.vehicle_hz)
        prev = np.concatenate([[np.nan if self._last_vehicle_tick is None else self._last_vehicle_tick], tick[:-1]])
        self._last_vehicle_tick = float(tick[-1])
        sel = np.flatnonzero(tick != prev)
        if len(sel):
            lateral = np.nan_to_num(cells["stagger_m"][sel]) * self._direction(t[sel]) * self.opts.plan_scale
            xy = np.column_stack([c[sel], lateral]).astype(np.float32)
            self._queue("series/speed/speed", t[sel], c[sel], cells["speed_kmh"][sel], col.scalar_columns)
            self._queue("plan/vehicle", t[sel], c[sel], xy, col.point_columns)

    def _send_limits(self, t: np.ndarray, c: np.ndarray) -> None:
        det = self.cfg.detection
        limits = {
            "series/force/limits": [det.force_high_N, det.contact_loss_force_N],
            "series/accel/limits": [det.hard_spot_accel_m_s2],
            "series/stagger/limits": [-det.stagger_max_m, det.stagger_max_m],
            "series/height/limits": [det.height_min_m, det.height_max_m],
        }
        for path, values in limits.items():
            self._queue(path, t, c, np.tile(np.asarray(values, float), (len(t), 1)), col.scalar_columns)

    # ------------------------------------------------------------------ events and plan

    def add_events(self, events: Sequence[Event]) -> None:
        """Text-log rows for every event (``log/alarms``, ``log/quality``), series markers for the
        alarms and, the first time, the full-rate windows around the alarms.

        ``events`` in rank order (most severe first): the windows are chosen in that order within
        the full-rate budgets.
        """
        if self._rec is None:
            raise RuntimeError("recording is closed")
        if not self._windows_sent:
            self._windows_sent = True
            with col.strict():
                self._send_windows(events)
        events = sorted((ev for ev in events if math.isfinite(ev.time_peak_s)), key=lambda ev: ev.time_peak_s)
        if not events:
            return
        with col.strict():
            self.stats["events"] += len(events)
            for entity, group in (
                ("log/alarms", [ev for ev in events if ev.kind in ALARM_KINDS]),
                ("log/quality", [ev for ev in events if ev.kind not in ALARM_KINDS]),
            ):
                if group:
                    t = np.array([ev.time_peak_s for ev in group])
                    c = np.array([ev.chainage_peak_m for ev in group])
                    text = [event_text(ev) for ev in group]
                    level = [LEVELS.get(ev.severity, "INFO") for ev in group]

                    def logs(s: int, e: int, x: list[str] = text, lv: list[str] = level) -> Any:
                        return rr.TextLog.columns(text=x[s:e], level=lv[s:e])

                    self._send(entity, t, c, logs, self._scalar_chunk)
            alarms = [ev for ev in events if ev.kind in MARKER_PLOT]
            self._alarms.extend(alarms)
            for plot in sorted(set(MARKER_PLOT.values())):
                group = [ev for ev in alarms if MARKER_PLOT[ev.kind] == plot]
                if not group:
                    continue
                t = np.array([ev.time_peak_s for ev in group])
                c = np.array([ev.chainage_peak_m for ev in group])
                v = np.array([marker_value(ev, self.cfg) for ev in group])
                self._send(f"series/{plot}/alarms", t, c, lambda s, e, v=v: rr.Scalars.columns(scalars=v[s:e]),
                           self._scalar_chunk)  # fmt: skip

    def _send_windows(self, events: Sequence[Event]) -> None:
        """Full rate around the alarms: the wide-band force and acceleration as ``series/*/detail``
        (a NaN row closes each window so that windows are not joined), the strip as extra frames."""
        o = self.opts
        dt = 1.0 / self.header.fs_hz if self.header.fs_hz > 0 else 1e-3
        rows = self._series_rows.select(events, o.alarm_window_s, self._budgets[0])
        self._series_rows.close()
        if rows is not None:
            self.stats["full_rate_rows"] += rows.n
            t, c = rows.time_s, rows.chainage_m
            ends = np.append(time_gaps(t, dt), rows.n - 1)
            src = np.insert(np.arange(rows.n), ends + 1, ends)  # each window's last row again, as a break
            brk = np.zeros(len(src), bool)
            brk[ends + 1 + np.arange(len(ends))] = True
            tt = t[src] + np.where(brk, dt / 2, 0.0)
            for entity, values in (
                ("series/force/detail", rows.contact_force_N),
                ("series/accel/detail", rows.accel_max_m_s2),
            ):
                v = np.where(rows.valid & np.isfinite(values), values, np.nan)[src]
                v[brk] = np.nan
                self._send(entity, tt, c[src], col.scalars(v), self._scalar_chunk)
        frames = self._shape_rows.select(events, o.shape_window_s, self._budgets[1])
        self._shape_rows.close()
        if frames is not None:
            # In slices (whole strip chunks), so the drawing's temporaries stay small.
            step = o.strip_chunk_rows * max(1, STRIP_SLICE_ROWS // o.strip_chunk_rows)
            for s in range(0, frames.n, step):
                self._send_strip(frames, np.arange(s, min(s + step, frames.n)))

    def add_provenance(self, header: dict[str, Any]) -> None:
        """Recording property ``provenance``: the summary's run header (input, sha256, config path,
        software versions...)."""
        if self._rec is None:
            raise RuntimeError("recording is closed")
        keep = ("input", "input_sha256", "rows", "fs_hz", "duration_s", "config_path", "software", "masts")
        flat: dict[str, Any] = {}
        flatten("", {k: header[k] for k in keep if k in header}, flat)
        if flat:
            with col.strict():
                self._rec.send_property("provenance", rr.AnyValues(**flat))

    def _send_plan(self) -> None:
        """The static plan view (stagger line, track, alarms) from what the blocks and events gave."""
        c = np.concatenate([p[0] for p in self._plan]) if self._plan else np.zeros(0)
        y = np.concatenate([p[1] for p in self._plan]) if self._plan else np.zeros(0)
        if len(self.header.segments) > 1 and len(c):  # no line across a jump: a NaN between segments
            seg = np.concatenate([p[2] for p in self._plan])
            cuts = np.flatnonzero(np.diff(seg) != 0) + 1
            c, y = np.insert(c, cuts, c[cuts]), np.insert(y, cuts, np.nan)
        for path, archetype in plan_view(c, y, self._alarms, 1, self.opts):
            self._log_static(path, archetype)

    def _direction(self, time_s: np.ndarray) -> np.ndarray | int:
        """Chainage direction at ``time_s``: the run's, or each row's segment's."""
        if len(self.header.segments) < 2:
            return self.header.direction
        dirs = np.array([d for _, d in self.header.segments])
        return dirs[self.header.segment_of_time(time_s)]
