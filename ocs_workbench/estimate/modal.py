"""The strip's motion in a few shapes: coordinates in a basis from the lasers that were measured.

Used by the estimators for the modal (inertia and damping) correction and to bridge missing
lasers so that quantities derived from all lasers do not jump when one drops out.
"""

from __future__ import annotations

import numpy as np

from ..model.fe import StripModel
from .patterns import code_groups, finite_codes
from .pointload import GreenTable


def fill_rows(x: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Linear interpolation over rows where ``ok`` is False (per column), so filters can run."""
    x = np.array(x, dtype=float, copy=True)
    if ok.all():
        return x
    if not ok.any():
        x[:] = 0.0
        return x
    idx = np.arange(len(x))
    if x.ndim == 1:
        return np.interp(idx, idx[ok], x[ok])
    for j in range(x.shape[1]):
        x[:, j] = np.interp(idx, idx[ok], x[ok, j])
    return x


def filter_reach_rows(fs_hz: float, band_hz: float, order: int, decay: float = 80.0) -> int:
    """Rows after which a zero-phase Butterworth low-pass (:func:`.filters.lowpass`) has decayed
    by e^-decay: its slowest pole pair decays at 2π·band·sin(π/2N) per second (the bilinear
    transform's prewarping only makes it faster), plus the odd padding's 12·(2·N/2 + 1) rows."""
    rate = 2 * np.pi * min(band_hz, fs_hz / 2) / fs_hz * np.sin(np.pi / (2 * order))
    return int(np.ceil(decay / rate)) + 12 * (2 * (order // 2) + 1)


def row_windows(rows: np.ndarray, margin: int) -> list[tuple[int, int]]:
    """The row ranges [a, b) covering the rows ``rows`` (n,) bool with ``margin`` rows either side,
    overlapping ones merged."""
    n = len(rows)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], rows.view(np.int8), [0]])))
    out: list[tuple[int, int]] = []
    for a, b in zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True):
        a, b = max(a - margin, 0), min(b + margin, n)
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], b)
        else:
            out.append((a, b))
    return out


def basis_coordinates(values: np.ndarray, psi_l: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares coordinates of each row of ``values`` (n, L; NaN = missing) in ``psi_l``
    (L, k), grouped by laser pattern. Returns (coords (n, k), solved (n,) bool)."""
    n = values.shape[0]
    k = psi_l.shape[1]
    out = np.zeros((n, k))
    solved = np.zeros(n, dtype=bool)
    for cols, rows in code_groups(finite_codes(values)[0], values.shape[1], k):
        if rows is None:
            out = values @ np.linalg.pinv(psi_l).T
            solved[:] = True
        else:
            out[rows] = values[np.ix_(rows, cols)] @ np.linalg.pinv(psi_l[cols]).T
            solved[rows] = True
    return out, solved


def shape_basis(model: StripModel, x_l: np.ndarray, k: int = 4) -> np.ndarray:
    """A smooth basis for the strip's shape at the lasers: [1, x] and the principal bending shapes
    of a point load anywhere on the strip (after the rigid part is removed), shape (L, k)."""
    half = model.slider.length_m / 2
    g = GreenTable(model, x_l)(np.linspace(-half, half, 101)).T  # (L, 101)
    rigid = np.stack([np.ones_like(x_l), x_l], axis=1)
    q, _ = np.linalg.qr(rigid)
    bend = g - q @ (q.T @ g)
    u, _, _ = np.linalg.svd(bend, full_matrices=False)
    return np.concatenate([rigid, u[:, : max(k - 2, 0)]], axis=1)[:, :k]


def fill_missing_lasers(values: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """Fill NaN lasers of each row from the valid ones through a shape basis (L, k), so that
    quantities derived from all lasers do not jump when the set of valid lasers changes.

    Rows are grouped by pattern; with fewer valid lasers than ``k`` the basis is truncated; rows
    with fewer than 2 valid lasers stay NaN. Nothing to fill: ``values`` itself (not a copy).
    """
    out = values
    n_l = values.shape[1]
    for cols, rows in code_groups(finite_codes(values)[0], n_l, 2):
        if len(cols) == n_l:
            continue
        if out is values:
            out = values.copy()
        miss = np.setdiff1d(np.arange(n_l), cols)
        k = min(basis.shape[1], len(cols))
        coef = values[np.ix_(rows, cols)] @ np.linalg.pinv(basis[cols, :k]).T
        out[np.ix_(rows, miss)] = coef @ basis[miss, :k].T
    return out
