"""Hour-long runs: analysis time as a multiple of its I/O floor, and peak memory (issues 8, 19).

Makes (once, cached in ``benchmarks/.cache``) an hour-long 5 kHz run (18 M rows, 5 strip lasers,
2 frame lasers) and one twice as long, then measures side by side, each in a fresh process:

- a bare ``pyarrow`` read of every column of the file (row group by row group);
- the I/O floor of the job (issue 19): the same read, and a results-sized Parquet written
  (one row per input row, as many float64 columns as the results file, filled from the run's
  columns, row group by row group);
- ``ocsw analyze`` without the recording (in the child as in the ``ocsw analyze`` process:
  pandas refused, so pyarrow does not import it);
- ``ocsw analyze`` with it;
- with ``--before DIR`` (a tree of an older commit, e.g. from ``git archive``): its two analyses
  too, alternating with this tree's in the same run.

Prints the wall times, the ratios to the bare read and to the floor, and each peak RSS. Targets:
issue 19: analysis ≤ 2× the floor, with the recording ≤ 2.5×; issue 8: peak RSS ≤ 1.5 GB (issue
19: ≤ 1 GB with the recording), doubling the run raises peak RSS by ≤ 10 %. Usage:
``python benchmarks/throughput.py [--minutes 60] [--skip-double] [--before DIR]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
CACHE = HERE / ".cache"
ROOT = HERE.parent

CHILD = r"""
import json, resource, sys, time
mode, path, out = sys.argv[1], sys.argv[2], sys.argv[3]
t0 = time.perf_counter()
if mode in ("read", "floor"):
    import pyarrow as pa
    import pyarrow.parquet as pq
    pf = pq.ParquetFile(path)
    rows, writer = 0, None
    if mode == "floor":
        from ocs_workbench.io.outputs import RESULT_COLUMNS
        names = [c for c in pf.schema_arrow.names if pa.types.is_floating(pf.schema_arrow.field(c).type)]
        schema = pa.schema([(c, pa.float64()) for c in RESULT_COLUMNS])
        writer = pq.ParquetWriter(out + "/floor.results.parquet", schema)
    for i in range(pf.metadata.num_row_groups):
        tab = pf.read_row_group(i)
        rows += tab.num_rows
        if writer is not None:
            cols = [tab.column(names[k % len(names)]).cast(pa.float64()) for k in range(len(RESULT_COLUMNS))]
            writer.write_table(pa.Table.from_arrays(cols, schema=schema))
    if writer is not None:
        writer.close()
else:
    class NoPandas:  # as in the ocsw analyze process (ocs_workbench/io/__init__.py), for every tree
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] == "pandas":
                raise ModuleNotFoundError(name)
    sys.meta_path.insert(0, NoPandas())
    from ocs_workbench.config import load_config
    from ocs_workbench.services import analyze_to_outputs
    cfg = load_config("configs/default.toml")
    result, _ = analyze_to_outputs(path, cfg, out, recording=(mode == "analyze+rrd"))
    rows = result.summary["header"]["rows"]
dt = time.perf_counter() - t0
use = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"mode": mode, "seconds": dt, "rows": rows, "cpu_s": use.ru_utime + use.ru_stime,
                  "peak_rss_mb": use.ru_maxrss / 1024}))
"""


def make_run(minutes: float) -> Path:
    """Simulate (once) a run of ``minutes`` at 5 kHz and 160 km/h; cached by length."""
    CACHE.mkdir(exist_ok=True)
    path = CACHE / f"run_{minutes:g}min.parquet"
    if path.exists():
        return path
    sys.path.insert(0, str(ROOT))
    from ocs_workbench.config import load_config
    from ocs_workbench.simulate import write_simulation

    cfg = load_config(ROOT / "configs" / "default.toml")
    length_m = 160 / 3.6 * minutes * 60
    t0 = time.perf_counter()
    write_simulation(path, cfg, length_m=length_m, speed_kmh=160, seed=1)
    print(f"simulated {minutes:g} min ({length_m / 1000:.1f} km) in {time.perf_counter() - t0:.1f} s -> {path}")
    return path


def measure(mode: str, path: Path, tree: Path = ROOT) -> dict:
    out = CACHE / "out"
    out.mkdir(exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(tree)}
    proc = subprocess.run([sys.executable, "-c", CHILD, mode, str(path), str(out)], cwd=tree, capture_output=True,
                          text=True, check=False, env=env)  # fmt: skip
    if proc.returncode != 0:
        raise SystemExit(f"{mode} failed:\n{proc.stderr}")
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    if mode == "analyze+rrd":
        rrd = out / f"{path.stem}.rrd"
        res["rrd_mb"] = rrd.stat().st_size / 1e6 if rrd.exists() else float("nan")
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--skip-double", action="store_true", help="only the base length")
    ap.add_argument("--before", type=Path, help="an older tree whose analyses run alternating with this one's")
    args = ap.parse_args()
    print(f"{os.uname().nodename}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    lengths = [args.minutes] if args.skip_double else [args.minutes, 2 * args.minutes]
    table = []
    for minutes in lengths:
        path = make_run(minutes)
        rows = {m: measure(m, path) for m in ("read", "floor")}
        for m in ("analyze", "analyze+rrd"):
            if args.before is not None:
                rows[f"before {m}"] = measure(m, path, args.before)
            rows[m] = measure(m, path)
        table.append((minutes, rows))
        base, floor = rows["read"]["seconds"], rows["floor"]["seconds"]
        print(f"\n{minutes:g} min, {rows['read']['rows']:,} rows, file {path.stat().st_size / 1e6:.0f} MB, "
              f"load average {os.getloadavg()[0]:.1f}")  # fmt: skip
        print(f"{'mode':<21}{'seconds':>9}{'x read':>8}{'x floor':>9}{'rows/s':>12}{'CPU s':>8}{'peak RSS MB':>13}")
        for mode, r in rows.items():
            print(
                f"{mode:<21}{r['seconds']:>9.2f}{r['seconds'] / base:>8.1f}{r['seconds'] / floor:>9.2f}"
                f"{r['rows'] / r['seconds']:>12,.0f}"
                f"{r['cpu_s']:>8.1f}{r['peak_rss_mb']:>13.0f}"
                + (f"   rrd {r['rrd_mb']:.0f} MB" if "rrd_mb" in r else "")
            )
    if len(table) == 2:
        for mode in ("analyze", "analyze+rrd"):
            a, b = table[0][1][mode]["peak_rss_mb"], table[1][1][mode]["peak_rss_mb"]
            print(f"peak RSS, {mode}: {a:.0f} -> {b:.0f} MB when the run doubles ({100 * (b / a - 1):+.1f} %)")


if __name__ == "__main__":
    main()
