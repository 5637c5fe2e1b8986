"""Read and validate track-run Parquet files (docs/data-format.md): one :class:`RunReader` per file.

A run is one Parquet file with ``time_s``, ``chainage_m``, optional ``speed_kmh`` and one column
per roof laser (range in mm; the names come from the config). :func:`open_run` opens it once
and keeps it open: the schema is checked from the footer, the header (rows, extent, sampling
rate) read from the first and last row groups, the SHA-256 computed on demand from the same open
file, and the data read whole (:meth:`RunReader.read`) or as contiguous blocks of rows in
bounded memory (:meth:`RunReader.blocks`). :func:`read_run` and :func:`iter_run_blocks` are
one-call conveniences over it.

The data objects and constants live in :mod:`ocs_workbench.io.run`, the schema checks in
:mod:`ocs_workbench.io.schema`, the value checks in :mod:`ocs_workbench.io.validate` and the
writer in :mod:`ocs_workbench.io.writer`; this module re-exports what callers use, so
``from ocs_workbench.io.reader import Run, write_run, STANDSTILL_KMH`` works.

Every problem found in one pass is collected into one single-line message,
``"<path>: <problem 1>; <problem 2>; ..."``, raised as :class:`~ocs_workbench.errors.SchemaError`
(schema) or :class:`~ocs_workbench.errors.InputDataError` (file or values). Dirty but usable
data — laser dropouts, time gaps, standstills — is never an error; it is counted in
:class:`RunQuality`. Row numbers in messages and in :class:`RunQuality` are 0-based rows of the
file.

The file is opened read-only and never modified.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterator, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..config import Config
from ..errors import InputDataError
from .columns import ColumnPlan, iter_batches, rechunk
from .run import (
    METADATA_PREFIX,
    STANDSTILL_KMH,
    Run,
    RunHeader,
    RunQuality,
    direction_of,
    median_step_s,
)
from .schema import check_schema, inspect_schema, open_parquet, short_message
from .segments import Segments, SegmentScanner
from .validate import chainage_rate_kmh, last_finite, value_problems
from .writer import write_run

__all__ = [
    "METADATA_PREFIX",
    "STANDSTILL_KMH",
    "Run",
    "RunHeader",
    "RunQuality",
    "RunReader",
    "derived_speed_kmh",
    "inspect_schema",
    "iter_run_blocks",
    "open_run",
    "read_run",
    "write_run",
]

#: Rows per Arrow batch while streaming.
BATCH_ROWS = 65_536
#: Rows of the first row group that give the header's sampling rate.
HEADER_RATE_ROWS = 65_536


class RunReader:
    """One run file, open from construction to :meth:`close` (a context manager).

    Construction opens the file read-only once, checks the schema and the row count (footer
    only) and reads ``time_s``/``chainage_m`` of the first and last row groups for
    :attr:`header` and :attr:`direction`. The data are read by :meth:`read` or :meth:`blocks`,
    one pass at a time.

    Attributes
    ----------
    path : str
    config : Config
        Names the columns read (strip and frame lasers).
    schema : pyarrow.Schema
    n_rows : int
    metadata : dict of str to str
        The file's ``ocsw.*`` metadata without the prefix.
    header : RunHeader
        Rows, first and last chainage (m), sampling rate (Hz, from the first 65,536 rows).
    direction : int
        +1 when chainage increases over the run (first to last row group), else -1.

    Raises
    ------
    InputDataError
        File missing or not Parquet; no rows or a single row; first or last row group unreadable.
    SchemaError
        See :func:`inspect_schema`.
    """

    def __init__(self, path: str | os.PathLike[str], config: Config, *, columns_extra: Sequence[str] = ()) -> None:
        self.path = str(path)
        self.config = config
        self._fh, self._pf = open_parquet(path)
        self._sha256: str | None = None
        self._segments: Segments | None = None
        try:
            self.schema = self._pf.schema_arrow
            check_schema(self.path, self.schema, config, columns_extra)
            self.n_rows = _check_rows(self.path, self._pf)
            self.metadata = _metadata(self._pf)
            self._plan = ColumnPlan(config, self.schema, columns_extra)
            t, c_first, c_last = self._ends()
        except BaseException:
            self.close()
            raise
        self.direction = direction_of(np.concatenate([c_first, c_last]))
        dt = median_step_s(t[:HEADER_RATE_ROWS]) if len(t) > 1 else float("nan")
        fs = 1.0 / dt if dt > 0 else float("nan")
        self.header = RunHeader(self.path, self.n_rows, float(c_first[0]), float(c_last[-1]), fs)

    @property
    def fs_hz(self) -> float:
        """Sampling rate, Hz (see :attr:`header`)."""
        return self.header.fs_hz

    @property
    def sha256(self) -> str:
        """Hex SHA-256 of the file's bytes: computed once, on first use, from the open file
        (read sequentially in 256 KiB pieces: bounded memory, no second open)."""
        if self._sha256 is None:
            try:
                self._fh.seek(0)
                self._sha256 = hashlib.file_digest(self._fh, "sha256").hexdigest()
            except OSError as exc:
                raise InputDataError(f"{self.path}: cannot read ({exc.strerror or exc})") from None
        return self._sha256

    @property
    def segments(self) -> Segments:
        """The run's segments of monotonic chainage and the chainage–speed check
        (:mod:`ocs_workbench.io.segments`): computed once, on first use, by one pass over
        ``time_s``, ``chainage_m`` and ``speed_kmh`` (bounded memory).

        Raises :class:`InputDataError` for ``time_s`` / ``chainage_m`` not finite, ``time_s`` not
        strictly increasing (naming the first row), chainage and speed off by a units factor,
        or a chainage cut into more than ``MAX_SEGMENTS`` segments.
        """
        if self._segments is None:
            has_speed = self._plan.has_speed
            cols = ["time_s", "chainage_m", *(["speed_kmh"] if has_speed else [])]
            scan = SegmentScanner(self.path, has_speed)
            row = 0
            for arrays, rows in iter_batches(self.path, self._pf, cols, BATCH_ROWS):
                # float64 columns as they are (no copy: the scanner only reads them)
                x = {k: np.asarray(a.to_numpy(zero_copy_only=False), dtype=np.float64) for k, a in arrays.items()}
                scan.add(x["time_s"], x["chainage_m"], x.get("speed_kmh"), row)
                row += rows
            self._segments = scan.finish()
        return self._segments

    def read(self) -> Run:
        """The whole run, validated (chainage direction from all rows).

        Raises :class:`InputDataError` for an undecodable page, ``time_s`` not finite or not
        strictly increasing, ``chainage_m`` not finite or not monotonic (all in one message).
        """
        digest = self.sha256  # before any data is read: nothing else reads the file meanwhile
        segments = self.segments
        plan, n = self._plan, self.n_rows
        buf = plan.allocate(n)
        row = 0
        for arrays, rows in iter_batches(self.path, self._pf, plan.columns, BATCH_ROWS):
            plan.fill(buf, arrays, row)
            row += rows
        if row != n:
            raise InputDataError(f"{self.path}: not a readable Parquet file (footer says {n} rows, data has {row})")
        direction = direction_of(buf["chainage_m"])
        problems = value_problems(buf["time_s"], buf["chainage_m"], 0, None, None, direction)
        if problems:
            raise InputDataError(f"{self.path}: {'; '.join(problems)}")
        return plan.build(buf, 0, self.path, digest, self.metadata, segment=segments.of_rows(0, n))

    def blocks(self, block_rows: int) -> Iterator[Run]:
        """The run as contiguous blocks of ``block_rows`` rows (the last may be shorter, even a
        single row), each with ``row_offset`` and ``quality`` for its rows.

        Values are checked block by block with the rules of :meth:`read` across block boundaries
        (chainage monotonic in :attr:`direction`); a problem raises :class:`InputDataError` when
        the block holding it is reached. A derived speed uses one-sided windows at block edges.
        """
        if block_rows < 1:
            raise ValueError(f"block_rows must be >= 1, got {block_rows}")
        return self._blocks(block_rows)

    def _blocks(self, block_rows: int) -> Iterator[Run]:
        digest = self.sha256
        segments = self.segments
        plan, where = self._plan, self.path
        prev_t: float | None = None
        prev_c: float | None = None
        offset = 0
        for pieces, rows in rechunk(iter_batches(where, self._pf, plan.columns, BATCH_ROWS), block_rows):
            buf = plan.allocate(rows)
            at = 0
            for arrays, k in pieces:  # straight into the block's buffers: no concatenated copy
                plan.fill(buf, arrays, at)
                at += k
            t, c = buf["time_s"], buf["chainage_m"]
            problems = value_problems(t, c, offset, prev_t, prev_c, self.direction)
            if problems:
                raise InputDataError(f"{where}: {'; '.join(problems)}")
            yield plan.build(buf, offset, where, digest, self.metadata, prev_t=prev_t,
                             segment=segments.of_rows(offset, rows))  # fmt: skip
            prev_t = last_finite(t, prev_t)
            prev_c = last_finite(c, prev_c)
            offset += rows

    def _ends(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``time_s`` and ``chainage_m`` of the first non-empty row group, ``chainage_m`` of the
        last, float64."""
        meta = self._pf.metadata
        groups = [i for i in range(meta.num_row_groups) if meta.row_group(i).num_rows > 0]
        try:
            first = self._pf.read_row_group(groups[0], columns=["time_s", "chainage_m"])
            last = first if groups[-1] == groups[0] else self._pf.read_row_group(groups[-1], columns=["chainage_m"])
        except (pa.ArrowException, OSError, ValueError) as exc:
            raise InputDataError(f"{self.path}: not a readable Parquet file ({short_message(exc)})") from None
        as_float = lambda table: table.column("chainage_m").to_numpy().astype(np.float64)  # noqa: E731
        return first.column("time_s").to_numpy().astype(np.float64), as_float(first), as_float(last)

    def close(self) -> None:
        """Close the file (idempotent)."""
        self._pf.close()
        self._fh.close()

    def __enter__(self) -> RunReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_run(path: str | os.PathLike[str], config: Config, *, columns_extra: Sequence[str] = ()) -> RunReader:
    """Open a run once: ``with open_run(path, cfg) as reader: ...`` (see :class:`RunReader`)."""
    return RunReader(path, config, columns_extra=columns_extra)


def read_run(path: str | os.PathLike[str], config: Config, *, columns_extra: Sequence[str] = ()) -> Run:
    """Read and validate a whole run: :meth:`RunReader.read` of a reader opened and closed here.

    Parameters
    ----------
    path : str or path-like
        The run's Parquet file (opened read-only).
    config : Config
        Names the laser columns, their positions and offsets.
    columns_extra : sequence of str, optional
        Further columns to read into ``Run.extra``.

    Returns
    -------
    Run
        The run in SI units, with its :class:`RunQuality`.

    Raises
    ------
    SchemaError, InputDataError
        See :class:`RunReader` and :meth:`RunReader.read`.
    """
    with RunReader(path, config, columns_extra=columns_extra) as reader:
        return reader.read()


def iter_run_blocks(
    path: str | os.PathLike[str],
    config: Config,
    block_rows: int = 262_144,
    *,
    columns_extra: Sequence[str] = (),
) -> Iterator[Run]:
    """Stream a run as blocks (:meth:`RunReader.blocks`); the file is opened and its schema and
    row count checked when this function is called, and closed when the blocks are exhausted."""
    if block_rows < 1:
        raise ValueError(f"block_rows must be >= 1, got {block_rows}")
    return _owned_blocks(RunReader(path, config, columns_extra=columns_extra), block_rows)


def _owned_blocks(reader: RunReader, block_rows: int) -> Iterator[Run]:
    with reader:
        yield from reader.blocks(block_rows)


def derived_speed_kmh(time_s: np.ndarray, chainage_m: np.ndarray) -> np.ndarray:
    """Speed from chainage and time as :func:`read_run` derives it (centred window), km/h."""
    return chainage_rate_kmh(time_s, chainage_m)


def _check_rows(where: str, pf: pq.ParquetFile) -> int:
    n = pf.metadata.num_rows
    if n == 0:
        raise InputDataError(f"{where}: the run has no rows")
    if n < 2:
        raise InputDataError(f"{where}: the run has only {n} row; at least 2 are needed")
    return n


def _metadata(pf: pq.ParquetFile) -> dict[str, str]:
    raw = pf.metadata.metadata or {}
    out = {}
    prefix = METADATA_PREFIX.encode()
    for key, value in raw.items():
        if key.startswith(prefix):
            out[key[len(prefix) :].decode("utf-8", errors="replace")] = value.decode("utf-8", errors="replace")
    return out
