"""The simulated line: masts, stagger, nominal wire height and the contact-force model.

Chainage ``c`` is metres along the line. Stagger is the lateral wire position, metres, positive to
the right looking towards increasing chainage (a run in decreasing chainage sees it mirrored).
All functions are vectorised over ``c``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

from ..kernels.strip import periodic_force


@dataclass(frozen=True)
class Overbridge:
    """A local lowering of the wire (e.g. under an overbridge): a trapezoid in chainage.

    ``drop_m`` is reached at ``centre_m ± flat_m / 2`` through ramps of slope ``gradient``.
    """

    centre_m: float
    drop_m: float = 0.2
    flat_m: float = 60.0
    gradient: float = 1.0 / 500.0

    def profile(self, c: np.ndarray) -> np.ndarray:
        ramp = abs(self.drop_m) / self.gradient
        half = self.flat_m / 2 + ramp
        frac = np.clip((half - np.abs(c - self.centre_m)) / max(ramp, 1e-9), 0.0, 1.0)
        return self.drop_m * frac


@dataclass(frozen=True)
class LineModel:
    """Masts, per-mast stagger and the nominal (unloaded) contact-wire height.

    Attributes
    ----------
    masts_m : ndarray, shape (n_masts,)
        Mast chainages, increasing, m.
    stagger_at_masts_m : ndarray, shape (n_masts,)
        Stagger at each mast (alternating sign), m; linear in between.
    wire_height_m : float
        Nominal wire height at the masts, m above rail.
    presag_ratio : float
        Parabolic pre-sag at mid-span as a fraction of the span length.
    overbridges : tuple of Overbridge
    """

    masts_m: np.ndarray
    stagger_at_masts_m: np.ndarray
    wire_height_m: float = 5.3
    presag_ratio: float = 1.0 / 1000.0
    overbridges: tuple[Overbridge, ...] = ()

    def span(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Span index, fraction ``s`` in [0, 1) along the span, span length (m), each shape of ``c``."""
        m = self.masts_m
        i = np.clip(np.searchsorted(m, c, side="right") - 1, 0, len(m) - 2)
        length = m[i + 1] - m[i]
        return i, (c - m[i]) / length, length

    def stagger(self, c: np.ndarray, sp: tuple | None = None) -> np.ndarray:
        """Lateral wire position, m (zig-zag, linear between masts); ``sp``: ``span(c)`` if known."""
        i, s, _ = self.span(c) if sp is None else sp
        a = self.stagger_at_masts_m
        return a[i] + (a[i + 1] - a[i]) * s

    def height(self, c: np.ndarray, sp: tuple | None = None) -> np.ndarray:
        """Nominal wire height above rail, m: pre-sag parabola per span minus overbridge drops."""
        _, s, length = self.span(c) if sp is None else sp
        h = self.wire_height_m - 4.0 * self.presag_ratio * length * s * (1.0 - s)
        for ob in self.overbridges:
            h = h - ob.profile(c)
        return h


def build_line(
    rng: np.random.Generator,
    c_lo: float,
    c_hi: float,
    *,
    span_range_m: tuple[float, float] = (45.0, 65.0),
    stagger_range_m: tuple[float, float] = (0.2, 0.3),
    wire_height_m: float = 5.3,
    presag_ratio: float = 1.0 / 1000.0,
    overbridges: tuple[Overbridge, ...] = (),
) -> LineModel:
    """Random masts (span uniform in ``span_range_m``) covering ``[c_lo, c_hi]`` with margin."""
    start = c_lo - rng.uniform(0.0, span_range_m[1]) - span_range_m[1]
    masts = [start]
    while masts[-1] < c_hi + 2 * span_range_m[1]:
        masts.append(masts[-1] + rng.uniform(*span_range_m))
    m = np.asarray(masts)
    sign = np.where(np.arange(len(m)) % 2 == 0, 1.0, -1.0) * (1.0 if rng.random() < 0.5 else -1.0)
    stagger = sign * rng.uniform(*stagger_range_m, size=len(m))
    return LineModel(m, stagger, wire_height_m, presag_ratio, tuple(overbridges))


@dataclass(frozen=True)
class ForceModel:
    """Contact force of the wire on the strip, before hard spots and contact losses.

    ``P = Fm(v) · (1 + span_ratio·cos 2πs + dropper_ratio·cos 2πs·n_d) + random`` where ``s`` is the
    fraction along the span, ``n_d = round(span / dropper_spacing_m)`` and the random part is
    white noise low-passed (Butterworth 4, causal) at ``band_hz``, scaled so that the total standard
    deviation is ``sigma_ratio · Fm``. ``Fm(v) = max(min_mean_N, a·v² + b)``, v in km/h.
    """

    a: float = 0.00047
    b: float = 90.0
    min_mean_N: float = 70.0
    span_ratio: float = 0.12
    dropper_ratio: float = 0.05
    dropper_spacing_m: float = 7.5
    sigma_ratio: float = 0.25
    band_hz: float = 20.0

    def mean(self, v_kmh: np.ndarray | float) -> np.ndarray:
        return np.maximum(self.min_mean_N, self.a * np.asarray(v_kmh, dtype=float) ** 2 + self.b)

    def deterministic(
        self,
        line: LineModel,
        c: np.ndarray,
        v_kmh: np.ndarray,
        sp: tuple | None = None,
        mean_N: np.ndarray | None = None,
    ) -> np.ndarray:
        """The span- and dropper-periodic force, N (``mean_N``: :meth:`mean` of ``v_kmh`` if known)."""
        _, s, length = line.span(c) if sp is None else sp
        fm = self.mean(v_kmh) if mean_N is None else mean_N
        f64 = np.float64
        s, length, fm = (np.ascontiguousarray(np.broadcast_to(a, np.shape(s)), dtype=f64) for a in (s, length, fm))
        out = np.empty(s.shape)
        periodic_force(s, length, fm, self.span_ratio, self.dropper_ratio, self.dropper_spacing_m, out)
        return out

    @property
    def random_ratio(self) -> float:
        """Standard deviation of the random part as a fraction of Fm."""
        periodic = (self.span_ratio**2 + self.dropper_ratio**2) / 2
        return float(np.sqrt(max(self.sigma_ratio**2 - periodic, 0.0)))


class RandomForce:
    """Band-limited Gaussian force fraction with carried filter state (stream-safe).

    ``next(n)`` returns the next ``n`` samples of a zero-mean process with standard deviation
    ``ratio`` (in units of Fm); it starts from rest (zero) at the first sample.
    """

    def __init__(self, rng: np.random.Generator, fs_hz: float, band_hz: float, ratio: float) -> None:
        self._rng = rng
        self._sos = scipy.signal.butter(4, min(band_hz, 0.45 * fs_hz), fs=fs_hz, output="sos")
        imp = np.zeros(int(10 * fs_hz / min(band_hz, 0.45 * fs_hz)) + 64)
        imp[0] = 1.0
        gain = float(np.sqrt(np.sum(scipy.signal.sosfilt(self._sos, imp) ** 2)))
        self._scale = ratio / gain if gain > 0 else 0.0
        self._zi = np.zeros((self._sos.shape[0], 2))

    def next(self, n: int) -> np.ndarray:
        if self._scale == 0.0:
            return np.zeros(n)
        w = self._rng.standard_normal(n)
        y, self._zi = scipy.signal.sosfilt(self._sos, w, zi=self._zi)
        return y * self._scale
