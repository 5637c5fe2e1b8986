"""Mast tables (CSV or Parquet with ``mast_id`` and ``chainage_m``), docs/data-format.md#masts."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputDataError, suggest

REQUIRED = ("mast_id", "chainage_m")


@dataclass(frozen=True)
class Masts:
    """Mast ids and chainages, sorted by chainage.

    Attributes
    ----------
    ids : tuple of str
    chainage_m : ndarray, shape (n_masts,)
    """

    ids: tuple[str, ...]
    chainage_m: np.ndarray
    path: str = ""

    def __post_init__(self) -> None:
        if len(self.ids) != len(self.chainage_m):
            raise InputDataError(f"{self.path}: {len(self.ids)} mast ids but {len(self.chainage_m)} chainages")


def read_masts(path: str | Path) -> Masts:
    """Read a mast table; every problem is an :class:`InputDataError` naming the file."""
    path = Path(path)
    if not path.is_file():
        raise InputDataError(f"{path}: mast table not found")
    try:
        if path.suffix.lower() == ".parquet":
            import pyarrow.parquet as pq

            table = pq.read_table(path)
            cols = {name: table.column(name).to_pylist() for name in table.column_names}
        else:
            with path.open(newline="", encoding="utf-8") as fh:
                reader = csv.DictReader(fh)
                rows = list(reader)
                names = reader.fieldnames or []
            cols = {name: [r[name] for r in rows] for name in names}
    except InputDataError:
        raise
    except Exception as exc:  # noqa: BLE001 - any reader failure is bad input
        raise InputDataError(f"{path}: not a readable mast table ({type(exc).__name__}: {exc})") from None
    for name in REQUIRED:
        if name not in cols:
            raise InputDataError(f"{path}: mast table has no column '{name}'{suggest(name, list(cols))}")
    ids = tuple(str(v).strip() for v in cols["mast_id"])
    try:
        ch = np.array([float(v) for v in cols["chainage_m"]], dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputDataError(f"{path}: chainage_m must be numbers ({exc})") from None
    if not np.isfinite(ch).all():
        raise InputDataError(f"{path}: chainage_m has non-finite values")
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise InputDataError(f"{path}: duplicate mast_id {dup[0]!r}")
    order = np.argsort(ch, kind="stable")
    return Masts(tuple(ids[i] for i in order), ch[order], str(path))
