"""The self-checks' steps of one fit pass, for :func:`.estimator.estimate_run`: the offset shifts
found on the first fit, the lasers that alone carry a misfit stretch, and the judged outputs
(valid rows, strip acceleration, misfit) of a pass. Shapes: n rows, L strip lasers."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..config import Config
from .frameoffset import frame_offsets, frame_or_strip
from .onelaser import one_laser_faults, swaps_refused
from .outputs import band_limited, strip_acceleration_max, valid_rows
from .passes import touched_rows
from .pointload import GreenTable
from .preprocess import CleanLasers, dilate
from .selfcheck import SelfCheck, fit_checks, judged_rows, self_check

#: the frame-laser offsets are not tracked this close (s) to a two-contact zone: a second wire
#: approaching (its share below the zone's evidence) reads as a line on the frame lasers (an hour
#: of clean run: a false -0.126 mm on frame_1 30-80 m before an overlap's zone with 0.5 s)
FRAME_ZONE_MARGIN_S = 3.0

__all__ = ["judged_pass", "off_laser_samples", "offsets_found", "without_samples"]


def without_samples(clean: CleanLasers, fault: np.ndarray, y: np.ndarray, off: np.ndarray):
    """(clean, fault mask, heights y) with the samples ``off`` (n, L) removed (NaN) and marked as faults."""
    return dataclasses.replace(clean, values=np.where(off, np.nan, clean.values)), fault | off, np.where(off, np.nan, y)


def offsets_found(passed, y: np.ndarray, table: GreenTable, frame, cfg: Config, fs: float,
                  refused: tuple[int, ...] = ()):  # fmt: skip
    """The offset shifts of the first fit (:func:`.selfcheck.self_check`), without those a column
    swap explains from these rows' start or that are on the lasers of a swap ``refused`` on the
    run's first block (:func:`.onelaser.swaps_refused`; ``SelfCheck.swapped`` the swaps' lasers)."""
    offsets = self_check(passed, table, frame.fit_options, fs, judged=np.zeros(len(y), dtype=bool))
    offsets, swapped = swaps_refused(offsets, passed.vs, y, passed.one_load.force_N, table, frame.fit_options,
                                     cfg.slider.length_m / 2, refused)  # fmt: skip
    offsets = dataclasses.replace(offsets, swapped=swapped)
    if frame.name != "measured":
        return offsets
    xf = np.array([las.x_m for las in cfg.sensors.frame_laser])
    near_zone = dilate(passed.tc.rows, round(FRAME_ZONE_MARGIN_S * fs))
    f_off, f_found = frame_offsets(passed.vs, passed.one_load, table, xf, fs, cfg.slider.length_m / 2, near_zone)
    wins = frame_or_strip(
        passed.vs, passed.one_load.force_N, offsets.offset_m, f_found, xf, table, cfg.slider.length_m / 2
    )
    for o, frame_wins in zip(f_found, wins, strict=True):
        if not frame_wins:  # a strip laser's shift explains it better: no frame-laser offset
            f_off[o.start : o.stop, o.laser] = 0.0
    f_found = [o for o, w in zip(f_found, wins, strict=True) if w]
    if f_found:  # the frame line explains the strip lasers' pattern there: no strip-laser offset
        hit = f_off.any(axis=1)
        keep = [o for o in offsets.offsets if not hit[o.start : o.stop].any()]
        strip = offsets.offset_m.copy()
        for o in offsets.offsets:
            if o not in keep:
                strip[o.start : o.stop, o.laser] = 0.0
        offsets = dataclasses.replace(offsets, offset_m=strip, offsets=keep)
    return dataclasses.replace(offsets, frame_offset_m=f_off, frame_offsets=tuple(f_found))


def off_laser_samples(passed, checks: SelfCheck, table: GreenTable, frame, cfg: Config, fs: float) -> np.ndarray:
    """Samples (n, L) of lasers that alone carry a misfit stretch (:func:`.onelaser.one_laser_faults`)."""
    r = fit_checks(passed, table, frame.fit_options.with_offset, fs).residual_m  # computed once per pass
    return one_laser_faults(passed.vs, r, checks, table, frame.fit_options, fs, cfg.slider.length_m / 2)


def judged_pass(passed, clean: CleanLasers, y: np.ndarray, fault: np.ndarray, ctx) -> tuple:
    """Valid rows (not misfit), the strip acceleration, the time gaps, the misfit checks with the
    offsets found before, and the band-limited outputs of one fit pass; ``ctx`` = (table, frame,
    cfg, fs, time_s, checking, offsets (:class:`SelfCheck`))."""
    table, frame, cfg, fs, time_s, checking, offsets = ctx
    fit, line, loads, q_dyn = passed.fit, passed.line, passed.loads, passed.q_dyn
    solved, bl = np.isfinite(fit.force_N), band_limited(fit, fs, cfg)
    valid, at_gap, gaps = valid_rows(solved, time_s, fs, bl.stats_band_hz)
    accel_max = strip_acceleration_max(cfg, fs, clean, y, at_gap, (line, table, loads.psi_l, bl, q_dyn))
    checks = SelfCheck.none(len(valid), fault.shape[1])
    if checking:  # misfit on this fit; the offsets as found on the first
        judged = judged_rows(valid, touched_rows(clean, fault), accel_max, fit.force_N, cfg, fs)
        checks = self_check(passed, table, frame.fit_options, fs, track=False, judged=judged)
    return valid & ~checks.misfit, accel_max, gaps, checks.with_offsets(offsets), bl
