"""Zero-phase band limits and derivatives: the filters every threshold is defined by.

A hard-spot threshold means nothing without its filter (docs/method.md#hard-spots): the acceleration of the
contract is the second central difference of the displacement after a zero-phase Butterworth
low-pass of order ``order`` (default 4) at ``band_hz``. Raw second differences amplify laser
noise by ~61 m/s² per µm at 5 kHz and are never used.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..kernels.filters import sosfiltfilt_rows
from ..kernels.tables import second_difference_rows


@lru_cache(maxsize=64)
def _sos_and_zi(band_hz: float, fs_hz: float, order: int) -> tuple[np.ndarray, np.ndarray]:
    sos = butter_sos(band_hz, fs_hz, order)
    return sos, sosfilt_zi(sos)


@lru_cache(maxsize=64)
def margin_rows(fs_hz: float, band_hz: float) -> int:
    """Rows a zero-phase low-pass of ``band_hz`` smears a row (or an edge) over: 2 / band, s."""
    return math.ceil(2.0 * fs_hz / band_hz)


def butter_sos(band_hz: float, fs_hz: float, order: int = 4) -> np.ndarray:
    """Second-order sections of a Butterworth low-pass, shape (n_sections, 6)."""
    if not 0 < band_hz < fs_hz / 2:
        raise ValueError(f"band {band_hz} Hz must lie in (0, {fs_hz / 2:g}) Hz (Nyquist of {fs_hz:g} Hz)")
    if order % 2:  # odd orders pair a real pole scipy's way: left to scipy (imported when needed)
        import scipy.signal

        return scipy.signal.butter(order, band_hz, btype="low", fs=fs_hz, output="sos")
    return _butter_even_sos(band_hz, fs_hz, order)


def _butter_even_sos(band_hz: float, fs_hz: float, order: int) -> np.ndarray:
    """``scipy.signal.butter(order, band_hz, fs=fs_hz, output="sos")`` for an even order, the same
    operations (prototype poles, pre-warped bilinear transform, sections ordered by the poles'
    distance to the unit circle, the gain in the first) without importing scipy.signal (1–2 s of
    an ``ocsw analyze`` start). tests/test_kernels.py compares the two."""
    wn = 2 * band_hz / fs_hz
    warped = 2 * 2.0 * np.tan(np.pi * wn / 2.0)
    m = np.arange(-order + 1, order, 2)
    p = -np.exp(1j * np.pi * m / (2 * order)) * warped  # buttap, lp2lp_zpk
    k = 1.0 * warped**order
    p_z = (4.0 + p) / (4.0 - p)  # bilinear_zpk at fs = 2
    k_z = k * np.real(np.prod(4.0 - np.array([], dtype=complex)) / np.prod(4.0 - p))
    upper = p_z[np.imag(p_z) > 0]
    lower = p_z[np.imag(p_z) < 0]
    upper = upper[np.lexsort((abs(upper.imag), upper.real))]
    lower = lower[np.lexsort((abs(lower.imag), lower.real))]
    pole = (upper + lower.conj()) / 2  # _cplxreal: the pairs averaged
    n_sections = order // 2
    sos = np.zeros((n_sections, 6))
    left = list(pole)
    for si in range(n_sections):
        i = int(np.argmin(np.abs(1 - np.abs(np.array(left)))))
        p1 = left.pop(i)
        a = np.poly([p1, p1.conjugate()])
        sos[n_sections - si - 1] = np.concatenate([np.real(np.poly([-1.0, -1.0])), np.real(a)])
    sos[0][:3] *= k_z
    return sos


def sosfilt_zi(sos: np.ndarray) -> np.ndarray:
    """``scipy.signal.sosfilt_zi``: each section's steady state for a unit step, shape (n_sections, 2)."""
    zi = np.empty((sos.shape[0], 2))
    scale = 1.0
    for s in range(sos.shape[0]):
        b, a = sos[s, :3] / sos[s, 3], sos[s, 3:] / sos[s, 3]
        i_minus_a = np.eye(2) - np.array([[-a[1] / a[0], -a[2] / a[0]], [1.0, 0.0]]).T
        zi[s] = scale * np.linalg.solve(i_minus_a, b[1:] - a[1:] * b[0])
        scale *= sos[s, :3].sum() / sos[s, 3:].sum()
    return zi


def lowpass(x: np.ndarray, fs_hz: float, band_hz: float, order: int = 4, axis: int = 0) -> np.ndarray:
    """Zero-phase (forward–backward) Butterworth low-pass.

    Parameters
    ----------
    x : ndarray, shape (n_samples, ...) along ``axis``; must be finite
    fs_hz, band_hz : float
        Sampling rate and −6 dB point of the forward–backward filter (−3 dB of each pass), Hz.
    order : int
        Butterworth order of each pass.

    Returns
    -------
    ndarray, same shape as ``x``, float64: ``scipy.signal.sosfiltfilt`` with odd padding of
    ``12·(2·n_sections + 1)`` rows (at most n − 1), computed by the compiled
    :func:`~ocs_workbench.kernels.filters.sosfiltfilt_rows`. A band at or above Nyquist returns
    ``x`` unchanged (copy).
    """
    if band_hz >= fs_hz / 2:
        return np.array(x, dtype=float, copy=True)
    sos, zi = _sos_and_zi(float(band_hz), float(fs_hz), int(order))
    n = x.shape[axis]
    padlen = min(3 * (2 * len(sos) + 1) * 4, n - 1)
    if n < 2:
        return np.array(x, dtype=float, copy=True)
    # scipy's layout for the result: the time axis last and contiguous (the same layout, so the same
    # rounding of any later reduction over it); the input is read in place, strided (the kernel copies
    # each channel into its padded buffer anyway: a transposing copy first cost as much as the filter)
    moved = np.moveaxis(np.asarray(x, dtype=float), axis, -1)
    rows = moved.reshape(-1, n)
    out = sosfiltfilt_rows(sos, zi, rows, padlen) if rows.shape[0] else np.empty(rows.shape)
    return np.moveaxis(out.reshape(moved.shape), -1, axis)


def first_difference(x: np.ndarray, fs_hz: float, axis: int = 0) -> np.ndarray:
    """Time derivative by central differences (one-sided at the ends), unit/s."""
    return np.gradient(np.asarray(x, dtype=float), 1.0 / fs_hz, axis=axis)


def second_difference(x: np.ndarray, fs_hz: float, axis: int = 0) -> np.ndarray:
    """Second time derivative (x[i+1] − 2x[i] + x[i−1])·fs², the end values repeated, unit/s²."""
    x = np.moveaxis(np.asarray(x, dtype=float), axis, 0)
    if len(x) < 3:
        return np.moveaxis(np.zeros(x.shape), 0, axis)
    rows = x.reshape(len(x), -1)  # any layout (a low-pass's result is time-contiguous per channel): read in place
    return np.moveaxis(second_difference_rows(rows, fs_hz * fs_hz).reshape(x.shape), 0, axis)


def band_limited_acceleration(
    y_m: np.ndarray, fs_hz: float, band_hz: float, order: int = 4, axis: int = 0
) -> np.ndarray:
    """The contract's strip acceleration: zero-phase low-pass, then the second central difference.

    Parameters
    ----------
    y_m : ndarray, shape (n_samples, ...)
        Displacement (height), m; finite.

    Returns
    -------
    ndarray, same shape, m/s²
    """
    return second_difference(lowpass(y_m, fs_hz, band_hz, order, axis=axis), fs_hz, axis=axis)
