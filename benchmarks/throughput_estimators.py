"""Estimator throughput on one core: samples per second of ``estimate_run`` per frame mode (issue 4).

Simulates (in memory) a run of ``--rows`` samples at 5 kHz and times ``estimate_run`` on it,
``--repeat`` times per frame mode; prints the median rate and the ratio to the targets
(issue 19: measured ≥ 3e6 samples/s, free ≥ 1e6 samples/s; issue 4's were 1e6 and 3e5). Set
OMP/BLAS threads to 1 for one core (done below before numpy is imported).

The two-contact check (issue 16) is part of ``estimate_run``; its own time is printed too, on
the same run (one wire) and on one with overlaps on a quarter of its length (where the two-load
fit runs: it runs only where the one-load misfit lets two loads win). The two-load fit alone
(:func:`~ocs_workbench.estimate.twoload.fit_two_loads`, grid of position pairs and Gauss–Newton
on four unknowns) is priced per row on 20 000 rows of two loads with noise.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ocs_workbench.config import load_config  # noqa: E402
from ocs_workbench.estimate import twocontact  # noqa: E402
from ocs_workbench.estimate.estimator import estimate_run  # noqa: E402
from ocs_workbench.model.response import build_model  # noqa: E402
from ocs_workbench.simulate import simulate_run  # noqa: E402

TARGETS = {"measured": 3e6, "free": 1e6, "fixed": 3e6}  # issue 19


def _timed_two_contacts(times: list[float]):
    """``analyse_two_contacts`` that appends its wall time to ``times``."""
    inner = twocontact.analyse_two_contacts

    def timed(*args, **kwargs):
        t0 = time.perf_counter()
        out = inner(*args, **kwargs)
        times.append(time.perf_counter() - t0)
        return out

    return inner, timed


def two_load_price(cfg, model, rows: int = 20_000) -> float:
    """Seconds per row of ``fit_two_loads`` (spring bases known) on ``rows`` rows of two loads."""
    from ocs_workbench.estimate.pointload import GreenTable
    from ocs_workbench.estimate.twoload import fit_two_loads

    table = GreenTable(model, cfg.sensors.laser_x_m)
    half = cfg.slider.length_m / 2
    rng = np.random.default_rng(2)
    a1, a2 = rng.uniform(-0.45, -0.05, rows), rng.uniform(0.1, 0.45, rows)
    v = rng.uniform(40, 120, (rows, 1)) * table(a1) + rng.uniform(20, 80, (rows, 1)) * table(a2)
    v += rng.normal(0, 5e-6, v.shape)
    fit_two_loads(v[:100], table, a_range_m=(-half, half))  # warm-up
    t0 = time.perf_counter()
    fit_two_loads(v, table, a_range_m=(-half, half))
    return (time.perf_counter() - t0) / rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=500_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cfg = load_config(ROOT / "configs" / "default.toml")
    length = args.rows / 5000 * 160 / 3.6
    sim = simulate_run(cfg, length_m=length, speed_kmh=160, seed=1)
    time_s, lasers, frames = sim.ranges_m(cfg)
    print(f"{sim.n_samples:,} samples, 5 strip lasers, 2 frame lasers, dirt on")
    print(f"{'frame':<10}{'median s':>10}{'samples/s':>14}{'target':>12}{'ratio':>8}{'two-contact s':>15}")
    overlaps = [(c, 150.0, 0.25) for c in np.arange(50.0, length - 200.0, 600.0)]
    sim_ov = simulate_run(cfg, length_m=length, speed_kmh=160, seed=1, overlaps=overlaps)
    for mode in ("measured", "free"):
        m_cfg = dataclasses.replace(cfg, sensors=dataclasses.replace(cfg.sensors, frame_mode=mode))
        model = build_model(m_cfg)
        fr = frames if mode == "measured" else np.zeros((len(lasers), 0))
        times, two = [], []
        inner, timed = _timed_two_contacts(two)
        twocontact.analyse_two_contacts = timed
        try:
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                estimate_run(time_s, lasers, fr, m_cfg, model=model)
                times.append(time.perf_counter() - t0)
            _, lasers_ov, frames_ov = sim_ov.ranges_m(m_cfg)
            fr_ov = frames_ov if mode == "measured" else np.zeros((len(lasers_ov), 0))
            t0 = time.perf_counter()
            estimate_run(time_s, lasers_ov, fr_ov, m_cfg, model=model)
            with_ov = time.perf_counter() - t0
        finally:
            twocontact.analyse_two_contacts = inner
        med = statistics.median(times)
        rate = sim.n_samples / med
        print(f"{mode:<10}{med:>10.2f}{rate:>14,.0f}{TARGETS[mode]:>12,.0f}{rate / TARGETS[mode]:>8.2f}"
              f"{statistics.median(two[:-1]):>15.3f}")  # fmt: skip
        print(f"{'  overlaps':<10}{with_ov:>10.2f}{sim.n_samples / with_ov:>14,.0f}{'':>20}{two[-1]:>15.3f}"
              f"   ({len(overlaps)} zones of 150 m)")  # fmt: skip
    price = two_load_price(cfg, build_model(cfg))
    print(f"two-load fit alone: {price * 1e6:.1f} µs per row ({1 / price:,.0f} rows/s)")


if __name__ == "__main__":
    main()
