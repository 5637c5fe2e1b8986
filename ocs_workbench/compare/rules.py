"""The rules of ``ocsw compare``: levels, tolerances and the comparison of section and span
statistics (including the stagger profile) between a baseline and a current run."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..errors import UsageError
from ..report.data import STATISTICS

LEVELS = ("ok", "info", "warning", "regression", "critical")
FAIL_LEVELS = ("never", "info", "warning", "regression", "critical")
#: Section/span check that belongs to each statistic (``checks`` in the summary).
STAT_CHECK = {
    "mean_N": "mean_force",
    "std_N": "std_force",
    "stat_min_N": "stat_min_force",
    "force_max_wide_N": "max_force",
    "contact_loss_pct": "contact_loss",
    "height_min_m": "height",
    "height_max_m": "height_max",
    "stagger_max_abs_m": "stagger",
    "accel_max_m_s2": "hard_spot",
    "coverage_pct": "coverage",
}
PROFILE_BIN_M = 2.0
EXTREME_SE_RATIO = 0.6


@dataclass(frozen=True)
class Tolerance:
    """How much a statistic may change before it counts, and which way is bad.

    The tolerance is ``max(rel·|baseline|, abs, limit_frac·|limit|, noise_k·noise)``; ``noise``
    names the sampling-error model (``mean``, ``std``, ``stat``, ``extreme`` or None); ``bad`` is
    ``up``, ``down`` or ``away`` (from the centre of the mean-force window); ``level`` is the
    level of a bad change beyond tolerance.
    """

    rel: float = 0.0
    abs: float = 0.0
    limit_frac: float = 0.0
    noise: str | None = None
    bad: str = "up"
    level: str = "regression"


DEFAULT_TOLERANCES: dict[str, Tolerance] = {
    "mean_N": Tolerance(rel=0.05, abs=2.0, noise="mean", bad="away"),
    "std_N": Tolerance(rel=0.10, abs=2.0, noise="std"),
    "max_N": Tolerance(rel=0.10, abs=10.0, noise="extreme"),
    "min_N": Tolerance(rel=0.10, abs=10.0, noise="extreme", bad="down"),
    "stat_max_N": Tolerance(rel=0.05, abs=5.0, noise="stat"),
    "stat_min_N": Tolerance(rel=0.05, abs=5.0, noise="stat", bad="down"),
    "contact_loss_pct": Tolerance(abs=0.1),
    "force_max_wide_N": Tolerance(rel=0.10, abs=20.0, noise="extreme"),
    "height_min_m": Tolerance(abs=0.05, bad="down"),
    "height_max_m": Tolerance(abs=0.05),
    "stagger_max_abs_m": Tolerance(abs=0.02),
    "accel_max_m_s2": Tolerance(rel=0.25, limit_frac=0.3),
    "coverage_pct": Tolerance(abs=5.0, bad="down", level="warning"),
    "stagger_profile_m": Tolerance(abs=0.02, level="warning"),
}
_UNITS = {key: unit for key, _, unit in STATISTICS} | {"stagger_profile_m": "m"}


def level_index(level: str) -> int:
    return LEVELS.index(level)


def parse_tolerances(specs: list[str] | None) -> dict[str, Tolerance]:
    """``STAT=REL[,ABS]`` overrides (REL a fraction, e.g. ``mean_N=0.08,3``) onto the defaults."""
    out = dict(DEFAULT_TOLERANCES)
    for spec in specs or []:
        name, sep, value = spec.partition("=")
        name = name.strip()
        if not sep or name not in out:
            from ..errors import suggest

            hint = suggest(name, list(out)) if name else ""
            raise UsageError(f"--tolerance {spec!r}: expected STAT=REL[,ABS] with STAT one of the statistics{hint}")
        parts = [p.strip() for p in value.split(",")]
        try:
            nums = [float(p) for p in parts if p]
        except ValueError:
            raise UsageError(f"--tolerance {spec!r}: REL and ABS must be numbers") from None
        if not 1 <= len(nums) <= 2 or any(not (math.isfinite(v) and v >= 0) for v in nums):
            raise UsageError(f"--tolerance {spec!r}: expected one or two numbers >= 0")
        out[name] = replace(out[name], rel=nums[0], **({"abs": nums[1]} if len(nums) == 2 else {}))
    return out


# --------------------------------------------------------------------------- statistics


def note(level: str, where: str, message: str) -> dict[str, Any]:
    return {"level": level, "group": "inputs", "where": where, "what": "note", "message": message}


def _se(stat: dict[str, Any], model: str | None, band_hz: float, fs_hz: float) -> float:
    """Sampling standard error of a force statistic of one section/span (0 when unknown)."""
    sd = stat.get("std_N")
    if model is None or sd is None or not math.isfinite(sd):
        return 0.0
    if model == "extreme":
        return EXTREME_SE_RATIO * sd
    n_rows, cov = stat.get("n_rows") or 0, stat.get("coverage_pct") or 0.0
    if fs_hz <= 0 or n_rows <= 0:
        return 0.0
    n_eff = max(2.0 * band_hz * n_rows * cov / 100.0 / fs_hz, 1.0)
    se_mean, se_std = sd / math.sqrt(n_eff), sd / math.sqrt(2.0 * n_eff)
    return {"mean": se_mean, "std": se_std, "stat": math.hypot(se_mean, 3.0 * se_std)}.get(model, 0.0)


def _limit(stat: dict[str, Any], check: str | None) -> float | None:
    chk = (stat.get("checks") or {}).get(check or "") or {}
    for key in ("max", "min"):
        if chk.get(key) is not None:
            return float(chk[key])
    return None


def _check_pass(stat: dict[str, Any], check: str | None) -> bool | None:
    chk = (stat.get("checks") or {}).get(check or "") or {}
    return chk.get("pass")


def _mean_centre(limits: dict[str, Any], speed: float | None) -> float | None:
    try:
        a, lo, hi = limits["mean_force_a"], limits["mean_force_lower_N"], limits["mean_force_upper_N"]
    except (KeyError, TypeError):
        return None
    if speed is None or not math.isfinite(speed):
        return None
    return a * speed * speed + (lo + hi) / 2.0


def _f(v: Any) -> float | None:
    if v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def compare_stat(
    key: str,
    b: dict[str, Any],
    c: dict[str, Any],
    tol: Tolerance,
    ctx: dict[str, Any],
) -> dict[str, Any]:
    """One statistic of one section/span: values, change, tolerance, level and reason."""
    vb, vc = _f(b.get(key)), _f(c.get(key))
    check = STAT_CHECK.get(key)
    pb, pc = _check_pass(b, check), _check_pass(c, check)
    out: dict[str, Any] = {
        "stat": key,
        "unit": _UNITS.get(key, ""),
        "baseline": vb,
        "current": vc,
        "delta": None,
        "delta_pct": None,
        "tolerance": None,
        "bad_direction": tol.bad,
        "check": check,
        "baseline_pass": pb,
        "current_pass": pc,
        "level": "ok",
        "reason": "",
    }
    if vb is None or vc is None:
        if (vb is None) != (vc is None):
            out["level"] = "info"
            out["reason"] = f"evaluable in the {'current' if vb is None else 'baseline'} run only"
        return out
    d = vc - vb
    se_b = _se(b, tol.noise, ctx["band_hz"], ctx["fs_b"])
    se_c = _se(c, tol.noise, ctx["band_hz"], ctx["fs_c"])
    limit = _limit(c, check)
    if limit is None:
        limit = _limit(b, check)
    parts = {
        "rel": tol.rel * abs(vb),
        "abs": tol.abs,
        "limit": tol.limit_frac * abs(limit) if limit is not None else 0.0,
        "noise": ctx["noise_k"] * math.hypot(se_b, se_c),
    }
    t = max(parts.values())
    out.update(delta=d, delta_pct=100.0 * d / abs(vb) if vb else None, tolerance=t)
    out["tolerance_from"] = max(parts, key=lambda k: parts[k])
    if tol.bad == "away":
        centre = _mean_centre(ctx["limits"], _f(c.get("speed_kmh")) or _f(b.get("speed_kmh")))
        bad = abs(vc - centre) > abs(vb - centre) if centre is not None else True
        if centre is not None:
            out["reference"] = centre
    else:
        bad = d > 0 if tol.bad == "up" else d < 0
    beyond = abs(d) > t
    flip = pb is True and pc is False
    unit = out["unit"]
    change = f"{_fmt(vb, unit)} → {_fmt(vc, unit)} ({_signed(d, unit)}, tolerance ±{_fmt(t, unit)})"
    if beyond and bad:
        out["level"] = tol.level
        out["reason"] = f"worse beyond tolerance: {change}" + (f"; now fails '{check}'" if flip else "")
    elif flip:
        out["level"] = "warning"
        out["reason"] = f"crossed its limit '{check}' by a change within tolerance: {change}"
    elif beyond:
        out["level"] = "info"
        out["reason"] = f"changed beyond tolerance in the good direction: {change}"
    elif pb is False and pc is True:
        out["level"] = "info"
        out["reason"] = f"now passes '{check}': {change}"
    return out


def _fmt(v: float | None, unit: str) -> str:
    if v is None:
        return "–"
    if unit == "m":
        return f"{v * 1000:.0f} mm" if abs(v) < 1.0 else f"{v:.3f} m"
    if unit == "%":
        return f"{v:.2f} %"
    return f"{v:.1f} {unit}"


def _signed(v: float, unit: str) -> str:
    return ("+" if v >= 0 else "−") + _fmt(abs(v), unit)


def _profile_stat(pb: dict[int, float], pc: dict[int, float], lo: float, hi: float, tol: Tolerance) -> dict:
    k0, k1 = math.floor(lo / PROFILE_BIN_M), math.ceil(hi / PROFILE_BIN_M)
    diffs = [abs(pc[k] - pb[k]) for k in range(k0, k1) if k in pb and k in pc]
    out: dict[str, Any] = {
        "stat": "stagger_profile_m",
        "unit": "m",
        "baseline": None,
        "current": None,
        "delta": None,
        "delta_pct": None,
        "tolerance": tol.abs,
        "bad_direction": "up",
        "check": None,
        "baseline_pass": None,
        "current_pass": None,
        "level": "ok",
        "reason": "",
        "bins_compared": len(diffs),
    }
    if not diffs:
        return out
    p95 = float(np.percentile(diffs, 95))
    out["delta"] = p95
    if p95 > tol.abs:
        out["level"] = tol.level
        out["reason"] = (
            f"stagger profile moved: 95th percentile of |Δ| over {PROFILE_BIN_M:g} m bins is "
            f"{_fmt(p95, 'm')} (tolerance {_fmt(tol.abs, 'm')})"
        )
    return out


def compare_units(
    kind: str,
    base_rows: list[dict],
    cur_rows: list[dict],
    tolerances: dict[str, Tolerance],
    ctx: dict[str, Any],
    profiles: tuple[dict, dict] | None,
) -> list[dict[str, Any]]:
    def key(row: dict) -> Any:
        if kind == "span":
            return str(row.get("span"))
        return (round(float(row["chainage_start_m"]), 3), round(float(row["chainage_end_m"]), 3))

    cur_by = {key(r): r for r in cur_rows}
    base_by = {key(r): r for r in base_rows}
    out = []
    for k in sorted(set(base_by) | set(cur_by), key=lambda k: _start(base_by.get(k) or cur_by[k])):
        b, c = base_by.get(k), cur_by.get(k)
        row = b or c
        assert row is not None
        entry: dict[str, Any] = {
            "kind": kind,
            "id": str(row.get(kind)),
            "chainage_start_m": float(row["chainage_start_m"]),
            "chainage_end_m": float(row["chainage_end_m"]),
            "baseline_pass": b.get("pass") if b else None,
            "current_pass": c.get("pass") if c else None,
            "stats": [],
        }
        if b is None or c is None:
            entry["level"] = "info"
            entry["reason"] = f"covered by the {'current' if b is None else 'baseline'} run only"
            out.append(entry)
            continue
        for stat in tolerances:
            if stat == "stagger_profile_m":
                continue
            if stat in b or stat in c:
                entry["stats"].append(compare_stat(stat, b, c, tolerances[stat], ctx))
        if profiles is not None and "stagger_profile_m" in tolerances:
            entry["stats"].append(
                _profile_stat(
                    profiles[0],
                    profiles[1],
                    entry["chainage_start_m"],
                    entry["chainage_end_m"],
                    tolerances["stagger_profile_m"],
                )
            )
        entry["level"] = max((s["level"] for s in entry["stats"]), key=level_index, default="ok")
        entry["reason"] = "; ".join(f"{s['stat']}: {s['reason']}" for s in entry["stats"] if s["level"] != "ok")
        out.append(entry)
    return out


def _start(row: dict) -> float:
    return float(row["chainage_start_m"])
