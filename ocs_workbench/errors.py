"""One exception family for the workbench, and the one map from exceptions to exit codes.

Every error subclasses both :class:`OcsError` and the matching builtin, so library callers can
catch ``ValueError`` and the CLI can map any :class:`OcsError` to the exit code of docs/data-format.md#exit-codes.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable

#: Exit codes of the commands (docs/data-format.md#exit-codes).
EXIT_OK = 0
EXIT_ALARM = 1
EXIT_USAGE = 2
EXIT_INPUT = 3
EXIT_INTERNAL = 4
#: Interrupted by Ctrl-C (128 + SIGINT) or terminated by SIGTERM (128 + SIGTERM).
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143


class OcsError(Exception):
    """Base of every error the workbench raises on purpose."""

    exit_code = EXIT_INTERNAL


class ConfigError(OcsError, ValueError):
    """The config file is missing, malformed or has values out of range (exit 2)."""

    exit_code = EXIT_USAGE


class UsageError(OcsError, ValueError):
    """A command was called with arguments that do not fit (exit 2)."""

    exit_code = EXIT_USAGE


class InputDataError(OcsError, ValueError):
    """The input data (a run, a mast table, a summary) is unreadable or invalid (exit 3)."""

    exit_code = EXIT_INPUT


class SchemaError(InputDataError):
    """The run's schema does not match docs/data-format.md#input or the config (exit 3)."""


class OutputError(OcsError, OSError):
    """An output could not be written (exit 3: the environment, not the software, failed)."""

    exit_code = EXIT_INPUT


class ModelError(OcsError, ValueError):
    """The strip model or sensor geometry cannot identify what is asked of it (exit 2)."""

    exit_code = EXIT_USAGE


def suggest(name: str, candidates: Iterable[str]) -> str:
    """Return ``"; did you mean 'x'?"`` for the nearest candidate, or ``""`` when none is close."""
    match = difflib.get_close_matches(name, list(candidates), n=1, cutoff=0.6)
    return f"; did you mean '{match[0]}'?" if match else ""


class Terminated(KeyboardInterrupt):
    """Raised by the CLI's SIGTERM handler; unwinds like an interrupt (exit 143)."""


#: Signals the CLI's handler received. The exception a handler raises can be lost when the signal
#: arrives inside compiled code that calls back into Python (pyarrow's lazy imports drop it), so
#: the analysis also checks this at every block (:func:`raise_if_terminated`).
_TERMINATION_SIGNALS: list[int] = []


def terminate(signum: int) -> None:
    """The SIGTERM handler's action: remember the signal, then unwind (:class:`Terminated`)."""
    _TERMINATION_SIGNALS.append(signum)
    raise Terminated(signum)


def raise_if_terminated() -> None:
    """Raise :class:`Terminated` again if a termination signal came and its exception was lost."""
    if _TERMINATION_SIGNALS:
        raise Terminated(_TERMINATION_SIGNALS[0])


def exit_code_for(exc: BaseException) -> int:
    """Map an exception to the exit code of docs/data-format.md#exit-codes: 143 terminated, 130 interrupted, an
    :class:`OcsError`'s own code, 4 for anything unexpected."""
    if isinstance(exc, Terminated):
        return EXIT_TERMINATED
    if isinstance(exc, KeyboardInterrupt):
        return EXIT_INTERRUPTED
    if isinstance(exc, OcsError):
        return exc.exit_code
    return EXIT_INTERNAL
