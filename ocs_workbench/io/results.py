"""Writing ``<stem>.results.parquet`` block by block (``docs/data-format.md``): one row group per
block, unit field metadata, the run's ``ocsw.*`` metadata, page checksums; atomically."""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import OutputError
from .atomic import AtomicFile
from .outputs import RESULT_UNITS

__all__ = ["ResultsWriter", "arrow_column"]

#: A str column with more distinct values than this is converted by ``pa.array`` (row by row).
MAX_LEVELS = 16
#: ...and so is a str column of fewer rows: the take needs ``pyarrow.compute`` (~60 ms to import,
#: once), which pays from a few blocks of rows on (``pa.array``: ~11 ms per 65,536 rows).
MIN_ROWS_BY_CODES = 65_536


def arrow_column(values: np.ndarray) -> pa.Array:
    """One results column (n,) as an Arrow array, equal to ``pa.array(values)``.

    Numeric and bool columns are ``pa.array``'s (no copy for numbers). A str column (numpy
    ``U``, e.g. ``frame_source``) repeats a few values: converted row by row it costs ~25 ms per
    131,072 rows, so it is built from codes instead, its distinct values taken by index (the
    same string array, values and type: ~2 ms); with more than :data:`MAX_LEVELS` distinct
    values, a NUL in one, or fewer than :data:`MIN_ROWS_BY_CODES` rows it is ``pa.array``'s.
    """
    if values.dtype.kind != "U" or values.ndim != 1 or len(values) < MIN_ROWS_BY_CODES:
        return pa.array(values)
    codes = np.empty(len(values), dtype=np.int8)
    todo = np.ones(len(values), dtype=bool)
    levels: list[str] = []
    first = 0
    while len(levels) < MAX_LEVELS:
        same = values == values[first]
        codes[same] = len(levels)
        levels.append(str(values[first]))
        todo &= ~same
        first = int(np.argmax(todo))
        if not todo[first]:
            if any("\x00" in level for level in levels):  # pa.array ends a numpy str at a NUL
                break
            import pyarrow.compute as pc  # here: only runs long enough to gain import it

            return pc.take(pa.array(levels, type=pa.string()), pa.array(codes))
    return pa.array(values)


class ResultsWriter:
    """``results.parquet`` written in blocks of rows: :meth:`write` each, then :meth:`close`
    (renamed into place) or :meth:`abort` (nothing left behind)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file: AtomicFile | None = None
        self._writer: pq.ParquetWriter | None = None

    def write(self, columns: dict[str, np.ndarray], metadata: dict[str, str]) -> None:
        """One row group of ``columns`` (each shape (n,)); ``metadata``: the file's key/values,
        taken from the first block."""
        if self._writer is None:
            fields = [pa.field(name, arrow_column(v[:1]).type, metadata={"unit": RESULT_UNITS[name]}
                               if name in RESULT_UNITS else None) for name, v in columns.items()]  # fmt: skip
            schema = pa.schema(fields, metadata={k.encode(): str(v).encode() for k, v in metadata.items()})
            self._file = AtomicFile(self.path)
            try:
                # float columns do not repeat: dictionary encoding only costs time (2x the write);
                # the string columns (frame_source) repeat a few values
                strings = [f.name for f in fields if pa.types.is_string(f.type)]
                self._writer = pq.ParquetWriter(
                    self._file.tmp, schema, write_page_checksum=True, use_dictionary=strings or False
                )
            except OSError as exc:
                self._file.discard()
                raise OutputError(f"{self.path}: cannot write ({exc})") from None
        n = len(next(iter(columns.values())))
        batch = pa.record_batch([arrow_column(v) for v in columns.values()], schema=self._writer.schema)
        self._writer.write_batch(batch, row_group_size=n)

    def close(self) -> None:
        """Finish the file and rename it into place."""
        if self._writer is not None and self._file is not None:
            self._writer.close()
            self._file.commit()

    def abort(self) -> None:
        """Drop the file being written."""
        if self._writer is not None:
            with contextlib.suppress(Exception):  # already failing; the temporary file goes anyway
                self._writer.close()
        if self._file is not None:
            self._file.discard()
