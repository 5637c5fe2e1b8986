"""Write every output of one analysed run into a directory (contract §4)."""

from __future__ import annotations

from pathlib import Path

from ..io.atomic import ensure_out_dir
from ..pipeline import AnalysisResult
from .files import write_events, write_json, write_results


def output_paths(out_dir: Path, stem: str) -> dict[str, Path]:
    """Where each output of ``<stem>`` goes."""
    return {
        "recording": out_dir / f"{stem}.rrd",
        "results": out_dir / f"{stem}.results.parquet",
        "events": out_dir / f"{stem}.events.csv",
        "summary": out_dir / f"{stem}.summary.json",
    }


def write_outputs(result: AnalysisResult, out_dir: str | Path, stem: str, *, recording: bool = True) -> dict[str, Path]:
    """Write results, events, the recording (when asked) and, last, the summary that names them.

    Every file is written to a temporary name and renamed when complete; the summary comes last,
    so a summary on disk always points at complete outputs.
    """
    out = ensure_out_dir(out_dir)
    paths = output_paths(out, stem)
    meta = {f"ocsw.{k}": v for k, v in result.run.metadata.items()}
    meta["ocsw.source_sha256"] = result.run.sha256
    write_results(paths["results"], result.results_columns(), meta)
    write_events(paths["events"], result.events)
    if recording:
        from .recording import write_recording

        write_recording(result, paths["recording"])
    else:
        paths.pop("recording")
    summary = dict(result.summary)
    summary["outputs"] = {k: p.name for k, p in paths.items()}
    write_json(paths["summary"], summary)
    return paths
