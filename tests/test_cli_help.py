"""The CLI's help: every command is there and units in brackets survive (no markup parsing)."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from kincal.cli import app

COMMANDS = [
    "calibrate",
    "validate",
    "study",
    "requirement",
    "export",
    "acquire",
    "design",
    "import",
]


def test_every_command_is_listed() -> None:
    """The root help lists each command of the README."""
    res = CliRunner().invoke(app, ["--help"])
    assert res.exit_code == 0
    for c in COMMANDS:
        assert c in res.output, c


@pytest.mark.parametrize(
    ("args", "text"),
    [
        (["calibrate", "--help"], "Position noise std [mm]"),
        (["calibrate", "--help"], "Orientation noise std [deg]"),
        (["design", "arbitrary", "--help"], "Circle radius [mm]"),
        (["import", "motive", "--help"], "[mm]"),
        (["acquire", "--help"], "window [s]"),
    ],
)
def test_units_in_brackets_are_printed(args: list[str], text: str) -> None:
    """Units written as [mm], [deg], [s] in option help are shown, not eaten as markup."""
    res = CliRunner().invoke(app, args, terminal_width=200)
    assert res.exit_code == 0, res.output
    assert text in " ".join(res.output.split())


def test_version() -> None:
    res = CliRunner().invoke(app, ["--version"])
    assert res.exit_code == 0 and res.output.startswith("kincal ")
