"""Numpy references of the fits' vectorised and compiled paths, for the tests only.

:func:`grid_pick_loop` is the two-load grid pick as it was first written: one
:func:`~ocs_workbench.estimate.twoload.forces_at` call per pair of grid positions.
"""

from __future__ import annotations

import numpy as np

from ocs_workbench.estimate.twoload import forces_at


def grid_pick_loop(v, g, gi, gj, with_offset):
    """The first pair of least residual with both forces ≥ 0 per row of ``v`` (m, L), and whether
    one is: pair by pair over ``gi``, ``gj`` (k,) into the grid's G ``g`` (n_grid, L)."""
    best = np.full(len(v), np.inf)
    k_best = np.zeros(len(v), dtype=np.int64)
    for k in range(len(gi)):
        p1, p2, rss = forces_at(v, np.broadcast_to(g[gi[k]], v.shape), np.broadcast_to(g[gj[k]], v.shape), with_offset)
        rss = np.where((p1 >= 0) & (p2 >= 0), rss, np.inf)
        better = rss < best
        best[better], k_best[better] = rss[better], k
    return k_best, np.isfinite(best)
