"""The ``kincal`` command line: thin wrappers that parse, call the library, print, exit.

Exit codes: 0 ok, 2 bad input, 3 not converged, 4 unidentifiable.
"""

from __future__ import annotations

import gc

import typer

from kincal.cli import acquire, calibrate, design, export, importers, report, study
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
complete_summaries(app)  # each command's summary: its docstring's whole first sentence


#: thresholds of the cyclic garbage collector in the ``kincal`` process (Python's: 700, 10, 10)
GC_THRESHOLDS = (50_000, 20, 20)


def main() -> None:
    """Console-script entry point.

    The process is short-lived and its start-up builds about 140,000 long-lived objects
    (numba's type system, scipy, typer), so it tunes the cyclic garbage collector: a higher
    generation-0 threshold (:data:`GC_THRESHOLDS`), so that the imports are not traversed again
    and again while they are built (Python's defaults collect every 700 new objects), and
    ``gc.freeze()`` at the end, so that the interpreter's collections at exit skip them (the
    memory goes back with the process). Together about 0.2 s CPU of a 10-pose ``kincal
    calibrate`` (``benchmarks/bench_startup.py``). Reference counting frees everything as
    before; only cycles wait longer (at most 50,000 new container objects).
    """
    gc.set_threshold(*GC_THRESHOLDS)
    try:
        app()
    finally:
        gc.freeze()
