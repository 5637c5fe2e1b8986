"""Full rate around alarms, for a streamed analysis (pure numpy).

Alarms are final only when the run is complete, so while the blocks pass, the rows around every
*candidate* peak (the peak of a raw alarm run of the block: in a streamed analysis those the
pipeline's detection found, ``Block.alarm_peaks``, of which every final alarm's peak is one;
else the block's own detector, :func:`~ocs_workbench.detect.events.detect_alarms_block`, run
again) are kept in a :class:`WindowBuffer`. When the ranked events arrive, the windows of the
alarms are taken from it within a row budget.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from ..config import Config
from ..detect.events import Event, alarm_peaks, detect_alarms_block
from ..detect.kinds import ALARM_KINDS
from .data import BLOCK_FIELDS, RecordingBlock

__all__ = ["SERIES_WINDOW_FIELDS", "SHAPE_WINDOW_FIELDS", "WindowBuffer", "WindowRows", "candidate_peaks"]


def candidate_peaks(block: RecordingBlock, cfg: Config) -> list[tuple[float, float]]:
    """Rows that may become an alarm's peak: the peaks of this block's alarm runs, as
    :func:`~ocs_workbench.detect.events.detect_alarms_block` finds them (the same detector).

    Returns
    -------
    list of (time_s, ratio)
        Peak time (s) and how far past the threshold (≥ 1; contact loss: 2), in time order.
    """
    raw = detect_alarms_block(
        cfg, row_offset=0, chainage_m=block.chainage_m, time_s=block.time_s, valid=block.valid,
        contact_force_N=block.contact_force_N, force_raw_N=block.force_raw_N,
        contact_position_m=block.contact_position_m, wire_height_m=block.wire_height_m,
        accel_max_m_s2=block.accel_max_m_s2, contact_position_2_m=block.contact_position_2_m,
    )  # fmt: skip
    return alarm_peaks(raw)


#: What each buffer keeps of a row: the series windows only the wide-band force and the
#: acceleration, the strip windows what :func:`~.data.strip_frames` draws from.
SERIES_WINDOW_FIELDS = ("time_s", "chainage_m", "contact_force_N", "accel_max_m_s2", "valid")
SHAPE_WINDOW_FIELDS = (
    "time_s", "chainage_m", "contact_force_N", "valid", "force_raw_N", "position_raw_m", "frame_line_m",
    "laser_height_m", "dynamic_modal", "contact_position_m", "contact_force_2_N", "contact_position_2_m",
)  # fmt: skip


class WindowRows:
    """Rows picked from the blocks, in time order: the fields a :class:`WindowBuffer` keeps, as
    attributes named as in :class:`~.data.RecordingBlock` (which it stands in for)."""

    def __init__(self, columns: dict[str, np.ndarray]) -> None:
        self.columns = columns
        for name, values in columns.items():
            setattr(self, name, values)

    @property
    def n(self) -> int:
        """Number of rows."""
        return len(self.columns["time_s"])


class Part:
    """Consecutive rows of one window: in memory (``columns``) or at ``offset`` of the spill file."""

    __slots__ = ("columns", "n", "offset")

    def __init__(self, n: int, offset: int = -1, columns: dict[str, np.ndarray] | None = None) -> None:
        self.n, self.offset, self.columns = n, offset, columns


class PartStore:
    """Where the rows of a :class:`WindowBuffer` wait: in memory, or, with ``directory``, in an
    unnamed temporary file there (removed when closed, or by the system if the process dies), so
    that memory holds only the parts' places. A part is its fields one after the other."""

    #: The file is compacted (live parts copied to a new one) when it exceeds twice the live
    #: bytes and at least this.
    COMPACT_MIN_BYTES = 64 << 20

    def __init__(self, directory: Path | None) -> None:
        self.directory = directory
        self.size = 0
        self._file: BinaryIO | None = None
        self._layout: list[tuple[str, np.dtype, tuple[int, ...], int]] = []  # name, dtype, row shape, row bytes
        self.row_bytes = 0

    def put(self, columns: dict[str, np.ndarray]) -> Part:
        """Keep rows (views are fine: they are copied or written here)."""
        n = len(columns["time_s"])
        if not self._layout:
            self._layout = [(k, v.dtype, v.shape[1:], v.dtype.itemsize * math.prod(v.shape[1:]))
                            for k, v in columns.items()]  # fmt: skip
            self.row_bytes = sum(lay[3] for lay in self._layout)
        if self.directory is None:
            return Part(n, columns={k: np.array(v) for k, v in columns.items()})
        if self._file is None:
            self._file = tempfile.TemporaryFile(prefix=".ocsw-windows-", dir=self.directory)
        part = Part(n, offset=self.size)
        self._file.seek(self.size)
        for name, dtype, _, _ in self._layout:
            self._file.write(np.ascontiguousarray(columns[name], dtype).data)
        self.size += n * self.row_bytes
        return part

    def get(self, part: Part, names: Sequence[str] | None = None) -> dict[str, np.ndarray]:
        """Fields ``names`` (default: all) of a part."""
        if part.columns is not None:
            return part.columns if names is None else {k: part.columns[k] for k in names}
        assert self._file is not None
        out, pos = {}, part.offset
        for name, dtype, shape, row_bytes in self._layout:
            if names is None or name in names:
                self._file.seek(pos)
                raw = self._file.read(part.n * row_bytes)
                out[name] = np.frombuffer(raw, dtype).reshape(part.n, *shape)
            pos += part.n * row_bytes
        return out

    def compact(self, live: Sequence[Part]) -> None:
        """Copy the ``live`` parts to a new file when the dropped ones take most of this one."""
        live_bytes = sum(p.n for p in live) * self.row_bytes
        if self._file is None or self.size <= max(2 * live_bytes, self.COMPACT_MIN_BYTES):
            return
        old, self._file, self.size = self._file, None, 0
        self._file = tempfile.TemporaryFile(prefix=".ocsw-windows-", dir=self.directory)
        for p in live:
            old.seek(p.offset)
            raw = old.read(p.n * self.row_bytes)
            p.offset = self.size
            self._file.write(raw)
            self.size += len(raw)
        old.close()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
        self.size = 0


class WindowBuffer:
    """The rows within ``half_width_s`` of candidate peaks, kept across blocks (copies of ``fields``).

    A window that starts before its block is completed from the previous block's tail, one that
    ends after it from the following blocks. At most ``max_rows`` rows are held: beyond that the
    windows of the smallest exceedance are dropped. Only ``fields`` of the rows are kept (all of
    :class:`~.data.RecordingBlock` by default). With ``spill_dir`` the rows wait in an
    unnamed temporary file in that directory instead of memory (the budgets grow with the run's
    length up to their cap, and so would the memory); call :meth:`close` when done.
    """

    def __init__(
        self, half_width_s: float, max_rows: int, fields: Sequence[str] | None = None, spill_dir: Path | None = None
    ) -> None:
        self.half_width_s = half_width_s
        self.max_rows = max_rows
        self.fields = tuple(fields) if fields is not None else BLOCK_FIELDS
        if "time_s" not in self.fields:
            raise ValueError("WindowBuffer fields must include time_s")
        #: [t_peak, t_from, t_to, ratio, parts]
        self.windows: list[list[Any]] = []
        self._tail: dict[str, np.ndarray] | None = None
        self._store = PartStore(spill_dir)

    @property
    def n_rows(self) -> int:
        """Rows held."""
        return sum(p.n for w in self.windows for p in w[4])

    @property
    def nbytes(self) -> int:
        """Bytes of the rows held (in memory or in the spill file)."""
        return self.n_rows * self._store.row_bytes

    @property
    def memory_bytes(self) -> int:
        """Bytes of the rows held in memory."""
        return sum(v.nbytes for w in self.windows for p in w[4] if p.columns for v in p.columns.values())

    def close(self) -> None:
        """Drop every row (and the spill file)."""
        self.windows = []
        self._tail = None
        self._store.close()

    def _keep(self, src: Any, a: int, b: int) -> Part:
        return self._store.put({name: getattr(src, name)[a:b] for name in self.fields})

    def push(self, block: RecordingBlock, peaks: Sequence[tuple[float, float]]) -> None:
        """Take this block's rows of open windows and open the windows of its candidate ``peaks``."""
        if block.n == 0:
            return
        t, hw = block.time_s, self.half_width_s
        for w in self.windows:
            if w[2] >= t[0]:
                a = int(np.searchsorted(t, w[1], side="left"))
                b = int(np.searchsorted(t, w[2], side="right"))
                if b > a:
                    w[4].append(self._keep(block, a, b))
        known = {round(w[0], 9) for w in self.windows}
        tail = WindowRows(self._tail) if self._tail is not None else None
        for tp, ratio in peaks:
            if round(tp, 9) in known:
                continue
            w = [tp, tp - hw, tp + hw, ratio, []]
            for src in (tail, block):
                if src is not None and src.n:
                    a = int(np.searchsorted(src.time_s, w[1], side="left"))
                    b = int(np.searchsorted(src.time_s, w[2], side="right"))
                    if b > a:
                        w[4].append(self._keep(src, a, b))
            self.windows.append(w)
        if self.n_rows > self.max_rows:
            self.windows.sort(key=lambda w: -w[3])
            while len(self.windows) > 1 and self.n_rows > self.max_rows:
                self.windows.pop()
            self.windows.sort(key=lambda w: w[0])
            self._store.compact([p for w in self.windows for p in w[4]])
        a = int(np.searchsorted(t, t[-1] - hw))
        self._tail = {name: np.array(getattr(block, name)[a:]) for name in self.fields}

    def select(self, events: Sequence[Event], half_width_s: float, max_rows: int) -> WindowRows | None:
        """The held rows within ``half_width_s`` of each alarm's peak, alarms taken in the order
        given (ranked: most severe first) while the total stays within ``max_rows``.

        Returns the rows in time order (each once), or None when there are none. Only the times
        of the held rows are joined; the picked rows are gathered part by part (so the memory
        this takes is that of the rows returned, not of all rows held).
        """
        parts: list[Part] = [p for w in self.windows for p in w[4]]
        if not parts:
            return None
        times = np.concatenate([self._store.get(p, ("time_s",))["time_s"] for p in parts])
        order = np.argsort(times, kind="stable")
        t = times[order]
        first = np.concatenate([[True], t[1:] != t[:-1]])
        order, t = order[first], t[first]
        mask = np.zeros(len(t), bool)
        used = 0
        for ev in events:
            if ev.kind not in ALARM_KINDS or not np.isfinite(ev.time_peak_s):
                continue
            a = int(np.searchsorted(t, ev.time_peak_s - half_width_s, side="left"))
            b = int(np.searchsorted(t, ev.time_peak_s + half_width_s, side="right"))
            new = b - a - int(np.count_nonzero(mask[a:b]))
            if new == 0 or used + new > max_rows:
                continue
            mask[a:b] = True
            used += new
        if not used:
            return None
        return WindowRows(self._gather(parts, order[mask]))

    def _gather(self, parts: Sequence[Part], index: np.ndarray) -> dict[str, np.ndarray]:
        """Rows ``index`` of the parts laid end to end, read part by part."""
        starts = np.cumsum([0] + [p.n for p in parts])
        which = np.searchsorted(starts, index, side="right") - 1
        local = index - starts[which]
        by_part = np.argsort(which, kind="stable")
        bounds = np.searchsorted(which[by_part], np.arange(len(parts) + 1))
        out: dict[str, np.ndarray] = {}
        for i in np.flatnonzero(np.diff(bounds)):
            pos = by_part[bounds[i] : bounds[i + 1]]
            for name, values in self._store.get(parts[i]).items():
                if name not in out:
                    out[name] = np.empty((len(index), *values.shape[1:]), values.dtype)
                out[name][pos] = values[local[pos]]
        return out
