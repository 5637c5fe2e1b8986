"""``ocsw calibrate``: fit EI, the spring stiffnesses and the spring positions to a lab run of
static holds, and write the calibrated config."""

from __future__ import annotations

import json
import math
from pathlib import Path

import typer

from .common import cli_errors, info


def calibrate(
    run: Path = typer.Argument(..., help="Lab or depot run (track-run Parquet) of static holds on a fixed frame."),
    loads: Path = typer.Option(
        ..., "--loads", "-l", help="Holds CSV: start_s, end_s, force_N, x_m (one row per hold; other columns ignored)."
    ),
    config: Path = typer.Option(
        ..., "--config", "-c", help='Nominal config of the lab run: frame = "fixed" and tare_window_s (zero load).'
    ),
    out: Path = typer.Option(..., "--out", "-o", help="Calibrated config to write (the input with the fitted values)."),
    target: Path = typer.Option(
        None,
        "--target",
        help="Write the fitted values into this config instead of --config (e.g. the vehicle's track config); "
        "it must describe the same strip.",
    ),
    settle_s: float = typer.Option(
        None,
        "--settle-s",
        help="Seconds skipped at the start of every hold before averaging (default: max(0.3 s, 5/(zeta*omega)) of "
        "the nominal heave mode, the time its ringing takes to decay to <1 %).",
    ),
    fit_zero: bool = typer.Option(
        False, "--fit-zero", help="Also fit a zero shift per laser (drift between the tare window and the holds)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON on stdout."),
) -> None:
    """Calibrate the strip model from RUN: least-squares fit of EI, k_L, k_R and the two spring
    positions to the settled deflections of known weights, with standard errors, residuals and
    identifiability warnings; writes OUT, a copy of the config that differs only in those values."""
    with cli_errors():
        from ..services import run_calibration

        result, report = run_calibration(run, loads, config, out, target=target, settle_s=settle_s, fit_zero=fit_zero)
    for w in result.warnings:
        info(f"ocsw: warning: {w}")
    if as_json:
        from ..io.atomic import jsonable

        typer.echo(json.dumps(jsonable(report), indent=2, allow_nan=False))
        return
    typer.echo(format_report(report))


def _num(value: float | None, fmt: str) -> str:
    if value is None or not math.isfinite(value):
        return "-"
    return format(value, fmt)


def format_report(r: dict) -> str:
    """Human-readable tables of a calibration report (``run_calibration``'s dict)."""
    holds = r["holds"]
    n_pos = len({round(h["x_m"], 3) for h in holds})
    settle = f"{r['settle_s']:.3g} s" + (" (auto: max(0.3 s, 5/(zeta*omega_heave)))" if r["settle_auto"] else "")
    taken = r["run_metadata"].get("started_at", "date not recorded")
    lines = [
        f"calibration from {r['run']} (sha256 {r['run_sha256'][:16]}..., taken {taken})",
        f"  {len(holds)} holds at {n_pos} positions, {len(r['lasers'])} lasers; each hold averaged after {settle}",
        "",
        f"  {'parameter':<22}{'nominal':>12}      {'fitted':>12}  {'± std error':>14}  {'change':>11}  identified",
    ]
    for p in r["parameters"]:
        unit, fmt, scale = _units(p["name"])
        if p["name"].startswith("spring_position"):
            change = _num(p["change"] * 1e3, "+.3f") + " mm"
        elif p["name"].startswith("zero_"):
            change = _num(p["change"] * 1e6, "+.3f") + " um"
        else:
            change = _num(None if p["change_rel"] is None else 100 * p["change_rel"], "+.3f") + " %"
        name = f"{p['label']} [{unit}]"
        ident = "yes" if p["identifiable"] else ("NO (kept nominal)" if not p["was_fitted"] else "NO")
        lines.append(
            f"  {name:<22}{_num(p['nominal'] * scale, fmt):>12}  ->  {_num(p['fitted'] * scale, fmt):>12}"
            f"  ± {_num(p['std_error'] * scale if p['std_error'] is not None else None, '.3g'):<12}"
            f"{change:>11}  {ident}"
        )
    cols = [las["column"] for las in r["lasers"]]
    width = max(11, *(len(c) + 1 for c in cols))
    lines += [
        "",
        f"  residuals (measured - model deflection) [um]: rms {r['residual_rms_um']:.3g} over {r['n_obs']} "
        f"deflections, {r['n_params']} parameters; noise of the settled means {r['noise_um']:.3g} um",
        "  " + f"{'row':>4}{'x_m':>9}{'force_N':>9}" + "".join(f"{c:>{width}}" for c in cols) + f"{'rms':>9}",
    ]
    for h in holds:
        cells = "".join(f"{_num(v, '+.3f'):>{width}}" for v in h["residuals_um"])
        lines.append(
            f"  {h['row']:>4}{h['x_m']:>+9.3f}{h['force_N']:>9.1f}{cells}{_num(h['residual_rms_um'], '.3f'):>9}"
        )
    lines.append(
        "  " + f"{'rms':>22}" + "".join(f"{_num(las['residual_rms_um'], '.3f'):>{width}}" for las in r["lasers"])
    )
    lines += ["", "  laser zeros from the tare window (reading + offset_mm; off the plane through all lasers):"]
    for las in r["lasers"]:
        lines.append(
            f"    {las['column']:<{width}} x = {las['x_m']:+.3f} m: {las['tare_mm']:.4f} mm ± "
            f"{_num(las['tare_se_um'], '.2g')} um, off plane {las['plane_residual_um']:+.2f} um"
        )
    changed = ", ".join(r["config_updates"]) or "nothing"
    lines += ["", f"wrote {r['out']} (changed: {changed})"]
    if r["warnings"]:
        lines.append(f"{len(r['warnings'])} warning(s) on stderr")
    return "\n".join(lines)


def _units(name: str) -> tuple[str, str, float]:
    """(unit label, number format, scale from SI) of a parameter in the table."""
    if name == "bending_stiffness_Nm2":
        return "N m^2", ".3f", 1.0
    if name.startswith("spring_stiffness"):
        return "N/m", ".3f", 1.0
    if name.startswith("spring_position"):
        return "m", ".6f", 1.0
    return "um", ".3f", 1e6
