"""Shared fixtures: the two shipped configs."""

from __future__ import annotations

from pathlib import Path

import pytest

from ocs_workbench.config import Config, load_config

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


@pytest.fixture
def paper_config() -> Config:
    """configs/paper-section5.toml: five lasers, fixed frame, no frame lasers."""
    return load_config(CONFIGS / "paper-section5.toml")


@pytest.fixture
def default_config() -> Config:
    """configs/default.toml: five strip lasers and two frame lasers (offset -60 mm)."""
    return load_config(CONFIGS / "default.toml")
