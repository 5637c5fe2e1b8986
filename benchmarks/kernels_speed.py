"""Compiled kernels (issue 19): estimators alone before/after, compile time and a cached start.

Before/after: the estimators of this tree and of an older commit (``--before``, exported with
``git archive`` into a temporary directory) on the same simulated run, one core
(``OPENBLAS_NUM_THREADS=1``), alternating fresh processes round by round (``--repeat`` rounds),
so a busy machine slows both alike; each process warms up once (compiling or loading the
kernels) and then times ``estimate_run`` per frame mode. Prints medians and the ratio.

Start-up: ``ocsw analyze`` of a tiny simulated run (2 s at 5 kHz), once with an empty numba
cache (``NUMBA_CACHE_DIR`` a fresh directory: the first run on a machine compiles) and then
``--repeat`` times cached. Usage: ``python benchmarks/kernels_speed.py [--rows 500000]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import dataclasses, json, sys, time
import numpy as np
from ocs_workbench.config import load_config
from ocs_workbench.estimate.estimator import estimate_run
from ocs_workbench.model.response import build_model
from ocs_workbench.simulate import simulate_run
rows = int(sys.argv[1])
cfg = load_config("configs/default.toml")
sim = simulate_run(cfg, length_m=rows / 5000 * 160 / 3.6, speed_kmh=160, seed=1)
time_s, lasers, frames = sim.ranges_m(cfg)
out = {"rows": len(time_s)}
for mode in ("measured", "free"):
    m_cfg = dataclasses.replace(cfg, sensors=dataclasses.replace(cfg.sensors, frame_mode=mode))
    model = build_model(m_cfg)
    fr = frames if mode == "measured" else np.zeros((len(lasers), 0))
    estimate_run(time_s[:20000], lasers[:20000], fr[:20000], m_cfg, model=model)  # warm-up
    t0 = time.perf_counter()
    estimate_run(time_s, lasers, fr, m_cfg, model=model)
    out[mode] = time.perf_counter() - t0
print(json.dumps(out))
"""


def _env(tree: Path, **extra: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", **extra}
    return env


def estimators(tree: Path, rows: int) -> dict:
    proc = subprocess.run([sys.executable, "-c", CHILD, str(rows)], cwd=tree, env=_env(tree), capture_output=True,
                          text=True, check=True)  # fmt: skip
    return json.loads(proc.stdout.strip().splitlines()[-1])


def analyze_start(tree: Path, run: Path, out: Path, cache: Path) -> float:
    code = "import sys; from ocs_workbench.cli.main import main; sys.argv = ['ocsw'] + sys.argv[1:]; main()"
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", code, "analyze", str(run), "--out-dir", str(out)], cwd=tree,
                   env=_env(tree, NUMBA_CACHE_DIR=str(cache)), capture_output=True, text=True, check=True)  # fmt: skip
    return time.perf_counter() - t0


def export_tree(rev: str, dest: Path) -> Path:
    """The files of commit ``rev`` exported into ``dest`` (``git archive``), for a before/after run."""
    dest.mkdir()
    archive = subprocess.run(["git", "archive", rev], cwd=ROOT, capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=500_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--before", default="174b34f", help="commit before the kernels")
    args = ap.parse_args()
    print(f"{os.uname().nodename}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory() as tmp:
        old = export_tree(args.before, Path(tmp) / "before")
        times = {"before": [], "after": []}
        for _ in range(args.repeat):
            times["before"].append(estimators(old, args.rows))
            times["after"].append(estimators(ROOT, args.rows))
        n = times["after"][0]["rows"]
        print(f"\nestimators alone, one core, {n:,} rows, medians of {args.repeat} (alternating processes)")
        print(f"{'frame':<10}{'before s':>10}{'after s':>10}{'before M/s':>12}{'after M/s':>11}{'speed-up':>10}")
        for mode in ("measured", "free"):
            b = statistics.median(t[mode] for t in times["before"])
            a = statistics.median(t[mode] for t in times["after"])
            print(f"{mode:<10}{b:>10.2f}{a:>10.2f}{n / b / 1e6:>12.3f}{n / a / 1e6:>11.3f}{b / a:>10.2f}")
        run, out = Path(tmp) / "tiny.parquet", Path(tmp) / "out"
        code = "import sys; from ocs_workbench.cli.main import main; sys.argv = ['ocsw'] + sys.argv[1:]; main()"
        subprocess.run([sys.executable, "-c", code, "simulate", str(run), "--length-m", "90"], cwd=ROOT,
                       env=_env(ROOT), capture_output=True, check=True)  # fmt: skip
        cache = Path(tmp) / "numba-cache"
        first = analyze_start(ROOT, run, out, cache)
        cached = [analyze_start(ROOT, run, out, cache) for _ in range(args.repeat)]
        before = [analyze_start(old, run, out, cache) for _ in range(args.repeat)]
        c, b = statistics.median(cached), statistics.median(before)
        print(f"\nocsw analyze, tiny run (90 m): first (compiling) {first:.2f} s, cached {c:.2f} s (before: {b:.2f} s)")


if __name__ == "__main__":
    main()
