"""Equality of the estimators' results between two trees (issue 19: ≤ 1e-9 relative).

``dump OUT.npz`` runs ``estimate_run`` of this tree on four dirty simulated runs (dropouts, spikes,
multi-laser interference, frame roll, a frame-laser shift, a strip-laser offset step, a frozen
laser, two-wire overlaps, a frame-laser dropout) in every frame mode (fixed, measured, measured with
the roll fitted, free) and saves every array of every :class:`Estimate` (float, int and bool).
``compare A.npz B.npz`` prints, per array, the largest relative difference (NaN pattern and
bool/int arrays compared exactly) and exits 1 when any exceeds ``--rtol`` (default 1e-9).

Usage: ``python benchmarks/results_equal.py dump /tmp/new.npz`` in each tree, then
``python benchmarks/results_equal.py compare /tmp/old.npz /tmp/new.npz``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

MODES = (("fixed", "off"), ("measured", "off"), ("measured", "fit"), ("free", "off"))


def _runs(cfg):
    """(name, time_s, lasers (n, L) m, frames (n, F) m) of the dirty runs compared."""
    from ocs_workbench.simulate import simulate_run

    out = []
    sim = simulate_run(cfg, length_m=500, speed_kmh=160, seed=4, frame_roll_mrad=2.0, multi_spikes=20)
    t, las, fr = sim.ranges_m(cfg)
    fr = fr.copy()
    fr[len(t) // 2 :, 0] += 0.0005  # a frame-laser shift half-way
    fr[len(t) // 3 : len(t) // 3 + 400, 1] = np.nan  # a frame-laser dropout: the fallback's free rows
    out.append(("roll_shift", t, las, fr))
    sim = simulate_run(cfg, length_m=500, speed_kmh=200, seed=5, overlaps=[(150.0, 120.0, 0.25)],
                       sensor_faults=(("offset", 1, 4.0, None, 0.3),))  # fmt: skip
    t, las, fr = sim.ranges_m(cfg)
    out.append(("overlap_offset", t, las, fr))
    sim = simulate_run(cfg, length_m=400, speed_kmh=120, seed=6, contact_losses=[150.0, 250.0],
                       hard_spots=[(100.0, 800.0, 0.006)])  # fmt: skip
    t, las, fr = sim.ranges_m(cfg)
    las = las.copy()
    las[3000:8000, 2] = las[3000, 2]  # a frozen laser
    out.append(("loss_frozen", t, las, fr))
    return out


def dump(path: Path) -> None:
    from ocs_workbench.config import load_config
    from ocs_workbench.estimate.estimator import estimate_run

    cfg = load_config(ROOT / "configs" / "default.toml")
    arrays: dict[str, np.ndarray] = {}
    for name, t, las, fr in _runs(cfg):
        for mode, roll in MODES:
            c = dataclasses.replace(
                cfg,
                sensors=dataclasses.replace(cfg.sensors, frame_mode=mode),
                estimation=dataclasses.replace(cfg.estimation, frame_roll=roll),
            )
            tare = (
                np.nanmedian(las[:2000], axis=0) if mode == "fixed" else None
            )  # (not a zero-load tare: equality only)
            e = estimate_run(t, las, fr if mode == "measured" else np.zeros((len(t), 0)), c, tare_m=tare)
            for f in dataclasses.fields(e):
                v = getattr(e, f.name)
                if isinstance(v, np.ndarray):
                    arrays[f"{name}.{mode}.{roll}.{f.name}"] = v
            print(f"{name} {mode}/{roll}: {len(t)} rows", flush=True)
    np.savez(path, **arrays)
    print(f"{len(arrays)} arrays -> {path}")


def _rel_diff(a: np.ndarray, b: np.ndarray) -> float:
    """Largest |a-b| / max(|a|, |b|, tiny) over finite pairs; inf on a shape/NaN-pattern/exact mismatch."""
    if a.shape != b.shape or a.dtype.kind != b.dtype.kind:
        return float("inf")
    if a.dtype.kind in "biu":
        return 0.0 if np.array_equal(a, b) else float("inf")
    if not np.array_equal(np.isnan(a), np.isnan(b)):
        return float("inf")
    ok = np.isfinite(a) & np.isfinite(b)
    if not np.array_equal(a[~ok & ~np.isnan(a)], b[~ok & ~np.isnan(b)]):
        return float("inf")
    if not ok.any():
        return 0.0
    scale = np.maximum(np.maximum(np.abs(a[ok]), np.abs(b[ok])), 1e-300)
    return float(np.max(np.abs(a[ok] - b[ok]) / scale))


def compare(a_path: Path, b_path: Path, rtol: float) -> int:
    a, b = np.load(a_path), np.load(b_path)
    keys = sorted(set(a.files) | set(b.files))
    worst, bad = 0.0, []
    for k in keys:
        if k not in a.files or k not in b.files:
            bad.append((k, "missing in " + (str(a_path) if k not in a.files else str(b_path))))
            continue
        d = _rel_diff(a[k], b[k])
        worst = max(worst, d)
        if d > rtol:
            bad.append((k, f"{d:.3g}"))
    for k, why in bad:
        print(f"DIFFERS {k}: {why}")
    print(f"{len(keys)} arrays, largest relative difference {worst:.3g}, {len(bad)} over {rtol:g}")
    return 1 if bad else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("dump")
    d.add_argument("out", type=Path)
    c = sub.add_parser("compare")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    c.add_argument("--rtol", type=float, default=1e-9)
    args = ap.parse_args()
    if args.cmd == "dump":
        dump(args.out)
        return 0
    return compare(args.a, args.b, args.rtol)


if __name__ == "__main__":
    raise SystemExit(main())
