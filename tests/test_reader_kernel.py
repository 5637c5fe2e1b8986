"""The reader's and the results writer's fast paths against what they replaced: the laser
readings' one-pass cleaning into the block's buffer (ocs_workbench.kernels.readings) against the
numpy column loop of io/columns.py, bit for bit on dirty readings, in pieces; the results' str columns built from codes
(io.results.arrow_column) against ``pa.array``."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest

from ocs_workbench.io.results import MAX_LEVELS, MIN_ROWS_BY_CODES, arrow_column
from ocs_workbench.io.run import MAX_RANGE_MM
from ocs_workbench.kernels.readings import clean_ranges_into


def reference_clean(out: np.ndarray, offsets_mm: list[float]) -> np.ndarray:
    """The numpy loop io/columns.py ran before the kernel (per strided column), counts (m, 3)."""
    n = out.shape[0]
    counts = np.zeros((out.shape[1], 3), np.int64)
    for j, off in enumerate(offsets_mm):
        col = out[:, j]
        finite = np.isfinite(col)
        bad = int(n - np.count_nonzero(finite))
        counts[j, 0] = bad
        counts[j, 1] = int(np.count_nonzero(np.isnan(col))) if bad else 0
        if bad:
            col[~finite] = np.nan
        if bad < n and not (np.fmin.reduce(col) >= 0.0 and np.fmax.reduce(col) <= MAX_RANGE_MM):
            with np.errstate(invalid="ignore"):
                absurd = (col < 0.0) | (col > MAX_RANGE_MM)
            counts[j, 2] = int(np.count_nonzero(absurd))
            col[absurd] = np.nan
        col += off
    out /= 1000.0
    return counts


def dirty_readings(n: int, m: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = rng.normal(150.0, 20.0, (n, m)).astype(np.float32).astype(np.float64)
    pick = rng.random((n, m))
    x[pick < 0.02] = np.nan
    x[(pick >= 0.02) & (pick < 0.03)] = np.inf
    x[(pick >= 0.03) & (pick < 0.035)] = -np.inf
    x[(pick >= 0.035) & (pick < 0.04)] = -3.0  # implausible: below 0
    x[(pick >= 0.04) & (pick < 0.045)] = MAX_RANGE_MM * 2  # implausible: too far
    x[(pick >= 0.045) & (pick < 0.05)] = -0.0  # plausible: -0 >= 0
    x[(pick >= 0.05) & (pick < 0.055)] = MAX_RANGE_MM  # plausible: the limit itself
    bits = x.view(np.uint64)
    bits[(pick >= 0.055) & (pick < 0.06)] = np.uint64(0xFFF8_0000_0000_0001)  # a NaN with sign and payload
    if m > 1:
        x[:, 1] = np.nan  # a column that never reads
    if m > 2:
        x[:, 2] = np.clip(np.abs(x[:, 2]), 0.0, MAX_RANGE_MM)  # a column without implausible readings
        x[~np.isfinite(x[:, 2]), 2] = 100.0
    return x


@pytest.mark.parametrize(("n", "m", "seed"), [(20_000, 5, 0), (7_001, 2, 1), (1, 3, 2), (0, 4, 3), (100, 0, 4)])
def test_reading_kernel_equals_numpy(n, m, seed):
    x = dirty_readings(n, m, seed)
    offsets = [float(v) for v in np.linspace(-2.5, 3.0, m)]
    ref = x.copy()
    counts_ref = reference_clean(ref, offsets)
    got = np.full((n + 3, m), 7.0)  # the block's buffer: pieces land at their rows
    counts = np.zeros((m, 3), np.int64)
    cut = n // 3
    for a, b in ((0, cut), (cut, n)):  # two pieces of one block, counted together
        clean_ranges_into(np.ascontiguousarray(x[a:b].T), got, 3 + a, np.array(offsets, float), MAX_RANGE_MM, counts)
    assert (got[:3] == 7.0).all()
    got = got[3:]
    np.testing.assert_array_equal(counts, counts_ref)
    assert got.tobytes() == ref.tobytes()  # bit for bit, NaNs included
    if n > 1000 and m > 2:
        assert counts[1, 0] == counts[1, 1] == n  # the column that never reads
        assert counts[0, 2] > 0 and counts[2, 2] == 0 and counts[0, 0] > counts[0, 1] > 0


@pytest.mark.parametrize(
    "values",
    [
        ["measured", "free", "measured"],
        ["fixed"] * 5,
        ["free"],
        ["", "a", ""],
        ["x", "é", "x", "ü"],  # not ASCII
        [str(i % (MAX_LEVELS + 3)) for i in range(200)],  # more levels than codes: pa.array
        ["a\x00b", "c"],  # pa.array ends a numpy str at a NUL
    ],
)
@pytest.mark.parametrize("long", [False, True])
def test_string_column_equals_pa_array(values, long):
    v = np.array(values)
    if long:  # built from codes (short columns are pa.array's)
        v = np.resize(v, max(len(v), MIN_ROWS_BY_CODES))
    got, ref = arrow_column(v), pa.array(v)
    assert got.type == ref.type == pa.string()
    assert got.equals(ref)
    got.validate(full=True)


def test_other_columns_are_pa_array():
    rng = np.random.default_rng(5)
    for v in (rng.normal(size=100), rng.random(100) < 0.5, np.arange(100, dtype=np.int8), np.zeros(0, "U4")):
        assert arrow_column(v).equals(pa.array(v))


def test_results_file_is_the_plain_conversions_file(tmp_path):
    """ResultsWriter's file, byte for byte, is the one written with ``pa.array`` of every column
    (the writer as it was): str column by codes, two blocks, units and metadata."""
    import pyarrow.parquet as pq

    from ocs_workbench.io.outputs import RESULT_UNITS
    from ocs_workbench.io.results import ResultsWriter

    rng = np.random.default_rng(6)
    n = MIN_ROWS_BY_CODES + 100
    blocks = []
    for b in range(2):
        free = rng.random(n) < (0.0 if b == 0 else 0.3)
        cols = {"time_s": np.arange(n) / 5000.0 + b, "contact_force_N": rng.normal(100, 20, n)}
        cols.update(valid=rng.random(n) > 0.01, lasers_used=rng.integers(3, 6, n).astype(np.int8))
        cols.update(segment=np.zeros(n, np.int32), frame_source=np.where(free, "free", "measured"))
        blocks.append(cols)
    meta = {"ocsw.run_id": "x", "ocsw.source_sha256": "0" * 64}
    writer = ResultsWriter(tmp_path / "a.results.parquet")
    for cols in blocks:
        writer.write(cols, meta)
    writer.close()
    fields = [pa.field(k, pa.array(v[:1]).type, metadata={"unit": RESULT_UNITS[k]} if k in RESULT_UNITS else None)
              for k, v in blocks[0].items()]  # fmt: skip
    schema = pa.schema(fields, metadata={k.encode(): v.encode() for k, v in meta.items()})
    with pq.ParquetWriter(
        tmp_path / "b.parquet", schema, write_page_checksum=True, use_dictionary=["frame_source"]
    ) as w:
        for cols in blocks:
            w.write_batch(pa.record_batch([pa.array(v) for v in cols.values()], schema=schema), row_group_size=n)
    assert (tmp_path / "a.results.parquet").read_bytes() == (tmp_path / "b.parquet").read_bytes()
