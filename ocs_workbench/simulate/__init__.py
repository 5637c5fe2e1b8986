"""Synthetic track and lab runs with ground truth (``ocsw simulate``)."""

from __future__ import annotations

from .line import ForceModel, LineModel, Overbridge
from .run import SimOptions, SimulatedRun, simulate_lab_run, simulate_run, write_lab_simulation, write_simulation

__all__ = [
    "ForceModel",
    "LineModel",
    "Overbridge",
    "SimOptions",
    "SimulatedRun",
    "simulate_lab_run",
    "simulate_run",
    "write_lab_simulation",
    "write_simulation",
]
