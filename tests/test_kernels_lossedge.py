"""The contact-loss edge model's compiled search (kernels/lossedge.py) against its numpy twin
(tests/lossedge_reference.py: ``np.linalg.lstsq`` per candidate, main before the kernel).

On the edges ``analyze`` meets in simulated runs with many contact losses (dirty lasers, both
moving frame modes, blocks) and on constructed fades to zero with noise (where the model decides):
every side's decision identical, every search's sum of squares, edge, level and break load within
1e-9 relative. A break's sub-row edge is not identified (docs/method.md#contact-loss): the ten
candidates between two rows are one fit, which the twin's ``lstsq`` ranks by its rounding; the
kernel (and the twin with ``first_of_group``) takes the group's first, as exact arithmetic
would — the loss's rows are the same either way.
"""

from __future__ import annotations

import math

import lossedge_reference as ref
import numpy as np
import pytest

from ocs_workbench.detect import contact_loss, loss_edges
from ocs_workbench.estimate.filters import lowpass
from ocs_workbench.pipeline import analyze
from ocs_workbench.simulate import simulate_run

FS = 5000.0
REL = 1e-9


def _rel(a: float, b: float) -> float:
    if a == b or (math.isnan(a) and math.isnan(b)):
        return 0.0
    return abs(a - b) / max(abs(a), abs(b))


def _loss_rows(edge: float | None, step: int) -> int | None:
    """The loss's first row (start side) or end (end side) a zero edge gives."""
    if edge is None or not math.isfinite(edge):
        return None
    return math.ceil(edge) if step < 0 else math.floor(edge) + 1


def _group(edge: float, step: int) -> int:
    """The rows an edge lies between, as the row after (end side) or before (start side) it."""
    return _loss_rows(edge, step)


def _check_sides(calls: list[tuple]) -> tuple[int, int, int]:
    """Every side: the kernel's decision equals the twin's, its searches within :data:`REL`. The
    twin ranking a break's tied candidates by ``lstsq``'s rounding (main before the kernel) finds
    the same sums of squares and levels and an edge between the same rows, so the same loss rows,
    except where its break load at the edge and the first candidate's lie on the two sides of
    :data:`BREAK_SHARE` of the level. Returns (sides, sides decided, sides so differing)."""
    decided = differ = 0
    for args in calls:
        searched: list[tuple] = []
        want = ref.zero_edge(*args, searched=searched)
        assert loss_edges.zero_edge(*args) == want
        decided += want is not None
        main: list[tuple] = []
        step = args[3]
        if _loss_rows(ref.zero_edge(*args, searched=main, first_of_group=False), step) != _loss_rows(want, step):
            differ += 1
            (*_, found), (*_, rounding) = searched[-1], main[-1]
            share = [found[3] > loss_edges.BREAK_SHARE * found[2], rounding[3] > loss_edges.BREAK_SHARE * rounding[2]]
            assert share in ([True, False], [False, True]), (found, rounding)
        for (y, row0, tab, span, step, floor_N, found), (*_, rounding) in zip(searched, main, strict=True):
            got = loss_edges.search(y, row0, tab, span, step, floor_N)
            assert max(_rel(a, b) for a, b in zip(found, got, strict=True)) <= REL, (found, got)
            assert _rel(found[0], rounding[0]) <= REL and _rel(found[2], rounding[2]) <= REL
            assert _group(found[1], step) == _group(rounding[1], step)
    return len(calls), decided, differ


@pytest.fixture(scope="module")
def many_losses(default_config, tmp_path_factory):
    """Two 400 m runs, 14 losses of 2–30 ms each, dirty lasers, overlaps, multi-laser hits."""
    d = tmp_path_factory.mktemp("manylosses")
    paths = []
    for seed, noise_um in ((7, 3.0), (8, 8.0)):
        rng = np.random.default_rng(seed)
        losses = [(40 + 24 * i, None, float(rng.uniform(0.002, 0.030))) for i in range(14)]
        sim = simulate_run(default_config, length_m=400, speed_kmh=160, seed=seed, noise_um=noise_um,
                           hard_spots=[], contact_losses=losses, overlaps=[(150.0, 60.0, 0.25)],
                           multi_spikes=6)  # fmt: skip
        paths.append(d / f"s{seed}.parquet")
        sim.write(paths[-1])
    return paths


@pytest.mark.parametrize(("mode", "run", "block_rows"), [("measured", 0, 8192), ("free", 1, 30000)])
def test_the_kernel_decides_every_side_of_a_run_as_the_twin(many_losses, default_config, free_config, mode, run,
                                                             block_rows, monkeypatch):  # fmt: skip
    cfg = default_config if mode == "measured" else free_config
    calls: list[tuple] = []
    real = contact_loss.zero_edge
    monkeypatch.setattr(contact_loss, "zero_edge", lambda *args: calls.append(args) or real(*args))  # a spy
    analyze(many_losses[run], cfg, block_rows=block_rows, keep_rows=False)
    sides, _, differ = _check_sides(calls)
    assert sides >= 20 and differ <= 1


def _fade(rng: np.random.Generator, n: int = 1500, t0: int = 600) -> tuple[np.ndarray, int]:
    """A load of 150–400 N fading to zero at 15–60 N/ms, no load for 3–20 ms, back by a rise or a step, smeared
    by the inertia band with coloured noise; returns (load, a row without load)."""
    level, rate = rng.uniform(150.0, 400.0), rng.uniform(15.0, 60.0) * 1000.0 / FS  # N per row
    fade = int(level / rate)
    p = np.full(n, level)
    p[t0 : t0 + fade] = level - rate * np.arange(fade)
    zero, dur = t0 + fade, int(rng.integers(15, 100))
    p[zero : zero + dur] = 0.0
    back = n - zero - dur
    p[zero + dur :] = level if rng.random() < 0.3 else np.minimum(level, rate * rng.uniform(0.5, 2.0) * np.arange(back))
    noise = lowpass(rng.normal(0.0, rng.uniform(1.0, 6.0), n), FS, 500.0)
    return np.maximum(lowpass(p + noise, FS, 300.0, 4), 0.0), zero + dur // 2


def test_the_kernel_decides_fades_to_zero_as_the_twin():
    """Loads that fade to zero (the model decides) or come back by a step (a break), with noise."""
    rng = np.random.default_rng(5)
    calls = []
    for _ in range(30):
        p, inside = _fade(rng)
        low = p <= 5.0
        if not low[inside]:
            continue
        s, e = inside, inside + 1
        while s > 0 and low[s - 1]:
            s -= 1
        while e < len(p) and low[e]:
            e += 1
        ok = np.ones(len(p), bool)
        calls += [(p, ok, s, -1, e - s, FS, 5.0, 300.0, 4), (p, ok, e, +1, e - s, FS, 5.0, 300.0, 4)]
    sides, decided, _ = _check_sides(calls)
    assert sides >= 40 and decided >= 10, (sides, decided)


def test_a_breaks_candidates_between_two_rows_are_one_fit():
    """Why ties: with a step column, an edge moved within a row only re-parametrises the model
    (the loaded rows are the same), so the ten sums of squares are equal but for rounding."""
    p = np.r_[np.full(60, 100.0), np.zeros(40)] + np.random.default_rng(1).normal(0.0, 1.0, 100)
    y = np.maximum(lowpass(p, FS, 300.0, 4), 0.0)[35:65]
    tab = loss_edges.responses(FS, 300.0, 4)
    rows = 35 + np.arange(30)
    sse = [ref.fit(tab[(10 - d) % 10][:, 58 - rows + (1 if d else 0) + 48].T, y, 5.0)[1] for d in range(1, 10)]
    assert max(sse) - min(sse) <= 1e-12 * max(sse) and max(sse) > 0.0
    one = ref.search(y, 35, tab, (58, 59), -1, 5.0)
    assert one[1] == 58.0 or one[1] == 58.1  # the first of its group, (57, 58] or (58, 59]
    assert loss_edges.search(y, 35, tab, (58, 59), -1, 5.0)[1] == one[1]


def test_candidates_outside_the_response_table_are_an_error():
    tab = loss_edges.responses(FS, 300.0, 4)
    y = np.full(80, 50.0)
    with pytest.raises(IndexError):
        ref.search(y, 0, tab, (20, 60), 1, 5.0)
    with pytest.raises(IndexError):
        loss_edges.search(y, 0, tab, (20, 60), 1, 5.0)


def test_the_least_squares_of_too_few_rows_is_nan_not_the_scratch():
    from ocs_workbench.kernels.lossedge import lstsq_rows

    rng = np.random.default_rng(3)
    a, y = rng.normal(size=(8, 3)), rng.normal(size=8)
    w, z, coef = np.full((8, 3), 7.0), np.full(8, 5.0), np.empty(3)
    sel = np.zeros(8, dtype=bool)
    sel[[1, 4]] = True  # two rows, three unknowns
    assert lstsq_rows(a, y, sel, 0, 3, coef, w, z) == 2
    assert np.isnan(coef).all()
    sel[[0, 6, 7]] = True  # five rows: the least-squares solution
    lstsq_rows(a, y, sel, 0, 3, coef, w, z)
    np.testing.assert_allclose(coef, np.linalg.lstsq(a[sel], y[sel], rcond=None)[0], rtol=1e-12)
