"""Project exceptions: one clear, user-facing message each (the CLI prints it as one line)."""

from __future__ import annotations

from pathlib import Path


class PRLPError(Exception):
    """Base class of every error the CLI reports as a single line without a traceback."""


class ConfigError(PRLPError):
    """A params file is missing, unreadable, or has an unknown or mistyped key."""


class SchemaError(PRLPError):
    """A table does not match its schema (missing column, wrong type, NaN, empty)."""


class InputError(PRLPError):
    """An input file is missing, unreadable or malformed."""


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
