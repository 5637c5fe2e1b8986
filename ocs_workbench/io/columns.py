"""From Parquet batches to :class:`~ocs_workbench.io.run.Run` arrays: which columns are read,
where each goes, and the batches regrouped into blocks (used by :mod:`ocs_workbench.io.reader`).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..config import Config
from ..errors import InputDataError
from .run import MAX_RANGE_MM, REQUIRED_COLUMNS, Run
from .schema import short_message
from .validate import rate_by_segment, run_quality

__all__ = ["Batch", "ColumnPlan", "iter_batches", "rechunk"]

#: One piece of a run as read: ``({column: Array}, rows)``.
Batch = tuple[dict[str, pa.Array], int]


class ColumnPlan:
    """Which columns to read, where each one goes, and how the buffers become a :class:`Run`.

    Laser readings are written straight into the ``(n, n_lasers)`` arrays of the run, cleaned
    and converted to metres on the way (:func:`~ocs_workbench.kernels.readings.clean_ranges_into`),
    so a run costs one float64 copy of its data (and one of a batch's lasers while it is copied).
    """

    def __init__(self, config: Config, schema: pa.Schema, columns_extra: Sequence[str]) -> None:
        self.lasers = config.sensors.laser
        self.frames = config.sensors.frame_laser
        self.has_speed = "speed_kmh" in schema.names
        self.scalars = [*REQUIRED_COLUMNS, *(["speed_kmh"] if self.has_speed else [])]
        # column -> (buffer key, column index in a 2-D buffer or None)
        self.slots: dict[str, tuple[str, int | None]] = {c: (c, None) for c in self.scalars}
        self.slots.update({las.column: ("laser", j) for j, las in enumerate(self.lasers)})
        self.slots.update({las.column: ("frame", j) for j, las in enumerate(self.frames)})
        self.groups = {"laser": self.lasers, "frame": self.frames}
        self.offsets_mm = {
            key: np.array([las.offset_mm for las in g], dtype=np.float64) for key, g in self.groups.items()
        }
        self.extra = list(dict.fromkeys(columns_extra))
        self.columns = list(dict.fromkeys([*self.slots, *self.extra]))

    def allocate(self, n: int) -> dict[str, Any]:
        """Empty buffers for ``n`` rows."""
        buf: dict[str, Any] = {c: np.empty(n, dtype=np.float64) for c in self.scalars}
        buf["laser"] = np.empty((n, len(self.lasers)), dtype=np.float64)
        buf["frame"] = np.empty((n, len(self.frames)), dtype=np.float64)
        # per laser, as the pieces are filled: non-finite, NaN (of those), implausible readings
        buf["counts"] = {key: np.zeros((len(g), 3), dtype=np.int64) for key, g in self.groups.items()}
        buf["extra"] = {c: [] for c in self.extra}
        return buf

    def fill(self, buf: dict[str, Any], arrays: dict[str, pa.Array], row: int) -> None:
        """Copy one batch into the buffers from ``row`` on: the lasers' readings cleaned, offset
        and converted to m on the way (one compiled pass per group of lasers; nulls are NaN)."""
        from ..kernels.readings import clean_ranges_into  # here: numba only where runs are read

        for col in self.scalars:
            values = arrays[col].to_numpy(zero_copy_only=False)  # nulls become NaN
            buf[col][row : row + len(values)] = values
        for key, group in self.groups.items():
            if group:
                cols = [arrays[las.column].to_numpy(zero_copy_only=False) for las in group]
                src = np.stack(cols, dtype=np.float64, casting="unsafe")  # as assigning into float64
                clean_ranges_into(src, buf[key], row, self.offsets_mm[key], MAX_RANGE_MM, buf["counts"][key])
        for col in self.extra:
            if col in arrays:
                buf["extra"][col].append(arrays[col])

    def build(
        self,
        buf: dict[str, Any],
        offset: int,
        where: str,
        digest: str,
        metadata: dict[str, str],
        prev_t: float | None = None,
        segment: np.ndarray | None = None,
    ) -> Run:
        """The filled buffers as a :class:`Run` of file rows ``offset ..`` (lasers cleaned of ±inf
        and implausible readings, offset and converted to m by :meth:`fill`): speed derived when
        absent, quality."""
        t, c = buf["time_s"], buf["chainage_m"]
        n = t.shape[0]
        nonfinite = {col: int(n - np.count_nonzero(np.isfinite(buf[col]))) for col in self.scalars}
        nan_count: dict[str, int] = {}
        implausible: dict[str, int] = {}
        for key, group in self.groups.items():  # counted while the pieces were filled
            for las, (bad, nan, absurd) in zip(group, buf["counts"][key].tolist(), strict=True):
                nonfinite[las.column] = bad
                nan_count[las.column] = nan
                implausible[las.column] = absurd
        rate = rate_by_segment(t, c, segment)
        speed = buf["speed_kmh"] if self.has_speed else rate
        quality = run_quality(t, speed, rate, offset, prev_t, nan_count, nonfinite, implausible)
        extra = {}
        for col, chunks in buf["extra"].items():
            extra[col] = pa.concat_arrays(chunks).to_numpy(zero_copy_only=False) if chunks else np.empty(0)
        return Run(
            time_s=t,
            chainage_m=c,
            speed_kmh=speed,
            speed_derived=not self.has_speed,
            laser_range_m=buf["laser"],
            frame_range_m=buf["frame"],
            laser_x_m=tuple(las.x_m for las in self.lasers),
            frame_x_m=tuple(las.x_m for las in self.frames),
            metadata=dict(metadata),
            path=where,
            sha256=digest,
            quality=quality,
            row_offset=offset,
            laser_columns=tuple(las.column for las in self.lasers),
            frame_columns=tuple(las.column for las in self.frames),
            extra=extra,
            segment=segment,
        )


def iter_batches(where: str, pf: pq.ParquetFile, columns: list[str], batch_rows: int) -> Iterator[Batch]:
    """Yield ``({column: Array}, rows)`` per batch, mapping decode failures to InputDataError."""
    it = pf.iter_batches(batch_size=batch_rows, columns=columns, use_threads=True)
    while True:
        try:
            batch = next(it)
        except StopIteration:
            return
        except (pa.ArrowException, OSError, ValueError) as exc:
            raise InputDataError(f"{where}: not a readable Parquet file ({short_message(exc)})") from None
        yield {c: batch.column(c) for c in columns}, batch.num_rows


def rechunk(batches: Iterable[Batch], block_rows: int) -> Iterator[tuple[list[Batch], int]]:
    """Regroup batches into blocks of exactly ``block_rows`` rows (the last may be shorter).

    Yields ``(pieces, rows)``: the block's consecutive pieces ``({column: Array}, rows)``
    (slices of the batches, zero-copy), to be copied once into the block's buffers.
    """
    pending: list[Batch] = []
    have = 0
    for arrays, rows in batches:
        offset = 0
        while rows - offset > 0:
            take = min(block_rows - have, rows - offset)
            pending.append(({c: a.slice(offset, take) for c, a in arrays.items()}, take))
            have += take
            offset += take
            if have == block_rows:
                yield pending, have
                pending, have = [], 0
    if have:
        yield pending, have
