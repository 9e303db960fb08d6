"""The ``prlp`` command line (typer).

Sub-command groups live in :mod:`prlp.commands`, one module each; they import their heavy
dependencies inside the command functions so that ``prlp --help`` answers instantly. Every
:class:`~prlp.errors.PRLPError` (and any other exception, unless ``--debug``) is printed as one
line on stderr with exit code 1.
"""

from __future__ import annotations

import os
import sys

import typer

from prlp.commands import bags, data, demo, flows, registry, risk, trajectory

app = typer.Typer(
    name="prlp",
    help="Pedestrian spatiotemporal risk-level prediction: ingest drives, learn, predict, operate.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
data.register(app)
bags.register(app)
app.add_typer(trajectory.app, name="trajectory")
app.add_typer(risk.app, name="risk")
app.add_typer(registry.app, name="registry")
flows.register(app)
demo.register(app)


@app.callback()
def _root(
    debug: bool = typer.Option(False, "--debug", help="Show full tracebacks on errors."),
) -> None:
    """Pedestrian spatiotemporal risk-level prediction for intelligent vehicles."""
    if debug:
        os.environ["PRLP_DEBUG"] = "1"


def main() -> None:
    """Console-script entry point: run the app, turning errors into one clear line."""
    debug = "--debug" in sys.argv or os.environ.get("PRLP_DEBUG") == "1"
    try:
        app(standalone_mode=False)
    except SystemExit:
        raise
    except KeyboardInterrupt:
        typer.echo("prlp: interrupted", err=True)
        raise SystemExit(130) from None
    except Exception as exc:
        import click

        if isinstance(exc, click.exceptions.Exit):
            raise SystemExit(exc.exit_code) from None
        if isinstance(exc, click.ClickException):
            exc.show()
            raise SystemExit(exc.exit_code) from None
        if isinstance(exc, click.exceptions.Abort):
            typer.echo("prlp: aborted", err=True)
            raise SystemExit(1) from None
        if debug:
            raise
        from prlp.errors import PRLPError

        kind = "error" if isinstance(exc, PRLPError) else f"error ({type(exc).__name__})"
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        typer.echo(f"prlp: {kind}: {message}", err=True)
        raise SystemExit(1) from None


if __name__ == "__main__":
    main()
