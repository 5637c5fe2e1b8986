"""The simulator's streaming Parquet sink (for :mod:`ocs_workbench.simulate`): the run and truth
files (row group by row group, in a background thread) plus the masts CSV and the events JSON,
each written atomically."""

from __future__ import annotations

import json
import os
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import OutputError, UsageError

TRUTH_UNITS = {
    "time_s": "s",
    "chainage_m": "m",
    "contact_force_N": "N",
    "contact_position_m": "m",
    "contact_force_1_N": "N",
    "contact_position_1_m": "m",
    "contact_force_2_N": "N",
    "contact_position_2_m": "m",
    "wire_height_m": "m",
    "accel_max_m_s2": "m/s2",
    "frame_accel_m_s2": "m/s2",
    "frame_height_m": "m",
    "dropout": None,
    "spike": None,
}
#: Truth columns only the coupled simulator (``--catenary``) writes: the wires' heights and uplifts
#: at the contact (wire 1, wire 2).
COUPLED_TRUTH_UNITS = {"wire_height_1_m": "m", "wire_height_2_m": "m", "wire_uplift_1_m": "m", "wire_uplift_2_m": "m"}
#: Truth column names before they were unified (prescribed: ``wire1_*``/``wire2_*``; coupled and
#: validate: ``wire_uplift_m``) -> the names both simulators write now (docs/data-format.md).
LEGACY_TRUTH_NAMES = {
    "wire1_force_N": "contact_force_1_N",
    "wire1_position_m": "contact_position_1_m",
    "wire2_force_N": "contact_force_2_N",
    "wire2_position_m": "contact_position_2_m",
    "wire_uplift_m": "wire_uplift_1_m",
}
#: File-level metadata key that marks what an ocsw-written Parquet holds (``truth`` for the
#: simulator's truth beside a run); :func:`is_truth_file` reads it.
CONTENT_KEY = "ocsw.content"
RUN_UNITS = {"time_s": "s", "chainage_m": "m", "speed_kmh": "km/h"}


def _schema(columns: dict[str, np.ndarray], units: dict[str, str | None], metadata: dict[str, str]) -> pa.Schema:
    fields = []
    for name, arr in columns.items():
        unit = units.get(name, "mm" if name.endswith("_mm") else None)
        meta = {b"unit": unit.encode()} if unit else None
        fields.append(pa.field(name, pa.from_numpy_dtype(arr.dtype), metadata=meta))
    return pa.schema(fields, metadata={k.encode(): v.encode() for k, v in metadata.items()} or None)


def _to_arrow(v: np.ndarray) -> pa.Array:
    """A numeric or boolean numpy column as an Arrow array with no nulls (NaN stays NaN), like
    ``pa.array(v)`` but without pyarrow's pandas checks (its first ``pa.array`` imports pandas, 0.3 s)."""
    v = np.ascontiguousarray(v)
    if v.dtype == np.bool_:
        return pa.Array.from_buffers(pa.bool_(), len(v), [None, pa.py_buffer(np.packbits(v, bitorder="little"))])
    return pa.Array.from_buffers(pa.from_numpy_dtype(v.dtype), len(v), [None, pa.py_buffer(v)])


class ParquetSink:
    """Atomic, row-group-streaming writer of the run and truth Parquet files plus masts/events."""

    def __init__(self, out: Path, run_columns: list[str], metadata: dict[str, str], row_group_rows: int) -> None:
        if out.suffix != ".parquet":
            raise UsageError(f"{out}: the output must be a .parquet file")
        stem = out.name[: -len(".parquet")]
        self.paths = {
            "run": out,
            "truth": out.with_name(f"{stem}.truth.parquet"),
            "masts": out.with_name(f"{stem}.masts.csv"),
            "events": out.with_name(f"{stem}.events.json"),
        }
        self._tmp = {k: p.with_name(f"{p.name}.tmp-{os.getpid()}") for k, p in self.paths.items()}
        self._metadata = metadata
        self._rg = max(1, int(row_group_rows))
        self._writers: dict[str, pq.ParquetWriter] = {}
        self._pending: list[tuple[dict[str, np.ndarray], dict[str, np.ndarray]]] = []
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="ocsw-sim-writer")
        self._futures: dict[str, Future[None]] = {}
        self._n_pending = 0
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{out.parent}: cannot create output directory ({exc.strerror or exc})") from None

    def _write(self, key: str, cols: dict[str, np.ndarray], units: dict[str, str | None]) -> None:
        """Write one row group in the background thread (one in flight per file, order kept)."""
        prev = self._futures.get(key)
        if prev is not None:
            prev.result()
        self._futures[key] = self._pool.submit(self._write_now, key, cols, units)

    def _write_now(self, key: str, cols: dict[str, np.ndarray], units: dict[str, str | None]) -> None:
        if key not in self._writers:
            meta = {**self._metadata, CONTENT_KEY: "truth"} if key == "truth" else self._metadata
            schema = _schema(cols, units, meta)
            self._writers[key] = pq.ParquetWriter(
                self._tmp[key], schema, use_dictionary=False, compression="snappy", write_page_checksum=True
            )
        w = self._writers[key]
        table = pa.Table.from_arrays([_to_arrow(v) for v in cols.values()], schema=w.schema)
        w.write_table(table, row_group_size=self._rg)

    def write(self, run: dict[str, np.ndarray], truth: dict[str, np.ndarray]) -> None:
        """Queue rows; full row groups of ``row_group_rows`` are written as they fill up."""
        self._pending.append((run, truth))
        self._n_pending += len(run["time_s"])
        if self._n_pending >= self._rg:
            self._flush(final=False)

    def _flush(self, final: bool) -> None:
        if not self._pending:
            return
        run = {k: np.concatenate([p[0][k] for p in self._pending]) for k in self._pending[0][0]}
        truth = {k: np.concatenate([p[1][k] for p in self._pending]) for k in self._pending[0][1]}
        n = len(run["time_s"])
        cut = n if final else (n // self._rg) * self._rg
        try:
            if cut:
                self._write("run", {k: v[:cut] for k, v in run.items()}, RUN_UNITS)
                self._write("truth", {k: v[:cut] for k, v in truth.items()}, TRUTH_UNITS | COUPLED_TRUTH_UNITS)
        except OSError as exc:
            self.abort()
            raise OutputError(f"{self.paths['run']}: cannot write ({exc.strerror or exc})") from None
        self._pending = [({k: v[cut:] for k, v in run.items()}, {k: v[cut:] for k, v in truth.items()})]
        self._n_pending = n - cut
        if self._n_pending == 0:
            self._pending = []

    def close(self, masts_m: np.ndarray, events: list[dict[str, Any]]) -> dict[str, Path]:
        self._flush(final=True)
        try:
            self._drain()
            for w in self._writers.values():
                w.close()
            lines = ["mast_id,chainage_m"] + [f"M{i + 1:04d},{c:.3f}" for i, c in enumerate(masts_m)]
            self._tmp["masts"].write_text("\n".join(lines) + "\n", encoding="utf-8")
            self._tmp["events"].write_text(json.dumps(events, indent=1) + "\n", encoding="utf-8")
            for key, path in self.paths.items():
                os.replace(self._tmp[key], path)
        except OSError as exc:
            self.abort()
            raise OutputError(f"{self.paths['run']}: cannot write ({exc.strerror or exc})") from None
        return dict(self.paths)

    def _drain(self) -> None:
        futures, self._futures = list(self._futures.values()), {}
        try:
            for f in futures:
                f.result()
        finally:
            self._pool.shutdown(wait=True)

    def abort(self) -> None:
        try:
            self._drain()
        except Exception:  # noqa: BLE001 - aborting: the temporary files are removed below
            pass
        for w in self._writers.values():
            try:
                w.close()
            except Exception:  # noqa: BLE001 - aborting: the temporary files are removed below
                pass
        for tmp in self._tmp.values():
            tmp.unlink(missing_ok=True)


def is_truth_file(path: str | os.PathLike[str]) -> bool:
    """True when ``path`` is a Parquet file whose footer says it is an ocsw truth file
    (``ocsw.content = truth``); False for anything else, unreadable files included."""
    try:
        meta = pq.read_metadata(path).metadata or {}
    except (OSError, pa.ArrowException, ValueError):
        return False
    return meta.get(CONTENT_KEY.encode()) == b"truth"


def read_truth(path: str | os.PathLike[str], columns: list[str] | None = None) -> pa.Table:
    """A simulator's truth file with the unified column names (docs/data-format.md).

    Files written before the names were unified are renamed on reading
    (:data:`LEGACY_TRUTH_NAMES`); in an old prescribed file ``wire2_force_N`` was 0 outside the
    overlaps, and reads as NaN wherever the old ``wire2_position_m`` is NaN (no second wire, or a
    second wire with no load: the old file does not tell them apart). An old coupled file's
    ``contact_position_1_m`` is its ``contact_position_m``.
    """
    table = pq.read_table(path)
    names = table.column_names
    if any(n in LEGACY_TRUTH_NAMES for n in names):
        table = table.rename_columns([LEGACY_TRUTH_NAMES.get(n, n) for n in names])
        if "wire2_force_N" in names and "wire2_position_m" in names:
            f2 = table["contact_force_2_N"].to_numpy()
            f2 = np.where(np.isnan(table["contact_position_2_m"].to_numpy()), np.nan, f2)
            i = table.column_names.index("contact_force_2_N")
            table = table.set_column(i, table.schema.field(i), pa.array(f2))
    if "contact_force_1_N" in table.column_names and "contact_position_1_m" not in table.column_names:
        field = pa.field("contact_position_1_m", pa.float64(), metadata={b"unit": b"m"})
        table = table.append_column(field, table["contact_position_m"])
    return table.select(columns) if columns is not None else table
