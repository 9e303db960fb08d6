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
