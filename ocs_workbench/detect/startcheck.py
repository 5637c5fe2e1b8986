"""Start-of-run consistency: does the configured geometry explain the data?

Over the first :data:`START_S` seconds of moving rows (collected block by block by
:class:`StartCheck`), three checks; a failed one is a ``start_check`` event (severity
``warning``) whose ``detail`` names the likely cause — never an error, never silent:

- **loads on the strip**: most rows carry a fitted load (> :data:`LOADED_N`), and a plausible one
  (median below twice ``force_high_N``); otherwise the readings are in a wrong unit (m for mm),
  or an offset or sign is wrong;
- **lasers in a plausible order** (frame measured): the strip hangs below the frame line at every
  strip laser (deflection v = b(x) − y ≥ −:data:`ORDER_TOL_M`), by less than
  :data:`MAX_DEFLECTION_M`;
- **residuals near the noise**: the median fit residual is within 3 σ + 5 µm of the lasers' noise
  σ (estimated from the data: the MAD of each laser's second difference). If not, the cause is
  sought: two strip columns swapped (a refit with them swapped explains the data), one laser's
  offset (its mean residual stands out, and the others explain the data without it), or else the
  geometry (laser or spring positions, the strip) itself.

``peak_value`` is the median residual (µm), ``threshold`` the limit it was held to.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from ..config import Config
from ..estimate.frames import frame_mode
from ..estimate.pointload import GreenTable, fit_point_load
from .events import Event

__all__ = ["START_S", "StartCheck", "start_consistency"]

START_S = 3.0  # seconds of moving rows the check looks at
LOADED_N = 20.0  # a row carries a load above this fitted force
ORDER_TOL_M = 0.002  # the strip may read this far above the frame line (noise, mounting)
MAX_DEFLECTION_M = 0.1  # a strip deflected further from its frame line is not this strip's reading
N_BASIS = 3
GEOMETRY = "the configured geometry (laser or spring positions, the strip) does not explain the readings"
_FIELDS = ("time_s", "chainage_m", "y", "line", "force", "position", "residual", "q_dyn", "valid", "offset")


class StartCheck:
    """Collects the first :data:`START_S` s of moving rows over the blocks, then checks them once."""

    def __init__(self, cfg: Config, fs_hz: float) -> None:
        self.cfg, self.fs_hz = cfg, fs_hz
        self.parts: dict[str, list[np.ndarray]] = {k: [] for k in _FIELDS}
        self.n = 0
        self.events: list[Event] | None = None

    def add(self, block: Any) -> None:
        """One block (:class:`~ocs_workbench.pipeline.types.Block`) along the run."""
        if self.events is not None:
            return
        e, r, moving = block.estimate, block.run, block.moving
        take = np.flatnonzero(moving)[: max(int(START_S * self.fs_hz) - self.n, 0)]
        # the raw evidence: the readings before the self-checks compensated an offset (a swap or a
        # wrong offset from the start is the start check's to name, not an offset shift's), and the
        # rows the misfit check took out (the evidence this check explains)
        # (of the rows taken only: the first seconds, not the block)
        offset = e.laser_offset_m[take]
        vals = (r.time_s[take], r.chainage_m[take], e.laser_height_m[take] + offset, e.frame_line_m[take],
                e.force_raw_N[take], e.position_raw_m[take], e.residual_rms_m[take], e.dynamic_modal[take],
                e.valid[take] | e.misfit[take], offset.any(axis=1))  # fmt: skip
        for k, v in zip(_FIELDS, vals, strict=True):
            self.parts[k].append(v)
        self.n += len(take)
        if self.n >= int(START_S * self.fs_hz):
            self.finish()

    def finish(self) -> list[Event]:
        """The check's events (run once; a run shorter than :data:`START_S` is checked on what it has)."""
        if self.events is None:
            rows = {k: np.concatenate(v) if v else np.zeros(0) for k, v in self.parts.items()}
            self.events = start_consistency(rows, self.cfg) if self.n >= 64 else []
            self.parts = {}
        return self.events


def noise_m(y: np.ndarray) -> np.ndarray:
    """Robust noise σ per laser (L,), m: MAD of the second difference / √6."""
    d2 = np.diff(y, 2, axis=0)
    with np.errstate(all="ignore"):
        med = np.nanmedian(d2, axis=0)
        return 1.4826 * np.nanmedian(np.abs(d2 - med), axis=0) / np.sqrt(6.0)


def start_consistency(rows: dict[str, np.ndarray], cfg: Config) -> list[Event]:
    """``start_check`` warnings for the first seconds of a run (``rows``: the :class:`StartCheck`
    fields, each (m,) or (m, k)); empty when the geometry explains the data."""
    from ..model.response import build_model

    model = build_model(cfg)
    table = GreenTable(model, cfg.sensors.laser_x_m)
    cols = [las.column for las in cfg.sensors.laser]
    x = np.asarray(cfg.sensors.laser_x_m)
    y, line = rows["y"], rows["line"]
    sigma = float(np.nanmedian(noise_m(y)))
    limit = 3 * sigma + 5e-6
    loaded = rows["valid"] & (rows["force"] > LOADED_N)
    causes: list[str] = []
    residual = float(np.nanmedian(rows["residual"][loaded])) if loaded.any() else float("nan")
    if loaded.any() and rows["offset"][loaded].mean() > 0.5:  # mostly compensated: the raw readings' residual
        residual = _raw_residual(rows, loaded, cfg, table, model, x)
    measured = cfg.sensors.frame_mode == "measured"
    if measured:
        with np.errstate(all="ignore"):
            v = np.nanmedian(line[:, :1] + line[:, 1:] * x[None, :] - y, axis=0)
        above = [f"{c} {1e3 * d:+.1f} mm" for c, d in zip(cols, v, strict=True) if d < -ORDER_TOL_M]
        if np.nanmax(np.abs(v)) > MAX_DEFLECTION_M:
            causes.append(f"the strip reads {1e3 * np.nanmax(np.abs(v)):.0f} mm from the frame line: readings in a "
                          "wrong unit (m for mm?), or a frame or strip laser offset wrong")  # fmt: skip
        elif above:
            causes.append(f"strip lasers read the strip above the frame line ({', '.join(above)}): a frame or strip "
                          "laser offset, or its sign, is wrong, or frame and strip columns are swapped")  # fmt: skip
    if causes:
        pass  # the frame and strip lasers disagree: the fit's load and residual follow from that
    elif loaded.mean() < 0.5:
        causes.append(f"no load on the strip in {100 * (1 - loaded.mean()):.0f} % of the first rows: readings in a "
                      "wrong unit (m for mm?), a sign or an offset wrong")  # fmt: skip
    else:
        force = float(np.nanmedian(rows["force"][loaded]))
        found = _misfit_cause(rows, loaded, cfg, table, model, cols, x, (residual, limit)) if residual > limit else None
        if found is not None and not found.endswith(GEOMETRY):
            causes.append(found)  # swapped columns or one laser's offset: the load follows from it
        elif force > 2 * cfg.detection.force_high_N:
            causes.append(f"implausible load on the strip (median {force:.0f} N, above twice force_high_N): "
                          + ("a frame-laser offset or its sign is wrong, or frame columns are swapped" if measured
                             else "a laser offset or the strip's stiffness is wrong"))  # fmt: skip
        elif found is not None:
            causes.append(found)
    if not causes:
        return []
    t, c = rows["time_s"], rows["chainage_m"]
    detail = "; ".join(causes)
    peak = residual * 1e6 if np.isfinite(residual) else 0.0
    return [Event("start_check", float(c[0]), float(c[-1]), float(c[0]), float(t[0]), peak, "um", limit * 1e6,
                  "warning", time_start_s=float(t[0]), time_end_s=float(t[-1]), detail=detail)]  # fmt: skip


def _raw_residual(rows, loaded, cfg, table, model, x) -> float:
    """Median fit residual (m) of the raw readings ``rows["y"]`` on a few hundred ``loaded`` rows."""
    sel = np.flatnonzero(loaded)[:: max(1, int(loaded.sum()) // 400)]
    y, line, q = rows["y"][sel], rows["line"][sel], rows["q_dyn"][sel]
    base = np.zeros_like(y) if frame_mode(cfg).fit_options.with_offset else line[:, :1] + line[:, 1:] * x[None, :]
    return _median_residual(base - y + q @ model.mode_shapes(x, N_BASIS).T, table, cfg)


def _refit(vs: np.ndarray, table: GreenTable, cfg: Config):
    """The point-load fit of ``vs`` (m, L') with the run's frame options (grid start)."""
    o = frame_mode(cfg).fit_options
    half = cfg.slider.length_m / 2
    return fit_point_load(vs, table, with_offset=o.with_offset, a_range_m=(-half, half), n_grid=41, n_iter=6,
                          min_lasers=min(o.min_lasers, vs.shape[1]), start="grid")  # fmt: skip


def _median_residual(vs: np.ndarray, table: GreenTable, cfg: Config) -> float:
    return float(np.nanmedian(_refit(vs, table, cfg).residual_rms_m))


def _misfit_cause(rows, loaded, cfg, table, model, cols, x, levels) -> str:
    """The likely cause of residuals far above the noise: swapped columns, one laser's offset, geometry."""
    residual, limit = levels
    sel = np.flatnonzero(loaded)[:: max(1, int(loaded.sum()) // 400)]  # a few hundred rows suffice
    y, line, q = rows["y"][sel], rows["line"][sel], rows["q_dyn"][sel]
    dyn = q @ model.mode_shapes(x, N_BASIS).T
    free = frame_mode(cfg).fit_options.with_offset
    base = np.zeros_like(y) if free else line[:, :1] + line[:, 1:] * x[None, :]
    head = (f"fit residual {1e6 * residual:.0f} µm over the first {START_S:g} s, against a noise of "
            f"{1e6 * (limit - 5e-6) / 3:.1f} µm")  # fmt: skip
    best = (np.inf, None)
    for i, j in itertools.combinations(range(len(cols)), 2):
        ys = y.copy()
        ys[:, [i, j]] = ys[:, [j, i]]
        r = _median_residual(base - ys + dyn, table, cfg)
        best = min(best, (r, (i, j)), key=lambda b: b[0])
    if best[1] is not None and best[0] < max(0.3 * residual, 2 * limit):
        i, j = best[1]
        return f"{head}: columns {cols[i]} and {cols[j]} look swapped (swapped back: {1e6 * best[0]:.0f} µm)"
    if len(cols) < 5:
        return f"{head}: {GEOMETRY}"
    vs = base - y + dyn
    best_k = (np.inf, -1, 0.0)
    for k in range(len(cols)):  # leave each laser out: the one whose absence explains the rest
        keep = np.delete(np.arange(len(cols)), k)
        fit = _refit(vs[:, keep], GreenTable(model, x[keep]), cfg)
        r_k = float(np.nanmedian(fit.residual_rms_m))
        pred = fit.force_N * table(np.nan_to_num(fit.position_m))[:, k] + fit.offset_m
        shift = float(np.nanmedian(pred - vs[:, k]))  # its reading + offset is this much too long (m)
        best_k = min(best_k, (r_k, k, shift), key=lambda b: b[0])
    r_k, k, shift = best_k
    if r_k < max(0.3 * residual, 2 * limit):
        return (f"{head}: the offset of {cols[k]} looks wrong by about {1e3 * shift:+.2f} mm (reading + offset "
                f"too {'long' if shift > 0 else 'short'}; the other lasers agree to {1e6 * r_k:.0f} µm)")  # fmt: skip
    return f"{head}: {GEOMETRY}"
