"""The ``kincal`` command line: thin wrappers that parse, call the library, print, exit.

Exit codes: 0 ok, 2 bad input, 3 not converged, 4 unidentifiable.
"""

from __future__ import annotations

import importlib

import typer

from kincal import __version__

__all__ = ["app", "main"]

app = typer.Typer(
    rich_markup_mode=None,  # help texts carry units in brackets, e.g. [mm]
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


# Commands live in their own modules. A module either registers its commands on ``app`` when
# imported (calibrate), or exposes a sub-application ``app`` (design, import) or plain command
# functions (study, requirement, export, acquire) that are registered here.
_SUBAPPS = {"design": "kincal.cli.design", "import": "kincal.cli.importers"}
_COMMANDS = {
    "study": ("kincal.cli.study", "study"),
    "requirement": ("kincal.cli.study", "requirement"),
    "export": ("kincal.cli.export", "export"),
    "acquire": ("kincal.cli.acquire", "acquire"),
}


def _optional(module: str) -> object | None:
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:  # a command module not written yet
        if exc.name != module:
            raise
        return None


importlib.import_module("kincal.cli.calibrate")
for _name, _module in _SUBAPPS.items():
    _mod = _optional(_module)
    _sub = getattr(_mod, "app", None)
    if isinstance(_sub, typer.Typer) and _sub is not app:
        app.add_typer(_sub, name=_name)
for _name, (_module, _func) in _COMMANDS.items():
    _mod = _optional(_module)
    _fn = getattr(_mod, _func, None)
    if callable(_fn) and not getattr(_fn, "_kincal_registered", False):
        app.command(name=_name)(_fn)


def main() -> None:
    """Console-script entry point."""
    app()
