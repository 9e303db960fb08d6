"""Project exceptions: one clear, user-facing message each (the CLI prints it as one line).

Exit codes of the ``prlp`` command (every command, :func:`prlp.cli.main`):

* :data:`EXIT_OK` (0): the command did what it was asked.
* :data:`EXIT_ERROR` (1): it did not: a :class:`PRLPError` (bad or missing input, a service
  that does not answer) or an unexpected exception, printed as one line.
* :data:`EXIT_USAGE` (2): the command line itself is wrong (click's usage errors).
* :data:`EXIT_REJECTED` (3): the promotion gate rejected the candidate (nothing is broken; the
  champion is unchanged). Raised as :class:`GateRejectedError`.
* :data:`EXIT_PARTIAL` (4): the command ran to its end but some inputs failed (e.g. some bags
  of an ingest were quarantined); distinct from a crash.
* 130: interrupted (Ctrl-C).

An exception carries its code in ``exit_code``; a command may also return an ``int`` or raise
``typer.Exit(code)``: :func:`prlp.cli.main` exits with it.
"""

from __future__ import annotations

from pathlib import Path

EXIT_OK = 0
EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_REJECTED = 3
EXIT_PARTIAL = 4


class PRLPError(Exception):
    """Base class of every error the CLI reports as a single line without a traceback."""

    exit_code: int = EXIT_ERROR


class ConfigError(PRLPError):
    """A params file is missing, unreadable, or has an unknown or mistyped key."""


class SchemaError(PRLPError):
    """A table does not match its schema (missing column, wrong type, NaN, empty)."""


class InputError(PRLPError):
    """An input file is missing, unreadable or malformed."""


class GateRejectedError(PRLPError):
    """The promotion gate rejected a candidate (exit code :data:`EXIT_REJECTED`)."""

    exit_code = EXIT_REJECTED


class UnsafeModelError(InputError):
    """A model refused by the safe loader (not promoted, pickled, foreign loader, bad layout)."""


class BagError(InputError):
    """A drive recording cannot be ingested (corrupt, truncated, missing topic, bad values)."""


def located(path: str | Path | None, problem: str) -> str:
    """Format an error message that names the file first.

    Args:
        path: The file the problem is about, or None.
        problem: What is wrong, as a short sentence without trailing period.

    Returns:
        ``"<path>: <problem>"`` or just the problem when no path is given.
    """
    return f"{path}: {problem}" if path is not None else problem
