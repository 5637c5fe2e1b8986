"""The runs of the report and compare tests (``test_reports``, ``test_compare``; fixtures
``cfg_path`` and ``runs`` in conftest.py), and the CLI app both drive.

Runs (800 m at 160 km/h, 5 kHz, one line: ``LINE_SEED`` fixed, 200 m sections, masts):

- ``baseline``: seed 1, a hard spot at 300 m;
- ``repeat``: the same line again with another seed (new force, noise and dirt realisation);
- ``changed``: the repeat plus a new hard spot at 700 m and +30 % contact force over 400–600 m
  (two simulations with the same seed, the second with every force term × 1.3, blended in
  chainage with 15 m raised-cosine ramps — the simulator has no "raise the force between A and B"
  knob);
- ``opposite``: seed 1 in decreasing chainage;
- ``shifted``: seed 1 with an odometer offset of ``OFFSET_M`` (masts and the hard spot moved too).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import typer
from typer.testing import CliRunner

from ocs_workbench.cli.compare_cmd import compare
from ocs_workbench.cli.report_cmd import report
from ocs_workbench.config import load_config
from ocs_workbench.pipeline import analyze
from ocs_workbench.simulate import ForceModel, simulate_run
from ocs_workbench.sinks.outputs import write_outputs

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
LENGTH_M, SPEED_KMH, LINE_SEED = 800.0, 160.0, 7
SECTION_M = 200.0
HARD_SPOT = (300.0, 800.0, 0.006)
NEW_HARD_SPOT = (700.0, 800.0, 0.006)
RAISED_M, RAISE, RAMP_M = (400.0, 600.0), 1.3, 15.0
OFFSET_M = 30.0
# mean 87 N (mid-window at 160 km/h), sigma 20 %: no random contact losses on these seeds
FORCE = ForceModel(b=75.0, sigma_ratio=0.2)


def cli_app() -> typer.Typer:
    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    app.command("report")(report)
    app.command("compare")(compare)
    return app


APP = cli_app()


def write_sections_config(d: Path) -> Path:
    """configs/default.toml with ``SECTION_M`` sections, written in ``d``."""
    text = (CONFIGS / "default.toml").read_text(encoding="utf-8")
    new, n = re.subn(r"(?m)^(\[sections\][^\n]*\n(?:#[^\n]*\n)*)length_m\s*=.*$", rf"\g<1>length_m = {SECTION_M}", text)
    if n == 0:
        assert "[sections]" not in text
        new = text + f"\n[sections]\nlength_m = {SECTION_M}\n"
    path = d / "sections200.toml"
    path.write_text(new, encoding="utf-8")
    return path


def _sim(cfg, seed: int, run_id: str, *, direction: int = 1, hard_spots=(HARD_SPOT,), force=FORCE):
    return simulate_run(
        cfg,
        length_m=LENGTH_M,
        speed_kmh=SPEED_KMH,
        seed=seed,
        direction=direction,
        hard_spots=list(hard_spots),
        contact_losses=[],
        line_seed=LINE_SEED,
        force=force,
        run_id=run_id,
    )


def _raised_weight(c: np.ndarray) -> np.ndarray:
    a, b = RAISED_M
    w = np.clip((c - a) / RAMP_M, 0.0, 1.0) * np.clip((b - c) / RAMP_M, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * w)


def _analyse(sim, cfg, out_dir: Path, stem: str) -> Path:
    paths = sim.write(out_dir / f"{stem}.parquet")
    result = analyze(paths["run"], cfg, masts=paths["masts"])
    write_outputs(result, out_dir, stem, recording=False)
    return out_dir / f"{stem}.summary.json"


def write_runs(cfg_path: Path, out: Path) -> dict[str, Path]:
    """Simulate and analyse the runs in ``out``: their ``*.summary.json`` by name."""
    cfg = load_config(cfg_path)
    summaries = {
        "baseline": _analyse(_sim(cfg, 1, "baseline"), cfg, out, "baseline"),
        "repeat": _analyse(_sim(cfg, 2, "repeat"), cfg, out, "repeat"),
        "opposite": _analyse(_sim(cfg, 1, "opposite", direction=-1), cfg, out, "opposite"),
    }
    spots = (HARD_SPOT, NEW_HARD_SPOT)
    low = _sim(cfg, 2, "changed", hard_spots=spots)
    f = FORCE
    high_force = ForceModel(a=f.a * RAISE, b=f.b * RAISE, min_mean_N=f.min_mean_N * RAISE, sigma_ratio=f.sigma_ratio)
    high = _sim(cfg, 2, "changed", hard_spots=spots, force=high_force)
    w = _raised_weight(low.columns["chainage_m"])
    for name, col in low.columns.items():
        if name.endswith("_mm"):
            low.columns[name] = ((1.0 - w) * col + w * high.columns[name]).astype(col.dtype)
    summaries["changed"] = _analyse(low, cfg, out, "changed")
    # the same line with an odometer offset: every chainage (masts, the hard spot) +30 m
    shifted = simulate_run(
        cfg,
        length_m=LENGTH_M,
        speed_kmh=SPEED_KMH,
        seed=1,
        hard_spots=[(HARD_SPOT[0] + OFFSET_M, *HARD_SPOT[1:])],
        contact_losses=[],
        line_seed=LINE_SEED,
        force=FORCE,
        run_id="shifted",
        start_chainage_m=OFFSET_M,
    )
    summaries["shifted"] = _analyse(shifted, cfg, out, "shifted")
    return summaries


def compare_cli(*args: str):
    return CliRunner().invoke(APP, ["compare", *map(str, args)])


def stdout_json(res) -> dict:
    return json.loads(res.stdout)
