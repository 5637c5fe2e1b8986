"""Run files for the reader tests (``test_reader``, ``test_reader_errors``): clean columns for a
config, a plain-pyarrow writer that bypasses the file contract, and the one-line error check."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
FS = 5000.0
SPEED = 160.0  # km/h


def columns(config, n=5000, *, speed_kmh=SPEED, start_m=100.0, direction=1, with_speed=True, seed=0):
    """Clean run columns for ``config``: uniform time, constant speed, laser readings in mm."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    c = start_m + direction * t * speed_kmh / 3.6
    cols = {"time_s": t, "chainage_m": c}
    if with_speed:
        cols["speed_kmh"] = np.full(n, speed_kmh)
    for j, las in enumerate(config.sensors.laser):
        cols[las.column] = (150.0 + j + rng.normal(0, 0.01, n)).astype(np.float32)
    for j, las in enumerate(config.sensors.frame_laser):
        cols[las.column] = (210.0 + j + rng.normal(0, 0.01, n)).astype(np.float32)
    return cols


def write_raw(path, cols, fields_meta=None, schema_meta=None):
    """Write ``cols`` with plain pyarrow (no contract help), optional per-field metadata."""
    fields_meta = fields_meta or {}
    arrays = [pa.array(v) for v in cols.values()]
    fields = [pa.field(k, a.type, metadata=fields_meta.get(k)) for k, a in zip(cols, arrays, strict=True)]
    pq.write_table(pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=schema_meta)), path)
    return path


def load_config_dict(path: Path) -> dict:
    return tomllib.loads(path.read_text(encoding="utf-8"))


def message(excinfo) -> str:
    text = str(excinfo.value)
    assert "\n" not in text
    return text
