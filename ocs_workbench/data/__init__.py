"""Package data: the default config shipped with the workbench (a copy of configs/default.toml)."""

from __future__ import annotations

from importlib.resources import as_file, files
from pathlib import Path


def default_config_path() -> Path:
    """Path of the packaged ``default.toml`` (falls back to the source tree's ``configs/``)."""
    res = files(__name__) / "default.toml"
    if res.is_file():
        with as_file(res) as p:
            return Path(p)
    return Path(__file__).resolve().parents[2] / "configs" / "default.toml"
