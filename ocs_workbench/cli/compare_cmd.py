"""``ocsw compare``: a regression report between two analysed runs of the same line."""

from __future__ import annotations

from pathlib import Path

import typer

from .common import cli_errors, info

FAIL_ON_HELP = (
    "Exit 1 when a finding is at or above this level: never | info | warning | regression | critical. "
    "regression = a new alarm (severity >= alarm), a worsened alarm, or a section/span statistic beyond "
    "tolerance in the bad direction; critical = a new or worsened critical event."
)


def compare(
    baseline: Path = typer.Argument(..., help="The baseline run's <stem>.summary.json."),
    current: Path = typer.Argument(..., help="The current run's <stem>.summary.json."),
    fail_on: str = typer.Option("regression", "--fail-on", help=FAIL_ON_HELP),
    junit: Path = typer.Option(None, "--junit", help="Also write JUnit XML (one testcase per check) to this file."),
    as_json: bool = typer.Option(False, "--json", help="Print the machine-readable comparison on stdout."),
    allow_different_lines: bool = typer.Option(
        False, "--allow-different-lines", help="Compare runs whose ocsw.line metadata differ."
    ),
    chainage_tol_m: float = typer.Option(10.0, "--chainage-tol-m", help="Events of one kind this close are one."),
    worsen_pct: float = typer.Option(
        10.0, "--worsen-pct", help="A matched event worse by more than this has worsened."
    ),
    noise_k: float = typer.Option(4.0, "--noise-k", help="Tolerance in sampling standard errors of a statistic."),
    tolerance: list[str] = typer.Option(
        [], "--tolerance", help="Override a statistic's tolerance: STAT=REL[,ABS], e.g. mean_N=0.08,3 (repeatable)."
    ),
) -> None:
    """Compare two analysed runs of the same line: section/span statistics, events, verdict."""
    with cli_errors():
        from ..compare import compare_files, comparison_json, format_table, parse_tolerances, write_junit

        result = compare_files(
            baseline,
            current,
            fail_on=fail_on,
            chainage_tol_m=chainage_tol_m,
            worsen_pct=worsen_pct,
            noise_k=noise_k,
            tolerances=parse_tolerances(tolerance),
            allow_different_lines=allow_different_lines,
        )
        if junit is not None:
            write_junit(result, junit)
            info(f"wrote {junit}")
        typer.echo(comparison_json(result) if as_json else format_table(result))
    code = int(result["verdict"]["exit_code"])
    if code:
        raise typer.Exit(code)
