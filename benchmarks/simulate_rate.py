"""Benchmark of ``write_simulation``: samples per second (wall and CPU) and peak RSS, block-streamed.

Usage: python benchmarks/simulate_rate.py [--minutes 10] [--fs-hz 5000] [--out DIR]
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

from ocs_workbench.config import load_config
from ocs_workbench.data import default_config_path
from ocs_workbench.simulate import write_simulation


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--fs-hz", type=float, default=5000.0)
    ap.add_argument("--speed-kmh", type=float, default=160.0)
    ap.add_argument("--config", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=None, help="Directory for the files (default: a temp dir).")
    args = ap.parse_args(argv)
    cfg = load_config(args.config or default_config_path())
    length_m = args.speed_kmh / 3.6 * args.minutes * 60.0
    with tempfile.TemporaryDirectory() as tmp:
        out = (args.out or Path(tmp)) / "bench.parquet"
        use0 = resource.getrusage(resource.RUSAGE_SELF)
        cpu0 = use0.ru_utime + use0.ru_stime
        t0 = time.perf_counter()
        paths = write_simulation(out, cfg, length_m=length_m, speed_kmh=args.speed_kmh, fs_hz=args.fs_hz, seed=1)
        dt = time.perf_counter() - t0
        n = round(args.minutes * 60 * args.fs_hz) + 1
        size = sum(p.stat().st_size for p in paths.values()) / 1e6
    use = resource.getrusage(resource.RUSAGE_SELF)
    peak_mb = use.ru_maxrss / 1024  # KiB on Linux
    cpu_s = use.ru_utime + use.ru_stime - cpu0
    print(
        f"simulate: {args.minutes:g} min at {args.fs_hz:g} Hz = {n} samples in {dt:.2f} s "
        f"-> {n / dt / 1e6:.2f} M samples/s ({cpu_s:.2f} CPU s: {n / cpu_s / 1e6:.2f} M samples per CPU second); "
        f"files {size:.0f} MB; peak RSS {peak_mb:.0f} MB; load average {os.getloadavg()[0]:.1f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
