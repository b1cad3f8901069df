"""Shared CLI helpers and the CLI's one vocabulary: exit codes, option definitions and defaults.

Exit codes: 0 ok; 2 bad input, which includes every output that cannot be written or may not be
replaced (:class:`~kincal.errors.OutputError`, an ``InputError``: the message names the path and
nothing was written); 3 not converged; 4 unidentifiable.

The rules every command follows (``tests/test_cli_consistency.py`` walks the command tree and
checks them; a new command uses the option factories below):

- ``--out PATH`` names a file, ``--out-dir DIR`` a folder (:func:`out_file_option`,
  :func:`out_dir_option`);
- ``--robot`` (a built-in name or a model YAML) is required wherever a robot matters
  (:func:`robot_option`); the study, ARIA's paper study, says ``robot: ARIA (built-in)``;
- measurement noise is ``--sigma-pos-mm``, ``--sigma-rot-deg``, ``--sigma-joint-deg``, with
  the defaults of :mod:`kincal.units` (:func:`sigma_pos_option` ...);
- method names are case-insensitive (:func:`parse_method`, :func:`parse_methods`);
- every option whose value has a unit says it in its name (``_mm``, ``_deg``, ``_s``, ``_m``,
  ``_ms``) or in its help (``[mm]``);
- a command's one-line summary is its docstring's first sentence, without abbreviations' dots
  (write "paper sec 4.2" or put the reference in the second sentence).

Start-up: ``kincal --help`` must not import scipy, numba or the numeric modules, so this module
and every ``kincal.cli`` module import at the top only typer, rich, the standard library and the
ground floor (``kincal.errors``, ``kincal._files``, ``kincal.units``, ``kincal._version``); the
commands import the library inside their functions.
"""

from __future__ import annotations

import hashlib
import inspect
import math
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import typer

from kincal._files import check_output_file, check_output_folder
from kincal.errors import InputError, OutputError
from kincal.units import DEG, MM, SIGMA_JOINT, SIGMA_POS, SIGMA_ROT

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress

    from kincal.model import Robot

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_NOT_CONVERGED = 3
EXIT_UNIDENTIFIABLE = 4
EXIT_POOR_FIT = 5
EXIT_REQUIREMENT = 6


class _LazyConsole:
    """A ``rich.console.Console`` made on first use (rich's console module is slow to import)."""

    def __init__(self, stderr: bool) -> None:
        self._stderr = stderr
        self._console: Console | None = None

    def real(self) -> Console:
        """The console itself (for rich objects that take one, e.g. ``Progress``)."""
        if self._console is None:
            from rich.console import Console

            self._console = Console(stderr=self._stderr)
        return self._console

    def __getattr__(self, name: str) -> Any:
        return getattr(self.real(), name)


console: Console = _LazyConsole(stderr=False)  # type: ignore[assignment]
err_console: Console = _LazyConsole(stderr=True)  # type: ignore[assignment]

#: the identification methods, as ``kincal.identification.METHODS`` (a test checks they agree)
METHODS = ("ols", "opt1", "opt2")

#: the defaults of the measurement noise options, in their display units (from kincal.units)
SIGMA_POS_MM = round(SIGMA_POS / MM, 12)
SIGMA_ROT_DEG = round(SIGMA_ROT / DEG, 12)
SIGMA_JOINT_DEG = round(SIGMA_JOINT / DEG, 12)

#: the ROS topics of the paper's set-up, as ``kincal.io.ros_topics`` (a test checks they agree;
#: repeated here so that ``kincal --help`` needs neither numpy nor yaml)
JOINTS_TOPIC = "/out/joint_states"
PROBE_POSE_TOPIC = "/mocap_node/probe/pose"

ROBOT_HELP = "Built-in name (aria) or model YAML."


def escape(text: str) -> str:
    """``rich.markup.escape`` (imported on first use: rich's markup module is slow to import)."""
    from rich.markup import escape as rich_escape

    return rich_escape(text)


def fail(message: str, code: int = EXIT_BAD_INPUT) -> NoReturn:
    """Print an error to stderr and exit with ``code``."""
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    sys.stderr.flush()
    raise typer.Exit(code)


def warn(message: str) -> None:
    """Print a warning to stderr."""
    err_console.print(f"[yellow]warning:[/] {escape(message)}", highlight=False, soft_wrap=True)


# ----------------------------------------------------------------------------- option factories


def robot_option(help: str = ROBOT_HELP) -> Any:
    """``--robot``, required: a built-in name or a model YAML."""
    return typer.Option(..., "--robot", help=help)


def out_file_option(default: Any, help: str) -> Any:
    """``--out PATH``: a file (``default`` a path, None, or ``...`` for required)."""
    return typer.Option(default, "--out", help=help)


def out_dir_option(default: Any, help: str) -> Any:
    """``--out-dir DIR``: a folder (``--out`` is kept, hidden, for a folder given the old way)."""
    return typer.Option(default, "--out-dir", help=help)


def legacy_out_option() -> Any:
    """The hidden ``--out`` of a command whose folder option is now ``--out-dir``."""
    return typer.Option(None, "--out", hidden=True, help="Deprecated: use --out-dir.")


def out_dir_or_legacy(ctx: typer.Context, out_dir: Path, legacy: Path | None) -> Path:
    """``--out-dir``, or the deprecated ``--out`` (with a warning); both given: exit 2."""
    if legacy is None:
        return out_dir
    source = ctx.get_parameter_source("out_dir")
    if source is not None and source.name != "DEFAULT":
        fail("--out and --out-dir: give the folder once, as --out-dir")
    warn("--out DIR for a folder is deprecated; use --out-dir DIR (--out names a file)")
    return legacy


def sigma_pos_option(help: str = "Position noise std [mm] of the measurements.") -> Any:
    """``--sigma-pos-mm`` with the default of :data:`kincal.units.SIGMA_POS`."""
    return typer.Option(SIGMA_POS_MM, "--sigma-pos-mm", help=help)


def sigma_rot_option(help: str = "Orientation noise std [deg] of the measurements.") -> Any:
    """``--sigma-rot-deg`` with the default of :data:`kincal.units.SIGMA_ROT`."""
    return typer.Option(SIGMA_ROT_DEG, "--sigma-rot-deg", help=help)


def sigma_joint_option(help: str = "Encoder noise std [deg] of the joint measurements.") -> Any:
    """``--sigma-joint-deg`` with the default of :data:`kincal.units.SIGMA_JOINT`."""
    return typer.Option(SIGMA_JOINT_DEG, "--sigma-joint-deg", help=help)


def check_sigmas(allow_zero: bool = False, **values_by_option: float) -> None:
    """Each noise std finite and > 0 (>= 0 with ``allow_zero``), or exit 2 naming the option."""
    for key, v in values_by_option.items():
        opt = "--" + key.replace("_", "-")
        ok = math.isfinite(v) and (v >= 0 if allow_zero else v > 0)
        if not ok:
            fail(f"{opt}: expected a finite number {'>=' if allow_zero else '>'} 0, got {v}")


def parse_method(value: str, option: str = "--method", allow_all: bool = False) -> list[str]:
    """One method name (any case; ``all`` with ``allow_all``) as lower-case names, or exit 2."""
    key = value.strip().lower()
    if allow_all and key == "all":
        return list(METHODS)
    if key not in METHODS:
        expected = ", ".join(METHODS) + (" or all" if allow_all else "")
        fail(f"{option}: expected {expected}, got {value!r} (names in any case)")
    return [key]


def parse_methods(value: str, option: str = "--methods") -> tuple[str, ...]:
    """A comma list of method names (any case) as lower-case names, or exit 2."""
    names = tuple(m.strip().lower() for m in value.split(",") if m.strip())
    if not names or any(m not in METHODS for m in names):
        fail(
            f"{option}: expected a comma list of {', '.join(METHODS)}, got {value!r} (names in any case)"
        )
    return names


# ------------------------------------------------------------------------------- help summaries

#: the end of a sentence: a full stop that is not part of ``..``, followed by a space or the end
_SENTENCE_END = re.compile(r"(?<!\.)\.(?=\s|$)")


def summary(doc: str | None) -> str:
    """The first sentence of a docstring's first paragraph, on one line (the command's summary).

    Click would cut a summary at 45 characters or at the first ``.``; kincal gives every command
    its docstring's whole first sentence instead (so the first sentence carries no
    abbreviation's full stop: "paper sec 4.2", not "sec. 4.2").
    """
    text = inspect.cleandoc(doc or "").split("\n\n")[0]
    text = " ".join(text.split())
    m = _SENTENCE_END.search(text)
    return text if m is None else text[: m.end()]


def complete_summaries(app: typer.Typer) -> None:
    """Set every command's and group's ``short_help`` (unless given) to :func:`summary`."""
    for cmd in app.registered_commands:
        if cmd.short_help is None and cmd.callback is not None:
            cmd.short_help = summary(cmd.help or cmd.callback.__doc__)
    from typer.models import DefaultPlaceholder

    def given(value: Any) -> Any:
        return None if isinstance(value, DefaultPlaceholder) else value

    for group in app.registered_groups:
        sub = group.typer_instance
        if sub is None:
            continue
        if given(group.short_help) is None:
            group.short_help = summary(given(group.help) or given(sub.info.help))
        complete_summaries(sub)


# ------------------------------------------------------------------------------ robots, outputs


def load_robot_or_fail(spec: str) -> Robot:
    """A built-in robot name or a model file; bad input exits 2."""
    from kincal.robots import resolve_robot

    try:
        return resolve_robot(spec)
    except (InputError, ValueError) as exc:
        fail(str(exc))


def robot_record(spec: str, model: Robot, identify: str | None = None) -> dict[str, Any]:
    """Which robot a file was made with: its name, the model's sha256 and where it came from.

    ``sha256`` is of the model as used (``dumps_robot``, after ``--identify``); ``file_sha256``
    of the model file as read (None for a built-in model). ``calibration.json`` records it as
    ``nominal_model`` (what ``kincal report`` reads); other outputs as ``robot``.
    """
    from kincal.io.model_file import model_sha256
    from kincal.robots import BUILTIN

    path = None if spec.lower() in BUILTIN else Path(spec)
    return {
        "spec": spec,
        "builtin": path is None,
        "file": None if path is None else str(path.absolute()),
        "file_sha256": None if path is None else hashlib.sha256(path.read_bytes()).hexdigest(),
        "identify": identify,
        "name": model.name,
        "sha256": model_sha256(model),
    }


def robot_line(record: dict[str, Any]) -> str:
    """``robot: NAME (built-in); model sha256 0123456789ab`` or ``robot: NAME (FILE); ...``."""
    where = "built-in" if record["builtin"] else record["spec"]
    return f"robot: {record['name']} ({where}); model sha256 {record['sha256'][:12]}"


def robot_csv_comment(record: dict[str, Any]) -> str:
    """The robot line a dataset CSV starts with (``kincal.dataset.robot_comment``):
    ``robot: NAME; model sha256 HEX; source: SPEC``, from :func:`robot_record`."""
    from kincal.dataset import robot_comment

    return robot_comment(record["name"], record["sha256"], record["spec"])


def check_output_or_fail(path: Path, option: str = "--out") -> None:
    """A file output that kincal may write (new, or a regular file), or exit 2 naming it."""
    try:
        check_output_file(path)
    except OutputError as exc:
        fail(f"{option}: {exc}")


def check_folder_or_fail(path: Path, command: str, option: str = "--out-dir") -> None:
    """A result folder that kincal may write or replace (see ``_files``), or exit 2."""
    try:
        check_output_folder(path, command)
    except OutputError as exc:
        fail(f"{option}: {exc}")


def _real(c: Console) -> Console:
    return c.real() if isinstance(c, _LazyConsole) else c


def progress_bar() -> Progress:
    """The one progress bar (stderr, transient): description, bar, done/total, elapsed time.

    Every task gets a total and advances on every long step (candidate, slot, robot).
    """
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
    )

    return Progress(
        TextColumn("[progress.description]{task.description}"), BarColumn(),
        MofNCompleteColumn(), TimeElapsedColumn(), console=_real(err_console), transient=True,
    )  # fmt: skip
