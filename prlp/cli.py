"""The ``prlp`` command line (typer).

Sub-command groups live in :mod:`prlp.commands`, one module each; they import their heavy
dependencies inside the command functions so that ``prlp --help`` answers instantly. Every
:class:`~prlp.errors.PRLPError` (and any other exception, unless ``--debug``) is printed as one
line on stderr. The exit code tells whether the command did what it was asked (codes in
:mod:`prlp.errors`): 0 only then; the ``exit_code`` of a :class:`~prlp.errors.PRLPError`
(1, or 3 when the gate rejected); 1 for any other exception; the code a command returns or
raises with ``typer.Exit``.
"""

from __future__ import annotations

import os
import sys

import typer

from prlp.commands import bags, data, demo, flows, perception, pipeline, registry, risk, trajectory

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
app.add_typer(perception.app, name="perception")
flows.register(app)
pipeline.register(app)
demo.register(app)


@app.callback()
def _root(
    debug: bool = typer.Option(False, "--debug", help="Show full tracebacks on errors."),
) -> None:
    """Pedestrian spatiotemporal risk-level prediction for intelligent vehicles."""
    if debug:
        os.environ["PRLP_DEBUG"] = "1"


def main() -> None:
    """Console-script entry point: run the app, exit with the command's code (see module doc)."""
    raise SystemExit(run(sys.argv[1:]))


def run(argv: list[str]) -> int:
    """Run the app on ``argv`` and return the exit code (errors printed as one line).

    Args:
        argv: The arguments after ``prlp``.

    Returns:
        0 when the command did what it was asked, else the code of :mod:`prlp.errors`.
    """
    from prlp.errors import EXIT_ERROR, PRLPError

    exit_types, usage_types, abort_types = _click_exceptions()
    debug = "--debug" in argv or os.environ.get("PRLP_DEBUG") == "1"
    try:
        result = app(args=argv, prog_name="prlp", standalone_mode=False)
    except SystemExit as exc:
        if isinstance(exc.code, str):
            typer.echo(f"prlp: error: {exc.code}", err=True)
        return _code(exc.code)
    except KeyboardInterrupt:
        typer.echo("prlp: interrupted", err=True)
        return 130
    except exit_types as exc:
        return _code(getattr(exc, "exit_code", EXIT_ERROR))
    except usage_types as exc:
        exc.show()  # type: ignore[attr-defined]  # click's and typer's ClickException
        return _code(getattr(exc, "exit_code", EXIT_ERROR))
    except abort_types as exc:
        if isinstance(exc.__cause__ or exc.__context__, KeyboardInterrupt):
            typer.echo("prlp: interrupted", err=True)
            return 130
        typer.echo("prlp: aborted", err=True)
        return EXIT_ERROR
    except Exception as exc:
        if debug:
            raise
        kind = "error" if isinstance(exc, PRLPError) else f"error ({type(exc).__name__})"
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        typer.echo(f"prlp: {kind}: {message}", err=True)
        return _code(exc.exit_code) if isinstance(exc, PRLPError) else EXIT_ERROR
    return _code(result)


_Types = tuple[type[Exception], ...]


def _click_exceptions() -> tuple[_Types, _Types, _Types]:
    """Exit, ClickException and Abort classes of typer (its vendored click) and of click."""
    exits: list[type[Exception]] = [typer.Exit]
    usage: list[type[Exception]] = []
    aborts: list[type[Exception]] = [typer.Abort]
    try:
        from typer._click import exceptions as vendored  # typer >= 0.26 vendors click
    except ImportError:  # pragma: no cover - older typer uses click itself
        pass
    else:
        usage.append(vendored.ClickException)
    try:
        import click
    except ImportError:  # pragma: no cover - click is typer's, not ours
        pass
    else:
        exits.append(click.exceptions.Exit)
        usage.append(click.ClickException)
        aborts.append(click.exceptions.Abort)
    return tuple(exits), tuple(usage), tuple(aborts)


def _code(value: object) -> int:
    """An exit code from a command's result, ``typer.Exit`` code or ``SystemExit`` argument."""
    if value is None:
        return 0
    if isinstance(value, bool) or not isinstance(value, int):
        return 1 if isinstance(value, str) else 0  # sys.exit("message") means failure
    return value


if __name__ == "__main__":
    main()
