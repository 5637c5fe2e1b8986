"""The contact-loss edge search (kernels/lossedge.py) before/after: time per loss side and
``ocsw analyze`` of a run with many losses.

Before is an older commit (``--before``, exported with ``git archive``), after is this tree; both
run in fresh processes, alternating round by round (``--repeat`` rounds), so a busy machine slows
both alike. Per side: a simulated run with ``--losses`` contact losses (dirty lasers, an overlap)
is analysed once with every ``zero_edge`` call recorded; each process then times ``zero_edge``
on those recorded sides (after one warm-up call). Analyze: ``ocsw analyze`` of the same run
(``--threads 1 --no-recording``), wall and CPU seconds of the child. Prints medians.
Usage: ``python benchmarks/loss_edges_speed.py [--losses 60] [--repeat 3]``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from kernels_speed import export_tree  # (benchmarks/ is on sys.path when a script there runs)

ROOT = Path(__file__).resolve().parents[1]

RECORD = r"""
import pickle, sys
from ocs_workbench.config import load_config
from ocs_workbench.detect import contact_loss
from ocs_workbench.pipeline import analyze
calls, real = [], contact_loss.zero_edge
contact_loss.zero_edge = lambda *args: calls.append(args) or real(*args)
analyze(sys.argv[1], load_config("configs/default.toml"), keep_rows=False)
pickle.dump(calls, open(sys.argv[2], "wb"))
"""

TIME = r"""
import json, pickle, sys, time
from ocs_workbench.detect import loss_edges
calls = pickle.load(open(sys.argv[1], "rb"))
loss_edges.zero_edge(*calls[0])  # warm-up: the response table, the kernel loaded or compiled
t0, c0 = time.perf_counter(), time.process_time()
for args in calls:
    loss_edges.zero_edge(*args)
print(json.dumps({"sides": len(calls), "wall": time.perf_counter() - t0, "cpu": time.process_time() - c0}))
"""

CLI = "import sys; from ocs_workbench.cli.main import main; sys.argv = ['ocsw'] + sys.argv[1:]; main()"


def _env(tree: Path) -> dict:
    return {**os.environ, "PYTHONPATH": str(tree), "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


def per_side(tree: Path, calls: Path) -> dict:
    proc = subprocess.run([sys.executable, "-c", TIME, str(calls)], cwd=tree, env=_env(tree), capture_output=True,
                          text=True, check=True)  # fmt: skip
    return json.loads(proc.stdout.strip().splitlines()[-1])


def analyze_run(tree: Path, run: Path, out: Path) -> tuple[float, float]:
    """Wall and CPU seconds (user + system) of one ``ocsw analyze`` child."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", CLI, "analyze", str(run), "--out-dir", str(out), "--threads", "1",
                    "--no-recording"], cwd=tree, env=_env(tree), capture_output=True, check=True)  # fmt: skip
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--losses", type=int, default=60)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--before", default="faae2f3", help="commit before the compiled edge search")
    args = ap.parse_args()
    print(f"{os.uname().nodename}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory() as tmp:
        old = export_tree(args.before, Path(tmp) / "before")
        run, calls = Path(tmp) / "losses.parquet", Path(tmp) / "calls.pkl"
        length_m = 25.0 * args.losses + 60.0
        chainages = ",".join(str(30 + 25 * i) for i in range(args.losses))
        subprocess.run([sys.executable, "-c", CLI, "simulate", str(run), "--length-m", str(length_m), "--seed", "11",
                        "--contact-losses", chainages, "--overlaps", "auto", "--multi-spikes", "10"], cwd=ROOT,
                       env=_env(ROOT), capture_output=True, check=True)  # fmt: skip
        subprocess.run([sys.executable, "-c", RECORD, str(run), str(calls)], cwd=ROOT, env=_env(ROOT), check=True)
        sides = {"before": [], "after": []}
        runs = {"before": [], "after": []}
        for _ in range(args.repeat):
            for name, tree in (("before", old), ("after", ROOT)):
                sides[name].append(per_side(tree, calls))
                runs[name].append(analyze_run(tree, run, Path(tmp) / name))
        n = sides["after"][0]["sides"]
        print(
            f"\n{args.losses} losses over {length_m:.0f} m: {n} sides, medians of {args.repeat} (alternating processes)"
        )
        print(f"{'':<8}{'ms/side wall':>14}{'ms/side CPU':>13}{'analyze wall s':>16}{'analyze CPU s':>15}")
        for name in ("before", "after"):
            w = statistics.median(s["wall"] for s in sides[name]) / n * 1e3
            c = statistics.median(s["cpu"] for s in sides[name]) / n * 1e3
            aw = statistics.median(r[0] for r in runs[name])
            ac = statistics.median(r[1] for r in runs[name])
            print(f"{name:<8}{w:>14.3f}{c:>13.3f}{aw:>16.2f}{ac:>15.2f}")


if __name__ == "__main__":
    main()
