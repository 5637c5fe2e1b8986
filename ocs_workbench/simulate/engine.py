"""The simulation engine: drive -> strip dynamics -> lasers, block by block with carried state."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

from ..estimate.filters import band_limited_acceleration
from ..io.simulation import TRUTH_UNITS
from ..kernels.strip import abs_max_rows, add_noise_f32, frame_plane, heights_in_place, ranges_f32
from .drives import LabDrive, SimSetup
from .dynamics import FrameFollower, StripDynamics
from .noise import NoiseStream
from .sensors import apply_dirt


def _roll(setup: SimSetup, w_roll: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frame roll θ (rad) and its acceleration (rad/s²) at ``t`` (s): the sinusoid plus the random roll."""
    theta = np.zeros(len(t))
    theta_acc = np.zeros(len(t))
    if setup.roll_rad:
        theta += setup.roll_rad * np.sin(w_roll * t)
        theta_acc -= (w_roll**2) * theta
    if setup.roll_components is not None:
        f, amp, phase = setup.roll_components
        w = 2 * np.pi * f
        for wk, ak, pk in zip(w, amp, phase, strict=True):  # k sinusoids, no (n, k) temporaries
            s = ak * np.sin(wk * t + pk)
            theta += s
            theta_acc -= wk**2 * s
    return theta, theta_acc


def _blocks(setup: SimSetup) -> Iterator[dict[str, np.ndarray]]:
    """Noiseless per-sample blocks at the output rate (heights, truth, kinematics)."""
    cfg = setup.cfg
    k = setup.oversample
    fs_int = setup.fs_hz * k
    dyn = StripDynamics(cfg, fs_int)
    follower = FrameFollower(setup.frame_f_hz, setup.frame_zeta, fs_int) if setup.moving_frame else None
    laser_x = dyn.laser_x
    frame_x = np.asarray([las.x_m for las in cfg.sensors.frame_laser], dtype=float)
    drive = setup.drive
    w_roll = 2 * np.pi * setup.roll_hz
    started = False
    for j0 in range(0, setup.n_samples, setup.block_rows):
        nb = min(setup.block_rows, setup.n_samples - j0)
        t = np.arange(j0 * k, (j0 + nb) * k, dtype=np.int64) / fs_int
        time_s = t if k == 1 else np.arange(j0, j0 + nb, dtype=np.int64) / setup.fs_hz
        c, v = drive.kinematics(t)
        sp, second = None, None
        reach2 = np.zeros(len(t), dtype=bool)  # a second wire within the strip's reach (an overlap)
        if isinstance(drive, LabDrive):
            x_c, p = drive.contact_and_force(t)
        else:
            sp = drive.line.span(c)
            x_c = drive.contact(c, sp)
            p = drive.force(t, c, v, sp)
            if drive.overlaps:
                wires = drive.wires(c, x_c)
                x_c = wires.x1_m
                reach2 = wires.inside
                p2 = p * wires.share2
                second = (np.where(wires.inside, wires.x2_m, x_c), p2)
                p = p - p2
        if follower is not None:
            target = drive.line.height(c, sp) - setup.frame_offset_m
            if not started:
                follower.start(float(target[0]))
            b0, _, b_acc = follower.run(target)
        else:
            b0 = np.full(len(t), setup.frame_const_m)
            b_acc = np.zeros(len(t))
        theta, theta_acc = _roll(setup, w_roll, t)
        if not started:
            first2 = None if second is None else (float(second[0][0]), float(second[1][0]))
            dyn.start(float(x_c[0]), float(p[0]), float(b_acc[0]), float(theta_acc[0]), first2)
            started = True
        u_l, u_c = dyn.step(x_c, p, b_acc, theta_acc, second)
        sl = slice(None, None, k)
        heights_in_place(b0, theta, laser_x, u_l)  # u_l becomes the strip's heights
        z_l = u_l[sl]
        z_f = np.empty((len(t), len(frame_x)))
        frame_plane(b0, theta, frame_x, z_f)
        z_f = z_f[sl]
        z_c = (b0 + theta * x_c - u_c)[sl]
        p2 = np.zeros(len(t)) if second is None else second[1]
        x2 = np.full(len(t), np.nan) if second is None else second[0]
        yield {
            "time_s": time_s,
            "chainage_m": c[sl],
            "speed_kmh": v[sl],
            "contact_force_N": (p + p2)[sl],
            "contact_position_m": x_c[sl],
            "contact_force_1_N": p[sl],
            "contact_position_1_m": x_c[sl],
            "contact_force_2_N": np.where(reach2, p2, np.nan)[sl],
            "contact_position_2_m": np.where(reach2, x2, np.nan)[sl],
            "wire_height_m": z_c + cfg.sensors.strip_height_m,
            "frame_accel_m_s2": b_acc[sl],
            "frame_height_m": b0[sl],
            "_z_lasers": z_l,
            "_z_frame": z_f,
        }


def _with_accel(blocks: Iterator[dict[str, np.ndarray]], fs_hz: float, band_hz: float) -> Iterator[dict]:
    """Add ``accel_max_m_s2`` computed on overlapping windows (identical to a whole-run filter)."""
    pad = max(64, math.ceil(15.0 / band_hz * fs_hz))
    buf: dict[str, np.ndarray] | None = None
    have_left = False

    def emit(b: dict[str, np.ndarray], a: int, e: int) -> dict[str, np.ndarray]:
        acc = band_limited_acceleration(b["_z_lasers"], fs_hz, band_hz)
        out = {key: val[a:e] for key, val in b.items()}
        out["accel_max_m_s2"] = abs_max_rows(acc, a, e)
        return out

    for blk in blocks:
        buf = blk if buf is None else {key: np.concatenate([buf[key], blk[key]]) for key in blk}
        n = len(buf["time_s"])
        a = pad if have_left else 0
        e = n - pad
        if e - a < pad:  # too short to emit yet
            continue
        yield emit(buf, a, e)
        buf = {key: val[e - pad :] for key, val in buf.items()}
        have_left = True
    if buf is not None and len(buf["time_s"]):
        a = pad if have_left else 0
        yield emit(buf, a, len(buf["time_s"]))


def _finish(setup: SimSetup, blocks: Iterator[dict]) -> Iterator[tuple[dict, dict, dict]]:
    """Lasers with noise and dirt: yields (run columns, truth columns, noiseless heights)."""
    cfg = setup.cfg
    names = [las.column for las in cfg.sensors.laser]
    fnames = [las.column for las in cfg.sensors.frame_laser] if setup.measured else []
    n_cols = len(names) + len(fnames)
    noise = NoiseStream(setup.noise_rng, n_cols, setup.n_samples, setup.block_rows) if setup.noise_um > 0 else None
    try:
        row = 0
        for blk in blocks:
            ranges32 = _ranges(setup, blk, n_cols, noise)
            drop, spike = apply_dirt(ranges32, row, setup.dirt)
            run = {"time_s": blk["time_s"], "chainage_m": blk["chainage_m"], "speed_kmh": blk["speed_kmh"]}
            for i, name in enumerate([*names, *fnames]):
                run[name] = ranges32[:, i]
            truth = {key: blk[key] for key in TRUTH_UNITS if key in blk}
            truth["dropout"] = drop
            truth["spike"] = spike
            truth = {key: truth[key] for key in TRUTH_UNITS}
            yield run, truth, {"strip": blk["_z_lasers"], "frame": blk["_z_frame"]}
            row += len(blk["time_s"])
    finally:
        if noise is not None:
            noise.close()


def _ranges(setup: SimSetup, blk: dict[str, np.ndarray], n_cols: int, noise: NoiseStream | None) -> np.ndarray:
    """The block's laser ranges with noise, float32 mm, shape (n, n_cols), columns contiguous."""
    sensors = setup.cfg.sensors
    h0 = sensors.base_height_m
    n = len(blk["time_s"])
    ranges32 = np.empty((n, n_cols), dtype=np.float32, order="F")
    strip_off = np.asarray([las.offset_mm for las in sensors.laser], dtype=float)
    ranges_f32(blk["_z_lasers"], h0, strip_off, ranges32, 0)
    if n_cols > len(strip_off):
        frame_off = np.asarray([las.offset_mm for las in sensors.frame_laser], dtype=float)
        ranges_f32(blk["_z_frame"], h0, frame_off, ranges32, len(strip_off))
    if noise is not None:  # the same row-major draws as one standard_normal((n, n_cols)) per block
        add_noise_f32(ranges32, noise.take(n), np.float32(setup.noise_um * 1e-3))
    return ranges32


def stream_blocks(setup: SimSetup) -> Iterator[tuple[dict, dict, dict]]:
    return _finish(setup, _with_accel(_blocks(setup), setup.fs_hz, setup.cfg.detection.accel_band_hz))
