"""Benchmark of the recording: size and write time against run length, extrapolated to one hour.

Usage: python benchmarks/recording_size.py [--minutes 2 5 10] [--fs-hz 5000] [--speed-kmh 160] [--verify]

For each length a run is simulated (``write_simulation``, default hard-spot and contact-loss
rates), analysed in memory (timed), and its recording written (timed). Prints, per run, the
recording's size in bytes per second of run, the write time and its ratio to the analysis time,
and what was sent (strip frames, series cells, full-rate rows); then a least-squares line of size
and write time against duration, extrapolated to one hour. ``--verify`` also times
``rerun rrd verify``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as `import ocs_workbench` does, before numpy loads

import numpy as np

from ocs_workbench.config import load_config
from ocs_workbench.data import default_config_path
from ocs_workbench.detect.events import ALARM_KINDS
from ocs_workbench.pipeline import analyze
from ocs_workbench.recording import write_recording
from ocs_workbench.simulate import write_simulation


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, nargs="+", default=[2.0, 5.0, 10.0])
    ap.add_argument("--fs-hz", type=float, default=5000.0)
    ap.add_argument("--speed-kmh", type=float, default=160.0)
    ap.add_argument("--config", type=Path, default=None)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--verify", action="store_true", help="Also time `rerun rrd verify` on each recording.")
    args = ap.parse_args(argv)
    cfg = load_config(args.config or default_config_path())
    rerun = str(Path(sys.executable).parent / "rerun")
    rows = []
    head = f"{'run':>8} {'rows':>10} {'alarms':>6} {'analyse s':>9} {'write s':>8} {'write/an':>8} "
    head += f"{'MB':>7} {'B/s run':>9} {'frames':>8} {'cells':>8} {'full':>7}"
    print(head + ("  verify s" if args.verify else ""))
    with tempfile.TemporaryDirectory() as tmp:
        for minutes in args.minutes:
            length_m = args.speed_kmh / 3.6 * minutes * 60.0
            run = Path(tmp) / f"run{minutes:g}.parquet"
            paths = write_simulation(run, cfg, length_m=length_m, speed_kmh=args.speed_kmh, fs_hz=args.fs_hz,
                                     seed=args.seed)  # fmt: skip
            t0 = time.perf_counter()
            result = analyze(run, cfg, masts=paths["masts"], keep_rows=True)
            t_an = time.perf_counter() - t0
            t0 = time.perf_counter()
            stats = write_recording(result, Path(tmp) / f"run{minutes:g}.rrd")
            t_wr = time.perf_counter() - t0
            duration = float(result.run.time_s[-1] - result.run.time_s[0])
            alarms = sum(ev.kind in ALARM_KINDS for ev in result.events)
            line = (f"{minutes:6g} m {stats['rows']:10d} {alarms:6d} {t_an:9.2f} {t_wr:8.2f} {t_wr / t_an:8.3f} "
                    f"{stats['bytes'] / 1e6:7.2f} {stats['bytes'] / duration:9.0f} {stats['strip_frames']:8d} "
                    f"{stats['series_cells']:8d} {stats['full_rate_rows']:7d}")  # fmt: skip
            if args.verify:
                t0 = time.perf_counter()
                ok = subprocess.run([rerun, "rrd", "verify", str(Path(tmp) / f"run{minutes:g}.rrd")],
                                    capture_output=True).returncode == 0  # fmt: skip
                line += f"  {time.perf_counter() - t0:8.2f}{'' if ok else ' FAILED'}"
            print(line, flush=True)
            kinds = Counter(ev.kind for ev in result.events if ev.kind in ALARM_KINDS)
            rows.append((duration, stats["bytes"], t_wr, t_an, dict(kinds)))
            del result
    d = np.array([r[0] for r in rows])
    size = np.array([r[1] for r in rows], float)
    write = np.array([r[2] for r in rows])
    an = np.array([r[3] for r in rows])
    if len(d) >= 2:
        a, b = np.polyfit(d, size, 1)
        wa, wb = np.polyfit(d, write, 1)
        aa, ab = np.polyfit(d, an, 1)
    else:
        a, b, wa, wb, aa, ab = size[0] / d[0], 0.0, write[0] / d[0], 0.0, an[0] / d[0], 0.0
    hour = 3600.0
    print(f"\nsize: {a:.0f} B per second of run (+{b / 1e3:.0f} kB fixed) -> one hour at {args.fs_hz:g} Hz: "
          f"{(a * hour + b) / 1e6:.0f} MB ({(a * hour + b) / 2**20:.0f} MiB)")  # fmt: skip
    print(f"write time: {wa * hour + wb:.0f} s per hour of run; analysis {aa * hour + ab:.0f} s per hour "
          f"-> ratio {(wa * hour + wb) / (aa * hour + ab):.2f}")  # fmt: skip
    print("alarms per run:", "; ".join(f"{r[0] / 60:.0f} min: {r[4]}" for r in rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
