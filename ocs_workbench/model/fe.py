"""Consistent finite-element model of the collector strip: a free Euler–Bernoulli beam on two
springs, with supports anywhere along it.

Sign convention inside the model: displacement ``u`` and load ``f`` are positive **down**
(the direction the contact wire pushes), so flexibilities are positive. Positions ``x_m`` are
metres from the strip centre, ``-L/2 … L/2``.

Degrees of freedom: per node the deflection ``w`` (m) and the rotation ``dw/dx`` (rad);
``dof = 2 * node + {0: w, 1: rotation}``. Cubic Hermite shape functions give the displacement
anywhere between nodes, so the Green's function can be evaluated at arbitrary points.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.linalg

from ..config import SliderConfig
from ..errors import ModelError


def _node_grid(length_m: float, n_elements: int, extra_x_m: Sequence[float]) -> np.ndarray:
    """Uniform nodes plus the extra points (supports, lasers), merged when closer than 1 mm/100."""
    half = length_m / 2
    base = np.linspace(-half, half, n_elements + 1)
    pts = np.concatenate([base, np.asarray(extra_x_m, dtype=float)])
    pts = np.sort(np.clip(pts, -half, half))
    tol = 1e-5 * length_m
    keep = [pts[0]]
    for x in pts[1:]:
        if x - keep[-1] > tol:
            keep.append(x)
        elif np.any(np.isclose(x, extra_x_m, atol=tol * 0.1)):
            keep[-1] = x  # snap to the requested point exactly
    keep[0], keep[-1] = -half, half
    return np.asarray(keep)


def _beam_element(h: float, ei: float, rho: float) -> tuple[np.ndarray, np.ndarray]:
    """Hermite beam element stiffness and consistent mass, shape (4, 4) each."""
    k = (ei / h**3) * np.array(
        [
            [12, 6 * h, -12, 6 * h],
            [6 * h, 4 * h * h, -6 * h, 2 * h * h],
            [-12, -6 * h, 12, -6 * h],
            [6 * h, 2 * h * h, -6 * h, 4 * h * h],
        ]
    )
    m = (rho * h / 420.0) * np.array(
        [
            [156, 22 * h, 54, -13 * h],
            [22 * h, 4 * h * h, 13 * h, -3 * h * h],
            [54, 13 * h, 156, -22 * h],
            [-13 * h, -3 * h * h, -22 * h, 4 * h * h],
        ]
    )
    return k, m


@dataclass(frozen=True)
class StripModel:
    """FE strip on springs: matrices, modes and Green's functions.

    Build with :func:`build_strip_model`. Matrices are dense (a strip needs < 200 DOFs).

    Attributes
    ----------
    slider : SliderConfig
    nodes_x_m : ndarray, shape (n_nodes,)
    stiffness : ndarray, shape (n_dof, n_dof), N/m (bending + springs)
    mass : ndarray, shape (n_dof, n_dof), kg
    """

    slider: SliderConfig
    nodes_x_m: np.ndarray
    stiffness: np.ndarray
    mass: np.ndarray
    spring_dofs: tuple[int, int]
    kind: str = field(default="fe")

    @property
    def n_dof(self) -> int:
        return self.stiffness.shape[0]

    @cached_property
    def _eig(self) -> tuple[np.ndarray, np.ndarray]:
        # Flexibility form Lᵀ K⁻¹ L ψ = ω⁻² ψ (M = L Lᵀ, φ = L⁻ᵀ ψ): the low modes, which carry the
        # physics, are its largest eigenvalues and come out ~1e-9 accurate; eigh(K, M) loses
        # ~1e-6 on them because cond(K) ≈ 1e9 (soft springs under a stiff beam).
        lower = scipy.linalg.cholesky(self.mass, lower=True)
        a = lower.T @ self.compliance @ lower
        mu, psi = scipy.linalg.eigh((a + a.T) / 2)
        mu, psi = mu[::-1], psi[:, ::-1]
        phi = scipy.linalg.solve_triangular(lower.T, psi, lower=False)
        return 1.0 / np.sqrt(mu), phi

    @property
    def omega_rad_s(self) -> np.ndarray:
        """All natural angular frequencies, ascending, rad/s, shape (n_dof,)."""
        return self._eig[0]

    @property
    def frequencies_hz(self) -> np.ndarray:
        """All natural frequencies, ascending, Hz, shape (n_dof,). The first two are heave/pitch."""
        return self._eig[0] / (2 * np.pi)

    @property
    def modes(self) -> np.ndarray:
        """Mass-normalised mode shapes (Φᵀ M Φ = I), shape (n_dof, n_dof), one column per mode."""
        return self._eig[1]

    @cached_property
    def compliance(self) -> np.ndarray:
        """K⁻¹ by Cholesky (symmetric to rounding), m/N, shape (n_dof, n_dof)."""
        return scipy.linalg.cho_solve(scipy.linalg.cho_factor(self.stiffness), np.eye(self.n_dof))

    @cached_property
    def heave_vector(self) -> np.ndarray:
        """DOF vector of a unit rigid translation, shape (n_dof,)."""
        e = np.zeros(self.n_dof)
        e[0::2] = 1.0
        return e

    @cached_property
    def pitch_vector(self) -> np.ndarray:
        """DOF vector of a unit rigid rotation about the centre (u = x), shape (n_dof,)."""
        e = np.zeros(self.n_dof)
        e[0::2] = self.nodes_x_m
        e[1::2] = 1.0
        return e

    def hermite(self, x_m: Sequence[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Element index and the 4 Hermite shape-function values at points.

        Returns
        -------
        element : ndarray of int, shape (n_points,)
            Points use DOFs ``2*element … 2*element+3``.
        values : ndarray, shape (n_points, 4)
        """
        x = np.atleast_1d(np.asarray(x_m, dtype=float))
        half = self.slider.length_m / 2
        if np.any(np.abs(x) > half * (1 + 1e-9)):
            raise ModelError(f"point(s) {x[np.abs(x) > half].tolist()[:5]} m lie outside the strip ±{half:g} m")
        nodes = self.nodes_x_m
        e = np.clip(np.searchsorted(nodes, x, side="right") - 1, 0, len(nodes) - 2)
        h = nodes[e + 1] - nodes[e]
        s = (x - nodes[e]) / h
        s2, s3 = s * s, s * s * s
        values = np.stack([1 - 3 * s2 + 2 * s3, h * (s - 2 * s2 + s3), 3 * s2 - 2 * s3, h * (s3 - s2)], axis=1)
        return e, values

    def interpolation(self, x_m: Sequence[float] | np.ndarray) -> np.ndarray:
        """Shape-function matrix N with u(x) = N @ dofs, shape (n_points, n_dof)."""
        e, values = self.hermite(x_m)
        n = np.zeros((len(e), self.n_dof))
        rows = np.arange(len(e))[:, None]
        n[rows, 2 * e[:, None] + np.arange(4)] = values
        return n

    def at_points(self, x_m: np.ndarray, right: np.ndarray) -> np.ndarray:
        """N(x) @ ``right`` without forming N: ``right`` (n_dof, k) → (n_points, k)."""
        e, values = self.hermite(x_m)
        dofs = 2 * e[:, None] + np.arange(4)
        return np.einsum("ni,nik->nk", values, right[dofs])

    def self_flexibility(self, x_m: np.ndarray) -> np.ndarray:
        """G(x, x): deflection at each point under a unit load at that point, m/N, shape (n,)."""
        e, values = self.hermite(x_m)
        dofs = 2 * e[:, None] + np.arange(4)
        block = self.compliance[dofs[:, :, None], dofs[:, None, :]]
        return np.einsum("ni,nij,nj->n", values, block, values)

    def mode_shapes(self, x_m: Sequence[float] | np.ndarray, n_modes: int | None = None) -> np.ndarray:
        """Mass-normalised mode shapes at points, shape (n_points, n_modes), 1/sqrt(kg)."""
        phi = self.modes if n_modes is None else self.modes[:, :n_modes]
        return self.interpolation(x_m) @ phi

    def flexibility(self, x_obs_m: Sequence[float], x_load_m: Sequence[float]) -> np.ndarray:
        """Static Green's function: deflection at ``x_obs`` per unit load at ``x_load``.

        Returns
        -------
        ndarray, shape (n_obs, n_load), m/N (both positive down)
        """
        return self.interpolation(x_obs_m) @ self.compliance @ self.interpolation(x_load_m).T

    def frf(
        self,
        x_obs_m: Sequence[float],
        x_load_m: Sequence[float],
        f_hz: Sequence[float] | np.ndarray,
        damping_ratio: float | None = None,
    ) -> np.ndarray:
        """Receptance between loads and observation points with modal damping.

        Computed as the exact static compliance plus the modal dynamic correction
        Σ φφᵀ (1/(ω_r² − ω² + 2iζω_rω) − 1/ω_r²), so it is exact at 0 Hz whatever the
        eigensolver's rounding.

        Returns
        -------
        ndarray, complex, shape (n_freq, n_obs, n_load), m/N
        """
        zeta = self.slider.damping_ratio if damping_ratio is None else damping_ratio
        w = 2 * np.pi * np.atleast_1d(np.asarray(f_hz, dtype=float))
        wr = self.omega_rad_s
        a = self.mode_shapes(x_obs_m)
        b = self.mode_shapes(x_load_m)
        den = wr[None, :] ** 2 - w[:, None] ** 2 + 2j * zeta * wr[None, :] * w[:, None]
        dyn = np.einsum("or,fr,lr->fol", a, 1.0 / den - 1.0 / wr[None, :] ** 2, b)
        return self.flexibility(x_obs_m, x_load_m)[None, :, :] + dyn

    def damping_matrix(self, damping_ratio: float | None = None) -> np.ndarray:
        """Modal damping matrix C = M Φ diag(2ζω) Φᵀ M, N·s/m, shape (n_dof, n_dof)."""
        zeta = self.slider.damping_ratio if damping_ratio is None else damping_ratio
        mp = self.mass @ self.modes
        return mp @ np.diag(2 * zeta * self.omega_rad_s) @ mp.T


def build_strip_model(slider: SliderConfig, n_elements: int = 40, points_m: Sequence[float] = ()) -> StripModel:
    """Assemble the FE strip: ``n_elements`` uniform elements refined so that the supports and
    ``points_m`` (e.g. laser positions) are nodes.

    Parameters
    ----------
    slider : SliderConfig
        Strip length, line density ρ (kg/m), EI (N·m²), springs (N/m) and their positions (m).
    n_elements : int
        Uniform elements before refinement.
    points_m : sequence of float
        Extra node positions, m from the strip centre.
    """
    if n_elements < 2:
        raise ModelError(f"n_elements must be >= 2, got {n_elements}")
    nodes = _node_grid(slider.length_m, n_elements, [*slider.spring_positions_m, *points_m])
    n_dof = 2 * len(nodes)
    k = np.zeros((n_dof, n_dof))
    m = np.zeros((n_dof, n_dof))
    for i, h in enumerate(np.diff(nodes)):
        ke, me = _beam_element(h, slider.bending_stiffness_Nm2, slider.line_density_kg_m)
        sl = slice(2 * i, 2 * i + 4)
        k[sl, sl] += ke
        m[sl, sl] += me
    dofs = []
    for x, ks in zip(slider.spring_positions_m, slider.spring_stiffness_N_m, strict=True):
        node = int(np.argmin(np.abs(nodes - x)))
        k[2 * node, 2 * node] += ks
        dofs.append(2 * node)
    return StripModel(slider=slider, nodes_x_m=nodes, stiffness=k, mass=m, spring_dofs=(dofs[0], dofs[1]))
