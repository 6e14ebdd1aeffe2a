"""The ``cadc`` command line (SPEC §7). Thin: it parses, calls the library, prints."""

from __future__ import annotations

import typer

import cadc

app = typer.Typer(
    name="cadc",
    help="Constrained anti-disturbance control of quadrotors (flatness MPC + CHADC).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"cadc {cadc.__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Constrained anti-disturbance control of quadrotors."""


def main() -> None:
    """Console-script entry point."""
    app()
