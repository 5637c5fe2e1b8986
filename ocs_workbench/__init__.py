"""ocs_workbench: overhead-contact-system inspection from pantograph-strip laser displacements.

Public API (nothing heavy is imported at package import):

- :func:`load_config` — read and validate a TOML config.
- :func:`read_run` — read and validate a track-run Parquet file.
- :func:`analyze` — analyse one run: returns an :class:`~ocs_workbench.pipeline.AnalysisResult`
  with the same content as the output files (write them with
  :func:`ocs_workbench.sinks.outputs.write_outputs`).
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

__all__ = ["__version__", "analyze", "load_config", "read_run"]


def __getattr__(name: str) -> Any:
    if name == "load_config":
        from .config import load_config

        return load_config
    if name == "read_run":
        from .io.reader import read_run

        return read_run
    if name == "analyze":
        from .pipeline import analyze

        return analyze
    raise AttributeError(name)
