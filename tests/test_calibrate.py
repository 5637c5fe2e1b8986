"""``ocsw calibrate``, the fit: a static least-squares calibration of EI, both springs and both
support positions from a lab run of known weights (issue 9); the CLI, the written config and bad
holds files are in ``test_calibrate_cli``.

The lab run (``calibration_lab``) is simulated with a TRUE strip that differs from the nominal
config; the calibration starts from the nominal config, reads the real Parquet and CSV files, and
must recover every value within 1 % (positions within 1 mm). A track run of the TRUE strip
analysed with the calibrated config then meets the estimator's accuracy (force ≤ 0.5 % rms of the
mean in 0–20 Hz), which the nominal config misses. Holds too close together, ringing windows and
a zero drift are handled and warned about.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from calibration_lab import TRUE
from calibration_lab import holds as _holds

from ocs_workbench.calibrate import (
    Holds,
    auto_settle_s,
    calibrate,
    pinned_flexibility,
    rigid_flexibility,
)
from ocs_workbench.config import LaserConfig, load_config
from ocs_workbench.estimate.estimator import estimate_run
from ocs_workbench.estimate.filters import lowpass
from ocs_workbench.io.calibration_io import read_holds_csv
from ocs_workbench.io.reader import read_run
from ocs_workbench.model.fe import build_strip_model
from ocs_workbench.simulate import simulate_lab_run, simulate_run


def _track(cfg):
    """The same strip on a moving, measured frame (a track config)."""
    frames = (LaserConfig("frame_1_mm", -0.42, -60.0), LaserConfig("frame_2_mm", 0.42, -60.0))
    sensors = dataclasses.replace(cfg.sensors, frame_mode="measured", frame_laser=frames, tare_window_s=None)
    return dataclasses.replace(cfg, sensors=sensors)


@pytest.fixture(scope="module")
def fitted(lab):
    run = read_run(lab["run"], lab["nominal"])
    return calibrate(run.time_s, run.laser_range_m, read_holds_csv(lab["holds"]), lab["nominal"])


def _arrays(sim, cfg):
    lasers = np.stack([sim.columns[las.column].astype(float) + las.offset_mm for las in cfg.sensors.laser], 1)
    return sim.columns["time_s"], lasers / 1000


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


# ---------------------------------------------------------------- identifiability and settling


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
