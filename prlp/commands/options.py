"""Options shared by several command groups (kept here so they read the same everywhere)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

ParamsOpt = Annotated[
    Path | None,
    typer.Option(
        "--params",
        help="Params file (default: ./params.yaml, else built-in defaults).",
        dir_okay=False,
    ),
]
"""``--params PATH``: the params file a command validates and reads."""

JobsOpt = Annotated[
    int | None,
    typer.Option(
        "--jobs",
        "-j",
        min=1,
        help="Worker processes for the folds (default: $PRLP_JOBS, else the usable cores). "
        "Results do not depend on it.",
    ),
]
"""``--jobs N``: worker processes of a cross-validation (:mod:`prlp.parallel`)."""


def resolve_jobs(jobs: int | None) -> int:
    """``--jobs`` as given, else :func:`prlp.parallel.default_jobs`."""
    from prlp.parallel import default_jobs

    return jobs if jobs is not None else default_jobs()
