"""Read, validate and write track-run Parquet files (contract §1).

A run is one Parquet file with ``time_s``, ``chainage_m``, optional ``speed_kmh`` and one column
per roof laser (range in mm; the names come from the config). This module

- checks the schema from the file footer alone, before any data is read
  (:func:`inspect_schema`),
- streams the needed columns into preallocated arrays and validates them (:func:`read_run`), or
  yields contiguous blocks of rows for bounded-memory processing (:func:`iter_run_blocks`),
- writes contract-conformant files for the simulator and the tests (:func:`write_run`).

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
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..config import Config
from ..errors import InputDataError, OutputError, SchemaError, suggest

__all__ = [
    "METADATA_PREFIX",
    "Run",
    "RunHeader",
    "RunQuality",
    "derived_speed_kmh",
    "inspect_schema",
    "iter_run_blocks",
    "peek_run",
    "read_run",
    "write_run",
]

#: Prefix of the run's file-level key-value metadata (``ocsw.run_id``, ``ocsw.line``, ...).
METADATA_PREFIX = "ocsw."
#: Laser readings outside [0, MAX_RANGE_MM] mm (before the offset) are physically impossible for a
#: roof laser; they are set to NaN and counted, like dropouts.
MAX_RANGE_MM = 20_000.0
#: A step in ``time_s`` longer than this many median steps is a time gap.
GAP_FACTOR = 1.5
#: Rows slower than this (km/h) are standstill.
STANDSTILL_KMH = 0.5
#: Window (s) of the chainage-rate estimate that derives speed and detects standstill.
SPEED_WINDOW_S = 0.5
#: Row lists in :class:`RunQuality` and in messages are capped at this many entries.
MAX_LISTED = 100
#: Rows named in one error message before "(N in all)".
_MAX_IN_MESSAGE = 5
#: Rows per Arrow batch while streaming.
_BATCH_ROWS = 65_536

_REQUIRED = ("time_s", "chainage_m")
_UNITS = {"time_s": "s", "chainage_m": "m", "speed_kmh": "km/h"}


@dataclass(frozen=True)
class RunQuality:
    """Data-quality findings of a run (or of one block of it), for reporting — never errors.

    Row numbers are 0-based rows of the file (a block's ``row_offset`` is already added). Row lists
    are capped at :data:`MAX_LISTED` entries; the ``n_*`` counts are complete.

    Attributes
    ----------
    n_rows : int
        Rows covered.
    median_dt_s : float
        Median sampling step, s (NaN with fewer than 2 rows).
    n_time_gaps : int
        Steps in ``time_s`` longer than ``GAP_FACTOR`` × ``median_dt_s``.
    time_gaps : tuple of (int, float)
        ``(row, gap_s)``: the first row after each gap and the step that led to it, s.
    n_standstill : int
        Rows at standstill: speed below ``STANDSTILL_KMH`` km/h, or chainage not changing (its
        rate over a ``SPEED_WINDOW_S`` window below that speed).
    standstill_rows : tuple of int
        The first standstill rows.
    standstill_spans : tuple of (int, int)
        ``(first_row, end_row)`` (end exclusive) of each contiguous standstill stretch.
    nan_count : dict of str to int
        Per laser and frame column: NaN or null samples in the file (dropouts, kept as NaN).
    implausible_count : dict of str to int
        Per laser and frame column: finite readings outside ``[0, MAX_RANGE_MM]`` mm (negative
        ranges, 1e12 mm), set to NaN.
    nonfinite_count : dict of str to int
        Per column read (``time_s``, ``chainage_m``, ``speed_kmh`` when present, lasers, frame
        lasers): samples that are NaN, null or ±inf. For a laser, ``nonfinite - nan`` is the
        number of ±inf readings, which the reader turns into NaN.
    """

    n_rows: int
    median_dt_s: float
    n_time_gaps: int = 0
    time_gaps: tuple[tuple[int, float], ...] = ()
    n_standstill: int = 0
    standstill_rows: tuple[int, ...] = ()
    standstill_spans: tuple[tuple[int, int], ...] = ()
    nan_count: dict[str, int] = field(default_factory=dict)
    nonfinite_count: dict[str, int] = field(default_factory=dict)
    implausible_count: dict[str, int] = field(default_factory=dict)

    def messages(self) -> list[str]:
        """One human-readable line per finding (empty for clean data)."""
        out: list[str] = []
        if self.n_time_gaps:
            row, gap = max(self.time_gaps, key=lambda g: g[1])
            out.append(f"{self.n_time_gaps} time gap(s) in time_s (largest listed: {gap:.6g} s before row {row})")
        if self.n_standstill:
            out.append(f"{self.n_standstill} standstill row(s) in {len(self.standstill_spans)} stretch(es)")
        for col, count in self.nonfinite_count.items():
            nan = self.nan_count.get(col)
            if nan is None:
                if count:
                    out.append(f"{col}: {count} non-finite sample(s)")
                continue
            if nan:
                out.append(f"{col}: {nan} dropout sample(s) (NaN)")
            if count - nan:
                out.append(f"{col}: {count - nan} infinite reading(s) set to NaN")
        for col, count in self.implausible_count.items():
            if count:
                out.append(f"{col}: {count} implausible reading(s) outside 0..{MAX_RANGE_MM:g} mm set to NaN")
        return out


@dataclass(frozen=True, eq=False)
class Run:
    """One track run (or one contiguous block of it) in SI units.

    Attributes
    ----------
    time_s : ndarray, shape (n,), float64
        Seconds since run start, strictly increasing.
    chainage_m : ndarray, shape (n,), float64
        Position along the line, m; monotonic.
    speed_kmh : ndarray, shape (n,), float64
        Vehicle speed, km/h, from the file or derived (see ``speed_derived``).
    speed_derived : bool
        True when the file had no ``speed_kmh``: speed is then ``|d chainage / dt|`` over a
        centred ``SPEED_WINDOW_S`` window (one-sided at the ends), in km/h.
    laser_range_m : ndarray, shape (n, n_lasers), float64
        ``(reading_mm + offset_mm) / 1000`` for each strip laser in config order, m. NaN marks a
        dropout (NaN, null or ±inf in the file).
    frame_range_m : ndarray, shape (n, n_frame), float64
        The same for the frame lasers; shape ``(n, 0)`` when the config has none.
    laser_x_m, frame_x_m : tuple of float
        Positions of those lasers across the strip, m.
    metadata : dict of str to str
        The file's ``ocsw.*`` key-value metadata **without** the ``ocsw.`` prefix, e.g.
        ``{"run_id": "r1", "line": "L7"}``. :func:`write_run` accepts either spelling.
    path : str
        The file read.
    sha256 : str
        Hex SHA-256 of the file's bytes.
    quality : RunQuality
        Data-quality findings for these rows.
    row_offset : int
        File row of this block's first row (0 for a whole run).
    laser_columns, frame_columns : tuple of str
        The column names of ``laser_range_m`` and ``frame_range_m``.
    extra : dict of str to ndarray
        Columns asked for with ``columns_extra``, each shape (n,), as stored.

    Notes
    -----
    Runs compare by identity (``eq=False``): element-wise comparison of arrays has no single
    truth value.
    """

    time_s: np.ndarray
    chainage_m: np.ndarray
    speed_kmh: np.ndarray
    speed_derived: bool
    laser_range_m: np.ndarray
    frame_range_m: np.ndarray
    laser_x_m: tuple[float, ...]
    frame_x_m: tuple[float, ...]
    metadata: dict[str, str]
    path: str
    sha256: str
    quality: RunQuality
    row_offset: int = 0
    laser_columns: tuple[str, ...] = ()
    frame_columns: tuple[str, ...] = ()
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = self.time_s.shape[0] if self.time_s.ndim == 1 else -1
        checks = {
            "time_s": (self.time_s.shape, (n,)),
            "chainage_m": (self.chainage_m.shape, (n,)),
            "speed_kmh": (self.speed_kmh.shape, (n,)),
            "laser_range_m": (self.laser_range_m.shape, (n, len(self.laser_x_m))),
            "frame_range_m": (self.frame_range_m.shape, (n, len(self.frame_x_m))),
        }
        checks.update({f"extra[{k!r}]": (v.shape, (n,)) for k, v in self.extra.items()})
        for name, (got, want) in checks.items():
            if got != want:
                raise ValueError(f"Run.{name}: shape {got}, expected {want}")
        for name, cols, xs in (
            ("laser", self.laser_columns, self.laser_x_m),
            ("frame", self.frame_columns, self.frame_x_m),
        ):
            if cols and len(cols) != len(xs):
                raise ValueError(f"Run.{name}_columns: {len(cols)} names for {len(xs)} lasers")

    @property
    def n_samples(self) -> int:
        """Number of rows."""
        return int(self.time_s.shape[0])

    @property
    def fs_hz(self) -> float:
        """Sampling rate, Hz: 1 / median step of ``time_s`` (NaN with fewer than 2 rows)."""
        return 1.0 / _median_dt(self.time_s)

    @property
    def direction(self) -> int:
        """+1 when chainage increases over the run (or does not change), -1 when it decreases."""
        return _direction(self.chainage_m)


# --------------------------------------------------------------------------- schema


def inspect_schema(path: str | os.PathLike[str], config: Config, *, columns_extra: Sequence[str] = ()) -> pa.Schema:
    """Check a run's schema against the contract and the config, from the file footer only.

    Parameters
    ----------
    path : str or path-like
        The run's Parquet file.
    config : Config
        Names the strip-laser and frame-laser columns that must be present.
    columns_extra : sequence of str, optional
        Further columns that must be present (of any type).

    Returns
    -------
    pyarrow.Schema
        The file's Arrow schema.

    Raises
    ------
    InputDataError
        The file is missing or not a readable Parquet file.
    SchemaError
        Every schema problem found, in one message: a missing required, laser or frame column
        (with the nearest unclaimed column suggested), a non-numeric column, a ``unit`` field
        metadata value that disagrees with the contract.
    """
    with _open(path) as (_, pf):
        schema = pf.schema_arrow
    _check_schema(str(path), schema, config, columns_extra)
    return schema


def _check_schema(where: str, schema: pa.Schema, config: Config, columns_extra: Sequence[str]) -> None:
    names = list(schema.names)
    wanted: list[tuple[str, str, str | None]] = [(c, "required column", _UNITS[c]) for c in _REQUIRED]
    wanted += [(las.column, "laser column", "mm") for las in config.sensors.laser]
    wanted += [(las.column, "frame laser column", "mm") for las in config.sensors.frame_laser]
    claimed = {c for c, _, _ in wanted}
    unclaimed = [n for n in names if n not in claimed]
    problems: list[str] = []
    for col, kind, unit in wanted:
        problems += _check_field(schema, names, col, kind, unit, unclaimed)
    if "speed_kmh" in names:
        problems += _check_field(schema, names, "speed_kmh", "column", "km/h", unclaimed)
    for col in columns_extra:
        if col not in names:
            problems.append(f"missing extra column '{col}'{suggest(col, unclaimed)}")
    if problems:
        raise SchemaError(f"{where}: {'; '.join(problems)}")


def _check_field(
    schema: pa.Schema, names: list[str], col: str, kind: str, unit: str | None, unclaimed: list[str]
) -> list[str]:
    count = names.count(col)
    if count == 0:
        return [f"missing {kind} '{col}'{suggest(col, unclaimed)}"]
    if count > 1:
        return [f"column '{col}' appears {count} times"]
    fld = schema.field(col)
    problems = []
    if not (pa.types.is_floating(fld.type) or pa.types.is_integer(fld.type)):
        problems.append(f"column '{col}' has type {fld.type}, expected a number (float or int)")
    got = (fld.metadata or {}).get(b"unit")
    if got is not None and unit is not None:
        text = got.decode("utf-8", errors="replace").strip()
        if text != unit:
            problems.append(f"column '{col}' has unit '{text}', expected '{unit}'")
    return problems


# --------------------------------------------------------------------------- reading


def read_run(path: str | os.PathLike[str], config: Config, *, columns_extra: Sequence[str] = ()) -> Run:
    """Read and validate a whole run.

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
    SchemaError
        See :func:`inspect_schema`.
    InputDataError
        File missing or unreadable; no rows or a single row; ``time_s`` not finite or not
        strictly increasing; ``chainage_m`` not finite or not monotonic. All value problems are
        reported in one message.
    """
    where = str(path)
    digest = _sha256(path)
    with _open(path) as (_, pf):
        _check_schema(where, pf.schema_arrow, config, columns_extra)
        n = _check_rows(where, pf)
        plan = _Plan(config, pf.schema_arrow, columns_extra)
        buf = plan.allocate(n)
        row = 0
        for arrays, rows in _iter_batches(where, pf, plan.columns, _BATCH_ROWS):
            plan.fill(buf, arrays, row)
            row += rows
        metadata = _metadata(pf)
    if row != n:
        raise InputDataError(f"{where}: not a readable Parquet file (footer says {n} rows, data has {row})")
    direction = _direction(buf["chainage_m"])
    problems = _check_values(buf["time_s"], buf["chainage_m"], 0, None, None, direction)
    if problems:
        raise InputDataError(f"{where}: {'; '.join(problems)}")
    return plan.build(buf, 0, where, digest, metadata)


def iter_run_blocks(
    path: str | os.PathLike[str],
    config: Config,
    block_rows: int = 262_144,
    *,
    columns_extra: Sequence[str] = (),
) -> Iterator[Run]:
    """Stream a run as contiguous blocks of rows, in bounded memory.

    The schema and row count are checked when this function is called (so a bad file fails
    before the first block); values are checked block by block, with the same rules as
    :func:`read_run` across block boundaries (strictly increasing time, chainage monotonic in the
    run's overall direction, taken from the first and last row groups). A value problem raises
    :class:`InputDataError` when the block holding it is reached.

    Parameters
    ----------
    path : str or path-like
        The run's Parquet file.
    config : Config
        As for :func:`read_run`.
    block_rows : int, optional
        Rows per block (the last block may be shorter, and hold a single row).
    columns_extra : sequence of str, optional
        As for :func:`read_run`.

    Yields
    ------
    Run
        One block, with ``row_offset`` set and ``quality`` for its rows. A derived speed uses
        one-sided windows at block edges.
    """
    if block_rows < 1:
        raise ValueError(f"block_rows must be >= 1, got {block_rows}")
    where = str(path)
    with _open(path) as (_, pf):
        _check_schema(where, pf.schema_arrow, config, columns_extra)
        _check_rows(where, pf)
    return _blocks(path, config, block_rows, columns_extra)


def _blocks(
    path: str | os.PathLike[str], config: Config, block_rows: int, columns_extra: Sequence[str]
) -> Iterator[Run]:
    where = str(path)
    digest = _sha256(path)
    with _open(path) as (_, pf):
        plan = _Plan(config, pf.schema_arrow, columns_extra)
        metadata = _metadata(pf)
        direction = _file_direction(where, pf)
        prev_t: float | None = None
        prev_c: float | None = None
        offset = 0
        for arrays, rows in _rechunk(_iter_batches(where, pf, plan.columns, _BATCH_ROWS), block_rows):
            buf = plan.allocate(rows)
            plan.fill(buf, arrays, 0)
            t, c = buf["time_s"], buf["chainage_m"]
            problems = _check_values(t, c, offset, prev_t, prev_c, direction)
            if problems:
                raise InputDataError(f"{where}: {'; '.join(problems)}")
            yield plan.build(buf, offset, where, digest, metadata, prev_t=prev_t)
            prev_t = _last_finite(t, prev_t)
            prev_c = _last_finite(c, prev_c)
            offset += rows


class _Plan:
    """Which columns to read, where each one goes, and how the buffers become a :class:`Run`.

    Laser readings are written straight into the ``(n, n_lasers)`` arrays of the run and
    converted to metres in place, so a run costs one float64 copy of its data.
    """

    def __init__(self, config: Config, schema: pa.Schema, columns_extra: Sequence[str]) -> None:
        self.lasers = config.sensors.laser
        self.frames = config.sensors.frame_laser
        self.has_speed = "speed_kmh" in schema.names
        self.scalars = [*_REQUIRED, *(["speed_kmh"] if self.has_speed else [])]
        # column -> (buffer key, column index in a 2-D buffer or None)
        self.slots: dict[str, tuple[str, int | None]] = {c: (c, None) for c in self.scalars}
        self.slots.update({las.column: ("laser", j) for j, las in enumerate(self.lasers)})
        self.slots.update({las.column: ("frame", j) for j, las in enumerate(self.frames)})
        self.extra = list(dict.fromkeys(columns_extra))
        self.columns = list(dict.fromkeys([*self.slots, *self.extra]))

    def allocate(self, n: int) -> dict[str, Any]:
        buf: dict[str, Any] = {c: np.empty(n, dtype=np.float64) for c in self.scalars}
        buf["laser"] = np.empty((n, len(self.lasers)), dtype=np.float64)
        buf["frame"] = np.empty((n, len(self.frames)), dtype=np.float64)
        buf["extra"] = {c: [] for c in self.extra}
        return buf

    def fill(self, buf: dict[str, Any], arrays: dict[str, pa.Array], row: int) -> None:
        for col, arr in arrays.items():
            slot = self.slots.get(col)
            if slot is not None:
                values = arr.to_numpy(zero_copy_only=False)  # nulls become NaN
                key, j = slot
                target = buf[key] if j is None else buf[key][:, j]
                target[row : row + len(values)] = values
            if col in buf["extra"]:
                buf["extra"][col].append(arr)

    def build(
        self,
        buf: dict[str, Any],
        offset: int,
        where: str,
        digest: str,
        metadata: dict[str, str],
        prev_t: float | None = None,
    ) -> Run:
        t, c = buf["time_s"], buf["chainage_m"]
        n = t.shape[0]
        nonfinite = {col: int(n - np.count_nonzero(np.isfinite(buf[col]))) for col in self.scalars}
        nan_count: dict[str, int] = {}
        implausible: dict[str, int] = {}
        for key, group in (("laser", self.lasers), ("frame", self.frames)):
            out = buf[key]
            for j, las in enumerate(group):
                col = out[:, j]
                finite = np.isfinite(col)
                nan_count[las.column] = int(np.count_nonzero(np.isnan(col)))
                nonfinite[las.column] = int(n - np.count_nonzero(finite))
                col[~finite] = np.nan  # +-inf is a dropout too
                with np.errstate(invalid="ignore"):
                    absurd = (col < 0.0) | (col > MAX_RANGE_MM)
                implausible[las.column] = int(np.count_nonzero(absurd))
                col[absurd] = np.nan
                col += las.offset_mm
            out /= 1000.0
        rate = _chainage_rate_kmh(t, c)
        speed = buf["speed_kmh"] if self.has_speed else rate
        quality = _quality(t, speed, rate, offset, prev_t, nan_count, nonfinite, implausible)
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
        )


class _open:
    """Context manager: open ``path`` read-only as ``(file, ParquetFile)`` with readable errors."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = path
        self.fh: Any = None
        self.pf: pq.ParquetFile | None = None

    def __enter__(self) -> tuple[Any, pq.ParquetFile]:
        where = str(self.path)
        try:
            self.fh = open(self.path, "rb")  # closed in __exit__
        except FileNotFoundError:
            raise InputDataError(f"{where}: file not found") from None
        except IsADirectoryError:
            raise InputDataError(f"{where}: not a readable Parquet file (it is a directory)") from None
        except OSError as exc:
            raise InputDataError(f"{where}: cannot open ({exc.strerror or exc})") from None
        try:
            self.pf = pq.ParquetFile(self.fh, page_checksum_verification=True)
        except (pa.ArrowException, OSError, ValueError) as exc:
            self.fh.close()
            raise InputDataError(f"{where}: not a readable Parquet file ({_short(exc)})") from None
        return self.fh, self.pf

    def __exit__(self, *exc: object) -> None:
        if self.pf is not None:
            self.pf.close()
        if self.fh is not None:
            self.fh.close()


def _short(exc: BaseException) -> str:
    """First sentence of an exception's message, for a one-line error."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    text = text.split(". ")[0].rstrip(".")
    return text if len(text) <= 160 else text[:157] + "..."


def _sha256(path: str | os.PathLike[str]) -> str:
    try:
        with open(path, "rb") as fh:
            return hashlib.file_digest(fh, "sha256").hexdigest()
    except FileNotFoundError:
        raise InputDataError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise InputDataError(f"{path}: not a readable Parquet file (it is a directory)") from None
    except OSError as exc:
        raise InputDataError(f"{path}: cannot open ({exc.strerror or exc})") from None


def _check_rows(where: str, pf: pq.ParquetFile) -> int:
    n = pf.metadata.num_rows
    if n == 0:
        raise InputDataError(f"{where}: the run has no rows")
    if n < 2:
        raise InputDataError(f"{where}: the run has only {n} row; at least 2 are needed")
    return n


def _iter_batches(
    where: str, pf: pq.ParquetFile, columns: list[str], batch_rows: int
) -> Iterator[tuple[dict[str, pa.Array], int]]:
    """Yield ``({column: Array}, rows)`` per batch, mapping decode failures to InputDataError."""
    it = pf.iter_batches(batch_size=batch_rows, columns=columns, use_threads=True)
    while True:
        try:
            batch = next(it)
        except StopIteration:
            return
        except (pa.ArrowException, OSError, ValueError) as exc:
            raise InputDataError(f"{where}: not a readable Parquet file ({_short(exc)})") from None
        yield {c: batch.column(c) for c in columns}, batch.num_rows


def _rechunk(
    batches: Iterable[tuple[dict[str, pa.Array], int]], block_rows: int
) -> Iterator[tuple[dict[str, pa.Array], int]]:
    """Regroup batches into blocks of exactly ``block_rows`` rows (the last may be shorter)."""
    pending: list[dict[str, pa.Array]] = []
    have = 0
    for arrays, rows in batches:
        pending.append(arrays)
        have += rows
        while have >= block_rows:
            merged = {c: pa.concat_arrays([p[c] for p in pending]) for c in pending[0]}
            yield {c: a.slice(0, block_rows) for c, a in merged.items()}, block_rows
            rest = have - block_rows
            pending = [{c: a.slice(block_rows) for c, a in merged.items()}] if rest else []
            have = rest
    if have:
        yield {c: pa.concat_arrays([p[c] for p in pending]) for c in pending[0]}, have


def _metadata(pf: pq.ParquetFile) -> dict[str, str]:
    raw = pf.metadata.metadata or {}
    out = {}
    prefix = METADATA_PREFIX.encode()
    for key, value in raw.items():
        if key.startswith(prefix):
            out[key[len(prefix) :].decode("utf-8", errors="replace")] = value.decode("utf-8", errors="replace")
    return out


def _file_direction(where: str, pf: pq.ParquetFile) -> int:
    """Overall chainage direction from the first and last non-empty row groups."""
    groups = [i for i in range(pf.metadata.num_row_groups) if pf.metadata.row_group(i).num_rows > 0]
    ends = []
    for i in (groups[0], groups[-1]):
        try:
            values = pf.read_row_group(i, columns=["chainage_m"]).column(0).to_numpy().astype(np.float64)
        except (pa.ArrowException, OSError, ValueError) as exc:
            raise InputDataError(f"{where}: not a readable Parquet file ({_short(exc)})") from None
        ends.append(values)
    return _direction(np.concatenate(ends))


@dataclass(frozen=True)
class RunHeader:
    """What a streamed analysis needs before its first block: size, extent and sampling rate.

    Attributes
    ----------
    n_rows : int
    chainage_first_m, chainage_last_m : float
        Chainage of the first and last row, m.
    fs_hz : float
        1 / median step of ``time_s`` over the first (up to 65,536) rows, Hz.
    """

    path: str
    n_rows: int
    chainage_first_m: float
    chainage_last_m: float
    fs_hz: float

    @property
    def chainage_min_m(self) -> float:
        return min(self.chainage_first_m, self.chainage_last_m)

    @property
    def chainage_max_m(self) -> float:
        return max(self.chainage_first_m, self.chainage_last_m)


def peek_run(path: str | os.PathLike[str], config: Config) -> RunHeader:
    """Check the schema and read only the first and last row groups' ``time_s``/``chainage_m``."""
    where = str(path)
    with _open(path) as (_, pf):
        _check_schema(where, pf.schema_arrow, config, ())
        n = _check_rows(where, pf)
        groups = [i for i in range(pf.metadata.num_row_groups) if pf.metadata.row_group(i).num_rows > 0]
        try:
            first = pf.read_row_group(groups[0], columns=["time_s", "chainage_m"])
            last = pf.read_row_group(groups[-1], columns=["chainage_m"])
        except (pa.ArrowException, OSError, ValueError) as exc:
            raise InputDataError(f"{where}: not a readable Parquet file ({_short(exc)})") from None
        t = first.column("time_s").to_numpy().astype(np.float64)[:65_536]
        c0 = float(first.column("chainage_m")[0].as_py())
        c1 = float(last.column("chainage_m")[-1].as_py())
    dt = _median_dt(t) if len(t) > 1 else float("nan")
    return RunHeader(where, n, c0, c1, 1.0 / dt if dt > 0 else float("nan"))


def derived_speed_kmh(time_s: np.ndarray, chainage_m: np.ndarray) -> np.ndarray:
    """Speed from chainage and time as :func:`read_run` derives it (centred window), km/h."""
    return _chainage_rate_kmh(time_s, chainage_m)


# --------------------------------------------------------------------------- validation


def _check_values(
    t: np.ndarray, c: np.ndarray, offset: int, prev_t: float | None, prev_c: float | None, direction: int
) -> list[str]:
    """Value problems of ``time_s`` and ``chainage_m``, with file rows (``offset`` added)."""
    problems = []
    for name, x in (("time_s", t), ("chainage_m", c)):
        bad = np.flatnonzero(~np.isfinite(x))
        if bad.size:
            problems.append(f"{name} is not finite at {_rows_text(bad + offset)}")
    idx, tf = _finite_with_prev(t, prev_t)
    steps = np.flatnonzero(np.diff(tf) <= 0)
    if steps.size:
        problems.append(f"time_s is not strictly increasing at {_rows_text(idx[steps + 1] + offset)}")
    idx, cf = _finite_with_prev(c, prev_c)
    dc = np.diff(cf)
    back = np.flatnonzero(dc < 0 if direction > 0 else dc > 0)
    if back.size:
        trend = "increases" if direction > 0 else "decreases"
        problems.append(
            f"chainage_m is not monotonic: it reverses at row {idx[back[0] + 1] + offset} "
            f"(the run {trend} overall; {back.size} step(s) go the other way)"
        )
    return problems


def _finite_with_prev(x: np.ndarray, prev: float | None) -> tuple[np.ndarray, np.ndarray]:
    """Rows of the finite values of ``x`` (row -1 for ``prev``, when given) and those values."""
    idx = np.flatnonzero(np.isfinite(x))
    values = x[idx]
    if prev is not None:
        idx = np.concatenate(([-1], idx))
        values = np.concatenate(([prev], values))
    return idx, values


def _rows_text(rows: np.ndarray) -> str:
    shown = ", ".join(str(int(r)) for r in rows[:_MAX_IN_MESSAGE])
    word = "row" if rows.size == 1 else "rows"
    more = f" ({rows.size} in all)" if rows.size > _MAX_IN_MESSAGE else ""
    return f"{word} {shown}{more}"


def _last_finite(x: np.ndarray, default: float | None) -> float | None:
    idx = np.flatnonzero(np.isfinite(x))
    return float(x[idx[-1]]) if idx.size else default


def _direction(c: np.ndarray) -> int:
    idx = np.flatnonzero(np.isfinite(c))
    if idx.size < 2:
        return 1
    return 1 if c[idx[-1]] - c[idx[0]] >= 0 else -1


def _median_dt(t: np.ndarray) -> float:
    dt = np.diff(t)
    dt = dt[np.isfinite(dt) & (dt > 0)]
    return float(np.median(dt)) if dt.size else float("nan")


def _chainage_rate_kmh(t: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``|d chainage / dt|`` over a centred ``SPEED_WINDOW_S`` window, km/h; shape (n,).

    The window is ``2 h`` rows with ``h = round(SPEED_WINDOW_S / 2 / median dt)`` (at least 1),
    clipped at the ends (one-sided there). Exact for constant speed; tolerates time gaps.
    """
    n = t.shape[0]
    dt = _median_dt(t)
    if n < 2 or not np.isfinite(dt):
        return np.zeros(n)
    h = max(1, round(SPEED_WINDOW_S / 2 / dt))
    rate = np.empty(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        if n > 2 * h:
            rate[h : n - h] = (c[2 * h :] - c[: n - 2 * h]) / (t[2 * h :] - t[: n - 2 * h])
            edge = np.r_[0:h, n - h : n]
        else:
            edge = np.arange(n)
        lo = np.maximum(edge - h, 0)
        hi = np.minimum(edge + h, n - 1)
        rate[edge] = (c[hi] - c[lo]) / (t[hi] - t[lo])
    np.abs(rate, out=rate)
    rate *= 3.6
    return rate


def _quality(
    t: np.ndarray,
    speed: np.ndarray,
    rate: np.ndarray,
    offset: int,
    prev_t: float | None,
    nan_count: dict[str, int],
    nonfinite: dict[str, int],
    implausible: dict[str, int] | None = None,
) -> RunQuality:
    med = _median_dt(t)
    tt = t if prev_t is None else np.concatenate(([prev_t], t))
    first = offset if prev_t is None else offset - 1
    dt = np.diff(tt)
    gaps = np.flatnonzero(dt > GAP_FACTOR * med) if np.isfinite(med) else np.empty(0, dtype=np.int64)
    still = (speed < STANDSTILL_KMH) | (rate < STANDSTILL_KMH)
    still_rows = np.flatnonzero(still)
    edges = np.diff(np.concatenate(([0], still.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return RunQuality(
        n_rows=int(t.shape[0]),
        median_dt_s=med,
        n_time_gaps=int(gaps.size),
        time_gaps=tuple((int(g + 1 + first), float(dt[g])) for g in gaps[:MAX_LISTED]),
        n_standstill=int(still_rows.size),
        standstill_rows=tuple(int(r + offset) for r in still_rows[:MAX_LISTED]),
        standstill_spans=tuple(
            (int(a + offset), int(b + offset)) for a, b in zip(starts[:MAX_LISTED], ends[:MAX_LISTED], strict=True)
        ),
        nan_count=nan_count,
        nonfinite_count=nonfinite,
        implausible_count=implausible or {},
    )


# --------------------------------------------------------------------------- writing


def write_run(
    path: str | os.PathLike[str],
    df_or_columns: Any,
    *,
    metadata: Mapping[str, Any] | None = None,
    row_group_rows: int = 65_536,
    mm_dtype: str | None = None,
) -> Path:
    """Write a contract-conformant run file, atomically.

    Parameters
    ----------
    path : str or path-like
        Destination; written as ``<path>.tmp-<pid>`` in the same directory, then renamed.
    df_or_columns : pandas.DataFrame, pyarrow.Table or mapping of str to array-like
        The columns, each shape (n,). ``time_s``, ``chainage_m`` and ``speed_kmh`` are written
        float64; columns ending ``_mm`` float32, unless given as float64 (or ``mm_dtype`` says
        otherwise); any other column as given.
    metadata : mapping, optional
        File key-value metadata; each key gets the ``ocsw.`` prefix unless it has it already
        (``{"run_id": "r1"}`` -> ``ocsw.run_id``); values are written as ``str(value)``.
    row_group_rows : int, optional
        Rows per Parquet row group.
    mm_dtype : {"float32", "float64"}, optional
        Force the type of every ``_mm`` column.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ValueError
        ``time_s`` or ``chainage_m`` missing, columns of unequal length.
    OutputError
        The file could not be written.

    Notes
    -----
    Field metadata ``unit`` is set to ``s`` (time_s), ``m`` (chainage_m), ``km/h`` (speed_kmh)
    and ``mm`` (columns ending ``_mm``). Values are not validated, so tests can write bad runs.
    """
    columns = _as_columns(df_or_columns)
    missing = [c for c in _REQUIRED if c not in columns]
    if missing:
        raise ValueError(f"write_run: missing required column(s) {missing}")
    arrays, fields = [], []
    for name, values in columns.items():
        arr = _to_arrow(name, values, mm_dtype)
        unit = _UNITS.get(name, "mm" if name.endswith("_mm") else None)
        meta = {b"unit": unit.encode()} if unit else None
        arrays.append(arr)
        fields.append(pa.field(name, arr.type, metadata=meta))
    file_meta = {}
    for key, value in (metadata or {}).items():
        key = key if key.startswith(METADATA_PREFIX) else METADATA_PREFIX + key
        file_meta[key.encode()] = str(value).encode()
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=file_meta or None))
    path = Path(path)
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    try:
        pq.write_table(table, tmp, row_group_size=max(1, int(row_group_rows)), write_page_checksum=True)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"{path}: cannot write run ({exc.strerror or exc})") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _as_columns(obj: Any) -> dict[str, Any]:
    if isinstance(obj, pa.Table):
        return {name: obj.column(name) for name in obj.column_names}
    if isinstance(obj, Mapping):
        return dict(obj)
    if hasattr(obj, "columns") and hasattr(obj, "__getitem__"):  # pandas.DataFrame, without importing pandas
        return {str(name): obj[name].to_numpy() for name in obj.columns}
    raise TypeError(f"write_run: expected a DataFrame, a pyarrow Table or a mapping of columns, got {type(obj)}")


def _to_arrow(name: str, values: Any, mm_dtype: str | None) -> pa.Array:
    if isinstance(values, pa.ChunkedArray):
        values = values.combine_chunks()
    if isinstance(values, pa.Array):
        if name in _UNITS:
            return values.cast(pa.float64())
        if name.endswith("_mm") and (mm_dtype or not pa.types.is_float64(values.type)):
            return values.cast(pa.from_numpy_dtype(np.dtype(mm_dtype or "float32")))
        return values
    if name in _UNITS:
        return pa.array(np.asarray(values, dtype=np.float64))
    if name.endswith("_mm"):
        arr = np.asarray(values)
        dtype = mm_dtype or ("float64" if arr.dtype == np.float64 else "float32")
        return pa.array(arr.astype(dtype, copy=False))
    return pa.array(np.asarray(values)) if not isinstance(values, list) else pa.array(values)
