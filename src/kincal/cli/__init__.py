"""The ``kincal`` command line: thin wrappers that parse, call the library, print, exit.

Exit codes: 0 ok, 2 bad input, 3 not converged, 4 unidentifiable.
"""

from __future__ import annotations

import gc

import typer

from kincal.cli import acquire, calibrate, compile, design, export, importers, report, study
from kincal.cli._common import complete_summaries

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
        from kincal._version import __version__  # importlib.metadata: not for every --help

        typer.echo(f"kincal {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """kincal: identify a robot's real kinematic parameters from measured poses."""


# Every command lives in its own module, as a plain function or a sub-application; they are
# registered here, in one place and one way.
app.command(name="study")(study.study)
app.command(name="calibrate")(calibrate.calibrate)
app.command(name="validate")(calibrate.validate)
app.add_typer(design.app, name="design")
app.command(name="export")(export.export)
app.add_typer(importers.app, name="import")
app.command(name="acquire")(acquire.acquire)
app.command(name="requirement")(study.requirement)
app.command(name="report")(report.report)
app.command(name="compile")(compile.compile_kernels)
complete_summaries(app)  # each command's summary: its docstring's whole first sentence


#: generation-0 threshold of the cyclic garbage collector during the ``kincal`` process's
#: start-up (Python's default is 700): a 10-pose calibrate ends with about 220,000 container
#: objects, almost all of them long-lived (numba's type system, scipy, typer)
START_UP_THRESHOLD = 400_000
# Python's thresholds, put back by the first collection
_AFTER_START_UP: list[tuple[int, int, int] | None] = [None]


def _start_up_over(phase: str, info: dict[str, int]) -> None:
    """gc callback: after the process's first collection, Python's thresholds again."""
    thresholds = _AFTER_START_UP[0]
    if phase == "stop" and thresholds is not None:
        _AFTER_START_UP[0] = None
        gc.set_threshold(*thresholds)


def main() -> None:
    """Console-script entry point.

    The process is short-lived and its start-up builds a few hundred thousand long-lived
    objects, which Python's default thresholds traverse again and again while they are built
    (about 300 collections for a calibrate), and which the interpreter collects once more at
    exit. So ``main`` runs no collection during start-up (generation 0 at
    :data:`START_UP_THRESHOLD`, until the first collection, which puts Python's thresholds
    back: a long command, such as ``kincal study``, then collects as usual), and ends with
    ``gc.freeze()``, so that the collections at exit skip them (the memory goes back with the
    process). Together 0.1-0.2 s CPU of a 10-pose ``kincal calibrate``
    (``benchmarks/bench_startup.py``). Reference counting frees everything as before; only
    garbage cycles wait longer.
    """
    if _start_up_over not in gc.callbacks:
        _AFTER_START_UP[0] = gc.get_threshold()
        gc.callbacks.append(_start_up_over)
        gc.set_threshold(START_UP_THRESHOLD, *gc.get_threshold()[1:])
    try:
        app()
    finally:
        gc.freeze()
