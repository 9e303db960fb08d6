"""CLI commands: prlp risk ... (placeholder, filled in by its issue)."""

from __future__ import annotations

import typer

app = typer.Typer(help="risk commands.", no_args_is_help=True)
