"""Shared CLI helpers: exit codes, robot loading, error reporting.

Exit codes: 0 ok; 2 bad input, which includes every output that cannot be written or may not be
replaced (:class:`~kincal.errors.OutputError`, an ``InputError``: the message names the path and
nothing was written); 3 not converged; 4 unidentifiable.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import NoReturn

import typer
from rich.console import Console
from rich.markup import escape

from kincal._files import check_output_file, check_output_folder
from kincal.errors import InputError, OutputError
from kincal.model import Robot
from kincal.robots import resolve_robot

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_NOT_CONVERGED = 3
EXIT_UNIDENTIFIABLE = 4
EXIT_POOR_FIT = 5
EXIT_REQUIREMENT = 6

console = Console()
err_console = Console(stderr=True)


def fail(message: str, code: int = EXIT_BAD_INPUT) -> NoReturn:
    """Print an error to stderr and exit with ``code``."""
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    sys.stderr.flush()
    raise typer.Exit(code)


def load_robot_or_fail(spec: str) -> Robot:
    """A built-in robot name or a model file; bad input exits 2."""
    try:
        return resolve_robot(spec)
    except (InputError, ValueError) as exc:
        fail(str(exc))


def check_output_or_fail(path: Path, option: str = "--out") -> None:
    """A file output that kincal may write (new, or a regular file), or exit 2 naming it."""
    try:
        check_output_file(path)
    except OutputError as exc:
        fail(f"{option}: {exc}")


def check_folder_or_fail(path: Path, command: str, option: str = "--out") -> None:
    """A result folder that kincal may write or replace (see ``_files``), or exit 2."""
    try:
        check_output_folder(path, command)
    except OutputError as exc:
        fail(f"{option}: {exc}")
