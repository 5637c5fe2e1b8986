"""Write run files as docs/data-format.md#input describes them, for the simulator and the tests (:func:`write_run`)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .atomic import atomic_path
from .run import COLUMN_UNITS, METADATA_PREFIX, REQUIRED_COLUMNS

__all__ = ["write_run"]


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
    missing = [c for c in REQUIRED_COLUMNS if c not in columns]
    if missing:
        raise ValueError(f"write_run: missing required column(s) {missing}")
    arrays, fields = [], []
    for name, values in columns.items():
        arr = _to_arrow(name, values, mm_dtype)
        unit = COLUMN_UNITS.get(name, "mm" if name.endswith("_mm") else None)
        meta = {b"unit": unit.encode()} if unit else None
        arrays.append(arr)
        fields.append(pa.field(name, arr.type, metadata=meta))
    file_meta = {}
    for key, value in (metadata or {}).items():
        key = key if key.startswith(METADATA_PREFIX) else METADATA_PREFIX + key
        file_meta[key.encode()] = str(value).encode()
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=file_meta or None))
    path = Path(path)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, row_group_size=max(1, int(row_group_rows)), write_page_checksum=True)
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
        if name in COLUMN_UNITS:
            return values.cast(pa.float64())
        if name.endswith("_mm") and (mm_dtype or not pa.types.is_float64(values.type)):
            return values.cast(pa.from_numpy_dtype(np.dtype(mm_dtype or "float32")))
        return values
    if name in COLUMN_UNITS:
        return pa.array(np.asarray(values, dtype=np.float64))
    if name.endswith("_mm"):
        arr = np.asarray(values)
        dtype = mm_dtype or ("float64" if arr.dtype == np.float64 else "float32")
        return pa.array(arr.astype(dtype, copy=False))
    return pa.array(np.asarray(values)) if not isinstance(values, list) else pa.array(values)
