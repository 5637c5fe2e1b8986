"""Orchestration of a simulated run: drive (track or lab rig) → strip dynamics → lasers → files.

Geometry (heights above rail, up positive):

- frame (spring-base line) ``b(x, t) = b0(t) + θ(t)·x``; on the track ``b0`` is the nominal wire
  height ``H(chainage)`` through a pantograph-like 2nd-order low-pass, minus ``strip_height_m``,
  minus the static deflection at the strip centre under the mean force (so the strip meets the
  wire); constant for ``frame = "fixed"``;
- strip underside ``z(x, t) = b(x, t) − u(x, t)``, with ``u`` the down-positive deflection
  relative to the unloaded springs (the strip's own weight is taken as part of the unloaded state);
- strip laser ``i`` reads ``1000·(z(x_i) − h0) − offset_mm_i``; frame laser ``j`` reads
  ``1000·(b(x_j) − h0) − offset_mm_j``;
- truth ``wire_height_m`` is the realised contact-surface height ``z(x_c) + strip_height_m``.

Runs are produced in blocks with carried filter state, so :func:`write_simulation` streams an
hour at 5 kHz in bounded memory; :func:`simulate_run` concatenates the same blocks in memory.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..config import Config
from ..errors import OutputError, UsageError, suggest
from ..estimate.filters import band_limited_acceleration
from .dynamics import FrameFollower, StripDynamics
from .line import ForceModel, LineModel, Overbridge, RandomForce, build_line
from .sensors import DirtPlan, apply_dirt, heights_to_ranges_mm, plan_dirt

__all__ = [
    "SimOptions",
    "SimulatedRun",
    "simulate_lab_run",
    "simulate_run",
    "write_lab_simulation",
    "write_simulation",
]

TRUTH_UNITS = {
    "time_s": "s",
    "chainage_m": "m",
    "contact_force_N": "N",
    "contact_position_m": "m",
    "wire_height_m": "m",
    "accel_max_m_s2": "m/s2",
    "frame_accel_m_s2": "m/s2",
    "frame_height_m": "m",
    "dropout": None,
    "spike": None,
}
RUN_UNITS = {"time_s": "s", "chainage_m": "m", "speed_kmh": "km/h"}


@dataclass(frozen=True)
class SimOptions:
    """Further knobs of a track simulation (keyword arguments of :func:`simulate_run`)."""

    start_chainage_m: float | None = None  # default: 0 (direction 1) or length_m (direction -1)
    line_seed: int | None = None  # masts/stagger; default: the run's seed
    ramp_s: float = 0.0  # speed ramp from standstill at the start, s
    span_range_m: tuple[float, float] = (45.0, 65.0)
    stagger_range_m: tuple[float, float] = (0.2, 0.3)
    wire_height_m: float = 5.3
    presag_ratio: float = 1.0 / 1000.0
    overbridges: tuple[Overbridge, ...] = ()
    force: ForceModel = field(default_factory=ForceModel)
    hard_spot_per_km: float = 1.0  # rate of random hard spots when hard_spots is None
    contact_loss_per_km: float = 0.5  # rate of random contact losses when contact_losses is None
    hard_spot_amplitude_N: tuple[float, float] = (150.0, 400.0)
    hard_spot_duration_s: tuple[float, float] = (0.002, 0.010)
    contact_loss_duration_s: tuple[float, float] = (0.005, 0.050)
    frame_f_hz: float = 3.0  # pantograph-like low-pass of the frame following the wire
    frame_zeta: float = 0.5
    roll_mrad: float = 0.0  # amplitude of a slow frame roll (sinusoid at roll_hz)
    roll_hz: float = 0.5
    oversample: int = 1  # internal rate = oversample × fs_hz
    dropout_rate_hz: float = 0.2
    spike_rate_hz: float = 0.5
    block_rows: int = 65_536
    row_group_rows: int = 65_536
    run_id: str | None = None  # default "sim-<seed>"
    line: str | None = None  # default "SIM-<line_seed>"
    track: str = "1"
    vehicle: str = "ocsw-simulator"
    started_at: str = "2024-01-01T00:00:00+00:00"
    lab_frame_height_m: float = 0.1  # lab rig: spring-base line this far above the laser plane

    @classmethod
    def from_kwargs(cls, kwargs: dict[str, Any]) -> SimOptions:
        names = [f.name for f in dataclasses.fields(cls)]
        for key in kwargs:
            if key not in names:
                raise UsageError(f"simulate: unknown option '{key}'{suggest(key, names)}")
        opts = dict(kwargs)
        if "overbridges" in opts:
            opts["overbridges"] = tuple(
                ob if isinstance(ob, Overbridge) else Overbridge(**ob) if isinstance(ob, dict) else Overbridge(*ob)
                for ob in opts["overbridges"]
            )
        out = cls(**opts)
        if out.oversample < 1 or int(out.oversample) != out.oversample:
            raise UsageError(f"simulate: oversample must be an integer >= 1, got {out.oversample}")
        if out.block_rows < 1:
            raise UsageError("simulate: block_rows must be >= 1")
        return out


@dataclass
class SimulatedRun:
    """A simulated run in memory.

    Attributes
    ----------
    columns : dict of str to ndarray
        Exactly the run file's columns (lasers float32, mm, with noise and dirt).
    truth : dict of str to ndarray
        The truth file's columns.
    strip_height_m : ndarray, shape (n, n_lasers)
        Noiseless absolute height of the strip underside at each strip laser, m above rail.
    frame_height_m : ndarray, shape (n, n_frame)
        Noiseless spring-base-line height at each frame laser, m (n_frame = 0 without frame lasers).
    masts_m : ndarray
        Mast chainages (empty for a lab run).
    events : list of dict
        Injected events (see :func:`write_simulation`).
    metadata : dict of str to str
        File metadata with the ``ocsw.`` prefix.
    fs_hz : float
    """

    columns: dict[str, np.ndarray]
    truth: dict[str, np.ndarray]
    strip_height_m: np.ndarray
    frame_height_m: np.ndarray
    masts_m: np.ndarray
    events: list[dict[str, Any]]
    metadata: dict[str, str]
    fs_hz: float
    row_group_rows: int = 65_536

    @property
    def n_samples(self) -> int:
        return len(self.columns["time_s"])

    def write(self, out_path: str | os.PathLike[str]) -> dict[str, Path]:
        """Write the run, truth, masts and events files (same bytes as :func:`write_simulation`)."""
        sink = _Sink(Path(out_path), list(self.columns), self.metadata, self.row_group_rows)
        try:
            step = self.row_group_rows
            for a in range(0, self.n_samples, step):
                sl = slice(a, a + step)
                sink.write({k: v[sl] for k, v in self.columns.items()}, {k: v[sl] for k, v in self.truth.items()})
            return sink.close(self.masts_m, self.events)
        except BaseException:
            sink.abort()
            raise


# --------------------------------------------------------------------------- drives


@dataclass
class _TrackDrive:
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
        p = self.force_model.deterministic(self.line, c, v, sp) + fm * self.random_force.next(len(t))
        _add_pulses(p, t, self.pulses)
        for t0, dur in self.losses:
            p[(t >= t0) & (t <= t0 + dur)] = 0.0
        return np.maximum(p, 0.0)


@dataclass
class _LabDrive:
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


# --------------------------------------------------------------------------- engine


@dataclass
class _Setup:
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


def _blocks(setup: _Setup) -> Iterator[dict[str, np.ndarray]]:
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
        c, v = drive.kinematics(t)
        sp = None
        if isinstance(drive, _LabDrive):
            x_c, p = drive.contact_and_force(t)
        else:
            sp = drive.line.span(c)
            x_c = drive.contact(c, sp)
            p = drive.force(t, c, v, sp)
        if follower is not None:
            target = drive.line.height(c, sp) - setup.frame_offset_m
            if not started:
                follower.start(float(target[0]))
            b0, _, b_acc = follower.run(target)
        else:
            b0 = np.full(len(t), setup.frame_const_m)
            b_acc = np.zeros(len(t))
        if setup.roll_rad:
            theta = setup.roll_rad * np.sin(w_roll * t)
            theta_acc = -(w_roll**2) * theta
        else:
            theta = np.zeros(len(t))
            theta_acc = theta
        if not started:
            dyn.start(float(x_c[0]), float(p[0]), float(b_acc[0]), float(theta_acc[0]))
            started = True
        u_l, u_c = dyn.step(x_c, p, b_acc, theta_acc)
        sl = slice(None, None, k)
        z_l = (b0[:, None] + theta[:, None] * laser_x[None, :] - u_l)[sl]
        z_f = (b0[:, None] + theta[:, None] * frame_x[None, :])[sl]
        z_c = (b0 + theta * x_c - u_c)[sl]
        yield {
            "time_s": np.arange(j0, j0 + nb, dtype=np.int64) / setup.fs_hz,
            "chainage_m": c[sl],
            "speed_kmh": v[sl],
            "contact_force_N": p[sl],
            "contact_position_m": x_c[sl],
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
        out["accel_max_m_s2"] = np.max(np.abs(acc[a:e]), axis=1)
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


def _finish(setup: _Setup, blocks: Iterator[dict]) -> Iterator[tuple[dict, dict, dict]]:
    """Lasers with noise and dirt: yields (run columns, truth columns, noiseless heights)."""
    cfg = setup.cfg
    h0 = cfg.sensors.base_height_m
    strip_off = np.asarray([las.offset_mm for las in cfg.sensors.laser], dtype=float)
    frame_off = np.asarray([las.offset_mm for las in cfg.sensors.frame_laser], dtype=float)
    names = [las.column for las in cfg.sensors.laser]
    fnames = [las.column for las in cfg.sensors.frame_laser] if setup.measured else []
    row = 0
    for blk in blocks:
        n = len(blk["time_s"])
        ranges = heights_to_ranges_mm(blk["_z_lasers"], h0, strip_off)
        if fnames:
            ranges = np.hstack([ranges, heights_to_ranges_mm(blk["_z_frame"], h0, frame_off)])
        ranges32 = ranges.astype(np.float32)
        if setup.noise_um > 0:
            noise = setup.noise_rng.standard_normal(ranges.shape, dtype=np.float32)
            noise *= np.float32(setup.noise_um * 1e-3)
            ranges32 += noise
        drop, spike = apply_dirt(ranges32, row, setup.dirt)
        run = {"time_s": blk["time_s"], "chainage_m": blk["chainage_m"], "speed_kmh": blk["speed_kmh"]}
        for i, name in enumerate([*names, *fnames]):
            run[name] = ranges32[:, i]
        truth = {key: blk[key] for key in TRUTH_UNITS if key in blk}
        truth["dropout"] = drop
        truth["spike"] = spike
        truth = {key: truth[key] for key in TRUTH_UNITS}
        yield run, truth, {"strip": blk["_z_lasers"], "frame": blk["_z_frame"]}
        row += n


def _stream(setup: _Setup) -> Iterator[tuple[dict, dict, dict]]:
    return _finish(setup, _with_accel(_blocks(setup), setup.fs_hz, setup.cfg.detection.accel_band_hz))


# --------------------------------------------------------------------------- writing


def _schema(columns: dict[str, np.ndarray], units: dict[str, str | None], metadata: dict[str, str]) -> pa.Schema:
    fields = []
    for name, arr in columns.items():
        unit = units.get(name, "mm" if name.endswith("_mm") else None)
        meta = {b"unit": unit.encode()} if unit else None
        fields.append(pa.field(name, pa.from_numpy_dtype(arr.dtype), metadata=meta))
    return pa.schema(fields, metadata={k.encode(): v.encode() for k, v in metadata.items()} or None)


class _Sink:
    """Atomic, row-group-streaming writer of the run and truth Parquet files plus masts/events."""

    def __init__(self, out: Path, run_columns: list[str], metadata: dict[str, str], row_group_rows: int) -> None:
        if out.suffix != ".parquet":
            raise UsageError(f"{out}: the output must be a .parquet file")
        stem = out.name[: -len(".parquet")]
        self.paths = {
            "run": out,
            "truth": out.with_name(f"{stem}.truth.parquet"),
            "masts": out.with_name(f"{stem}.masts.csv"),
            "events": out.with_name(f"{stem}.events.json"),
        }
        self._tmp = {k: p.with_name(f"{p.name}.tmp-{os.getpid()}") for k, p in self.paths.items()}
        self._metadata = metadata
        self._rg = max(1, int(row_group_rows))
        self._writers: dict[str, pq.ParquetWriter] = {}
        self._pending: list[tuple[dict[str, np.ndarray], dict[str, np.ndarray]]] = []
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="ocsw-sim-writer")
        self._futures: dict[str, Future[None]] = {}
        self._n_pending = 0
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{out.parent}: cannot create output directory ({exc.strerror or exc})") from None

    def _write(self, key: str, cols: dict[str, np.ndarray], units: dict[str, str | None]) -> None:
        """Write one row group in the background thread (one in flight per file, order kept)."""
        prev = self._futures.get(key)
        if prev is not None:
            prev.result()
        self._futures[key] = self._pool.submit(self._write_now, key, cols, units)

    def _write_now(self, key: str, cols: dict[str, np.ndarray], units: dict[str, str | None]) -> None:
        if key not in self._writers:
            schema = _schema(cols, units, self._metadata)
            self._writers[key] = pq.ParquetWriter(
                self._tmp[key], schema, use_dictionary=False, compression="snappy", write_page_checksum=True
            )
        w = self._writers[key]
        table = pa.Table.from_arrays([pa.array(v) for v in cols.values()], schema=w.schema)
        w.write_table(table, row_group_size=self._rg)

    def write(self, run: dict[str, np.ndarray], truth: dict[str, np.ndarray]) -> None:
        """Queue rows; full row groups of ``row_group_rows`` are written as they fill up."""
        self._pending.append((run, truth))
        self._n_pending += len(run["time_s"])
        if self._n_pending >= self._rg:
            self._flush(final=False)

    def _flush(self, final: bool) -> None:
        if not self._pending:
            return
        run = {k: np.concatenate([p[0][k] for p in self._pending]) for k in self._pending[0][0]}
        truth = {k: np.concatenate([p[1][k] for p in self._pending]) for k in self._pending[0][1]}
        n = len(run["time_s"])
        cut = n if final else (n // self._rg) * self._rg
        try:
            if cut:
                self._write("run", {k: v[:cut] for k, v in run.items()}, RUN_UNITS)
                self._write("truth", {k: v[:cut] for k, v in truth.items()}, TRUTH_UNITS)
        except OSError as exc:
            self.abort()
            raise OutputError(f"{self.paths['run']}: cannot write ({exc.strerror or exc})") from None
        self._pending = [({k: v[cut:] for k, v in run.items()}, {k: v[cut:] for k, v in truth.items()})]
        self._n_pending = n - cut
        if self._n_pending == 0:
            self._pending = []

    def close(self, masts_m: np.ndarray, events: list[dict[str, Any]]) -> dict[str, Path]:
        self._flush(final=True)
        try:
            self._drain()
            for w in self._writers.values():
                w.close()
            lines = ["mast_id,chainage_m"] + [f"M{i + 1:04d},{c:.3f}" for i, c in enumerate(masts_m)]
            self._tmp["masts"].write_text("\n".join(lines) + "\n", encoding="utf-8")
            self._tmp["events"].write_text(json.dumps(events, indent=1) + "\n", encoding="utf-8")
            for key, path in self.paths.items():
                os.replace(self._tmp[key], path)
        except OSError as exc:
            self.abort()
            raise OutputError(f"{self.paths['run']}: cannot write ({exc.strerror or exc})") from None
        return dict(self.paths)

    def _drain(self) -> None:
        futures, self._futures = list(self._futures.values()), {}
        try:
            for f in futures:
                f.result()
        finally:
            self._pool.shutdown(wait=True)

    def abort(self) -> None:
        try:
            self._drain()
        except Exception:  # noqa: BLE001 - aborting: the temporary files are removed below
            pass
        for w in self._writers.values():
            try:
                w.close()
            except Exception:  # noqa: BLE001 - aborting: the temporary files are removed below
                pass
        for tmp in self._tmp.values():
            tmp.unlink(missing_ok=True)


# --------------------------------------------------------------------------- setup


def _events_arg(value: Any, what: str) -> list[tuple[float, float | None, float | None]] | None:
    """Normalise hard_spots / contact_losses: None, or a list of chainages / (chainage, amp, dur)."""
    if value is None:
        return None
    out = []
    for item in value:
        if isinstance(item, dict):
            out.append((float(item["chainage_m"]), item.get("amplitude"), item.get("duration_s")))
        elif isinstance(item, list | tuple):
            vals = [*item, None, None]
            out.append((float(vals[0]), vals[1], vals[2]))
        else:
            out.append((float(item), None, None))
    return out


def _metadata(opts: SimOptions, seed: int, line_seed: int, params: dict[str, Any]) -> dict[str, str]:
    return {
        "ocsw.run_id": opts.run_id or f"sim-{seed}",
        "ocsw.line": opts.line or f"SIM-{line_seed}",
        "ocsw.track": opts.track,
        "ocsw.vehicle": opts.vehicle,
        "ocsw.started_at": opts.started_at,
        "ocsw.simulated": "true",
        "ocsw.seed": str(seed),
        "ocsw.simulation": json.dumps(params, sort_keys=True, default=str),
    }


def _track_setup(
    cfg: Config,
    *,
    length_m: float | None,
    speed_kmh: float | None,
    fs_hz: float | None,
    seed: int,
    noise_um: float | None,
    hard_spots: Any,
    contact_losses: Any,
    direction: int,
    dropouts: bool,
    spikes: bool,
    options: dict[str, Any],
) -> _Setup:
    opts = SimOptions.from_kwargs(options)
    sim = cfg.simulation
    length = float(sim.length_m if length_m is None else length_m)
    speed = float(sim.speed_kmh if speed_kmh is None else speed_kmh)
    fs = float(sim.fs_hz if fs_hz is None else fs_hz)
    noise = float(sim.noise_um if noise_um is None else noise_um)
    if direction not in (1, -1):
        raise UsageError(f"simulate: direction must be 1 or -1, got {direction}")
    if not (length > 0 and speed > 0 and fs > 0):
        raise UsageError("simulate: length_m, speed_kmh and fs_hz must be > 0")
    if noise < 0:
        raise UsageError("simulate: noise_um must be >= 0")
    start = opts.start_chainage_m
    if start is None:
        start = 0.0 if direction == 1 else length
    end = start + direction * length
    c_lo, c_hi = min(start, end), max(start, end)
    line_seed = seed if opts.line_seed is None else int(opts.line_seed)
    ss = np.random.SeedSequence(seed)
    rng_events, rng_force, rng_noise, rng_dirt = (np.random.default_rng(s) for s in ss.spawn(4))
    line = build_line(
        np.random.default_rng(np.random.SeedSequence([line_seed, 1])),
        c_lo,
        c_hi,
        span_range_m=opts.span_range_m,
        stagger_range_m=opts.stagger_range_m,
        wire_height_m=opts.wire_height_m,
        presag_ratio=opts.presag_ratio,
        overbridges=opts.overbridges,
    )
    k = int(opts.oversample)
    fs_int = fs * k
    fmodel = opts.force
    half = cfg.slider.length_m / 2 - 1e-3
    drive = _TrackDrive(
        fs_int=fs_int,
        length_m=length,
        speed_kmh=speed,
        direction=direction,
        start_m=start,
        ramp_s=float(opts.ramp_s),
        line=line,
        force_model=fmodel,
        random_force=RandomForce(rng_force, fs_int, fmodel.band_hz, fmodel.random_ratio),
        pulses=[],
        losses=[],
        stagger_sign=float(direction),
        half_width=half,
    )
    duration = drive.duration_s
    n = math.floor(duration * fs + 1e-9) + 1
    margin = min(0.05 * length, 20.0)
    events: list[dict[str, Any]] = []

    def place(spec: Any, rate: float, what: str) -> list[tuple[float, float | None, float | None]]:
        given = _events_arg(spec, what)
        if given is None:
            count = rng_events.poisson(rate * length / 1000.0)
            chain = (
                np.sort(rng_events.uniform(c_lo + margin, c_hi - margin, size=count))
                if c_hi - c_lo > 2 * margin
                else []
            )
            given = [(float(c), None, None) for c in chain]
        for c, _, _ in given:
            if not (c_lo <= c <= c_hi):
                raise UsageError(f"simulate: {what} at chainage {c} m lies outside the run [{c_lo:g}, {c_hi:g}] m")
        return given

    for c, amp, dur in place(hard_spots, opts.hard_spot_per_km, "hard spot"):
        amp = float(rng_events.uniform(*opts.hard_spot_amplitude_N)) if amp is None else float(amp)
        dur = float(rng_events.uniform(*opts.hard_spot_duration_s)) if dur is None else float(dur)
        t_mid = drive.time_at(abs(c - start))
        drive.pulses.append((t_mid - dur / 2, dur, amp))
        events.append(_event("hard_spot", c, t_mid, dur, amp, t_mid - dur / 2, t_mid + dur / 2))
    for c, _amp, dur in place(contact_losses, opts.contact_loss_per_km, "contact loss"):
        dur = float(rng_events.uniform(*opts.contact_loss_duration_s)) if dur is None else float(dur)
        t0 = drive.time_at(abs(c - start))
        drive.losses.append((t0, dur))
        events.append(_event("contact_loss", c, t0, dur, 0.0, t0, t0 + dur))

    measured = cfg.sensors.frame_mode == "measured"
    n_las = len(cfg.sensors.laser) + (len(cfg.sensors.frame_laser) if measured else 0)
    dirt = plan_dirt(
        rng_dirt,
        n,
        fs,
        n_las,
        dropouts=dropouts,
        spikes=spikes,
        dropout_rate_hz=opts.dropout_rate_hz,
        spike_rate_hz=opts.spike_rate_hz,
    )
    moving = cfg.sensors.frame_mode != "fixed"
    dyn_probe = StripDynamics(cfg, fs)
    mean_force = float(fmodel.mean(speed))
    delta = float(dyn_probe.static_deflection([0.0], 0.0)[0]) * mean_force
    frame_offset = cfg.sensors.strip_height_m + delta
    frame_const = opts.wire_height_m - frame_offset
    _add_dirt_events(
        events, dirt, cfg, measured, fs, lambda t: start + direction * float(drive.distance(np.array([t]))[0])
    )
    events.sort(key=lambda e: (e["time_s"], e["kind"]))
    params = {
        "kind": "track",
        "length_m": length,
        "speed_kmh": speed,
        "fs_hz": fs,
        "seed": seed,
        "line_seed": line_seed,
        "noise_um": noise,
        "direction": direction,
        "dropouts": dropouts,
        "spikes": spikes,
        "start_chainage_m": start,
        "options": {f.name: getattr(opts, f.name) for f in dataclasses.fields(opts)},
    }
    setup = _Setup(
        cfg=cfg,
        fs_hz=fs,
        oversample=k,
        n_samples=n,
        drive=drive,
        moving_frame=moving,
        frame_const_m=frame_const,
        frame_offset_m=frame_offset,
        roll_rad=opts.roll_mrad * 1e-3,
        roll_hz=opts.roll_hz,
        noise_um=noise,
        dirt=dirt,
        noise_rng=rng_noise,
        events=events,
        masts_m=line.masts_m[(line.masts_m >= c_lo - 100) & (line.masts_m <= c_hi + 100)],
        metadata=_metadata(opts, seed, line_seed, params),
        block_rows=opts.block_rows,
        row_group_rows=opts.row_group_rows,
        measured=measured,
        frame_f_hz=opts.frame_f_hz,
        frame_zeta=opts.frame_zeta,
    )
    return setup


def _event(kind: str, c: float, t: float, dur: float, amp: float | None, t0: float, t1: float, **extra: Any) -> dict:
    out = {
        "kind": kind,
        "chainage_m": round(float(c), 6),
        "time_s": round(float(t), 9),
        "duration_s": round(float(dur), 9),
        "amplitude": None if amp is None else round(float(amp), 6),
        "time_start_s": round(float(t0), 9),
        "time_end_s": round(float(t1), 9),
    }
    out.update(extra)
    return out


def _add_dirt_events(
    events: list[dict], dirt: DirtPlan, cfg: Config, measured: bool, fs: float, chain: Callable[[float], float]
) -> None:
    cols = [las.column for las in cfg.sensors.laser]
    if measured:
        cols += [las.column for las in cfg.sensors.frame_laser]
    for d in dirt.dropouts:
        t0, dur = d.start / fs, d.length / fs
        events.append(
            _event("dropout", chain(t0), t0, dur, None, t0, (d.start + d.length - 1) / fs, column=cols[d.laser])
        )
    for s in dirt.spikes:
        t = s.sample / fs
        events.append(_event("spike", chain(t), t, 1.0 / fs, s.amplitude_mm, t, t, column=cols[s.laser], unit="mm"))


def _lab_setup(
    cfg: Config,
    holds: Sequence[Sequence[float]],
    *,
    fs_hz: float | None,
    seed: int,
    noise_um: float | None,
    pulses: Sequence[Sequence[float]],
    ramp_s: float,
    settle_s: float,
    duration_s: float | None,
    dropouts: bool,
    spikes: bool,
    options: dict[str, Any],
) -> _Setup:
    opts = SimOptions.from_kwargs(options)
    fs = float(cfg.simulation.fs_hz if fs_hz is None else fs_hz)
    noise = float(cfg.simulation.noise_um if noise_um is None else noise_um)
    tare_end = cfg.sensors.tare_window_s[1] if cfg.sensors.tare_window_s is not None else 0.0
    holds_l = sorted((tuple(map(float, h)) for h in holds), key=lambda h: h[2])
    half = cfg.slider.length_m / 2
    kt, kf, kx = [0.0], [0.0], [holds_l[0][1] if holds_l else 0.0]
    for i, (f, x, t0, t1) in enumerate(holds_l):
        if not (t1 >= t0 >= 0) or abs(x) > half:
            raise UsageError(
                f"simulate_lab_run: hold #{i + 1} {(f, x, t0, t1)} is not (force, x in strip, start <= end)"
            )
        if i == 0:
            ramp_start = max(tare_end, t0 - ramp_s)
            if t0 < tare_end:
                raise UsageError(f"simulate_lab_run: the first hold starts at {t0} s, inside the tare window")
            kt.append(ramp_start)
            kf.append(0.0)
            kx.append(x)
        elif t0 < kt[-1]:
            raise UsageError(f"simulate_lab_run: hold #{i + 1} overlaps the previous one")
        kt += [t0, t1]
        kf += [f, f]
        kx += [x, x]
    last = kt[-1]
    if holds_l:
        kt.append(last + ramp_s)
        kf.append(0.0)
        kx.append(kx[-1])
    pulse_l = [(float(p[2]), float(p[3]), float(p[0]), float(p[1])) for p in pulses]  # (t0, dur, amp, x)
    end = max([kt[-1] + settle_s] + [p[0] + p[1] + settle_s for p in pulse_l])
    duration = float(duration_s) if duration_s is not None else end
    kt.append(max(duration, kt[-1]) + 1.0)
    kf.append(0.0)
    kx.append(kx[-1])
    drive = _LabDrive(np.asarray(kt), np.asarray(kf), np.asarray(kx), pulse_l, duration)
    n = math.floor(duration * fs + 1e-9) + 1
    ss = np.random.SeedSequence(seed)
    _, _, rng_noise, rng_dirt = (np.random.default_rng(s) for s in ss.spawn(4))
    measured = cfg.sensors.frame_mode == "measured"
    n_las = len(cfg.sensors.laser) + (len(cfg.sensors.frame_laser) if measured else 0)
    dirt = plan_dirt(rng_dirt, n, fs, n_las, dropouts=dropouts, spikes=spikes)
    events: list[dict[str, Any]] = []
    for t0, dur, amp, x in pulse_l:
        events.append(_event("hard_spot", 0.0, t0 + dur / 2, dur, amp, t0, t0 + dur, x_m=x))
    _add_dirt_events(events, dirt, cfg, measured, fs, lambda t: 0.0)
    events.sort(key=lambda e: (e["time_s"], e["kind"]))
    params = {
        "kind": "lab",
        "holds": [list(h) for h in holds_l],
        "pulses": [list(p) for p in pulses],
        "fs_hz": fs,
        "seed": seed,
        "noise_um": noise,
        "ramp_s": ramp_s,
    }
    setup = _Setup(
        cfg=cfg,
        fs_hz=fs,
        oversample=int(opts.oversample),
        n_samples=n,
        drive=drive,
        moving_frame=False,
        frame_const_m=cfg.sensors.base_height_m + opts.lab_frame_height_m,
        frame_offset_m=0.0,
        roll_rad=0.0,
        roll_hz=0.0,
        noise_um=noise,
        dirt=dirt,
        noise_rng=rng_noise,
        events=events,
        masts_m=np.zeros(0),
        metadata=_metadata(dataclasses.replace(opts, line=opts.line or "LAB"), seed, seed, params),
        block_rows=opts.block_rows,
        row_group_rows=opts.row_group_rows,
        measured=measured,
    )
    return setup


# --------------------------------------------------------------------------- public API


def _collect(setup: _Setup) -> SimulatedRun:
    runs, truths, strip, frame = [], [], [], []
    for run, truth, heights in _stream(setup):
        runs.append(run)
        truths.append(truth)
        strip.append(heights["strip"])
        frame.append(heights["frame"])

    def cat(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
        return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}

    return SimulatedRun(
        columns=cat(runs),
        truth=cat(truths),
        strip_height_m=np.concatenate(strip),
        frame_height_m=np.concatenate(frame),
        masts_m=setup.masts_m,
        events=setup.events,
        metadata=setup.metadata,
        fs_hz=setup.fs_hz,
        row_group_rows=setup.row_group_rows,
    )


def _write(
    out_path: str | os.PathLike[str], setup: _Setup, progress: Callable[[int, int], None] | None
) -> dict[str, Path]:
    cfg = setup.cfg
    cols = ["time_s", "chainage_m", "speed_kmh", *(las.column for las in cfg.sensors.laser)]
    if setup.measured:
        cols += [las.column for las in cfg.sensors.frame_laser]
    sink = _Sink(Path(out_path), cols, setup.metadata, setup.row_group_rows)
    done = 0
    try:
        for run, truth, _ in _stream(setup):
            sink.write(run, truth)  # re-chunked into fixed row groups inside
            done += len(run["time_s"])
            if progress is not None:
                progress(done, setup.n_samples)
        return sink.close(setup.masts_m, setup.events)
    except BaseException:
        sink.abort()
        raise


def simulate_run(
    cfg: Config,
    *,
    length_m: float | None = None,
    speed_kmh: float | None = None,
    fs_hz: float | None = None,
    seed: int = 0,
    noise_um: float | None = None,
    hard_spots: Sequence[Any] | None = None,
    contact_losses: Sequence[Any] | None = None,
    direction: int = 1,
    dropouts: bool = True,
    spikes: bool = True,
    **options: Any,
) -> SimulatedRun:
    """Simulate a track run in memory (fine for runs of minutes).

    Parameters
    ----------
    cfg : Config
        Strip, sensors and the ``[simulation]`` defaults of length, speed, fs and noise.
    length_m, speed_kmh, fs_hz, noise_um : float, optional
        Override ``cfg.simulation``. ``noise_um`` is the rms of each laser's Gaussian noise, µm.
    seed : int
        Seeds everything (the line too unless ``line_seed`` is given): same seed, same output.
    hard_spots, contact_losses : sequence, optional
        Chainages (m), or ``(chainage_m, amplitude_N, duration_s)`` tuples / dicts; amplitude and
        duration are drawn (150–400 N, 2–10 ms; losses 5–50 ms) when not given. ``None`` places
        them at random (``hard_spot_per_km``, ``contact_loss_per_km``); ``[]`` means none.
    direction : {1, -1}
        Running direction in chainage.
    dropouts, spikes : bool
        Inject NaN bursts and single-sample spikes.
    **options
        Fields of :class:`SimOptions`.
    """
    return _collect(
        _track_setup(
            cfg,
            length_m=length_m,
            speed_kmh=speed_kmh,
            fs_hz=fs_hz,
            seed=seed,
            noise_um=noise_um,
            hard_spots=hard_spots,
            contact_losses=contact_losses,
            direction=direction,
            dropouts=dropouts,
            spikes=spikes,
            options=options,
        )
    )


def write_simulation(
    out_path: str | os.PathLike[str],
    cfg: Config,
    *,
    length_m: float | None = None,
    speed_kmh: float | None = None,
    fs_hz: float | None = None,
    seed: int = 0,
    noise_um: float | None = None,
    hard_spots: Sequence[Any] | None = None,
    contact_losses: Sequence[Any] | None = None,
    direction: int = 1,
    dropouts: bool = True,
    spikes: bool = True,
    progress: Callable[[int, int], None] | None = None,
    **options: Any,
) -> dict[str, Path]:
    """Simulate a track run block by block and write it (bounded memory).

    Writes ``OUT.parquet`` (contract §1), ``<stem>.truth.parquet``, ``<stem>.masts.csv`` and
    ``<stem>.events.json`` (each atomically). Arguments as for :func:`simulate_run`;
    ``progress(done_rows, total_rows)`` is called after each block.

    Returns
    -------
    dict
        ``{"run": Path, "truth": Path, "masts": Path, "events": Path}``.
    """
    setup = _track_setup(
        cfg,
        length_m=length_m,
        speed_kmh=speed_kmh,
        fs_hz=fs_hz,
        seed=seed,
        noise_um=noise_um,
        hard_spots=hard_spots,
        contact_losses=contact_losses,
        direction=direction,
        dropouts=dropouts,
        spikes=spikes,
        options=options,
    )
    return _write(out_path, setup, progress)


def simulate_lab_run(
    cfg: Config,
    holds: Sequence[Sequence[float]],
    *,
    fs_hz: float | None = None,
    seed: int = 0,
    noise_um: float | None = None,
    pulses: Sequence[Sequence[float]] = (),
    ramp_s: float = 0.5,
    settle_s: float = 0.5,
    duration_s: float | None = None,
    dropouts: bool = False,
    spikes: bool = False,
    **options: Any,
) -> SimulatedRun:
    """Simulate a lab rig (fixed frame): static holds of known weights.

    Parameters
    ----------
    holds : sequence of (force_N, x_m, start_s, end_s)
        Loads held constant over ``[start_s, end_s]``; zero load before the first (the tare
        window ``cfg.sensors.tare_window_s`` must lie before it) and after the last; raised-cosine
        ramps in force and position between consecutive holds (the first ramp is ``ramp_s`` long).
    pulses : sequence of (amplitude_N, x_m, start_s, duration_s)
        Half-sine force pulses added on top (e.g. for free-vibration tests).
    duration_s : float, optional
        Run length; default last hold end + ``ramp_s`` + ``settle_s``.
    """
    return _collect(
        _lab_setup(
            cfg,
            holds,
            fs_hz=fs_hz,
            seed=seed,
            noise_um=noise_um,
            pulses=pulses,
            ramp_s=ramp_s,
            settle_s=settle_s,
            duration_s=duration_s,
            dropouts=dropouts,
            spikes=spikes,
            options=options,
        )
    )


def write_lab_simulation(
    out_path: str | os.PathLike[str], cfg: Config, holds: Sequence[Sequence[float]], **kwargs: Any
) -> dict[str, Path]:
    """:func:`simulate_lab_run`, written block by block (same files as :func:`write_simulation`)."""
    progress = kwargs.pop("progress", None)
    names = ("fs_hz", "seed", "noise_um", "pulses", "ramp_s", "settle_s", "duration_s", "dropouts", "spikes")
    defaults: dict[str, Any] = {
        "fs_hz": None,
        "seed": 0,
        "noise_um": None,
        "pulses": (),
        "ramp_s": 0.5,
        "settle_s": 0.5,
        "duration_s": None,
        "dropouts": False,
        "spikes": False,
    }
    args = {k: kwargs.pop(k, defaults[k]) for k in names}
    return _write(out_path, _lab_setup(cfg, holds, options=kwargs, **args), progress)
