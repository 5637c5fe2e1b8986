"""What a simulation drives: the track and lab-rig drives (kinematics, contact point, force) and
what a run's setup holds (:class:`SimSetup`: drive, events, dirt, seeds, metadata; built by
:mod:`.setup` from the public arguments)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..config import Config
from .line import ForceModel, LineModel, RandomForce
from .overlaps import OverlapState, overlap_state
from .sensors import DirtPlan

# --------------------------------------------------------------------------- drives


@dataclass
class TrackDrive:
    fs_int: float
    length_m: float
    speed_kmh: float
    direction: int
    start_m: float
    ramp_s: float
    line: LineModel
    force_model: ForceModel
    random_force: RandomForce
    pulses: list[tuple[float, float, float]]  # (t_start, duration, amplitude)
    losses: list[tuple[float, float]]  # (t_start, duration)
    stagger_sign: float
    half_width: float
    overlaps: tuple = ()  # of .overlaps.Overlap

    def wires(self, c: np.ndarray, stagger_m: np.ndarray) -> OverlapState:
        """Both wires at chainages ``c`` (``stagger_m``: the contact of :meth:`contact` there)."""
        return overlap_state(self.overlaps, c, stagger_m, self.half_width)

    @property
    def duration_s(self) -> float:
        return self.length_m / (self.speed_kmh / 3.6) + self.ramp_s / 2

    def distance(self, t: np.ndarray) -> np.ndarray:
        v = self.speed_kmh / 3.6
        if self.ramp_s <= 0:
            return v * t
        return np.where(t < self.ramp_s, v * t * t / (2 * self.ramp_s), v * (t - self.ramp_s / 2))

    def time_at(self, distance: float) -> float:
        v = self.speed_kmh / 3.6
        if self.ramp_s > 0 and distance < v * self.ramp_s / 2:
            return math.sqrt(2 * self.ramp_s * distance / v)
        return distance / v + max(self.ramp_s, 0) / 2

    def kinematics(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = self.distance(t)
        c = self.start_m + self.direction * d
        if self.ramp_s > 0:
            v = self.speed_kmh * np.clip(t / self.ramp_s, 0.0, 1.0)
        else:
            v = np.full(len(t), float(self.speed_kmh))
        return c, v

    def contact(self, c: np.ndarray, sp: tuple | None = None) -> np.ndarray:
        return np.clip(self.stagger_sign * self.line.stagger(c, sp), -self.half_width, self.half_width)

    def force(self, t: np.ndarray, c: np.ndarray, v: np.ndarray, sp: tuple | None = None) -> np.ndarray:
        fm = self.force_model.mean(v)
        p = self.force_model.deterministic(self.line, c, v, sp, fm) + fm * self.random_force.next(len(t))
        _add_pulses(p, t, self.pulses)
        for t0, dur in self.losses:
            p[(t >= t0) & (t <= t0 + dur)] = 0.0
        return np.maximum(p, 0.0)


@dataclass
class LabDrive:
    knots_t: np.ndarray
    knots_f: np.ndarray
    knots_x: np.ndarray
    pulses: list[tuple[float, float, float, float]]  # (t_start, duration, amplitude, x)
    duration: float

    @property
    def duration_s(self) -> float:
        return self.duration

    def _smooth(self, t: np.ndarray, values: np.ndarray) -> np.ndarray:
        kt = self.knots_t
        i = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, len(kt) - 2)
        span = kt[i + 1] - kt[i]
        s = np.clip(np.where(span > 0, (t - kt[i]) / np.where(span > 0, span, 1.0), 1.0), 0.0, 1.0)
        w = 0.5 - 0.5 * np.cos(np.pi * s)
        return values[i] + (values[i + 1] - values[i]) * w

    def kinematics(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(len(t)), np.zeros(len(t))

    def contact_and_force(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = self._smooth(t, self.knots_x)
        p = self._smooth(t, self.knots_f)
        for t0, dur, amp, xp in self.pulses:
            a, b = np.searchsorted(t, [t0, t0 + dur])
            if a < b:
                x[a:b] = xp
                p[a:b] += amp * np.sin(np.pi * (t[a:b] - t0) / dur)
        return x, p


def _add_pulses(p: np.ndarray, t: np.ndarray, pulses: Sequence[tuple[float, float, float]]) -> None:
    if not len(t):
        return
    for t0, dur, amp in pulses:
        if t0 + dur < t[0] or t0 > t[-1]:
            continue
        a, b = np.searchsorted(t, [t0, t0 + dur])
        p[a:b] += amp * np.sin(np.pi * (t[a:b] - t0) / dur)


@dataclass
class SimSetup:
    """Everything one simulated run needs: drive, frame motion, noise and dirt, events, metadata."""

    cfg: Config
    fs_hz: float
    oversample: int
    n_samples: int
    drive: Any
    moving_frame: bool
    frame_const_m: float
    frame_offset_m: float  # b0 = LP(H) - frame_offset_m on the track
    roll_rad: float
    roll_hz: float
    noise_um: float
    dirt: DirtPlan
    noise_rng: np.random.Generator
    events: list[dict[str, Any]]
    masts_m: np.ndarray
    metadata: dict[str, str]
    block_rows: int
    row_group_rows: int
    measured: bool
    frame_f_hz: float = 3.0
    frame_zeta: float = 0.5
    #: random roll: (frequencies Hz, amplitudes rad, phases rad) of its sinusoids, each shape (k,)
    roll_components: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
