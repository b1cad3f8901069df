"""The ``kincal`` command line: thin wrappers that parse, call the library, print, exit.

Exit codes: 0 ok, 2 bad input, 3 not converged, 4 unidentifiable.
"""

from __future__ import annotations

import importlib

import typer

from kincal import __version__

__all__ = ["app", "main"]

app = typer.Typer(
    name="kincal",
    help="Kinematic calibration of serial robot arms (Hayati/mDH models, fixture calibration).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"kincal {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """kincal: identify a robot's real kinematic parameters from measured poses."""


# Commands live in their own modules; each registers itself on ``app`` when imported.
for _mod in ("calibrate", "study", "design", "export", "importers", "acquire"):
    try:
        importlib.import_module(f"kincal.cli.{_mod}")
    except ModuleNotFoundError as _exc:  # a command module not written yet
        if _exc.name != f"kincal.cli.{_mod}":
            raise


def main() -> None:
    """Console-script entry point."""
    app()
