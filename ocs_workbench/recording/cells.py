"""The series cells of the recording: rows grouped into cells along chainage (or time), and their
min/max envelopes and means, streamed across blocks (pure numpy)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["SERIES_FIELDS", "CellStream", "cell_starts", "envelope_cells", "smooth_cells"]


def cell_starts(time_s: np.ndarray, chainage_m: np.ndarray, step_m: float, max_dt_s: float) -> np.ndarray:
    """First row of each cell: where the chainage crosses a multiple of ``step_m`` or the time a
    multiple of ``max_dt_s``.

    The grid is absolute, so this works for increasing and decreasing chainage, for standstill, and
    across blocks.
    """
    n = len(time_s)
    if n == 0:
        return np.zeros(0, np.int64)
    kc = np.floor(chainage_m / step_m)
    kt = np.floor(time_s / max_dt_s)
    new = np.empty(n, bool)
    new[0] = True
    new[1:] = (kc[1:] != kc[:-1]) | (kt[1:] != kt[:-1])
    return np.flatnonzero(new)


def _mean_cells(x: np.ndarray, ok: np.ndarray, starts: np.ndarray) -> np.ndarray:
    ok = ok & np.isfinite(x)
    total = np.add.reduceat(np.where(ok, x, 0.0), starts)
    count = np.add.reduceat(ok.astype(np.int64), starts)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def envelope_cells(rows: dict[str, np.ndarray], starts: np.ndarray) -> dict[str, np.ndarray]:
    """Per cell: ``force_N`` (m, 3) = wide-band min, wide-band max, 0–20 Hz mean (N); ``accel_m_s2``
    (m,) = max of the largest strip acceleration (m/s²). Invalid rows do not count."""
    valid = rows["valid"]
    wide = np.where(valid, rows["contact_force_N"], np.nan)
    force = np.column_stack(
        [
            np.fmin.reduceat(wide, starts),
            np.fmax.reduceat(wide, starts),
            _mean_cells(rows["contact_force_stats_N"], valid, starts),
        ]
    )
    accel = np.fmax.reduceat(np.where(valid, rows["accel_max_m_s2"], np.nan), starts)
    return {"force_N": force, "accel_m_s2": accel}


def smooth_cells(rows: dict[str, np.ndarray], starts: np.ndarray) -> dict[str, np.ndarray]:
    """Per cell: means of ``stagger_m``, ``height_m`` (valid rows) and ``speed_kmh`` (all rows)."""
    valid = rows["valid"]
    return {
        "stagger_m": _mean_cells(rows["contact_position_m"], valid, starts),
        "height_m": _mean_cells(rows["wire_height_m"], valid, starts),
        "speed_kmh": _mean_cells(rows["speed_kmh"], np.ones_like(valid), starts),
    }


#: Fields of a block the series need (kept between blocks while a cell is open).
SERIES_FIELDS = (
    "time_s", "chainage_m", "speed_kmh", "contact_force_N", "contact_force_stats_N", "contact_position_m",
    "wire_height_m", "accel_max_m_s2", "valid",
)  # fmt: skip


class CellStream:
    """Cells over consecutive blocks: the last, possibly unfinished cell of a block is held back and
    continued by the next block.

    Parameters
    ----------
    step_m, max_dt_s : float
        Cell grid (see :func:`cell_starts`).
    emit : callable(rows, starts)
        Called with the rows of the closed cells (dict of arrays) and the cells' first rows.
    """

    def __init__(self, step_m: float, max_dt_s: float, emit: Callable[[dict, np.ndarray], None]) -> None:
        self.step_m, self.max_dt_s, self.emit = step_m, max_dt_s, emit
        self.pending: dict[str, np.ndarray] | None = None

    def push(self, rows: dict[str, np.ndarray] | None, *, final: bool = False) -> None:
        """Add rows (None: none); with ``final`` the held-back cell is closed too.

        The held-back cell is joined with the new rows of its cell only (a few rows, not the whole
        block) and emitted on its own; the cells the same as over the rows joined (tested).
        """
        if self.pending is not None and rows is not None and len(rows["time_s"]):
            rows = self._continue(rows, final)
            if rows is None:
                return
        elif self.pending is not None:
            rows = self.pending
        self.pending = None
        if rows is None or len(rows["time_s"]) == 0:
            return
        starts = cell_starts(rows["time_s"], rows["chainage_m"], self.step_m, self.max_dt_s)
        if not final:
            cut = int(starts[-1])
            self.pending = {k: v[cut:] for k, v in rows.items()}
            rows, starts = {k: v[:cut] for k, v in rows.items()}, starts[:-1]
        if len(starts):
            self.emit(rows, starts)

    def _continue(self, rows: dict[str, np.ndarray], final: bool) -> dict[str, np.ndarray] | None:
        """Close the held-back cell with the new rows that continue it; the rows after it (None:
        all of them continue it, still held back)."""
        pending = self.pending
        assert pending is not None
        t, c = rows["time_s"], rows["chainage_m"]
        same = len(cell_starts(np.r_[pending["time_s"][-1], t[:1]], np.r_[pending["chainage_m"][-1], c[:1]],
                               self.step_m, self.max_dt_s)) == 1  # fmt: skip
        end = 0
        if same:
            starts = cell_starts(t, c, self.step_m, self.max_dt_s)
            end = int(starts[1]) if len(starts) > 1 else len(t)
        head = {k: np.concatenate([pending[k], v[:end]]) for k, v in rows.items()}
        if end == len(t) and not final:
            self.pending = head
            return None
        self.pending = None
        self.emit(head, np.zeros(1, np.int64))
        return {k: v[end:] for k, v in rows.items()}
