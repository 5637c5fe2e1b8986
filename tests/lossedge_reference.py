"""The numpy twin of the contact-loss edge model's search (main before the kernel,
``ocs_workbench.kernels.lossedge``): ``np.linalg.lstsq`` per candidate and model, and the side's
decision as :func:`ocs_workbench.detect.loss_edges.zero_edge` takes it. The reference of
tests/test_kernels_lossedge.py only."""

from __future__ import annotations

import math

import numpy as np

from ocs_workbench.detect import loss_edges as le


def fit(a: np.ndarray, y: np.ndarray, floor_N: float) -> tuple[np.ndarray, float]:
    """Least squares of ``y`` on the columns of ``a``; rows at or below ``floor_N`` enter only
    where the model exceeds the floor. Returns (coefficients, sum of squares)."""
    low = y <= floor_N
    use = ~low
    coef = np.linalg.lstsq(a[use], y[use], rcond=None)[0]
    for _ in range(2):
        over = low & (a @ coef > floor_N)
        if not over.any():
            break
        use2 = use | over
        coef = np.linalg.lstsq(a[use2], np.where(low, floor_N, y)[use2], rcond=None)[0]
    m = np.maximum(a @ coef, 0.0)
    r = np.where(low, np.maximum(m - floor_N, 0.0), y - m)
    return coef, float(r @ r)


def search(y, row0, tab, span, step, floor_N, first_of_group=True):
    """(sum of squares, edge row, load at the window's outer end, the break's load at the edge) as
    :func:`ocs_workbench.detect.loss_edges.search`, one ``lstsq`` per candidate and model."""
    rows = row0 + np.arange(len(y))
    outer = -1 if step > 0 else 0
    best = {True: (math.inf, math.nan, 0.0), False: (math.inf, math.nan, 0.0)}
    step_N = math.inf  # the break fit's load at its edge
    half = (tab.shape[2] - 1) // 2
    seen = span[0] - 2
    for e_int in range(*span):
        for d in range(le.FRAC):
            if step < 0:  # loaded before e_int + d/FRAC: the table mirrored
                dd, idx = (le.FRAC - d) % le.FRAC, e_int - rows + (1 if d else 0) + half
            else:
                dd, idx = d, rows - e_int + half
            a = tab[dd][:, idx].T
            group = e_int - 1 if step < 0 and d == 0 else e_int
            for brk in (True, False):
                if brk and first_of_group and group == seen:
                    continue
                coef, sse = fit(a if brk else a[:, 1:], y, floor_N)
                if brk and coef[0] < 0:
                    continue
                seen = group if brk else seen
                flat = coef[-1] < -le.FLATTEN * coef[-2] / (1000.0 * le.WINDOW_S)  # the fade part levels off
                if flat and not brk:
                    continue  # a "fade" levelling off within the window is a smeared step
                if sse < best[brk][0]:  # the model's load at the window's outer end
                    level = float(a[outer] @ (coef if brk else np.r_[0.0, coef]))
                    best[brk] = (sse, e_int + d / le.FRAC, level)
                    step_N = (math.inf if flat else float(coef[0])) if brk else step_N
    var = max(best[True][0] / max(len(rows) - 3, 1), le.VAR_MIN_N2)
    if best[True][0] < best[False][0] - le.KAPPA * var:
        return (*best[True], step_N)
    return (*best[False], 0.0)


def zero_edge(p, ok, i, step, inner, fs_hz, enter_N, band_hz, order, searched=None, first_of_group=True):
    """:func:`ocs_workbench.detect.loss_edges.zero_edge` on :func:`search`; each search's inputs
    and result are appended to ``searched`` (a list) when given."""
    n_out, n_in = round(le.WINDOW_S * fs_hz), min(round(le.SEARCH_IN_S * fs_hz), inner)
    rows = np.arange(i - n_out, i + n_in) if step < 0 else np.arange(i - n_in, i + n_out)
    if rows[0] < 0 or rows[-1] >= len(p) or not ok[rows].all():
        return None
    y = p[rows]
    if (y > enter_N).sum() < 6:
        return None
    tab = le.responses(float(fs_hz), float(band_hz), int(order))
    out = round(le.SEARCH_OUT_S * fs_hz)
    span = (i - out, i + n_in) if step < 0 else (i - n_in, i + out)
    sse, edge, level, step_N = found = search(y, int(rows[0]), tab, span, step, enter_N, first_of_group)
    if searched is not None:
        searched.append((y, int(rows[0]), tab, span, step, enter_N, found))
    floor = le.FLOOR_SIGMAS * math.sqrt(sse / len(rows))
    if floor > enter_N and (y > floor).sum() >= 6:
        sse, edge, level, step_N = found = search(y, int(rows[0]), tab, span, step, floor, first_of_group)
        if searched is not None:
            searched.append((y, int(rows[0]), tab, span, step, floor, found))
    rms = math.sqrt(sse / len(rows))
    if (
        step_N > le.BREAK_SHARE * level
        or not math.isfinite(edge)
        or level < max(le.LEVEL_SNR * rms, le.LEVEL_ENTERS * enter_N)
    ):
        return None
    return edge
