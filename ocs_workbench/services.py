"""Library services: whole jobs the CLI, batch and notebooks call (the CLI only parses and prints).

- :func:`analyze_to_outputs` — analyse a run streaming, writing every output of ``docs/data-format.md``.
- :func:`run_calibration` — fit the strip model to a lab run and write the calibrated config.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .config import Config, load_config
from .errors import UsageError
from .io.atomic import ensure_out_dir
from .io.outputs import output_paths
from .io.reader import open_run
from .pipeline import AnalysisResult, Progress, analyze
from .sinks.outputs import finish_outputs, output_sinks

if TYPE_CHECKING:
    from .calibrate import CalibrationResult

__all__ = ["analyze_to_outputs", "run_calibration"]


def analyze_to_outputs(
    run_path: str | Path,
    config: Config,
    out_dir: str | Path,
    stem: str | None = None,
    *,
    masts: str | Path | None = None,
    recording: bool = True,
    progress: Progress | None = None,
    block_rows: int | None = None,
    threads: int | None = None,
) -> tuple[AnalysisResult, dict[str, Path]]:
    """Analyse a run streaming, writing every output into ``out_dir`` as ``<stem>.*``
    (``threads``: see :func:`~ocs_workbench.pipeline.analyze`)."""
    with open_run(run_path, config) as reader:  # a bad input fails before anything is created
        out = ensure_out_dir(out_dir)
        paths = output_paths(out, stem or Path(run_path).stem)
        sinks = output_sinks(paths, recording)
        result = analyze(reader, config, masts=masts, progress=progress, block_rows=block_rows, keep_rows=False,
                         sinks=sinks, threads=threads)  # fmt: skip
    return result, finish_outputs(result, paths, recording)


def run_calibration(
    run: str | Path,
    loads: str | Path,
    config: str | Path,
    out: str | Path,
    *,
    target: str | Path | None = None,
    settle_s: float | None = None,
    fit_zero: bool = False,
) -> tuple[CalibrationResult, dict[str, Any]]:
    """Calibrate the strip model from a lab ``run`` of static holds (``loads``: holds CSV) and
    write ``out``, a copy of ``target`` (default ``config``) with the fitted values: validate the
    options, read the inputs, fit, write; return ``(CalibrationResult, report dict)``."""
    from .calibrate import calibrate, check_lab_config
    from .io.calibration_io import read_holds_csv, write_calibrated_config
    from .io.reader import read_run

    target = Path(target) if target is not None else Path(config)
    if Path(out).resolve() in {Path(config).resolve(), target.resolve()}:
        raise UsageError(f"--out {out}: must differ from the input config (the nominal values are kept there)")
    if settle_s is not None and not (settle_s >= 0 and math.isfinite(settle_s)):
        raise UsageError(f"--settle-s: must be a number >= 0, got {settle_s}")
    cfg = load_config(config)
    check_lab_config(cfg)
    target_cfg = load_config(target) if target != Path(config) else cfg
    holds = read_holds_csv(loads)
    lab = read_run(run, cfg)
    result = calibrate(lab.time_s, lab.laser_range_m, holds, cfg, settle_s=settle_s, fit_zero=fit_zero)
    result.apply(target_cfg)  # same strip? fitted values valid there?
    written = write_calibrated_config(
        target, out, result, run_name=Path(run).name, run_sha256=lab.sha256, run_metadata=lab.metadata
    )
    report = result.to_dict()
    report.update(
        {
            "run": str(run),
            "run_sha256": lab.sha256,
            "run_metadata": dict(lab.metadata),
            "holds_file": str(loads),
            "config": str(config),
            "target": str(target),
            "out": str(written),
        }
    )
    return result, report
