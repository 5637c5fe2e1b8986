"""ocs_workbench: overhead-contact-system inspection from pantograph-strip laser displacements.

Public API (nothing heavy is imported at package import):

- :func:`load_config` — read and validate a TOML config.
- :func:`read_run` — read and validate a track-run Parquet file; :func:`open_run` — open it once
  as a :class:`~ocs_workbench.io.reader.RunReader` (header, hash, blocks), e.g. for :func:`analyze`.
- :func:`analyze` — analyse one run: returns an :class:`~ocs_workbench.pipeline.AnalysisResult`
  with the same content as the output files (write them with
  :func:`ocs_workbench.sinks.outputs.write_outputs`).
"""

from __future__ import annotations

import os
from typing import Any

# The estimators' products are tall and thin ((n, 5) @ (5, k)): OpenBLAS threads gain nothing on
# them and contend with the pipeline's own estimation threads (measured: the estimator ran 2x
# slower with them on a busy 2-core machine). Takes effect when numpy is not yet imported; an
# explicit OPENBLAS_NUM_THREADS wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"

__all__ = ["__version__", "analyze", "load_config", "open_run", "read_run"]


def __getattr__(name: str) -> Any:
    if name == "load_config":
        from .config import load_config

        return load_config
    if name in ("read_run", "open_run"):
        from .io import reader

        return getattr(reader, name)
    if name == "analyze":
        from .pipeline import analyze

        return analyze
    raise AttributeError(name)
