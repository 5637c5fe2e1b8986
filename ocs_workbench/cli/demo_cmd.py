"""``ocsw demo``: simulate a built-in run, analyse it, write ``recordings/demo.*``."""

from __future__ import annotations

from pathlib import Path

import typer

from .analyze_cmd import print_analysis, run_analysis
from .common import cli_errors, info

#: The built-in demo: 3 km at 160 km/h, two hard spots, a contact loss, dropouts and spikes.
DEMO = {
    "length_m": 3000.0,
    "speed_kmh": 160.0,
    "seed": 2026,
    "noise_um": 3.0,
    "hard_spots": [(820.0, 900.0, 0.006), (2140.0, 800.0, 0.005)],
    "contact_losses": [(1510.0, None, 0.02)],
}


def demo(
    out_dir: Path = typer.Option(Path("recordings"), "--out-dir", "-o", help="Directory for the outputs."),
    no_recording: bool = typer.Option(False, "--no-recording", help="Skip the Rerun recording."),
) -> None:
    """Simulate a built-in 3 km run (hard spots, a contact loss, dropouts, spikes), analyse it and
    write OUT_DIR/demo.rrd with the results, events and summary beside it."""
    with cli_errors():
        from ..config import load_config
        from ..data import default_config_path
        from ..io.atomic import ensure_out_dir
        from ..simulate import write_simulation

        out = ensure_out_dir(out_dir)
        cfg = load_config(default_config_path())
        info(f"simulating the demo run ({DEMO['length_m']:.0f} m at {DEMO['speed_kmh']:.0f} km/h)", level=0)
        sim = write_simulation(out / "demo.parquet", cfg, **DEMO)
        result, paths = run_analysis(
            sim["run"], None, out, sim["masts"], "never", recording=not no_recording, stem="demo"
        )
    print_analysis(result, paths, as_json=False)
    info(f"  simulated input and truth: {sim['run']}, {sim['truth']}", level=0)
