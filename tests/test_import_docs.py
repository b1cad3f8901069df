"""The import commands' pages name every option of their command (docs/motive.md, docs/ros.md)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import typer

from kincal.cli import app

DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.mark.parametrize(("command", "page"), [("motive", "motive.md"), ("bag", "ros.md")])
def test_every_option_of_the_import_command_is_documented(command: str, page: str) -> None:
    """Each option of ``kincal import <command>`` (as its --help lists it) appears on its page
    in code, e.g. ```--markers all|M1,M2,..``` or ```--bodies```, and the page has a section on
    several markers or bodies per row."""
    cmd = typer.main.get_command(app).commands["import"].commands[command]  # type: ignore[attr-defined]
    names = [o for p in cmd.params if p.param_type_name == "option" and not p.hidden
             for o in p.opts if o != "--help"]  # fmt: skip
    text = (DOCS / page).read_text(encoding="utf-8")
    fenced = re.findall(r"```\w*\n(.*?)```", text, flags=re.S)
    inline = re.findall(r"`([^`\n]+)`", re.sub(r"```\w*\n.*?```", "", text, flags=re.S))
    code = " ".join(fenced + inline)
    missing = [o for o in names if not re.search(re.escape(o) + r"(?![\w-])", code)]
    assert "--markers" in names and "--bodies" in names
    assert not missing, f"docs/{page} does not name {', '.join(missing)}"
    assert "Several markers or bodies per row: `--markers`, `--bodies`" in text
