"""Rerun columns of the recording: the two timelines, strict mode, component batches and the
queue of scalar rows (used by :mod:`.writer`)."""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr

from .data import Ragged, StripFrames

__all__ = [
    "ListColumn", "Queued", "descriptors", "head_columns", "indexes", "mm", "ns", "point_columns", "points",
    "scalar_columns", "scalars", "strict", "strip_array", "vec2_array",
]  # fmt: skip


def ns(time_s: np.ndarray) -> np.ndarray:
    """Seconds → integer nanoseconds as timedelta64[ns] (float seconds would put stamps 1 ns off)."""
    return np.rint(np.asarray(time_s, float) * 1e9).astype(np.int64).astype("timedelta64[ns]")


def mm(chainage_m: np.ndarray) -> np.ndarray:
    """Metres → integer millimetres."""
    return np.rint(np.asarray(chainage_m, float) * 1e3).astype(np.int64)


def indexes(time_s: np.ndarray, chainage_m: np.ndarray, timeline: str = "chainage") -> list[rr.TimeColumn]:
    """The ``time`` column and the chainage column on ``timeline`` (a segment's own; integer mm)."""
    return [rr.TimeColumn("time", duration=ns(time_s)), rr.TimeColumn(timeline, sequence=mm(chainage_m))]


@contextlib.contextmanager
def strict() -> Iterator[None]:
    """Rerun strict mode for the enclosed calls: a misuse raises instead of warning and dropping data."""
    before = rr.strict_mode()
    rr.set_strict_mode(True)
    try:
        yield
    finally:
        rr.set_strict_mode(before)


def points(ragged: Ragged, start: int, stop: int) -> list[ListColumn]:
    """A Points2D positions column of rows ``start:stop`` (rows may be empty)."""
    values, counts = ragged.rows(start, stop)
    return [ListColumn(descriptors()["positions"], vec2_array(values), counts)]


def scalar_columns(values: np.ndarray) -> Any:
    """Scalars columns of values (n,) or (n, k)."""
    return rr.Scalars.columns(scalars=values)


def point_columns(xy: np.ndarray) -> Any:
    """Points2D position columns of points (n, 2)."""
    return rr.Points2D.columns(positions=xy)


class Queued:
    """Rows of one entity waiting for a full chunk: ``(time, chainage, values)`` parts."""

    def __init__(self, make: Callable[[np.ndarray], Any]) -> None:
        self.make = make
        self.parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.n = 0


def scalars(values: np.ndarray) -> Callable[[int, int], Any]:
    """Columns of rows ``start:stop`` of scalars (n,) or (n, k)."""
    return lambda s, e: rr.Scalars.columns(scalars=values[s:e])


class ListColumn:
    """A component column for ``send_columns``: the Arrow list array rerun's
    :class:`rerun.ComponentColumn` would send (``inner`` cut into rows of ``counts`` (k,)
    elements), built directly instead of through rerun's batch objects (the strip chunks of 128
    rows cost more in those than in rerun's own send). The same array: type, values, offsets."""

    __slots__ = ("array", "descriptor")

    def __init__(self, descriptor: Any, inner: pa.Array, counts: np.ndarray) -> None:
        offsets = np.zeros(len(counts) + 1, dtype=np.int32)
        np.cumsum(counts, dtype=np.int32, out=offsets[1:])
        self.descriptor = descriptor
        self.array = pa.ListArray.from_arrays(offsets, inner)

    def component_descriptor(self) -> Any:
        return self.descriptor

    def as_arrow_array(self) -> pa.Array:
        return self.array


@functools.cache
def descriptors() -> dict[str, Any]:
    """The component descriptors of the strip entities (made once)."""
    return {
        "strips": rr.LineStrips2D.descriptor_strips(),
        "positions": rr.Points2D.descriptor_positions(),
        "origins": rr.Arrows2D.descriptor_origins(),
        "vectors": rr.Arrows2D.descriptor_vectors(),
    }


def vec2_array(xy: np.ndarray) -> pa.Array:
    """Points or vectors (N, 2) as the Arrow array of a position/vector batch (float32 pairs)."""
    dtype = rr.components.Position2DBatch._ARROW_DATATYPE
    return pa.FixedSizeListArray.from_arrays(np.ascontiguousarray(xy, np.float32).reshape(-1), type=dtype)


def strip_array(points: np.ndarray, lengths: np.ndarray) -> pa.Array:
    """Line strips as the Arrow array of a line-strip batch: flat points (N, 2), points per strip."""
    offsets = np.zeros(len(lengths) + 1, dtype=np.int32)
    np.cumsum(lengths, dtype=np.int32, out=offsets[1:])
    return pa.ListArray.from_arrays(offsets, vec2_array(points), type=rr.components.LineStrip2DBatch._ARROW_DATATYPE)


def head_columns(fr: StripFrames, start: int, stop: int) -> list[ListColumn]:
    """The ``strip/head`` columns of frames ``start:stop``: the strips (frame line, shape), the
    lasers' points, the force arrows' origins and vectors."""
    d = descriptors()
    points, _ = fr.points.rows(start, stop)
    lengths, n_strips = fr.strip_lengths.rows(start, stop)
    lasers, n_lasers = fr.lasers.rows(start, stop)
    origins, n_arrows = fr.arrow_origins.rows(start, stop)
    vectors, _ = fr.arrow_vectors.rows(start, stop)
    return [
        ListColumn(d["strips"], strip_array(points, lengths), n_strips),
        ListColumn(d["positions"], vec2_array(lasers), n_lasers),
        ListColumn(d["origins"], vec2_array(origins), n_arrows),
        ListColumn(d["vectors"], vec2_array(vectors), n_arrows),
    ]
