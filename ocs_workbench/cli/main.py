"""The ``ocsw`` console script: one module per command, each parsing options and calling one
library function."""

from __future__ import annotations

import signal
import sys
from collections.abc import Iterable

import typer

from .. import __version__
from ..errors import terminate
from ..io import load_lazy_imports
from . import (
    analyze_cmd,
    batch_cmd,
    calibrate_cmd,
    compare_cmd,
    demo_cmd,
    model_cmd,
    report_cmd,
    simulate_cmd,
    validate_cmd,
    view_cmd,
)
from .common import STATE


def _version(value: bool) -> None:
    if value:
        typer.echo(f"ocsw {__version__}")
        raise typer.Exit(0)


def _root(
    debug: bool = typer.Option(False, "--debug", help="Print tracebacks on errors."),
    quiet: bool = typer.Option(False, "-q", "--quiet", help="Only errors on stderr."),
    verbose: int = typer.Option(0, "-v", "--verbose", count=True, help="More detail on stderr."),
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
) -> None:
    STATE["debug"] = debug
    STATE["verbosity"] = -1 if quiet else verbose


#: The commands, in the order of the help.
COMMANDS = {
    "analyze": analyze_cmd.analyze,
    "batch": batch_cmd.batch,
    "calibrate": calibrate_cmd.calibrate,
    "compare": compare_cmd.compare,
    "demo": demo_cmd.demo,
    "model": model_cmd.model,
    "report": report_cmd.report,
    "simulate": simulate_cmd.simulate,
    "validate": validate_cmd.validate,
    "view": view_cmd.view,
}


def make_app(names: Iterable[str] = COMMANDS) -> typer.Typer:
    """The ``ocsw`` app with the commands ``names`` (all by default) and the root options."""
    out = typer.Typer(
        name="ocsw",
        help="Overhead-contact-system inspection: contact force, stagger, wire height and hard spots "
        "from pantograph-strip laser displacements.",
        no_args_is_help=True,
        pretty_exceptions_enable=False,
        add_completion=False,
        rich_markup_mode=None,
    )
    out.callback()(_root)
    for name in names:
        out.command(name)(COMMANDS[name])
    return out


app = make_app()


def _terminate(signum: int, _frame: object) -> None:
    """SIGTERM behaves like Ctrl-C: unwind, so temporary outputs are removed, then exit 143."""
    terminate(signum)


#: Commands that read Parquet: pyarrow's lazy imports are done before the SIGTERM handler is set.
READS_FILES = frozenset({"analyze", "batch", "calibrate", "compare", "demo", "report", "simulate", "validate"})


#: Commands whose process never needs pandas (pyarrow would import it, 0.2-0.3 s): it is marked absent.
WITHOUT_PANDAS = frozenset({"analyze"})


def _command() -> str | None:
    """The command word of ``sys.argv`` (the first argument that is not a root option)."""
    return next((a for a in sys.argv[1:] if not a.startswith("-")), None)


def main() -> None:
    """Console-script entry point."""
    if READS_FILES.intersection(sys.argv[1:]):
        load_lazy_imports(without_pandas=_command() in WITHOUT_PANDAS)
    signal.signal(signal.SIGTERM, _terminate)
    word = _command()
    if word in COMMANDS and "--help" not in sys.argv[1 : sys.argv.index(word)]:
        make_app([word])()  # typer builds every command's options at start: only the one run (0.07 s)
    else:
        app()
