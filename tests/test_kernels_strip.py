"""The simulator's compiled strip kernel against the numpy/lfilter path it replaced (to rounding)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from ocs_workbench.simulate.dynamics import FrameFollower, SecondOrder, StripDynamics


def _reference_step(dyn: StripDynamics, zi0, x_c, force, frame_acc, roll_acc, second):
    """The einsum/``lfilter`` step (the simulator's numpy implementation before the kernel)."""
    model, n_m, n_l = dyn.model, dyn.n_modes, len(dyn.laser_x)
    resid = dyn._resid

    def gather(x):
        e, nv = model.hermite(x)
        return e, nv, np.einsum("nk,nkm->nm", nv, dyn._table_e[e])

    def bilinear(e1, nv1, e2, nv2):
        idx = 2 * e1[:, None] + np.arange(4)[None, :]
        jdx = 2 * e2[:, None] + np.arange(4)[None, :]
        return np.einsum("ni,nij,nj->n", nv1, resid[idx[:, :, None], jdx[:, None, :]], nv2)

    e, nv, g = gather(x_c)
    mf = g[:, :n_m] * force[:, None] + frame_acc[:, None] * dyn.g_heave + roll_acc[:, None] * dyn.g_pitch
    if second is not None:
        e2, nv2, g2 = gather(second[0])
        mf += g2[:, :n_m] * second[1][:, None]
    q = np.empty_like(mf)
    for r, (b, a) in enumerate(dyn.oscillators._tf):
        q[:, r], _ = scipy.signal.lfilter(b, a, mf[:, r], zi=zi0[r])
    coef = dyn._coef
    u_l = q @ dyn.phi_lasers.T + g[:, n_m : n_m + n_l] * force[:, None]
    u_l += frame_acc[:, None] * coef[n_l + 2, :n_l] + roll_acc[:, None] * coef[n_l + 3, :n_l]
    u_c = np.sum(g[:, :n_m] * q, axis=1) + bilinear(e, nv, e, nv) * force
    u_c += g[:, n_m + n_l] * frame_acc + g[:, n_m + n_l + 1] * roll_acc
    if second is None:
        return u_l, u_c, None
    f2 = second[1]
    u_l += g2[:, n_m : n_m + n_l] * f2[:, None]
    u_c += bilinear(e, nv, e2, nv2) * f2
    u_2 = np.sum(g2[:, :n_m] * q, axis=1) + bilinear(e2, nv2, e2, nv2) * f2 + bilinear(e2, nv2, e, nv) * force
    u_2 += g2[:, n_m + n_l] * frame_acc + g2[:, n_m + n_l + 1] * roll_acc
    return u_l, u_c, u_2


def _close(a, b):
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.max(np.abs(b)))


@pytest.mark.parametrize("second", [False, True])
@pytest.mark.parametrize("frame", [False, True])
def test_strip_kernel_equals_the_numpy_step(default_config, second, frame):
    dyn = StripDynamics(default_config, 5000.0)
    rng = np.random.default_rng(3)
    n = 3000
    half = default_config.slider.length_m / 2
    x_c = np.clip(0.3 * np.sin(np.arange(n) / 300.0) + 0.01 * rng.standard_normal(n), -half, half)
    force = 120 + 40 * rng.standard_normal(n)
    frame_acc = rng.standard_normal(n) if frame else np.zeros(n)
    roll_acc = 0.1 * rng.standard_normal(n) if frame else np.zeros(n)
    sec = (np.clip(x_c - 0.2, -half, half), 30 * rng.random(n)) if second else None
    first2 = None if sec is None else (float(sec[0][0]), float(sec[1][0]))
    dyn.start(float(x_c[0]), float(force[0]), float(frame_acc[0]), float(roll_acc[0]), first2)
    zi0 = dyn.oscillators.state.copy()
    # two blocks carry the state as one
    u_a, c_a = dyn.step(
        x_c[:1234],
        force[:1234],
        frame_acc[:1234],
        roll_acc[:1234],
        None if sec is None else (sec[0][:1234], sec[1][:1234]),
    )
    u2_a = dyn.last_u_second if sec else None
    u_b, c_b = dyn.step(
        x_c[1234:],
        force[1234:],
        frame_acc[1234:],
        roll_acc[1234:],
        None if sec is None else (sec[0][1234:], sec[1][1234:]),
    )
    ref_l, ref_c, ref_2 = _reference_step(dyn, zi0, x_c, force, frame_acc, roll_acc, sec)
    _close(np.vstack([u_a, u_b]), ref_l)
    _close(np.concatenate([c_a, c_b]), ref_c)
    if sec:
        _close(np.concatenate([u2_a, dyn.last_u_second]), ref_2)


def test_oscillator_bank_equals_lfilter():
    osc = SecondOrder([2 * np.pi * 40.0, 2 * np.pi * 300.0], [0.02, 0.1], 1.0 / 5000.0, "v")
    u = np.random.default_rng(1).standard_normal((5000, 2))
    osc.start(u[0])
    zi0 = osc.state.copy()
    out = np.vstack([osc.run(u[:777]), osc.run(u[777:])])
    for r, (b, a) in enumerate(osc._tf):
        ref, _ = scipy.signal.lfilter(b, a, u[:, r], zi=zi0[r])
        _close(out[:, r], ref)
    follower = FrameFollower(3.0, 0.5, 5000.0)
    follower.start(5.0)
    y, _, acc = follower.run(5.0 + 0.01 * np.sin(np.arange(2000) / 100.0))
    assert np.all(np.isfinite(acc)) and abs(y[0] - 5.0) < 1e-6


def test_strip_step_rejects_points_off_the_strip(default_config):
    from ocs_workbench.errors import ModelError

    dyn = StripDynamics(default_config, 5000.0)
    x = np.full(10, default_config.slider.length_m)
    with pytest.raises(ModelError):
        dyn.step(x, np.ones(10), np.zeros(10), np.zeros(10))


def test_height_range_noise_and_max_kernels_equal_numpy():
    from ocs_workbench.kernels.strip import abs_max_rows, add_noise_f32, frame_plane, heights_in_place, ranges_f32

    rng = np.random.default_rng(5)
    n, m = 500, 5
    b0, theta, x = 5.0 + rng.random(n), 1e-3 * rng.standard_normal(n), np.linspace(-0.4, 0.4, m)
    u = 1e-3 * rng.standard_normal((n, m))
    ref_z = b0[:, None] + theta[:, None] * x[None, :] - u
    z = u.copy()
    heights_in_place(b0, theta, x, z)
    np.testing.assert_array_equal(z, ref_z)
    plane = np.empty((n, 2))
    frame_plane(b0, theta, x[:2], plane)
    np.testing.assert_array_equal(plane, b0[:, None] + theta[:, None] * x[None, :2])
    off = rng.standard_normal(m)
    ref_r = (1000.0 * (ref_z - 5.2) - off[None, :]).astype(np.float32)
    out = np.zeros((n, m + 1), dtype=np.float32, order="F")
    ranges_f32(z, 5.2, off, out, 1)
    np.testing.assert_array_equal(out[:, 1:], ref_r)
    noise = rng.standard_normal((n, m + 1), dtype=np.float32)
    ref_n = out.copy()
    scaled = noise.copy()
    scaled *= np.float32(0.003)
    ref_n += scaled
    add_noise_f32(out, noise, np.float32(0.003))
    np.testing.assert_array_equal(out, ref_n)
    z[7, 2] = np.nan
    z[9, 0] = -9.0
    np.testing.assert_array_equal(abs_max_rows(z, 3, 400), np.max(np.abs(z[3:400]), axis=1))


def test_noise_stream_gives_the_one_call_draws():
    from ocs_workbench.simulate.noise import NoiseStream

    ref = np.random.default_rng(4).standard_normal((1001, 7), dtype=np.float32)
    stream = NoiseStream(np.random.default_rng(4), 7, 1001, 300)
    got = np.vstack([stream.take(n) for n in (3, 500, 1, 497)])
    stream.close()
    np.testing.assert_array_equal(got, ref)
    per_block = np.random.default_rng(4)  # what the simulator drew before: one call per block
    np.testing.assert_array_equal(
        np.vstack([per_block.standard_normal((n, 7), dtype=np.float32) for n in (3, 998)]), ref
    )


def test_periodic_force_kernel_equals_numpy():
    from ocs_workbench.simulate.line import ForceModel

    rng = np.random.default_rng(9)
    s, length, v = rng.random(4000), rng.uniform(40.0, 70.0, 4000), rng.uniform(0.0, 300.0, 4000)
    fm = ForceModel()
    n_d = np.maximum(1.0, np.round(length / fm.dropper_spacing_m))
    shape = 1.0 + fm.span_ratio * np.cos(2 * np.pi * s) + fm.dropper_ratio * np.cos(2 * np.pi * s * n_d)
    ref = np.maximum(fm.min_mean_N, fm.a * v**2 + fm.b) * shape
    got = fm.deterministic(None, np.zeros(4000), v, (None, s, length))
    np.testing.assert_allclose(got, ref, rtol=1e-15, atol=0)
