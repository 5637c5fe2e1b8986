"""The machine-readable outputs of ``analyze`` (contract §4), each written atomically:
``<stem>.results.parquet``, ``<stem>.events.csv``, ``<stem>.summary.json``."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..io.atomic import atomic_path

EVENT_COLUMNS = (
    "kind", "chainage_start_m", "chainage_end_m", "chainage_peak_m", "time_peak_s", "peak_value", "unit",
    "threshold", "severity", "span", "time_start_s", "time_end_s", "duration_s", "detail",
)  # fmt: skip
RESULT_UNITS = {
    "time_s": "s", "chainage_m": "m", "contact_force_N": "N", "contact_position_m": "m", "wire_height_m": "m",
    "accel_max_m_s2": "m/s^2", "contact_force_stats_N": "N", "speed_kmh": "km/h", "fit_residual_um": "um",
}  # fmt: skip


def jsonable(obj: Any) -> Any:
    """Plain JSON data: NaN/inf → None, numpy scalars and arrays → Python, tuples → lists."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_results(
    path: Path, columns: dict[str, np.ndarray], metadata: dict[str, str], row_group_rows: int = 262_144
) -> Path:
    """One row per input row, same order; unit field metadata; run metadata carried."""
    fields = [
        pa.field(
            name,
            pa.array(values[:0]).type if len(values) else pa.float64(),
            metadata={"unit": RESULT_UNITS[name]} if name in RESULT_UNITS else None,
        )
        for name, values in columns.items()
    ]
    schema = pa.schema(fields, metadata={k.encode(): str(v).encode() for k, v in metadata.items()})
    n = len(next(iter(columns.values())))
    with atomic_path(path) as tmp:
        with pq.ParquetWriter(tmp, schema, write_page_checksum=True) as writer:
            for s in range(0, max(n, 1), row_group_rows):
                batch = pa.record_batch([pa.array(v[s : s + row_group_rows]) for v in columns.values()], schema=schema)
                writer.write_batch(batch)
    return path


def write_events(path: Path, events: list) -> Path:
    """``events.csv``: one row per event, the contract's columns first."""
    with atomic_path(path) as tmp:
        with tmp.open("w", newline="", encoding="utf-8") as fh:
            writer = csv.DictWriter(fh, fieldnames=EVENT_COLUMNS)
            writer.writeheader()
            for ev in events:
                row = ev.to_row()
                writer.writerow({k: _fmt(row[k]) for k in EVENT_COLUMNS})
    return path


def _fmt(v: Any) -> Any:
    if isinstance(v, float):
        return "" if not math.isfinite(v) else repr(round(v, 9))
    return v


def write_json(path: Path, data: dict[str, Any]) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return path
