"""The strip model against independent references.

References and tolerances:
- Seed paper Table 1 frequencies (94.5 / 258 / 505 Hz, printed to 3 digits): FE within 0.1 %;
  the physics notes' converged FE values 94.48 / 257.85 / 504.92 / 834.45 Hz within 0.01 %.
- Rigid heave / pitch on end springs (FE, l = 1.0 m): 7.03 / 12.31 Hz within 0.1 %.
- The paper's superposition model: 92.70 / 257.51 / 504.72 Hz with eq. (12), 93.40 / 257.46 /
  504.72 Hz with exact clamped–clamped roots, to ±0.005 Hz (the printed digits).
- Statics: closed form (statically determinate reactions on the springs + simply supported
  bending between the supports, rigid overhangs) to 1e-6 relative.
- The receptance (static compliance + modal correction) against a direct solve of
  (K − ω²M + iωC) to 1e-6.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ocs_workbench.config import load_config
from ocs_workbench.model.fe import build_strip_model
from ocs_workbench.model.paper import PaperModel, clamped_roots
from ocs_workbench.model.response import build_model, response_matrices


@pytest.fixture
def table1(table1_config):
    return table1_config


def test_fe_reproduces_paper_table1_frequencies(table1):
    m = build_strip_model(table1.slider, 80)
    f = m.frequencies_hz
    np.testing.assert_allclose(f[2:5], [94.5, 258.0, 505.0], rtol=1e-3)
    np.testing.assert_allclose(f[2:6], [94.48, 257.85, 504.92, 834.45], rtol=1e-4)
    np.testing.assert_allclose(f[:2], [7.03, 12.31], rtol=1e-3)


def test_fe_converges_with_element_count(table1):
    f = [build_strip_model(table1.slider, n).frequencies_hz[2:6] for n in (8, 16, 32, 64)]
    errs = [np.max(np.abs(fi / f[-1] - 1)) for fi in f[:-1]]
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 1e-4


def test_paper_model_frequencies(table1):
    eq12 = PaperModel(table1.slider, 3, roots="eq12").bending_frequencies_hz
    exact = PaperModel(table1.slider, 3, roots="exact").bending_frequencies_hz
    np.testing.assert_allclose(eq12, [92.70, 257.51, 504.72], atol=0.005)
    np.testing.assert_allclose(exact, [93.40, 257.46, 504.72], atol=0.005)
    rigid = PaperModel(table1.slider).rigid_frequencies_hz
    m, k = table1.slider.mass_kg, 2500.0
    np.testing.assert_allclose(rigid, np.sqrt([2 * k / m, 6 * k / m]) / (2 * np.pi), rtol=1e-12)


def test_clamped_roots_satisfy_characteristic_equation():
    b = clamped_roots(6)
    np.testing.assert_allclose(np.cos(b), 1.0 / np.cosh(b), atol=1e-9)
    np.testing.assert_allclose(b[:3], [4.730041, 7.853205, 10.995608], atol=1e-6)


def _closed_form(slider, x_obs, xi):
    """Deflection (down) at x_obs for a unit load at xi between the supports."""
    (k1, k2), (s1, s2) = slider.spring_stiffness_N_m, slider.spring_positions_m
    ei, span = slider.bending_stiffness_Nm2, s2 - s1
    a = xi - s1
    b = span - a
    r1, r2 = b / span, a / span
    out = []
    for x in x_obs:
        chord = r1 / k1 + (r2 / k2 - r1 / k1) * (x - s1) / span
        xp = x - s1
        if xp < 0:
            bend = b * (span**2 - b**2) / (6 * ei * span) * xp
        elif xp > span:
            bend = -a * (span**2 - a**2) / (6 * ei * span) * (x - s2)
        elif xp <= a:
            bend = b * xp * (span**2 - b**2 - xp**2) / (6 * ei * span)
        else:
            q = span - xp
            bend = a * q * (span**2 - a**2 - q**2) / (6 * ei * span)
        out.append(chord + bend)
    return np.array(out)


@pytest.mark.parametrize("cfg_path", ["paper-section5.toml", "default.toml"])
def test_statics_match_closed_form(cfg_path, default_toml):
    cfg = load_config(default_toml.parent / cfg_path)
    slider = dataclasses.replace(cfg.slider, spring_stiffness_N_m=(2500.0, 3100.0))
    s1, s2 = slider.spring_positions_m
    loads = np.linspace(s1 + 0.01, s2 - 0.01, 7)
    x_obs = np.linspace(-slider.length_m / 2, slider.length_m / 2, 41)
    model = build_strip_model(slider, 20, loads)
    got = model.flexibility(x_obs, loads)
    for j, xi in enumerate(loads):
        want = _closed_form(slider, x_obs, xi)
        np.testing.assert_allclose(got[:, j], want, rtol=1e-6, atol=1e-6 * np.abs(want).max())


def test_collocated_response_is_symmetric_reciprocity(default_config):
    cfg = default_config
    model = build_model(cfg)
    rm = response_matrices(model, cfg.sensors.laser_x_m)
    np.testing.assert_allclose(rm.D_m_per_N, rm.D_m_per_N.T, rtol=1e-10, atol=1e-16)
    h = model.frf(cfg.sensors.laser_x_m, cfg.sensors.laser_x_m, [30.0, 150.0])
    np.testing.assert_allclose(h, np.transpose(h, (0, 2, 1)), rtol=1e-10, atol=1e-16)


def test_paper_estimator_is_exact_with_lasers_at_springs_on_fixed_frame(paper_config):
    """physics.md: 1ᵀD⁻¹ = k·[1,0,0,0,1], so 110 N at −0.25 m is recovered exactly (paper: 98.77 N)."""
    cfg = paper_config
    model = build_model(cfg)
    rm = response_matrices(model, cfg.sensors.laser_x_m)
    np.testing.assert_allclose(rm.force_weights_N_per_m, [2500, 0, 0, 0, 2500], atol=1e-6 * 2500)
    y = 110.0 * model.flexibility(cfg.sensors.laser_x_m, [-0.25])[:, 0]
    assert abs(rm.force_weights_N_per_m @ y - 110.0) < 110.0 * 1e-6
    assert 5e3 < rm.cond < 9e3  # physics.md: a consistent D has cond 6e3–9e3
    assert rm.noise_gain_N_per_um == pytest.approx(0.0035, rel=0.02)


def test_frf_matches_direct_solve_and_statics(default_config):
    cfg = default_config
    model = build_model(cfg)
    x = cfg.sensors.laser_x_m
    c = model.damping_matrix()
    for f in (0.0, 9.0, 120.0, 700.0):
        w = 2 * np.pi * f
        dyn = model.stiffness - w**2 * model.mass + 1j * w * c
        n = model.interpolation(x)
        direct = n @ np.linalg.solve(dyn, n.T)
        np.testing.assert_allclose(model.frf(x, x, [f])[0], direct, rtol=1e-6, atol=1e-7 * np.abs(direct).max())
    np.testing.assert_allclose(model.frf(x, x, [0.0])[0].real, model.flexibility(x, x), rtol=1e-8)


def test_modes_are_mass_normalised(default_config):
    cfg = default_config
    model = build_model(cfg)
    phi = model.modes
    np.testing.assert_allclose(phi.T @ model.mass @ phi, np.eye(model.n_dof), atol=1e-9)


def test_paper_model_statics_rigid_part_matches_fe_at_supports(table1):
    """At the end springs both models give the spring compressions (statically determinate)."""
    fe = build_strip_model(table1.slider, 40)
    paper = PaperModel(table1.slider)
    x = [-0.5, 0.5]
    np.testing.assert_allclose(paper.flexibility(x, [0.1]), fe.flexibility(x, [0.1]), rtol=1e-6)


def test_nonsquare_response_uses_pseudo_inverse(default_config):
    cfg = default_config
    rm = response_matrices(build_model(cfg), cfg.sensors.laser_x_m, load_x_m=[-0.2, 0.0, 0.2])
    assert rm.pseudo_inverse and rm.M_N_per_m.shape == (3, 5)
    np.testing.assert_allclose(rm.M_N_per_m @ rm.D_m_per_N, np.eye(3), atol=1e-8)
