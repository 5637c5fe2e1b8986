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

The pieces: :mod:`.options` (:class:`SimOptions`, :class:`SimulatedRun`), :mod:`.drives` (track
and lab drives, the setup of a run), :mod:`.engine` (the block loop) and :mod:`.writer` (the
streaming Parquet sink); this module holds the public functions.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Config
from ..io.simulation import RUN_UNITS as RUN_UNITS
from ..io.simulation import TRUTH_UNITS as TRUTH_UNITS
from ..io.simulation import ParquetSink
from .drives import SimSetup
from .engine import stream_blocks
from .options import SimOptions, SimulatedRun
from .setup import lab_setup, track_setup

__all__ = [
    "SimOptions",
    "SimulatedRun",
    "simulate_lab_run",
    "simulate_run",
    "write_lab_simulation",
    "write_simulation",
]


# --------------------------------------------------------------------------- public API


def _collect(setup: SimSetup) -> SimulatedRun:
    runs, truths, strip, frame = [], [], [], []
    for run, truth, heights in stream_blocks(setup):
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
    out_path: str | os.PathLike[str], setup: SimSetup, progress: Callable[[int, int], None] | None
) -> dict[str, Path]:
    cfg = setup.cfg
    cols = ["time_s", "chainage_m", "speed_kmh", *(las.column for las in cfg.sensors.laser)]
    if setup.measured:
        cols += [las.column for las in cfg.sensors.frame_laser]
    sink = ParquetSink(Path(out_path), cols, setup.metadata, setup.row_group_rows)
    done = 0
    try:
        for run, truth, _ in stream_blocks(setup):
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
        track_setup(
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

    Writes ``OUT.parquet`` (``docs/data-format.md``), ``<stem>.truth.parquet``, ``<stem>.masts.csv`` and
    ``<stem>.events.json`` (each atomically). Arguments as for :func:`simulate_run`;
    ``progress(done_rows, total_rows)`` is called after each block.

    Returns
    -------
    dict
        ``{"run": Path, "truth": Path, "masts": Path, "events": Path}``.
    """
    setup = track_setup(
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
        lab_setup(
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
    return _write(out_path, lab_setup(cfg, holds, options=kwargs, **args), progress)
