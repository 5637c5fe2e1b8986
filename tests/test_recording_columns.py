"""The recording's strip view against what it replaced: the strip frames drawn by the compiled
kernel (recording/data.py strip_frames, kernels/drawing.py) against the numpy drawing, bit for
bit; the strip columns built straight as Arrow arrays (recording/columns.py) against rerun's own
batch objects: the same arrays (type, offsets, values) and descriptors, empty rows included."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr

from ocs_workbench.estimate.estimator import fitted_shape
from ocs_workbench.model.response import build_model
from ocs_workbench.recording import columns as col
from ocs_workbench.recording.cells import SERIES_FIELDS, CellStream, cell_starts, envelope_cells, smooth_cells
from ocs_workbench.recording.data import Ragged, RecordingBlock, RecordingOptions, StripFrames, strip_frames


def reference_strip_frames(block, rows, model, cfg, laser_x_m, opts) -> StripFrames:
    """recording/data.py's strip_frames in numpy, as it was before the kernel."""
    scale = opts.deflection_scale
    half = cfg.slider.length_m / 2
    x = np.linspace(-half, half, max(3, cfg.estimation.shape_points))
    n_pts, k = len(x), len(rows)
    b0 = block.frame_line_m[rows, 0][:, None]
    b1 = block.frame_line_m[rows, 1][:, None]

    def xy(xs: np.ndarray, heights: np.ndarray) -> np.ndarray:
        """Display points (k, m, 2) of heights above rail (k, m) at xs (m,)."""
        ys = -(heights - b0) * scale
        return np.stack([np.broadcast_to(xs, ys.shape), ys], axis=-1).astype(np.float32)

    shape = xy(x, fitted_shape(block, model, rows, x))  # NaN where the fit did not solve
    springs = np.asarray(cfg.slider.spring_positions_m, float)
    frame = xy(springs, b0 + b1 * springs[None, :])
    shape_ok = np.all(np.isfinite(shape), axis=(1, 2))
    frame_ok = np.all(np.isfinite(frame), axis=(1, 2))
    both = np.concatenate([frame, shape], axis=1)
    take = np.concatenate([np.repeat(frame_ok[:, None], 2, 1), np.repeat(shape_ok[:, None], n_pts, 1)], axis=1)
    which = np.column_stack([frame_ok, shape_ok])
    lengths = np.broadcast_to(np.array([2, n_pts], np.int32), which.shape)

    lasers = xy(np.asarray(laser_x_m, float), block.laser_height_m[rows])
    laser_ok = np.all(np.isfinite(lasers), axis=2)

    # Contact points: the drawn shape linearly interpolated at each contact position (uniform
    # grid); two where the second wire was fitted (then the wires' band positions and loads)
    f2 = block.contact_force_2_N[rows]
    two = np.isfinite(f2) & np.isfinite(block.contact_position_2_m[rows])
    a = np.stack([np.where(two, block.contact_position_m[rows], block.position_raw_m[rows]),
                  np.where(two, block.contact_position_2_m[rows], np.nan)], axis=1)  # fmt: skip
    force = np.stack([np.where(two, block.contact_force_N[rows] - f2, block.contact_force_N[rows]),
                      np.where(two, f2, np.nan)], axis=1)  # fmt: skip
    u = np.clip((np.nan_to_num(a) + half) / (2 * half) * (n_pts - 1), 0, n_pts - 1)
    i0 = np.minimum(np.floor(u).astype(np.int64), n_pts - 2)
    w = (u - i0).astype(np.float32)
    r = np.arange(k)[:, None]
    yc = shape[r, i0, 1] * (1 - w) + shape[r, i0 + 1, 1] * w
    contact = np.stack([a, yc], axis=-1).astype(np.float32)  # (k, 2, 2)
    ok = (shape_ok & block.valid[rows])[:, None] & np.isfinite(a) & np.isfinite(force)
    vectors = np.stack([np.zeros_like(force), np.nan_to_num(force) * opts.force_scale_m_per_N], axis=-1)
    vectors = vectors.astype(np.float32)
    n_ok = ok.sum(axis=1).astype(np.int32)
    return StripFrames(
        rows=rows,
        points=Ragged(both[take], take.sum(axis=1)),
        strip_lengths=Ragged(lengths[which], which.sum(axis=1)),
        lasers=Ragged(lasers[laser_ok], laser_ok.sum(axis=1)),
        contact=Ragged(contact[ok], n_ok),
        arrow_origins=Ragged((contact - vectors)[ok], n_ok),
        arrow_vectors=Ragged(vectors[ok], n_ok),
    )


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
    f2, p2, pos = block.contact_force_2_N.copy(), block.contact_position_2_m.copy(), block.position_raw_m.copy()
    f2[1000:3000], p2[1000:3000] = 30.0, 0.25  # a second wire
    p2[1500:1600] = np.nan  # ... not fitted there
    pos[::77], pos[5::77], pos[9::77] = np.inf, -np.inf, np.nan  # contact positions off the grid
    block = dataclasses.replace(block, valid=valid, frame_line_m=line, contact_force_2_N=f2,
                                contact_position_2_m=p2, position_raw_m=pos)  # fmt: skip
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


def test_strip_frames_equal_numpy(dirty_analysed):
    """The compiled drawing against the numpy one, bit for bit, on the same dirty frames."""
    res = dirty_analysed
    block = RecordingBlock.from_parts(res.run, res.estimate)
    line, valid = block.frame_line_m.copy(), block.valid.copy()
    line[::90] = np.nan
    valid[::40] = False
    f2, p2, pos = block.contact_force_2_N.copy(), block.contact_position_2_m.copy(), block.position_raw_m.copy()
    f2[1000:3000], p2[1000:3000] = 30.0, 0.25
    p2[1500:1600] = np.nan
    pos[::77], pos[5::77], pos[9::77] = np.inf, -np.inf, np.nan
    block = dataclasses.replace(block, valid=valid, frame_line_m=line, contact_force_2_N=f2,
                                contact_position_2_m=p2, position_raw_m=pos)  # fmt: skip
    model, opts = build_model(res.config), RecordingOptions()
    for rows in (np.arange(0, block.n, 3), np.arange(1000, 3000), np.array([9]), np.array([], dtype=np.int64)):
        got = strip_frames(block, rows, model, res.config, res.run.laser_x_m, opts)
        with np.errstate(over="ignore"):  # the infinite positions, as numpy drew them
            ref = reference_strip_frames(block, rows, model, res.config, res.run.laser_x_m, opts)
        for name in ("points", "strip_lengths", "lasers", "contact", "arrow_origins", "arrow_vectors"):
            g, r = getattr(got, name), getattr(ref, name)
            assert g.values.dtype == r.values.dtype and g.values.shape == r.values.shape, name
            assert g.values.tobytes() == r.values.tobytes(), name
            np.testing.assert_array_equal(g.counts, r.counts)
        if len(rows) > 100:
            assert (got.contact.counts == 2).any() and (got.contact.counts == 0).any()


class ReferenceCellStream:
    """recording/cells.py's CellStream as it was: the held-back cell joined with the whole block."""

    def __init__(self, step_m, max_dt_s, emit):
        self.step_m, self.max_dt_s, self.emit = step_m, max_dt_s, emit
        self.pending = None

    def push(self, rows, *, final=False):
        if self.pending is not None:
            rows = self.pending if rows is None else {k: np.concatenate([self.pending[k], v]) for k, v in rows.items()}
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


def cells_of(stream_cls, rows, cuts, step_m=0.5, max_dt_s=0.1):
    """Every emitted cell (first time, envelopes, means) of ``rows`` pushed in pieces at ``cuts``."""
    out = []

    def emit(r, starts):
        env, smooth = envelope_cells(r, starts), smooth_cells(r, starts)
        out.append(np.column_stack([r["time_s"][starts], env["force_N"], env["accel_m_s2"], *smooth.values()]))

    stream = stream_cls(step_m, max_dt_s, emit)
    edges = [0, *cuts, len(rows["time_s"])]
    for a, b in itertools.pairwise(edges):
        stream.push({k: v[a:b] for k, v in rows.items()})
    stream.push(None, final=True)
    return np.concatenate(out) if out else np.zeros((0, 8))


def series_rows(n, seed, direction=1):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 2000.0
    v = np.where((t > 0.3) & (t < 0.6), 0.0, 40.0)  # a standstill: cells close on time
    c = direction * np.cumsum(v) / 2000.0
    rows = {"time_s": t, "chainage_m": c, "speed_kmh": v * 3.6}
    for name in ("contact_force_N", "contact_force_stats_N", "contact_position_m", "wire_height_m", "accel_max_m_s2"):
        rows[name] = rng.normal(size=n)
    rows["contact_force_N"][rng.random(n) < 0.05] = np.nan
    rows["valid"] = rng.random(n) > 0.1
    return {k: rows[k] for k in SERIES_FIELDS}


@pytest.mark.parametrize("direction", [1, -1])
def test_cell_stream_equals_joining_whole_blocks(direction):
    rows = series_rows(3000, 3, direction)
    rng = np.random.default_rng(4)
    for cuts in ([], [1], [1, 2, 3], [100, 101, 1500], sorted(rng.choice(np.arange(1, 3000), 60, replace=False))):
        got, ref = cells_of(CellStream, rows, cuts), cells_of(ReferenceCellStream, rows, cuts)
        assert got.shape == ref.shape and got.shape[0] > 50
        assert got.tobytes() == ref.tobytes()
