"""Atomic output, the one way every output is written: to a temporary name in the target
directory, then renamed (:func:`atomic_path` for a write in one block, :class:`AtomicFile` for
a file written over a whole streamed run; :func:`write_text` and :func:`write_json` on top).

A failed or interrupted write leaves no partial file under the final name, and an earlier output
of the same name survives until the new one is complete. Temporary files are created like any
output (0666 less the umask).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import OutputError


def ensure_out_dir(out_dir: str | Path) -> Path:
    """Create ``out_dir`` if needed and check it is writable (OutputError otherwise)."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out}: cannot create output directory ({exc.strerror or exc})") from None
    if not out.is_dir():
        raise OutputError(f"{out}: output path is not a directory")
    if not os.access(out, os.W_OK | os.X_OK):
        raise OutputError(f"{out}: output directory is not writable")
    return out


@contextlib.contextmanager
def atomic_path(final: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``final``; rename it to ``final`` when the block succeeds."""
    final = Path(final)
    tmp_path = final.with_name(f".{final.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:  # created like any output (0666 less the umask), not mkstemp's 0600
        with open(tmp_path, "x"):
            pass
    except OSError as exc:
        raise OutputError(f"{final.parent}: cannot write outputs ({exc.strerror or exc})") from None
    try:
        yield tmp_path
        os.replace(tmp_path, final)
    except OSError as exc:
        tmp_path.unlink(missing_ok=True)
        raise OutputError(f"{final}: cannot write ({exc.strerror or exc})") from None
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


class AtomicFile:
    """A temporary path beside ``final`` (:attr:`tmp`, created empty) kept until :meth:`commit`
    renames it to ``final`` or :meth:`discard` removes it: for outputs written block by block."""

    def __init__(self, final: str | Path) -> None:
        self.final = Path(final)
        self._context = atomic_path(self.final)
        self.tmp = self._context.__enter__()
        self._open = True

    def commit(self) -> Path:
        """Rename the temporary file to the final name (OutputError when that fails)."""
        if self._open:
            self._open = False
            self._context.__exit__(None, None, None)
        return self.final

    def discard(self) -> None:
        """Remove the temporary file (nothing after :meth:`commit`)."""
        if self._open:
            self._open = False
            with contextlib.suppress(RuntimeError):
                self._context.__exit__(RuntimeError, RuntimeError("discarded"), None)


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


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json(path: str | Path, data: dict[str, Any]) -> Path:
    """Write ``data`` as indented JSON (NaN → null) atomically."""
    return write_text(path, json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n")
