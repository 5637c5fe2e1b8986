"""``ocsw view``: open a recording in the Rerun viewer (the ``rerun`` binary of the pinned rerun-sdk)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import typer

from ..errors import InputDataError
from .common import cli_errors


def viewer_command(path: Path) -> list[str]:
    """The command line that opens ``path``: the ``rerun`` beside this interpreter, else on PATH.

    Raises
    ------
    InputDataError
        ``path`` is not a file, or no viewer binary is installed.
    """
    if not path.is_file():
        raise InputDataError(f"{path}: recording not found")
    beside = Path(sys.executable).parent / "rerun"
    binary = str(beside) if beside.is_file() else shutil.which("rerun")
    if binary is None:
        raise InputDataError("the Rerun viewer ('rerun', installed with rerun-sdk) was not found")
    return [binary, str(path)]


def view(path: Path = typer.Argument(..., help="A recording (.rrd) written by analyze or demo.")) -> None:
    """Open a recording in the Rerun viewer (its blueprint lays out the views)."""
    with cli_errors():
        command = viewer_command(path)
        code = subprocess.call(command)
    if code:
        raise typer.Exit(code)
