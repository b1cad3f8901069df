"""Shared CLI helpers: exit codes, robot loading, error reporting."""

from __future__ import annotations

import sys
from typing import NoReturn

import typer
from rich.console import Console
from rich.markup import escape

from kincal.errors import InputError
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
