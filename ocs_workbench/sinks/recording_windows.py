"""Full rate around alarms, for a streamed analysis (pure numpy).

Alarms are final only when the run is complete, so while the blocks pass, the rows around every
*candidate* peak (a valid row past a ``[detection]`` threshold, the extreme of its run: the row
:mod:`~ocs_workbench.detect.events` names as the peak) are kept in a :class:`WindowBuffer`. When the
ranked events arrive, the windows of the alarms are taken from it within a row budget.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..config import Config
from ..detect.events import ALARM_KINDS, Event
from .recording_data import RecordingBlock

__all__ = ["WindowBuffer", "candidate_peaks"]


def candidate_peaks(block: RecordingBlock, cfg: Config) -> list[tuple[float, float]]:
    """Rows that may become an alarm's peak: for every run of consecutive valid rows past a
    ``[detection]`` threshold, its extreme (the row :mod:`~ocs_workbench.detect.events` would
    name as the peak).

    Returns
    -------
    list of (time_s, ratio)
        Peak time (s) and how far past the threshold (≥ 1; contact loss: 2), in time order.
    """
    det = cfg.detection
    ok = block.valid
    accel, force, stagger = block.accel_max_m_s2, block.contact_force_N, np.abs(block.contact_position_m)
    height, raw = block.wire_height_m, block.force_raw_N
    with np.errstate(invalid="ignore", divide="ignore"):
        # (key whose max is the peak, rows past the threshold, exceedance ratio of the key)
        tests = [
            (accel, accel > det.hard_spot_accel_m_s2, lambda v: v / det.hard_spot_accel_m_s2),
            (force, force > det.force_high_N, lambda v: v / det.force_high_N),
            (stagger, stagger > det.stagger_max_m, lambda v: v / det.stagger_max_m),
            (height, height > det.height_max_m, lambda v: v / det.height_max_m),
            (-height, height < det.height_min_m, lambda v: det.height_min_m / max(-v, 1e-9)),
            (-raw, raw <= det.contact_loss_force_N, lambda v: 2.0),
        ]
    out = []
    for key, hit, ratio in tests:
        mask = np.concatenate([[False], ok & hit, [False]])
        edges = np.flatnonzero(np.diff(mask.astype(np.int8)))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            i = a + int(np.argmax(key[a:b]))
            out.append((float(block.time_s[i]), float(ratio(key[i]))))
    return sorted(out)


class WindowBuffer:
    """The rows within ``half_width_s`` of candidate peaks, kept across blocks (copies).

    A window that starts before its block is completed from the previous block's tail, one that
    ends after it from the following blocks. At most ``max_rows`` rows are held: beyond that the
    windows of the smallest exceedance are dropped.
    """

    def __init__(self, half_width_s: float, max_rows: int) -> None:
        self.half_width_s = half_width_s
        self.max_rows = max_rows
        #: [t_peak, t_from, t_to, ratio, parts]
        self.windows: list[list[Any]] = []
        self._tail: RecordingBlock | None = None

    @property
    def n_rows(self) -> int:
        """Rows held."""
        return sum(p.n for w in self.windows for p in w[4])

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
                    w[4].append(block.take(slice(a, b), copy=True))
        known = {round(w[0], 9) for w in self.windows}
        for tp, ratio in peaks:
            if round(tp, 9) in known:
                continue
            w = [tp, tp - hw, tp + hw, ratio, []]
            for src in (self._tail, block):
                if src is not None and src.n:
                    a = int(np.searchsorted(src.time_s, w[1], side="left"))
                    b = int(np.searchsorted(src.time_s, w[2], side="right"))
                    if b > a:
                        w[4].append(src.take(slice(a, b), copy=True))
            self.windows.append(w)
        if self.n_rows > self.max_rows:
            self.windows.sort(key=lambda w: -w[3])
            while len(self.windows) > 1 and self.n_rows > self.max_rows:
                self.windows.pop()
            self.windows.sort(key=lambda w: w[0])
        self._tail = block.take(slice(int(np.searchsorted(t, t[-1] - hw)), block.n), copy=True)

    def select(self, events: Sequence[Event], half_width_s: float, max_rows: int) -> RecordingBlock | None:
        """The held rows within ``half_width_s`` of each alarm's peak, alarms taken in the order
        given (ranked: most severe first) while the total stays within ``max_rows``.

        Returns the rows in time order (each once), or None when there are none.
        """
        parts = [p for w in self.windows for p in w[4]]
        if not parts:
            return None
        rows = RecordingBlock.concat(parts)
        order = np.argsort(rows.time_s, kind="stable")
        t = rows.time_s[order]
        first = np.concatenate([[True], t[1:] != t[:-1]])
        rows = rows.take(order[first])
        t = rows.time_s
        mask = np.zeros(rows.n, bool)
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
        return rows.take(mask) if used else None
