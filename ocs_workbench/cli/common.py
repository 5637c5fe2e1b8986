"""Shared CLI plumbing: the one place exceptions become one stderr line and an exit code."""

from __future__ import annotations

import contextlib
import sys
import traceback
from collections.abc import Iterator

import typer

from ..errors import EXIT_INTERNAL, OcsError, exit_code_for

#: Set by the app callback from ``--debug``; read only by :func:`cli_errors`.
STATE = {"debug": False, "verbosity": 0}


@contextlib.contextmanager
def cli_errors() -> Iterator[None]:
    """Turn any exception into one readable stderr line and the exit code of docs/data-format.md#exit-codes.

    With ``--debug`` the traceback is printed too.
    """
    try:
        yield
    except typer.Exit:
        raise
    except KeyboardInterrupt as exc:
        typer.echo("ocsw: interrupted; no partial output was left under a final name", err=True)
        raise typer.Exit(exit_code_for(exc)) from None
    except Exception as exc:  # noqa: BLE001 - the CLI boundary maps everything to an exit code
        if STATE["debug"]:
            traceback.print_exc(file=sys.stderr)
        code = exit_code_for(exc)
        if isinstance(exc, OcsError):
            msg = str(exc)
        else:
            msg = f"internal error: {type(exc).__name__}: {exc} (rerun with --debug for the traceback)"
            code = EXIT_INTERNAL
        typer.echo(f"ocsw: error: {msg}".replace("\n", " "), err=True)
        raise typer.Exit(code) from None


def info(message: str, level: int = 0) -> None:
    """Print a progress or summary line on stderr unless ``-q`` asked for less."""
    if STATE["verbosity"] >= level:
        typer.echo(message, err=True)


def progress_bar():
    """A progress bar on stderr for long work (rows done of rows total), only on a terminal and
    not with ``-q``; ``-v`` prints one line per 10 % instead when stderr is not a terminal."""
    tty = sys.stderr.isatty()
    if STATE["verbosity"] < 0 or not (tty or STATE["verbosity"] >= 1):
        return None
    last = {"pct": -1}

    def show(stage: str, done: int, total: int) -> None:
        pct = int(100 * done / max(total, 1))
        if tty:
            width = 30
            filled = width * done // max(total, 1)
            sys.stderr.write(
                f"\rocsw: {stage} [{'#' * filled}{'.' * (width - filled)}] {pct:3d}% ({done}/{total} rows)"
            )
            if done >= total:
                sys.stderr.write("\n")
            sys.stderr.flush()
        elif pct // 10 > last["pct"] // 10:
            typer.echo(f"ocsw: {stage} {pct}% ({done}/{total} rows)", err=True)
        last["pct"] = pct

    return show
