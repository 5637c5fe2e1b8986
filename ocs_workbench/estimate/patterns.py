"""Rows grouped by which lasers are valid: every per-sample solve is vectorised per group.

A run has a handful of validity patterns (all lasers; one laser out for a dropout; …), so a
solve loops over patterns, not samples. The all-valid group usually holds nearly every row and
is passed as ``rows=None`` (no gather, no copy).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from ..kernels.patterns import finite_codes_rows, pattern_codes_rows, rows_by_code


def pattern_codes(ok: np.ndarray) -> np.ndarray:
    """Bit pattern of the valid columns of each row: bit j set when ``ok[:, j]``.

    Parameters
    ----------
    ok : ndarray of bool, shape (n, n_lasers), n_lasers ≤ 62

    Returns
    -------
    ndarray of int64, shape (n,)
    """
    n_l = ok.shape[1]
    if n_l > 62:
        raise ValueError(f"at most 62 lasers, got {n_l}")
    return pattern_codes_rows(np.ascontiguousarray(ok, dtype=bool))  # compiled, one pass


def pattern_groups(ok: np.ndarray, min_valid: int = 0) -> Iterator[tuple[np.ndarray, np.ndarray | None]]:
    """Yield ``(cols, rows)`` per validity pattern with at least ``min_valid`` valid columns.

    ``cols`` are the valid column indices (ascending); ``rows`` the row indices of the group, or
    ``None`` when the group is every row and every column (use the arrays as they are).
    """
    return code_groups(pattern_codes(ok), ok.shape[1], min_valid)


def finite_codes(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``pattern_codes(np.isfinite(v))`` and ``np.isfinite(v).sum(axis=1)`` (each (n,) int64) of
    ``v`` (n, L) float, L ≤ 62, in one compiled pass."""
    if v.shape[1] > 62:
        raise ValueError(f"at most 62 lasers, got {v.shape[1]}")
    return finite_codes_rows(v)


def code_groups(codes: np.ndarray, n_l: int, min_valid: int = 0) -> Iterator[tuple[np.ndarray, np.ndarray | None]]:
    """:func:`pattern_groups` from the rows' codes (n,) (:func:`pattern_codes`) of ``n_l`` columns."""
    full = (1 << n_l) - 1
    if n_l > 16:
        present = np.unique(codes)
        for code in present.tolist():
            cols = np.flatnonzero((code >> np.arange(n_l)) & 1)
            if len(cols) >= min_valid:
                yield cols, (None if code == full and len(present) == 1 else np.flatnonzero(codes == code))
        return
    counts, start, order = rows_by_code(codes, 1 << n_l)  # one counting sort, not a pass per pattern
    present = np.flatnonzero(counts)
    for code in present.tolist():
        cols = np.flatnonzero((code >> np.arange(n_l)) & 1)
        if len(cols) < min_valid:
            continue
        if code == full and len(present) == 1:
            yield cols, None
        else:
            yield cols, order[start[code] : start[code] + counts[code]]
