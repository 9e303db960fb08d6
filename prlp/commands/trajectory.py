"""CLI commands: prlp trajectory ... (placeholder, filled in by its issue)."""

from __future__ import annotations

import typer

app = typer.Typer(help="trajectory commands.", no_args_is_help=True)
