"""Schema checks of a run file from its footer alone (docs/data-format.md): :func:`inspect_schema`,
:func:`check_schema`.

Also the read-only opening of a Parquet file with one-line errors (:func:`open_parquet`), used by
:class:`ocs_workbench.io.reader.RunReader`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import BinaryIO

import pyarrow as pa
import pyarrow.parquet as pq

from ..config import Config
from ..errors import InputDataError, SchemaError, suggest
from .run import COLUMN_UNITS, REQUIRED_COLUMNS

__all__ = ["check_schema", "inspect_schema", "open_parquet", "short_message"]


def inspect_schema(path: str | os.PathLike[str], config: Config, *, columns_extra: Sequence[str] = ()) -> pa.Schema:
    """Check a run's schema against docs/data-format.md and the config, from the file footer only.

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
        metadata value that disagrees with docs/data-format.md.
    """
    fh, pf = open_parquet(path)
    try:
        schema = pf.schema_arrow
    finally:
        pf.close()
        fh.close()
    check_schema(str(path), schema, config, columns_extra)
    return schema


def check_schema(where: str, schema: pa.Schema, config: Config, columns_extra: Sequence[str] = ()) -> None:
    """Raise :class:`SchemaError` naming every problem of ``schema`` (see :func:`inspect_schema`);
    ``where`` (the file) starts the message."""
    names = list(schema.names)
    wanted: list[tuple[str, str, str | None]] = [(c, "required column", COLUMN_UNITS[c]) for c in REQUIRED_COLUMNS]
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


def open_parquet(path: str | os.PathLike[str]) -> tuple[BinaryIO, pq.ParquetFile]:
    """Open ``path`` read-only as ``(file, ParquetFile)`` (footer read, page checksums verified);
    the caller closes both. A missing, unreadable or non-Parquet file is an :class:`InputDataError`."""
    where = str(path)
    try:
        fh = open(path, "rb")  # closed by the caller
    except FileNotFoundError:
        raise InputDataError(f"{where}: file not found") from None
    except IsADirectoryError:
        raise InputDataError(f"{where}: not a readable Parquet file (it is a directory)") from None
    except OSError as exc:
        raise InputDataError(f"{where}: cannot open ({exc.strerror or exc})") from None
    try:
        pf = pq.ParquetFile(fh, page_checksum_verification=True, pre_buffer=False)
    except (pa.ArrowException, OSError, ValueError) as exc:
        fh.close()
        raise InputDataError(f"{where}: not a readable Parquet file ({short_message(exc)})") from None
    return fh, pf


def short_message(exc: BaseException) -> str:
    """First sentence of an exception's message, for a one-line error."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    text = text.split(". ")[0].rstrip(".")
    return text if len(text) <= 160 else text[:157] + "..."
