"""The lab rig of the calibration tests (``test_calibrate``, ``test_calibrate_cli``; fixtures
``lab`` and ``small_lab`` in conftest.py).

The lab run is simulated (dynamics included: the heave mode rings after every load change) with a
TRUE strip that differs from the nominal config (EI +8 %, left spring −5 %, right spring +3 %,
both supports 10 mm inboard); the calibration starts from the nominal config and reads the real
Parquet and CSV files written here.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ocs_workbench.config import load_config
from ocs_workbench.simulate import simulate_lab_run

LAB_TOML = """\
# Lab rig of the calibration tests: a 1.0 m strip on springs inboard of the ends (nominal
# +-0.42 m), five lasers, a fixed frame; readings in the tare window are zero load.
[slider]
length_m = 1.0
line_density_kg_m = 2.5            # kg/m
bending_stiffness_Nm2 = 1720.0     # EI, N m^2
spring_stiffness_N_m = 2500.0      # both springs, N/m
spring_positions_m = [-0.42, 0.42]
damping_ratio = 0.03

[sensors]
base_height_m = 4.1                # laser plane above rail top
strip_height_m = 0.05
frame = "fixed"
tare_window_s = [0.0, 0.4]

[[sensors.laser]]
column = "laser_1_mm"
x_m = -0.4

[[sensors.laser]]
column = "laser_2_mm"
x_m = -0.2

[[sensors.laser]]
column = "laser_3_mm"
x_m = 0.0

[[sensors.laser]]
column = "laser_4_mm"
x_m = 0.2

[[sensors.laser]]
column = "laser_5_mm"
x_m = 0.4

[model]
n_elements = 40

[simulation]
fs_hz = 5000.0
"""

STARTED_AT = "2025-03-14T09:30:00+00:00"
POSITIONS = np.linspace(-0.48, 0.48, 9)  # both overhangs (outboard of the springs) included
WEIGHTS_N = (5 * 9.80665, 15 * 9.80665)
HOLD_S, GAP_S = 5.0, 0.5  # 5 s holds: settled after 3.7 s (5 decay constants of the heave mode)
TRUE = {
    "bending_stiffness_Nm2": 1720.0 * 1.08,
    "spring_stiffness_left_N_m": 2500.0 * 0.95,
    "spring_stiffness_right_N_m": 2500.0 * 1.03,
    "spring_position_left_m": -0.41,
    "spring_position_right_m": 0.41,
}


def holds(positions=POSITIONS, weights=WEIGHTS_N, hold_s=HOLD_S, gap_s=GAP_S, t0=1.0):
    """Simulator holds (force_N, x_m, start_s, end_s)."""
    out = []
    for x in positions:
        for f in weights:
            out.append((float(f), float(x), t0, t0 + hold_s))
            t0 += hold_s + gap_s
    return out


def write_holds_csv(path, holds, header="start_s,end_s,force_N,x_m,label"):
    lines = [header] + [f"{a:.3f},{b:.3f},{f:.5f},{x:.4f},w{i}" for i, (f, x, a, b) in enumerate(holds)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def true_slider(slider):
    return dataclasses.replace(
        slider,
        bending_stiffness_Nm2=TRUE["bending_stiffness_Nm2"],
        spring_stiffness_N_m=(TRUE["spring_stiffness_left_N_m"], TRUE["spring_stiffness_right_N_m"]),
        spring_positions_m=(TRUE["spring_position_left_m"], TRUE["spring_position_right_m"]),
    )


def write_lab(d: Path) -> dict:
    """Real files in ``d``: nominal lab config, the TRUE strip's lab run (3 µm noise), the holds CSV."""
    cfg_path = d / "lab.toml"
    cfg_path.write_text(LAB_TOML, encoding="utf-8")
    nominal = load_config(cfg_path)
    true_cfg = dataclasses.replace(nominal, slider=true_slider(nominal.slider))
    schedule = holds()
    sim = simulate_lab_run(true_cfg, schedule, noise_um=3.0, seed=7, started_at=STARTED_AT, run_id="lab-2025-03-14")
    run_path = d / "lab.parquet"
    sim.write(run_path)
    csv_path = write_holds_csv(d / "holds.csv", schedule)
    return {"dir": d, "config": cfg_path, "nominal": nominal, "true": true_cfg, "run": run_path, "holds": csv_path}


def write_small_lab(d: Path) -> dict:
    """A short lab run in ``d`` (1 kHz, nominal strip) with every laser NaN over 30-32 s."""
    cfg_path = d / "lab.toml"
    cfg_path.write_text(LAB_TOML, encoding="utf-8")
    cfg = load_config(cfg_path)
    schedule = holds(positions=(-0.3, 0.0, 0.3), weights=(100.0,), hold_s=4.0)
    sim = simulate_lab_run(cfg, schedule, noise_um=3.0, seed=1, fs_hz=1000.0, duration_s=40.0)
    t = sim.columns["time_s"]
    for las in cfg.sensors.laser:
        sim.columns[las.column][(t >= 30.0) & (t <= 32.0)] = np.nan
    sim.write(d / "lab.parquet")
    return {"dir": d, "config": cfg_path, "cfg": cfg, "run": d / "lab.parquet", "holds": schedule}
