"""The recording's strip columns built straight as Arrow arrays (recording/columns.py) against
rerun's own batch objects they replaced: the same arrays (type, offsets, values) and descriptors
for every chunk of a real analysis' strip frames, empty rows (invalid fits, dropouts) included."""

from __future__ import annotations

import dataclasses

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr

from ocs_workbench.model.response import build_model
from ocs_workbench.recording import columns as col
from ocs_workbench.recording.data import RecordingBlock, RecordingOptions, strip_frames


def reference_strips(points: np.ndarray, lengths: np.ndarray) -> rr.components.LineStrip2DBatch:
    """The line-strip batch as the writer built it before (rerun's batch from an Arrow array)."""
    dtype = rr.components.LineStrip2DBatch._ARROW_DATATYPE
    values = pa.FixedSizeListArray.from_arrays(
        pa.array(np.ascontiguousarray(points, np.float32).ravel()), type=dtype.value_type
    )
    offsets = pa.array(np.concatenate([[0], np.cumsum(lengths, dtype=np.int64)]).astype(np.int32))
    return rr.components.LineStrip2DBatch(pa.ListArray.from_arrays(offsets, values, type=dtype))


def reference_head(fr, s: int, e: int) -> list[rr.ComponentColumn]:
    points, _ = fr.points.rows(s, e)
    lengths, n_strips = fr.strip_lengths.rows(s, e)
    lasers, n_lasers = fr.lasers.rows(s, e)
    origins, n_arrows = fr.arrow_origins.rows(s, e)
    vectors, _ = fr.arrow_vectors.rows(s, e)
    return [
        rr.ComponentColumn(rr.LineStrips2D.descriptor_strips(), reference_strips(points, lengths), lengths=n_strips),
        rr.ComponentColumn(rr.Points2D.descriptor_positions(), rr.components.Position2DBatch(lasers), lengths=n_lasers),
        rr.ComponentColumn(rr.Arrows2D.descriptor_origins(), rr.components.Position2DBatch(origins), lengths=n_arrows),
        rr.ComponentColumn(rr.Arrows2D.descriptor_vectors(), rr.components.Vector2DBatch(vectors), lengths=n_arrows),
    ]


def reference_points(ragged, s: int, e: int) -> list[rr.ComponentColumn]:
    values, counts = ragged.rows(s, e)
    return [
        rr.ComponentColumn(rr.Points2D.descriptor_positions(), rr.components.Position2DBatch(values), lengths=counts)
    ]


def assert_same_columns(got, ref) -> None:
    assert len(got) == len(ref)
    for g, r in zip(got, ref, strict=True):
        assert g.component_descriptor() == r.component_descriptor()
        a, b = g.as_arrow_array(), r.as_arrow_array()
        assert a.type == b.type
        assert a.equals(b)
        a.validate(full=True)


@pytest.fixture(scope="module")
def frames(dirty_analysed):
    res = dirty_analysed
    block = RecordingBlock.from_parts(res.run, res.estimate)
    valid, line = block.valid.copy(), block.frame_line_m.copy()
    valid[::40] = False  # no contact drawn
    line[::90] = np.nan  # no frame line, no shape
    block = dataclasses.replace(block, valid=valid, frame_line_m=line)
    rows = np.arange(0, block.n, 7)
    return strip_frames(block, rows, build_model(res.config), res.config, res.run.laser_x_m, RecordingOptions())


def test_head_columns_equal_rerun_batches(frames):
    k = len(frames.rows)
    empty_lasers = np.flatnonzero(frames.lasers.counts < frames.lasers.counts.max())
    no_arrow = np.flatnonzero(frames.contact.counts == 0)
    no_strip = np.flatnonzero(frames.strip_lengths.counts == 0)
    assert len(empty_lasers) and len(no_arrow) and len(no_strip)  # rows with nothing drawn are covered
    for s, e in [(0, 128), (128, 256), (k - 50, k), (5, 6), (3, 3)] + [
        (r, r + 1) for r in [*no_arrow[:3], *no_strip[:3]]
    ]:
        assert_same_columns(col.head_columns(frames, s, e), reference_head(frames, s, e))
        assert_same_columns(col.points(frames.contact, s, e), reference_points(frames.contact, s, e))
