"""Integration of the strip on its springs, relative to the moving head frame.

The strip's deflection relative to the frame's rigid motion, in modal coordinates::

    q̈_r + 2ζω_r q̇_r + ω_r² q_r = φ_r(x_c)·P(t) + g_r^h·b̈(t) + g_r^p·θ̈(t)

with ``g^h = Φᵀ M e_heave`` and ``g^p = Φᵀ M e_pitch`` (the frame's rigid acceleration, up-positive
heave ``b̈`` at the strip centre and roll ``θ̈``, enters as the d'Alembert load ``−M ü_b`` with the
model's down-positive ``ü_b = −(b̈ e_h + θ̈ e_p)``). ``cfg.model.n_modes`` modes are integrated
exactly (first-order-hold discretisation, ``lfilter``'s recursion with carried state, compiled:
:mod:`ocs_workbench.kernels.strip`); the
truncated modes enter quasi-statically through the residual flexibility
``R = K⁻¹ − Φ_n Ω_n⁻² Φ_nᵀ``, so a static load gives exactly ``model.flexibility``.

Deflections ``u`` are positive down (the model's convention).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.signal

from ..config import Config
from ..kernels.strip import oscillator_bank, pack_coefficients, strip_step
from ..model.fe import StripModel, build_strip_model


def _second_order_tf(omega: float, zeta: float, dt: float, output: str) -> tuple[np.ndarray, np.ndarray]:
    """FOH-exact discrete transfer function of ``y'' + 2ζω y' + ω² y = u`` (output y or y')."""
    a = np.array([[0.0, 1.0], [-(omega**2), -2.0 * zeta * omega]])
    b = np.array([[0.0], [1.0]])
    c = np.array([[1.0, 0.0]]) if output == "y" else np.array([[0.0, 1.0]])
    ad, bd, cd, dd, _ = scipy.signal.cont2discrete((a, b, c, np.zeros((1, 1))), dt, method="foh")
    num, den = scipy.signal.ss2tf(ad, bd, cd, dd)
    return np.asarray(num[0], dtype=float), np.asarray(den, dtype=float)


class SecondOrder:
    """A bank of independent 2nd-order oscillators, integrated block by block with carried state."""

    def __init__(self, omega: Sequence[float], zeta: float | Sequence[float], dt: float, output: str = "y") -> None:
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        zeta = np.broadcast_to(np.asarray(zeta, dtype=float), omega.shape)
        self._tf = [_second_order_tf(w, z, dt, output) for w, z in zip(omega, zeta, strict=True)]
        #: (n_osc, 5) ``(b0, b1, b2, a1, a2)`` normalised by ``a0`` (as ``lfilter`` does)
        self.coefficients = np.array([[*(b / a[0]), *(a[1:] / a[0])] for b, a in self._tf])
        #: (n_osc, 2) direct-form-II-transposed states, ``None`` before :meth:`start`
        self.state: np.ndarray | None = None

    def start(self, u0: np.ndarray) -> None:
        """Steady state under the constant input ``u0`` (shape (n_osc,)): nothing rings at t = 0."""
        u0 = np.atleast_1d(np.asarray(u0, dtype=float))
        self.state = np.array([scipy.signal.lfilter_zi(b, a) * u for (b, a), u in zip(self._tf, u0, strict=True)])

    def run(self, u: np.ndarray) -> np.ndarray:
        """Responses to the input block ``u`` (shape (n, n_osc)), shape (n, n_osc)."""
        if self.state is None:
            self.start(u[0])
        assert self.state is not None
        out = np.empty(u.shape)
        oscillator_bank(self.coefficients, self.state, np.ascontiguousarray(u, dtype=np.float64), out)
        return out


def _element_table(table: np.ndarray) -> np.ndarray:
    """Per-element rows of a (n_dof, m) table: shape (n_elements, 4, m)."""
    n_el = table.shape[0] // 2 - 1
    idx = 2 * np.arange(n_el)[:, None] + np.arange(4)[None, :]
    return table[idx]


class StripDynamics:
    """The strip's relative deflection under a moving point load and frame accelerations.

    Parameters
    ----------
    cfg : Config
        Slider, model (``n_elements``, ``n_modes``) and the strip-laser positions.
    fs_hz : float
        Integration rate, Hz.
    """

    def __init__(self, cfg: Config, fs_hz: float) -> None:
        points = [*cfg.sensors.laser_x_m, *(las.x_m for las in cfg.sensors.frame_laser)]
        model: StripModel = build_strip_model(cfg.slider, cfg.model.n_elements, points)
        self.model = model
        n = min(cfg.model.n_modes, model.n_dof)
        phi = model.modes[:, :n]
        w = model.omega_rad_s[:n]
        self.n_modes = n
        self.omega = w
        self.zeta = cfg.slider.damping_ratio
        resid = model.compliance - (phi / w**2) @ phi.T
        resid = (resid + resid.T) / 2
        self._phi = phi
        self._resid = resid
        self._nodes = model.nodes_x_m
        n_las = model.interpolation(cfg.sensors.laser_x_m)
        self.laser_x = np.asarray(cfg.sensors.laser_x_m, dtype=float)
        self.phi_lasers = n_las @ phi  # (n_lasers, n_modes)
        mh = model.mass @ model.heave_vector
        mp = model.mass @ model.pitch_vector
        self.g_heave = phi.T @ mh
        self.g_pitch = phi.T @ mp
        # tables gathered at x_c: [modes | residual towards the lasers | residual inertia terms]
        table = np.hstack([phi, resid @ n_las.T, (resid @ mh)[:, None], (resid @ mp)[:, None]])
        self._table_e = _element_table(table)
        self._phi_e = _element_table(phi)
        self._coef = pack_coefficients(
            self.phi_lasers, self.g_heave, self.g_pitch, n_las @ resid @ mh, n_las @ resid @ mp
        )
        self.oscillators = SecondOrder(w, self.zeta, 1.0 / fs_hz)

    def static_deflection(self, x_obs: Sequence[float], x_load: float) -> np.ndarray:
        """Deflection (m, down) at ``x_obs`` per newton at ``x_load``."""
        return self.model.flexibility(x_obs, [x_load])[:, 0]

    def step(
        self,
        x_c: np.ndarray,
        force: np.ndarray,
        frame_acc: np.ndarray,
        roll_acc: np.ndarray,
        second: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Advance one block.

        Parameters
        ----------
        x_c, force, frame_acc, roll_acc : ndarray, shape (n,)
            Contact position (m), contact force (N, down), frame heave acceleration (m/s², up) and
            roll acceleration (rad/s²).
        second : (ndarray, ndarray), optional
            A second contact wire: its position (m) and force (N), each shape (n); the strip is
            linear, so its response adds (its own deflection is :attr:`last_u_second`).

        Returns
        -------
        u_lasers : ndarray, shape (n, n_lasers)
            Relative deflection at the strip lasers, m, positive down.
        u_contact : ndarray, shape (n,)
            Relative deflection at the contact point, m, positive down.
        """
        n, n_l = len(x_c), len(self.laser_x)
        self._check_inside(x_c)
        x2, f2 = (x_c, force) if second is None else second
        if second is not None:
            self._check_inside(x2)
        osc = self.oscillators
        if osc.state is None:
            first2 = None if second is None else (float(x2[0]), float(f2[0]))
            self.start(float(x_c[0]), float(force[0]), float(frame_acc[0]), float(roll_acc[0]), first2)
        u_l, u_c, u_2 = np.empty((n, n_l)), np.empty(n), np.empty(n)
        f64 = np.float64
        strip_step(
            np.ascontiguousarray(x_c, dtype=f64),
            np.ascontiguousarray(force, dtype=f64),
            np.ascontiguousarray(frame_acc, dtype=f64),
            np.ascontiguousarray(roll_acc, dtype=f64),
            np.ascontiguousarray(x2, dtype=f64),
            np.ascontiguousarray(f2, dtype=f64),
            second is not None,
            self._nodes,
            self._table_e,
            self._resid,
            osc.coefficients,
            osc.state,
            self._coef,
            u_l,
            u_c,
            u_2,
        )
        if second is not None:
            self.last_u_second = u_2
        return u_l, u_c

    def _check_inside(self, x: np.ndarray) -> None:
        """Raise the model's error for points off the strip (as :meth:`StripModel.hermite`)."""
        half = self.model.slider.length_m / 2
        if len(x) and max(-float(np.min(x)), float(np.max(x))) > half * (1 + 1e-9):
            self.model.hermite(x)

    def start(
        self,
        x_c0: float,
        force0: float,
        frame_acc0: float = 0.0,
        roll_acc0: float = 0.0,
        second: tuple[float, float] | None = None,
    ) -> None:
        """Static equilibrium under the initial load (and a second wire's, ``(x_m, force_N)``)."""
        e, nv = self.model.hermite(np.array([x_c0]))
        phi_c = nv[0] @ self._phi_e[e[0]]
        u0 = phi_c * force0 + frame_acc0 * self.g_heave + roll_acc0 * self.g_pitch
        if second is not None:
            e2, nv2 = self.model.hermite(np.array([second[0]]))
            u0 = u0 + (nv2[0] @ self._phi_e[e2[0]]) * second[1]
        self.oscillators.start(u0)


class FrameFollower:
    """The head frame following a target height through a pantograph-like 2nd-order low-pass.

    ``y'' + 2ζω y' + ω² y = ω² u``; returns height, velocity and acceleration (exact at the
    samples for a piecewise-linear input).
    """

    def __init__(self, f_hz: float, zeta: float, fs_hz: float) -> None:
        self.omega = 2 * np.pi * f_hz
        self.zeta = zeta
        self._y = SecondOrder([self.omega], zeta, 1.0 / fs_hz, "y")
        self._v = SecondOrder([self.omega], zeta, 1.0 / fs_hz, "v")

    def start(self, u0: float) -> None:
        self._y.start(np.array([u0 * self.omega**2]))
        self._v.start(np.array([u0 * self.omega**2]))

    def run(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w2 = self.omega**2
        inp = (u * w2)[:, None]
        y = self._y.run(inp)[:, 0]
        v = self._v.run(inp)[:, 0]
        acc = w2 * (u - y) - 2 * self.zeta * self.omega * v
        return y, v, acc
