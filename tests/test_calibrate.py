"""``ocsw calibrate``: a static least-squares calibration of EI, both springs and both support
positions from a lab run of known weights (issue 9).

The lab run is simulated (dynamics included: the heave mode rings after every load change) with a
TRUE strip that differs from the nominal config (EI +8 %, left spring −5 %, right spring +3 %,
both supports 10 mm inboard); the calibration starts from the nominal config, reads the real
Parquet and CSV files, and must recover every value within 1 % (positions within 1 mm). A track run
of the TRUE strip analysed with the calibrated config then meets the estimator's accuracy (force
≤ 0.5 % rms of the mean in 0–20 Hz), which the nominal config misses.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from ocs_workbench.calibrate import (
    Holds,
    auto_settle_s,
    calibrate,
    pinned_flexibility,
    rigid_flexibility,
)
from ocs_workbench.cli.calibrate_cmd import calibrate as calibrate_cmd
from ocs_workbench.config import LaserConfig, load_config
from ocs_workbench.errors import ConfigError, InputDataError
from ocs_workbench.estimate.estimator import estimate_run
from ocs_workbench.estimate.filters import lowpass
from ocs_workbench.io.calibration_io import read_holds_csv, rewrite_toml_values
from ocs_workbench.io.reader import read_run
from ocs_workbench.model.fe import build_strip_model
from ocs_workbench.simulate import simulate_lab_run, simulate_run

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


def _holds(positions=POSITIONS, weights=WEIGHTS_N, hold_s=HOLD_S, gap_s=GAP_S, t0=1.0):
    """Simulator holds (force_N, x_m, start_s, end_s)."""
    out = []
    for x in positions:
        for f in weights:
            out.append((float(f), float(x), t0, t0 + hold_s))
            t0 += hold_s + gap_s
    return out


def _write_csv(path, holds, header="start_s,end_s,force_N,x_m,label"):
    lines = [header] + [f"{a:.3f},{b:.3f},{f:.5f},{x:.4f},w{i}" for i, (f, x, a, b) in enumerate(holds)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _true_slider(slider):
    return dataclasses.replace(
        slider,
        bending_stiffness_Nm2=TRUE["bending_stiffness_Nm2"],
        spring_stiffness_N_m=(TRUE["spring_stiffness_left_N_m"], TRUE["spring_stiffness_right_N_m"]),
        spring_positions_m=(TRUE["spring_position_left_m"], TRUE["spring_position_right_m"]),
    )


def _track(cfg):
    """The same strip on a moving, measured frame (a track config)."""
    frames = (LaserConfig("frame_1_mm", -0.42, -60.0), LaserConfig("frame_2_mm", 0.42, -60.0))
    sensors = dataclasses.replace(cfg.sensors, frame_mode="measured", frame_laser=frames, tare_window_s=None)
    return dataclasses.replace(cfg, sensors=sensors)


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """Real files: nominal lab config, the TRUE strip's lab run (3 µm noise), the holds CSV."""
    d = tmp_path_factory.mktemp("calibrate")
    cfg_path = d / "lab.toml"
    cfg_path.write_text(LAB_TOML, encoding="utf-8")
    nominal = load_config(cfg_path)
    true_cfg = dataclasses.replace(nominal, slider=_true_slider(nominal.slider))
    holds = _holds()
    sim = simulate_lab_run(true_cfg, holds, noise_um=3.0, seed=7, started_at=STARTED_AT, run_id="lab-2025-03-14")
    run_path = d / "lab.parquet"
    sim.write(run_path)
    csv_path = _write_csv(d / "holds.csv", holds)
    return {"dir": d, "config": cfg_path, "nominal": nominal, "true": true_cfg, "run": run_path, "holds": csv_path}


@pytest.fixture(scope="module")
def fitted(lab):
    run = read_run(lab["run"], lab["nominal"])
    return calibrate(run.time_s, run.laser_range_m, read_holds_csv(lab["holds"]), lab["nominal"])


def _app():
    app = typer.Typer()

    @app.callback()
    def _root() -> None:
        pass

    app.command("calibrate")(calibrate_cmd)
    return app


def _cli(*args):
    return CliRunner().invoke(_app(), ["calibrate", *map(str, args)])


# ---------------------------------------------------------------- model pieces


def test_rigid_plus_pinned_parts_equal_the_fe_flexibility(lab):
    """The well-conditioned split (rigid body on springs + beam pinned at the supports) the fit
    uses is the FE model's static Green's function."""
    slider = lab["true"].slider
    x = np.array([-0.4, -0.2, 0.0, 0.2, 0.4])
    a = np.linspace(-0.5, 0.5, 13)
    model = build_strip_model(slider, 40, [*x, *a])
    split = rigid_flexibility(*slider.spring_stiffness_N_m, *slider.spring_positions_m, x, a) + pinned_flexibility(
        model, x, a
    )
    full = model.flexibility(x, a)
    np.testing.assert_allclose(split, full, rtol=0, atol=1e-7 * np.abs(full).max())


def test_default_settling_skip_is_five_heave_decay_constants(lab):
    slider = lab["nominal"].slider
    omega = build_strip_model(slider, 40).omega_rad_s[0]
    assert auto_settle_s(slider) == pytest.approx(5.0 / (slider.damping_ratio * omega))
    assert 3.0 < auto_settle_s(slider) < 4.5  # ~7 Hz heave, 3 % damping


# ---------------------------------------------------------------- recovery


def test_recovers_the_true_strip_from_the_nominal_start(fitted):
    res = fitted
    errors = {}
    for name, true in TRUE.items():
        got = res.params[name]
        if name.startswith("spring_position"):
            errors[name] = (got - true) * 1e3  # mm
            assert abs(got - true) < 1e-3, (name, got, true)
        else:
            errors[name] = 100 * (got / true - 1)  # %
            assert abs(got / true - 1) < 0.01, (name, got, true)
        # the reported standard error is honest: the true value lies within a few of them
        assert abs(got - true) < 5 * res.std_errors[name] + (2e-5 if "position" in name else 1e-4 * true), name
    print("recovery errors (% / mm):", {k: round(v, 4) for k, v in errors.items()})
    assert all(res.identifiable.values()) and all(res.fitted.values())
    assert res.nominal["spring_position_left_m"] == -0.42 and res.nominal["bending_stiffness_Nm2"] == 1720.0
    assert res.residuals_um.shape == (18, 5) and res.rms_um < 1.0
    assert not [w for w in res.warnings if "identif" in w], res.warnings
    assert np.all(res.means.settle_s == pytest.approx(res.settle_s)) and res.settle_auto
    # zero offsets: the simulated lasers are on one plane
    assert np.all(np.abs(res.tare.plane_residual_m) < 1e-6)


def test_calibrated_config_meets_the_estimator_accuracy_on_track(lab, fitted, tmp_path):
    """A track run of the TRUE strip: the calibrated config's force is within 0.5 % rms of the
    mean (0–20 Hz); the nominal config's is not."""
    out = tmp_path / "calibrated.toml"
    from ocs_workbench.io.calibration_io import write_calibrated_config

    write_calibrated_config(lab["config"], out, fitted, run_name="lab.parquet", run_sha256="0" * 64, run_metadata={})
    calibrated_slider = load_config(out).slider  # the values as written (rounded to 1 µm / 1 mN)
    nominal = _track(lab["nominal"])
    calibrated = dataclasses.replace(nominal, slider=calibrated_slider)
    true_cfg = _track(lab["true"])
    sim = simulate_run(true_cfg, length_m=250, speed_kmh=160, seed=11, noise_um=10, dropouts=False, spikes=False)
    c = sim.columns
    fs = sim.fs_hz
    p = sim.truth["contact_force_N"]
    sl = slice(int(0.3 * fs), -int(0.3 * fs))
    truth20 = lowpass(p, fs, 20.0)[sl]

    def error(cfg):
        lasers = np.stack([c[las.column].astype(float) + las.offset_mm for las in cfg.sensors.laser], 1) / 1000
        frames = np.stack([c[las.column].astype(float) + las.offset_mm for las in cfg.sensors.frame_laser], 1) / 1000
        est = estimate_run(c["time_s"], lasers, frames, cfg)
        return float(np.sqrt(np.mean(np.square(est.contact_force_stats_N[sl] - truth20))) / p.mean())

    e_cal, e_nom = error(calibrated), error(nominal)
    print(f"force rms error 0-20 Hz: calibrated {100 * e_cal:.4f} %, nominal {100 * e_nom:.3f} %")
    assert e_cal <= 0.005, e_cal
    assert e_nom > 0.005 and e_nom > 10 * e_cal, (e_nom, e_cal)


# ---------------------------------------------------------------- CLI and the written config


def test_cli_writes_a_config_that_differs_only_in_the_fitted_values(lab, tmp_path):
    out = tmp_path / "calibrated.toml"
    res = _cli(lab["run"], "--loads", lab["holds"], "--config", lab["config"], "--out", out, "--json")
    assert res.exit_code == 0, res.output
    report = json.loads(res.stdout)
    params = {p["name"]: p for p in report["parameters"]}
    assert set(TRUE) <= set(params)
    for name, true in TRUE.items():
        tol = 1e-3 if "position" in name else 0.01 * true
        assert abs(params[name]["fitted"] - true) < tol and params[name]["std_error"] > 0
    assert len(report["holds"]) == 18 and len(report["holds"][0]["residuals_um"]) == 5
    assert report["residual_rms_um"] < 1.0 and report["warnings"] == []

    cfg = load_config(out)  # loads and validates
    assert cfg.slider.spring_positions_m == pytest.approx((-0.41, 0.41), abs=1e-3)
    old = lab["config"].read_text(encoding="utf-8").splitlines()
    new = out.read_text(encoding="utf-8").splitlines()
    added = [line for line in new if line.startswith("# ocsw calibrate:")]
    assert len(added) == 1 and len(new) == len(old) + 1
    comment = added[0]
    sha = hashlib.sha256(lab["run"].read_bytes()).hexdigest()
    assert "lab.parquet" in comment and sha in comment and STARTED_AT in comment
    assert new.index(comment) == old.index("[slider]")  # right above the [slider] header
    rest = [line for line in new if line != comment]
    changed = [(a, b) for a, b in zip(old, rest, strict=True) if a != b]
    assert sorted(a.split("=")[0].strip() for a, _ in changed) == [
        "bending_stiffness_Nm2",
        "spring_positions_m",
        "spring_stiffness_N_m",
    ]
    for a, b in changed:  # inline comments kept
        assert ("#" in a) == ("#" in b) and (a.partition("#")[2] == b.partition("#")[2])
    assert "spring_stiffness_N_m = [2375." in "\n".join(new)  # scalar -> [left, right]

    table = _cli(lab["run"], "--loads", lab["holds"], "--config", lab["config"], "--out", tmp_path / "t.toml")
    assert table.exit_code == 0, table.output
    text = table.stdout
    for lab_text in ("EI [N m^2]", "k_L [N/m]", "k_R [N/m]", "s_L [m]", "s_R [m]", "->", "±", "rms", "wrote"):
        assert lab_text in text, text
    assert (tmp_path / "t.toml").read_text(encoding="utf-8") == out.read_text(encoding="utf-8")


def test_cli_target_writes_the_fit_into_the_track_config(lab, tmp_path):
    frames = "".join(
        f'[[sensors.frame]]\ncolumn = "frame_{i}_mm"\nx_m = {x}\noffset_mm = -60.0\n\n'
        for i, x in ((1, -0.42), (2, 0.42))
    )
    track = tmp_path / "track.toml"
    track.write_text(
        LAB_TOML.replace('frame = "fixed"\ntare_window_s = [0.0, 0.4]\n', "").replace("[model]", frames + "[model]"),
        encoding="utf-8",
    )
    out = tmp_path / "track-calibrated.toml"
    res = _cli(lab["run"], "-l", lab["holds"], "-c", lab["config"], "-o", out, "--target", track)
    assert res.exit_code == 0, res.output
    cfg = load_config(out)
    assert cfg.sensors.frame_mode == "measured" and len(cfg.sensors.frame_laser) == 2
    assert cfg.slider.spring_stiffness_N_m == pytest.approx((2375.0, 2575.0), rel=1e-3)
    old, new = track.read_text().splitlines(), out.read_text().splitlines()
    assert (
        len(new) == len(old) + 1
        and sum(a != b for a, b in zip(old, [x for x in new if "ocsw calibrate" not in x], strict=True)) == 3
    )


def test_cli_refuses_to_overwrite_its_input_and_needs_a_fixed_frame(lab, tmp_path):
    res = _cli(lab["run"], "--loads", lab["holds"], "--config", lab["config"], "--out", lab["config"])
    assert res.exit_code == 2 and "must differ" in res.stderr
    track = tmp_path / "track.toml"
    track.write_text(LAB_TOML.replace('frame = "fixed"\n', 'frame = "free"\n'), encoding="utf-8")
    res = _cli(lab["run"], "--loads", lab["holds"], "--config", track, "--out", tmp_path / "o.toml")
    assert res.exit_code == 2 and 'frame = "fixed"' in res.stderr, res.stderr


# ---------------------------------------------------------------- bad holds


@pytest.fixture(scope="module")
def small_lab(tmp_path_factory):
    """A short lab run (1 kHz, nominal strip) with every laser NaN over 30-32 s."""
    d = tmp_path_factory.mktemp("calibrate_small")
    cfg_path = d / "lab.toml"
    cfg_path.write_text(LAB_TOML, encoding="utf-8")
    cfg = load_config(cfg_path)
    holds = _holds(positions=(-0.3, 0.0, 0.3), weights=(100.0,), hold_s=4.0)
    sim = simulate_lab_run(cfg, holds, noise_um=3.0, seed=1, fs_hz=1000.0, duration_s=40.0)
    t = sim.columns["time_s"]
    for las in cfg.sensors.laser:
        sim.columns[las.column][(t >= 30.0) & (t <= 32.0)] = np.nan
    sim.write(d / "lab.parquet")
    return {"dir": d, "config": cfg_path, "cfg": cfg, "run": d / "lab.parquet", "holds": holds}


def _bad(small_lab, rows, header="start_s,end_s,force_N,x_m"):
    path = small_lab["dir"] / "bad.csv"
    path.write_text(header + "\n" + "\n".join(rows) + "\n", encoding="utf-8")
    res = _cli(small_lab["run"], "--loads", path, "--config", small_lab["config"], "--out", small_lab["dir"] / "o.toml")
    lines = res.stderr.strip().splitlines()
    assert res.exit_code == 3 and len(lines) == 1, (res.exit_code, res.output)
    assert not (small_lab["dir"] / "o.toml").exists()
    return lines[0]


GOOD = ["1.0,5.0,100,-0.3", "5.5,9.5,100,0.0", "10.0,14.0,100,0.3"]


def test_small_good_run_calibrates(small_lab):
    path = small_lab["dir"] / "good.csv"
    path.write_text("start_s,end_s,force_N,x_m\n" + "\n".join(GOOD) + "\n", encoding="utf-8")
    res = _cli(small_lab["run"], "--loads", path, "--config", small_lab["config"], "--out", small_lab["dir"] / "g.toml")
    assert res.exit_code == 0, res.output
    (small_lab["dir"] / "g.toml").unlink()


def test_overlapping_windows_are_an_error_naming_the_row(small_lab):
    msg = _bad(small_lab, [GOOD[0], "4.0,9.5,100,0.0", GOOD[2]])
    assert "hold row 2 (line 3)" in msg and "overlaps hold row 1" in msg, msg


def test_a_hold_without_data_is_an_error(small_lab):
    msg = _bad(small_lab, [*GOOD, "50.0,54.0,100,0.1"])  # after the run's end (40 s)
    assert "hold row 4" in msg and "has no data" in msg and "the run covers" in msg, msg
    msg = _bad(small_lab, [*GOOD, "30.2,31.8,100,0.1"])  # every laser NaN there
    assert "hold row 4" in msg and "every laser is NaN" in msg, msg


def test_too_few_positions_is_an_error_saying_how_many_are_needed(small_lab):
    msg = _bad(small_lab, ["1.0,5.0,100,-0.3", "5.5,9.5,200,-0.3", "10.0,14.0,100,0.3"])
    assert "too few positions" in msg and "2 distinct position(s)" in msg and "at least 3" in msg, msg


def test_nonpositive_force_and_missing_columns_are_errors(small_lab):
    msg = _bad(small_lab, [GOOD[0], "5.5,9.5,0,0.0", GOOD[2]])
    assert "hold row 2 (line 3)" in msg and "force_N must be > 0" in msg, msg
    msg = _bad(small_lab, GOOD, header="start_s,end_s,force_n,x_m")
    assert "missing column(s) 'force_N'; did you mean 'force_n'?" in msg, msg
    msg = _bad(small_lab, [GOOD[0], "5.5,9.5,abc,0.0", GOOD[2]])
    assert "hold row 2 (line 3)" in msg and "not a number" in msg, msg
    msg = _bad(small_lab, ["0.2,5.0,100,-0.3", *GOOD[1:]])
    assert "hold row 1" in msg and "tare window" in msg, msg


def test_explicit_settle_longer_than_a_hold_is_an_error(small_lab):
    path = small_lab["dir"] / "ok.csv"
    path.write_text("start_s,end_s,force_N,x_m\n" + "\n".join(GOOD) + "\n", encoding="utf-8")
    res = _cli(
        small_lab["run"], "--loads", path, "--config", small_lab["config"], "--out", small_lab["dir"] / "s.toml",
        "--settle-s", "4.5",
    )  # fmt: skip
    assert res.exit_code == 3 and "hold row 1" in res.stderr and "--settle-s" in res.stderr, res.output


# ---------------------------------------------------------------- identifiability and settling


def _arrays(sim, cfg):
    lasers = np.stack([sim.columns[las.column].astype(float) + las.offset_mm for las in cfg.sensors.laser], 1)
    return sim.columns["time_s"], lasers / 1000


def test_unidentifiable_combinations_are_warned_about_with_the_holds_that_fix_them(small_lab):
    """Three holds close together at the centre, on noisy lasers: the support positions (shifted
    together) cannot be told apart; the warning names the combination and what would fix it, and
    the dominant parameter keeps its nominal value."""
    cfg = small_lab["cfg"]
    holds = _holds(positions=(-0.05, 0.0, 0.05), weights=(100.0,), hold_s=4.0)
    sim = simulate_lab_run(cfg, holds, noise_um=100.0, seed=1, fs_hz=500.0)
    res = calibrate(*_arrays(sim, cfg), Holds.from_simulation(holds), cfg, settle_s=1.0)
    assert not res.all_identifiable
    frozen = [n for n, f in res.fitted.items() if not f]
    assert frozen and all(res.params[n] == res.nominal[n] and math.isinf(res.std_errors[n]) for n in frozen)
    text = " | ".join(res.warnings)
    assert "cannot identify the combination" in text and "s_L" in text and "s_R" in text, text
    assert "holds on both sides of the left spring" in text and "kept at its nominal value" in text, text
    assert res.weak_combinations and min(res.information) < 1
    # what is written leaves the frozen values alone
    updates = res.config_updates()
    assert updates["spring_positions_m"][0] == -0.42 or updates["spring_positions_m"][1] == 0.42


def test_settled_samples_beat_ringing_ones(lab):
    """0.2 s load ramps ring the heave mode into the windows: averaging them from the start
    (settle 0) biases the fit; skipping the automatic settling time removes the bias; a hold too
    short for it is warned about."""
    true_cfg = lab["true"]
    holds = _holds(hold_s=4.5, gap_s=0.2)
    sim = simulate_lab_run(true_cfg, holds, noise_um=3.0, seed=3, fs_hz=1000.0, ramp_s=0.2)
    arrays = _arrays(sim, true_cfg)
    h = Holds.from_simulation(holds)

    def worst(res):
        return max(
            abs(res.params[n] - v) / (1e-3 if "position" in n else 0.01 * v)  # in units of 1 % / 1 mm
            for n, v in TRUE.items()
        )

    settled = calibrate(*arrays, h, lab["nominal"])
    ringing = calibrate(*arrays, h, lab["nominal"], settle_s=0.0)
    assert worst(settled) < 0.05 and worst(ringing) > 3 * worst(settled), (worst(settled), worst(ringing))
    short = _holds(hold_s=2.0, gap_s=0.2)
    sim = simulate_lab_run(true_cfg, short, noise_um=3.0, seed=3, fs_hz=1000.0, ramp_s=0.2)
    res = calibrate(*_arrays(sim, true_cfg), Holds.from_simulation(short), lab["nominal"])
    assert any("shorter than the settling time" in w for w in res.warnings), res.warnings


def test_fit_zero_recovers_a_zero_drift(small_lab):
    """With ``fit_zero`` a per-laser shift between the tare and the holds is fitted (and the
    strip parameters are not dragged by it)."""
    cfg = small_lab["cfg"]
    holds = _holds(positions=(-0.45, -0.2, 0.0, 0.2, 0.45), weights=(50.0, 150.0), hold_s=4.0)
    sim = simulate_lab_run(cfg, holds, noise_um=1.0, seed=2, fs_hz=500.0)
    t, lasers = _arrays(sim, cfg)
    drift = np.array([2.0, -1.0, 0.0, 3.0, -2.0]) * 1e-6
    lasers = lasers + np.where(t[:, None] > 0.5, drift[None, :], 0.0)  # every laser moves after the tare
    res = calibrate(t, lasers, Holds.from_simulation(holds), cfg, fit_zero=True)
    zeros = np.array([res.params[f"zero_{las.column}_m"] for las in cfg.sensors.laser])
    np.testing.assert_allclose(-zeros, drift, atol=0.3e-6)  # a range increase reads as an upward shift
    assert abs(res.params["spring_position_left_m"] + 0.42) < 2e-4
    assert abs(res.params["bending_stiffness_Nm2"] / 1720 - 1) < 0.01


# ---------------------------------------------------------------- TOML editing and the holds CSV


def test_toml_rewrite_keeps_everything_else_byte_identical():
    text = (
        '# head\r\n[slider]\r\nlength_m = 0.8\r\n"bending_stiffness_Nm2" = 1720  # EI\r\n'
        "spring_stiffness_N_m = [\r\n  2500.0,  # left\r\n  2500.0,\r\n]\r\nspring_positions_m = [-0.4, 0.4]   # x\r\n"
        "[sensors.extra]\r\nspring_positions_m = [1, 2]\r\n"
    )
    new = rewrite_toml_values(
        text,
        "slider",
        {
            "bending_stiffness_Nm2": 1857.7216,
            "spring_stiffness_N_m": [2374.5, 2575.0],
            "spring_positions_m": [-0.41, 0.41],
        },
        comment="# calibrated",
    )
    assert new == (
        '# head\r\n# calibrated\r\n[slider]\r\nlength_m = 0.8\r\n"bending_stiffness_Nm2" = 1857.722 # EI\r\n'
        "spring_stiffness_N_m = [2374.5, 2575.0]\r\nspring_positions_m = [-0.41, 0.41] # x\r\n"
        "[sensors.extra]\r\nspring_positions_m = [1, 2]\r\n"
    )
    with pytest.raises(ConfigError, match=r"cannot find 'damping_ratio = \.\.\.'"):
        rewrite_toml_values(text, "slider", {"damping_ratio": 0.02})


def test_holds_csv_reader(tmp_path):
    path = tmp_path / "h.csv"
    path.write_text("# weights of the depot rig\nx_m,force_N,start_s,end_s,note\n0.1,98.1,1,5,a\n\n-0.2,49,6,9,b\n")
    h = read_holds_csv(path)
    assert h.x_m.tolist() == [0.1, -0.2] and h.start_s.tolist() == [1, 6] and h.line.tolist() == [3, 5]
    with pytest.raises(InputDataError, match="holds file not found"):
        read_holds_csv(tmp_path / "none.csv")
    path.write_text("start_s,end_s,force_N\n")
    with pytest.raises(InputDataError, match="missing column"):
        read_holds_csv(path)
