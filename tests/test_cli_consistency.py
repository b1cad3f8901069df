"""The command line speaks one vocabulary (``kincal.cli._common``), checked over the whole tree.

Every subcommand's options are walked (typer's click command tree): outputs are ``--out`` (a
file) or ``--out-dir`` (a folder); an option whose value has a unit says it in its name and
help; noise options are the shared ones with the shared defaults; ``--robot`` is required
wherever a robot matters; method names are case-insensitive; every command's one-line summary
is its docstring's whole first sentence; ``kincal --help`` imports neither scipy nor numba.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from kincal.cli import _common as common
from kincal.cli import app

ROOT = Path(__file__).resolve().parents[1]

#: commands where a robot matters: --robot is required
ROBOT_REQUIRED = {
    "calibrate", "validate", "export", "acquire", "design arbitrary", "design cluster",
    "design evaluate", "design tolerance", "import motive", "import bag",
}  # fmt: skip
#: commands without a required --robot, and why
ROBOT_NOT_REQUIRED = {
    "study": "ARIA's paper study: prints 'robot: ARIA (built-in)'",
    "requirement": "eq. 3 only, no robot",
    "import urdf": "makes the model from a URDF",
    "report": "the nominal model is read from calibration.json (--robot only if it moved)",
    "compile": "compiles the kernels on a virtual ARIA, for every robot",
}
#: float options without a unit (each with its reason)
DIMENSIONLESS = {"--stiffness-factor": "a factor on every joint stiffness"}
#: option name suffix -> the unit its help writes in brackets
UNITS = {"-mm": "[mm]", "-deg": "[deg]", "-ms": "[ms]", "-s": "[s]", "-m": "[m]"}
NOISE = {
    "--sigma-pos-mm": common.SIGMA_POS_MM,
    "--sigma-rot-deg": common.SIGMA_ROT_DEG,
    "--sigma-joint-deg": common.SIGMA_JOINT_DEG,
}


def commands() -> Iterator[tuple[str, Any]]:
    """(``"design evaluate"``, the click command) for every leaf command of ``kincal``."""

    def walk(cmd: Any, path: list[str]) -> Iterator[tuple[str, Any]]:
        if hasattr(cmd, "commands"):
            for name, sub in cmd.commands.items():
                yield from walk(sub, [*path, name])
        else:
            yield " ".join(path), cmd

    yield from walk(typer.main.get_command(app), [])


def options(cmd: Any) -> list[Any]:
    """The visible options of a command."""
    return [p for p in cmd.params if p.param_type_name == "option" and not p.hidden]


def float_valued(p: Any) -> bool:
    """An option whose value is a float or a tuple of floats."""
    ann = p.type_descriptor.annotation
    return ann is float or (getattr(ann, "__origin__", None) is tuple and float in ann.__args__)


ALL = dict(commands())


def test_the_tree_is_walked() -> None:
    """The walk finds every command of the README's table (so the checks below see them)."""
    assert set(ALL) == ROBOT_REQUIRED | set(ROBOT_NOT_REQUIRED)


@pytest.mark.parametrize("name", sorted(ALL))
def test_outputs_are_out_for_a_file_and_out_dir_for_a_folder(name: str) -> None:
    """No other output option names (--output, --outdir); --out's help never says folder;
    --out-dir's help says folder."""
    for p in options(ALL[name]):
        for opt in p.opts:
            if re.fullmatch(r"--out\w*|--out-.*|--output.*", opt):
                assert opt in ("--out", "--out-dir"), (name, opt)
        if "--out" in p.opts:
            assert not re.search(r"folder|director", p.help or "", re.I), (name, p.help)
        if "--out-dir" in p.opts:
            assert "folder" in (p.help or "").lower(), (name, p.help)


@pytest.mark.parametrize("name", sorted(ALL))
def test_every_value_with_a_unit_says_it(name: str) -> None:
    """A float option names its unit (``-mm``, ``-deg``, ``-s``, ``-ms``, ``-m``) and writes it
    in brackets in its help, or is declared dimensionless with a reason."""
    for p in options(ALL[name]):
        if not float_valued(p):
            continue
        opt = p.opts[0]
        if opt in DIMENSIONLESS:
            continue
        suffix = next((s for s in UNITS if opt.endswith(s)), None)
        assert suffix is not None, f"{name} {opt}: a float option without a unit in its name"
        assert UNITS[suffix] in (p.help or ""), f"{name} {opt}: help lacks {UNITS[suffix]}"


@pytest.mark.parametrize("name", sorted(ALL))
def test_noise_options_are_the_shared_ones(name: str) -> None:
    """Every noise option is --sigma-pos-mm / --sigma-rot-deg / --sigma-joint-deg with the
    defaults of kincal.units (no --noise-*, no other defaults)."""
    for p in options(ALL[name]):
        opt = p.opts[0]
        if re.search(r"noise|sigma", opt):
            assert opt in NOISE, (name, opt)
            assert p.default == NOISE[opt], (name, opt, p.default)


def test_noise_defaults_are_those_of_kincal_units() -> None:
    """The shared defaults in mm / deg equal kincal.units' SI values."""
    from kincal.units import DEG, MM, SIGMA_JOINT, SIGMA_POS, SIGMA_ROT

    assert common.SIGMA_POS_MM * MM == pytest.approx(SIGMA_POS, rel=1e-12)
    assert common.SIGMA_ROT_DEG * DEG == pytest.approx(SIGMA_ROT, rel=1e-12)
    assert common.SIGMA_JOINT_DEG * DEG == pytest.approx(SIGMA_JOINT, rel=1e-10)


@pytest.mark.parametrize("name", sorted(ALL))
def test_robot_is_required_where_a_robot_matters(name: str) -> None:
    """--robot is a required option of every command in ROBOT_REQUIRED; the others are listed
    with the reason they do not need one."""
    robot = [p for p in options(ALL[name]) if "--robot" in p.opts]
    if name in ROBOT_REQUIRED:
        assert robot and robot[0].required, name
    else:
        assert name in ROBOT_NOT_REQUIRED
        assert not robot or not robot[0].required, name


def test_constants_repeated_for_start_up_agree_with_the_library() -> None:
    """The few defaults the CLI repeats (so that --help needs no numpy) equal the library's."""
    from kincal.cli import acquire, report
    from kincal.identification import METHODS
    from kincal.io.ros_topics import JOINTS_TOPIC, PROBE_POSE_TOPIC
    from kincal.report.calibration_document import (
        DEFAULT_REQUIREMENT_DEG,
        DEFAULT_REQUIREMENT_MM,
    )
    from kincal.ros.recorder import AcquireSettings

    assert tuple(METHODS) == common.METHODS
    assert (common.JOINTS_TOPIC, common.PROBE_POSE_TOPIC) == (JOINTS_TOPIC, PROBE_POSE_TOPIC)
    assert acquire.WINDOW_S == AcquireSettings.window_s
    assert report.DEFAULT_REQUIREMENT_MM == round(DEFAULT_REQUIREMENT_MM, 6)
    assert report.DEFAULT_REQUIREMENT_DEG == round(DEFAULT_REQUIREMENT_DEG, 6)


@pytest.mark.parametrize("value", ["ols", "OLS", "Opt1", "opt2", "ALL"])
def test_method_names_are_case_insensitive(value: str) -> None:
    """--method OLS is OLS (every output prints the names in capitals)."""
    names = common.parse_method(value, allow_all=True)
    assert names == (list(common.METHODS) if value.lower() == "all" else [value.lower()])
    assert common.parse_methods(f"{value if value != 'ALL' else 'ols'},OPT2")[-1] == "opt2"


def test_bad_method_names_exit_2() -> None:
    """An unknown name exits 2 naming the option."""
    with pytest.raises(typer.Exit) as exc:
        common.parse_methods("ols,lsq")
    assert exc.value.exit_code == 2


def _listed_summaries(args: list[str]) -> str:
    res = CliRunner().invoke(app, args, terminal_width=100)
    assert res.exit_code == 0, res.output
    return " ".join(res.output.split())


@pytest.mark.parametrize(("group", "prefix"), [([], ""), (["design"], "design "),
                                               (["import"], "import ")])  # fmt: skip
def test_help_summaries_are_whole_first_sentences(group: list[str], prefix: str) -> None:
    """Each summary listed by ``kincal --help`` / ``kincal design --help`` is its docstring's
    first sentence, whole (not cut at 45 characters or at a "sec."), and ends where it ends."""
    text = _listed_summaries([*group, "--help"])
    listed = [n for n in ALL if n.startswith(prefix) and " " not in n[len(prefix) :]]
    assert listed
    for name in listed:
        doc = ALL[name].callback.__doc__
        first = common.summary(doc)
        assert first.endswith(".") and "..." not in first, (name, first)
        assert f"{name[len(prefix) :]} {first}" in text, (name, first)
        # the sentence ends there: the docstring continues with a new sentence or paragraph
        rest = " ".join((doc or "").split())[len(first) :]
        assert rest == "" or rest.startswith(" "), (name, rest[:40])


def test_summary_rule() -> None:
    """The summary is the first sentence; ``..`` and dotted names do not end it."""
    assert common.summary("A b.c file.  More.") == "A b.c file."
    assert common.summary("The chain --base .. --tip of a URDF.\n\nMore.") == (
        "The chain --base .. --tip of a URDF."
    )
    assert common.summary("Two\nlines, one sentence\n\nNext.") == "Two lines, one sentence"


def test_help_imports_neither_scipy_nor_numba() -> None:
    """``kincal --help`` (a fresh interpreter) loads no scipy, numba, numpy, matplotlib or
    numeric kincal module: the commands import the library when they run."""
    code = (
        "import json, sys\n"
        "from kincal.cli import main\n"
        "sys.argv = ['kincal', '--help']\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        "heavy = ('scipy', 'numba', 'numpy', 'matplotlib', 'yaml', 'kincal.model', "
        "'kincal.study', 'kincal.report', 'kincal.identification')\n"
        "sys.stderr.write(json.dumps(sorted(m for m in heavy if m in sys.modules)))\n"
    )
    env_path = str(ROOT / "src")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={"PYTHONPATH": env_path, "PATH": "/usr/bin:/bin"}, check=True)  # fmt: skip
    assert "Commands:" in res.stdout
    assert json.loads(res.stderr.strip().splitlines()[-1]) == []


def test_calibrate_imports_neither_scipy_stats_nor_matplotlib(tmp_path: Path) -> None:
    """``kincal calibrate`` of a small clean dataset (a fresh interpreter, exit 0) loads neither
    ``scipy.stats`` (1.8 s of import; the chi-square quantiles come from ``scipy.special``) nor
    matplotlib: its fixed cost is the start-up of issue 15."""
    import numpy as np

    from kincal.dataset import Dataset, write_csv
    from kincal.robots import aria
    from kincal.simulation import perturb_parameters

    robot = aria()
    rng = np.random.default_rng(3)
    lo, hi = np.maximum(robot.limits[:, 0], -np.pi), np.minimum(robot.limits[:, 1], np.pi)
    data = tmp_path / "d.csv"
    write_csv(data, Dataset.simulate(perturb_parameters(robot, rng=1), rng.uniform(lo, hi, (12, 6))),
              robot)  # fmt: skip
    code = (
        "import json, sys\n"
        "from kincal.cli import main\n"
        f"sys.argv = ['kincal', 'calibrate', {str(data)!r}, '--robot', 'aria', '--out-dir', "
        f"{str(tmp_path / 'out')!r}]\n"
        "try:\n    main()\nexcept SystemExit as exc:\n    code = exc.code\n"
        "heavy = ('scipy.stats', 'matplotlib')\n"
        "sys.stderr.write(json.dumps([code, sorted(m for m in heavy if m in sys.modules)]))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT / "src")}, check=True)  # fmt: skip
    assert json.loads(res.stderr.strip().splitlines()[-1]) == [0, []], res.stdout
