"""Files of ``ocsw calibrate``: the holds CSV in, the calibrated config TOML out.

The holds CSV has one row per static hold with the columns ``start_s``, ``end_s`` (the hold
window, seconds since run start), ``force_N`` (the weight, N, > 0) and ``x_m`` (its position
across the strip, m from the centre); other columns (a label, a note) are ignored, as are blank
lines and lines starting with ``#``.

The calibrated config is the input TOML **edited in place**: only the values of the fitted keys
change (``[slider] bending_stiffness_Nm2``, ``spring_stiffness_N_m``, ``spring_positions_m``), with
their comments, the layout and every other line kept byte for byte, plus one comment line above
``[slider]`` naming the calibration run, its sha256 and the date it was taken (from the run's
``ocsw.started_at`` metadata, never the clock). The result is re-parsed and checked to differ
from the input in exactly those values before it is written (atomically).
"""

from __future__ import annotations

import copy
import csv
import math
import os
import re
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..calibrate import CalibrationResult, Holds, label
from ..config import config_from_dict
from ..errors import ConfigError, InputDataError, suggest
from .atomic import atomic_path

__all__ = [
    "HOLD_COLUMNS",
    "calibration_comment",
    "read_holds_csv",
    "rewrite_toml_values",
    "write_calibrated_config",
]

#: Required columns of the holds CSV.
HOLD_COLUMNS = ("start_s", "end_s", "force_N", "x_m")
#: Decimals written per fitted key (1 mN/m, 1 mN m², 1 µm).
_DECIMALS = {"bending_stiffness_Nm2": 3, "spring_stiffness_N_m": 3, "spring_positions_m": 6}
#: First characters of the comment line this module adds.
COMMENT_PREFIX = "# ocsw calibrate:"


# --------------------------------------------------------------------------- holds CSV


def read_holds_csv(path: str | os.PathLike[str]) -> Holds:
    """Read a holds CSV into :class:`~ocs_workbench.calibrate.Holds` (values not yet validated
    against a run or strip: :func:`~ocs_workbench.calibrate.calibrate` does that).

    Raises
    ------
    InputDataError
        File missing or unreadable; a required column missing (the nearest header name is
        suggested); a value that is not a number (naming the hold row and line); no rows.
    """
    where = str(path)
    try:
        with open(path, encoding="utf-8-sig", newline="") as fh:
            lines = list(enumerate(csv.reader(fh), start=1))
    except FileNotFoundError:
        raise InputDataError(f"{where}: holds file not found") from None
    except IsADirectoryError:
        raise InputDataError(f"{where}: holds file is a directory") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputDataError(f"{where}: cannot read the holds CSV ({exc})") from None
    rows = [(n, r) for n, r in lines if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    if not rows:
        raise InputDataError(
            f"{where}: empty holds file; expected a header {','.join(HOLD_COLUMNS)} and one row per hold"
        )
    header_line, header = rows[0]
    names = [h.strip() for h in header]
    missing = [c for c in HOLD_COLUMNS if c not in names]
    if missing:
        unclaimed = [n for n in names if n not in HOLD_COLUMNS]
        parts = [f"'{c}'{suggest(c, unclaimed)}" for c in missing]
        raise InputDataError(
            f"{where}: missing column(s) {', '.join(parts)} in the header (line {header_line}); "
            f"the holds CSV needs {', '.join(HOLD_COLUMNS)}"
        )
    index = {c: names.index(c) for c in HOLD_COLUMNS}
    values: list[list[float]] = []
    line_no: list[int] = []
    for k, (n, r) in enumerate(rows[1:], start=1):
        vals = []
        for c in HOLD_COLUMNS:
            cell = r[index[c]].strip() if index[c] < len(r) else ""
            try:
                v = float(cell)
            except ValueError:
                raise InputDataError(
                    f"{where}: hold row {k} (line {n}): column '{c}' is not a number: {cell!r}"
                ) from None
            if not math.isfinite(v):
                raise InputDataError(f"{where}: hold row {k} (line {n}): column '{c}' must be finite, got {cell!r}")
            vals.append(v)
        values.append(vals)
        line_no.append(n)
    if not values:
        raise InputDataError(f"{where}: the holds file has a header but no holds")
    data = np.asarray(values, dtype=float)
    return Holds(
        start_s=data[:, 0],
        end_s=data[:, 1],
        force_N=data[:, 2],
        x_m=data[:, 3],
        row=np.arange(1, len(values) + 1),
        line=np.asarray(line_no, dtype=int),
        source=where,
    )


# --------------------------------------------------------------------------- TOML in place

_HEADER = re.compile(r"^\s*(\[\[?)\s*([^\[\]#]+?)\s*(\]\]?)\s*(#.*)?$")
_ARRAY_VALUE = re.compile(r"^\s*[A-Za-z0-9_\-\"'. ]+?\s*=\s*(?=\[)")


def _table_name(raw: str) -> str:
    parts = [p.strip().strip('"').strip("'") for p in raw.split(".")]
    return ".".join(parts)


def _format_number(value: float, decimals: int) -> str:
    r = round(float(value), decimals)
    text = repr(r)
    if "e" in text or "E" in text:
        text = f"{r:.{decimals}f}"
    if "." not in text:
        text += ".0"
    return text


def format_value(key: str, value: float | Sequence[float]) -> str:
    """TOML text of a fitted value (floats, rounded to 1 µm / 1 mN m² / 1 mN/m)."""
    decimals = _DECIMALS.get(key, 9)
    if isinstance(value, list | tuple | np.ndarray):
        return "[" + ", ".join(_format_number(v, decimals) for v in value) + "]"
    return _format_number(float(value), decimals)


def _value_end(lines: list[str], i: int, start: int) -> tuple[int, int]:
    """End (line, column) of the TOML value starting at ``lines[i][start]`` (exclusive)."""
    line = lines[i]
    if line[start] != "[":
        body = line[start:].rstrip("\r\n")
        cut = body.find("#")
        body = body if cut < 0 else body[:cut]
        return i, start + len(body.rstrip())
    depth, quote = 0, ""
    j, col = i, start
    while j < len(lines):
        text = lines[j]
        while col < len(text):
            ch = text[col]
            if quote:
                if ch == "\\" and quote == '"':
                    col += 2
                    continue
                if ch == quote:
                    quote = ""
            elif ch in "\"'":
                quote = ch
            elif ch == "#":
                break
            elif ch == "[":
                depth += 1
            elif ch == "]":
                depth -= 1
                if depth == 0:
                    return j, col + 1
            col += 1
        j, col = j + 1, 0
    raise ConfigError("unterminated array")


def rewrite_toml_values(
    text: str,
    table: str,
    updates: Mapping[str, Any],
    *,
    comment: str | None = None,
    where: str = "<config>",
) -> str:
    """Replace the values of ``updates``' keys in ``[table]`` of a TOML text, keeping everything
    else byte-identical (inline comments after a value included), and insert ``comment`` as its
    own line above the ``[table]`` header.

    Values are numbers or lists of numbers; a multi-line array is replaced by a one-line array.

    Raises
    ------
    ConfigError
        A key is not found as ``key = value`` directly under ``[table]`` (dotted or inline-table
        spellings cannot be edited in place).
    """
    lines = text.splitlines(keepends=True)
    newline = "\r\n" if "\r\n" in text else "\n"
    current = ""
    header_at: int | None = None
    found: dict[str, tuple[int, int, int, int]] = {}
    in_string = ""
    patterns = {
        key: re.compile(
            r"^(\s*)(?:" + re.escape(key) + r"|\"" + re.escape(key) + r"\"|'" + re.escape(key) + r"')\s*=\s*"
        )
        for key in updates
    }
    i = 0
    while i < len(lines):
        line = lines[i]
        if in_string:
            if line.count(in_string) % 2 == 1:
                in_string = ""
            i += 1
            continue
        for delim in ('"""', "'''"):
            if line.count(delim) % 2 == 1:
                in_string = delim
        if in_string:
            i += 1
            continue
        m = _HEADER.match(line)
        if m and m.group(1) in ("[", "[[") and len(m.group(1)) == len(m.group(3)):
            current = _table_name(m.group(2))
            if current == table and m.group(1) == "[" and header_at is None:
                header_at = i
            i += 1
            continue
        hit = False
        if current == table:
            for key, pat in patterns.items():
                km = pat.match(line)
                if km:
                    start = km.end()
                    end_line, end_col = _value_end(lines, i, start)
                    found[key] = (i, start, end_line, end_col)
                    i, hit = end_line, True
                    break
        if not hit:
            am = _ARRAY_VALUE.match(line)
            if am:  # skip any multi-line array, so that its lines are not taken for headers
                i = _value_end(lines, i, am.end())[0]
        i += 1
    missing = [k for k in updates if k not in found]
    if missing or header_at is None:
        key = missing[0] if missing else next(iter(updates))
        raise ConfigError(
            f"{where}: cannot find '{key} = ...' under a [{table}] header to rewrite it in place; write it as "
            f"'{key} = value' in the [{table}] table"
        )
    out = list(lines)
    for key in sorted(found, key=lambda k: -found[k][0]):  # bottom up: line numbers stay valid
        i, start, end_line, end_col = found[key]
        value = format_value(key, updates[key])
        rest = out[end_line][end_col:]
        gap = len(rest) - len(rest.lstrip(" \t"))
        if end_line == i and gap and rest[gap:].startswith("#"):  # keep an aligned comment's column
            rest = " " * max(1, gap - (len(value) - (end_col - start))) + rest[gap:]
        new = out[i][:start] + value + rest
        out[i : end_line + 1] = [new]
    if comment is not None:
        out.insert(header_at, comment.rstrip("\r\n") + newline)
    return "".join(out)


def calibration_comment(
    run_name: str, sha256: str, metadata: Mapping[str, str], result: CalibrationResult | None = None
) -> str:
    """The provenance comment line: run file, its sha256, the date it was taken (run metadata)."""
    taken = metadata.get("started_at")
    date = f"taken {taken}" if taken else "date not recorded (no ocsw.started_at in the run)"
    run_id = metadata.get("run_id")
    rid = f", run_id {run_id}" if run_id else ""
    text = f"{COMMENT_PREFIX} {run_name} (sha256 {sha256}{rid}) {date}"
    if result is not None:
        fitted = [label(n) for n, f in result.fitted.items() if f and not n.startswith("zero_")]
        text += f"; fitted {', '.join(fitted)}; rms residual {result.rms_um:.3g} um"
    return text


def _expected(old: dict[str, Any], table: str, updates: Mapping[str, Any]) -> dict[str, Any]:
    want = copy.deepcopy(old)
    for key, value in updates.items():
        want[table][key] = tomllib.loads(f"v = {format_value(key, value)}")["v"]
    return want


def write_calibrated_config(
    config_path: str | os.PathLike[str],
    out_path: str | os.PathLike[str],
    result: CalibrationResult,
    *,
    run_name: str,
    run_sha256: str,
    run_metadata: Mapping[str, str],
) -> Path:
    """Write ``config_path`` with the calibrated values to ``out_path`` (atomically).

    Returns
    -------
    Path
        ``out_path``.

    Raises
    ------
    ConfigError
        The config cannot be read, or the fitted keys cannot be edited in place, or the result
        does not validate.
    """
    src = Path(config_path)
    try:
        raw = src.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{src}: config file not found") from None
    except OSError as exc:
        raise ConfigError(f"{src}: cannot read config ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
        old = tomllib.loads(text)
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{src}: not valid TOML: {exc}") from None
    updates = result.config_updates()
    comment = calibration_comment(run_name, run_sha256, run_metadata, result)
    new_text = rewrite_toml_values(text, "slider", updates, comment=comment, where=str(src))
    new = tomllib.loads(new_text)
    if new != _expected(old, "slider", updates):  # pragma: no cover - a bug in the in-place editor
        raise RuntimeError(f"{src}: the in-place TOML edit changed more than the fitted values")
    config_from_dict(new, source=str(out_path))
    out = Path(out_path)
    with atomic_path(out) as tmp:
        tmp.write_bytes(new_text.encode("utf-8"))
    return out
