"""``ocsw report``: an offline HTML report (plus JSON) over analysed runs."""

from __future__ import annotations

from pathlib import Path

import typer

from .common import cli_errors, info


def report(
    summaries: list[Path] = typer.Argument(
        ..., help="One or more <stem>.summary.json written by analyze (events.csv and results.parquet beside each)."
    ),
    out: Path = typer.Option(
        Path("report.html"), "--out", "-o", help="HTML file to write; REPORT.json goes beside it."
    ),
) -> None:
    """Write one self-contained HTML report (inline SVG plots, no network) and the same content as JSON."""
    with cli_errors():
        from ..report import write_report

        paths = write_report(list(summaries), out)
        info(f"wrote {paths['html']} and {paths['json']}")
