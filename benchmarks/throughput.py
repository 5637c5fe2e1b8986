"""Hour-long runs: analysis time as a multiple of its I/O floor, and peak memory (issues 8, 19).

Makes (once, cached in ``benchmarks/.cache``) an hour-long 5 kHz run (18 M rows, 5 strip lasers,
2 frame lasers) and one twice as long, then measures side by side, each in a fresh process:

- a bare ``pyarrow`` read of every column of the file (row group by row group);
- the I/O floor of the job (issue 19): the same read, and a results-shaped Parquet written
  (one row per input row; the results file's 15 columns with their types, filled from the run's
  columns with pyarrow compute, row group by row group) with the results writer's settings
  (snappy, page checksums, dictionary encoding on the one string column only). Until session 7
  the floor wrote 10 float64 columns with pyarrow's defaults, dictionary-encoding every column:
  2.3x slower than the writer ``analyze`` uses, which made the ratios look about half what they
  are (docs/performance.md);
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
    import pyarrow.compute as pc
    import pyarrow.parquet as pq
    pf = pq.ParquetFile(path)
    rows, writer = 0, None
    if mode == "floor":  # the results file's columns, types and writer settings (io/results.py)
        f64 = pa.float64()
        schema = pa.schema([(c, f64) for c in ("time_s", "chainage_m", "contact_force_N", "contact_position_m",
            "wire_height_m", "accel_max_m_s2")] + [("valid", pa.bool_())] + [(c, f64) for c in ("contact_force_2_N",
            "contact_position_2_m", "contact_force_stats_N", "speed_kmh", "fit_residual_um")]
            + [("lasers_used", pa.int8()), ("segment", pa.int32()), ("frame_source", pa.string())])  # fmt: skip
        names = [c for c in pf.schema_arrow.names if pa.types.is_floating(pf.schema_arrow.field(c).type)]
        writer = pq.ParquetWriter(out + "/floor.results.parquet", schema, write_page_checksum=True,
                                  use_dictionary=["frame_source"])  # as io/results.py writes
    for i in range(pf.metadata.num_row_groups):
        tab = pf.read_row_group(i)
        rows += tab.num_rows
        if writer is not None:
            src = [tab.column(names[k % len(names)]).combine_chunks() for k in range(len(schema))]
            cols = []
            for k, field in enumerate(schema):
                if pa.types.is_floating(field.type):
                    cols.append(src[k].cast(field.type))
                elif pa.types.is_boolean(field.type):
                    cols.append(pc.is_finite(src[k]))
                elif pa.types.is_integer(field.type):
                    cols.append(pc.cast(pc.fill_null(pc.if_else(pc.is_finite(src[k]), 1, 0), 0), field.type))
                else:  # a string column of a few repeated values (frame_source)
                    codes = pc.cast(pc.if_else(pc.is_finite(src[k]), 0, 1), pa.int8())
                    cols.append(pa.DictionaryArray.from_arrays(codes, pa.array(["measured", "free"])).cast(field.type))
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


def _floor_shape(out: Path, stem: str) -> str:
    """Whether the floor's file has the results file's columns and types, and both sizes."""
    import pyarrow.parquet as pq

    floor, res = out / "floor.results.parquet", out / f"{stem}.results.parquet"
    a, b = pq.read_schema(floor), pq.read_schema(res)
    same = [(f.name, f.type) for f in a] == [(f.name, f.type) for f in b]
    sizes = f"floor file {floor.stat().st_size / 1e6:.0f} MB, results file {res.stat().st_size / 1e6:.0f} MB"
    return f"{sizes}; " + ("the same columns and types" if same else f"WARNING: columns differ: {a} vs {b}")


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
        print(_floor_shape(CACHE / "out", path.stem))
    if len(table) == 2:
        for mode in ("analyze", "analyze+rrd"):
            a, b = table[0][1][mode]["peak_rss_mb"], table[1][1][mode]["peak_rss_mb"]
            print(f"peak RSS, {mode}: {a:.0f} -> {b:.0f} MB when the run doubles ({100 * (b / a - 1):+.1f} %)")


if __name__ == "__main__":
    main()
