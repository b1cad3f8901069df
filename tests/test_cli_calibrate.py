"""``kincal calibrate`` and ``kincal validate`` through the command line (typer's CliRunner on
``kincal.cli.app``): exit codes 0 ok, 2 bad input, 3 not converged, 4 unidentifiable; what is
written (calibration.json, model.yaml) and that nothing is written on failure."""

from __future__ import annotations

import csv
import dataclasses
import functools
import hashlib
import io
import json
import os
import stat
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

import kincal
import kincal.identification
from conftest import perturbed_aria, random_joints
from kincal.cli import app
from kincal.dataset import Dataset, dataset_to_csv_text
from kincal.fixture import aria_table2, reach
from kincal.identification import identify
from kincal.io.model_file import save_robot
from kincal.model import Robot
from kincal.robots import aria, resolve_robot

runner = CliRunner()

OUT_FILES = {"calibration.json", "model.yaml"}
NAMES_24 = aria().identified_names


# -- helpers ---------------------------------------------------------------------------------
def virtual_aria(seed: int) -> tuple[Robot, np.ndarray]:
    """A virtual ARIA (up to 5 mm / 5 deg off nominal) and its joints at the Table 2 slots."""
    true = perturbed_aria(np.random.default_rng(seed))
    ik = reach(true, aria_table2())
    assert ik.all_success
    return true, ik.q


def write_data(path: Path, robot: Robot, q: np.ndarray, **kw: Any) -> Path:
    path.write_text(dataset_to_csv_text(Dataset.simulate(robot, q), robot, **kw), "utf-8")
    return path


def run(*args: str | Path) -> Any:
    return runner.invoke(app, [str(a) for a in args])


def calibrate(data: Path, out: Path, *extra: str | Path) -> Any:
    robot = () if "--robot" in extra else ("--robot", "aria")  # --robot is required
    return run("calibrate", data, *robot, "--out-dir", out, *extra)


def assert_nothing_written(out: Path) -> None:
    """The output folder was not created, or holds nothing (not even a temporary file)."""
    assert not out.exists() or list(out.iterdir()) == []


def edit(text: str, fn: Callable[[list[list[str]]], None]) -> str:
    rows = list(csv.reader(io.StringIO(text)))
    fn(rows)
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()


def set_cell(line: int, column: str, value: str) -> Callable[[list[list[str]]], None]:
    def fn(rows: list[list[str]]) -> None:
        rows[line - 1][rows[0].index(column)] = value

    return fn


def drop_column(column: str) -> Callable[[list[list[str]]], None]:
    def fn(rows: list[list[str]]) -> None:
        c = rows[0].index(column)
        for r in rows:
            del r[c]

    return fn


def rename(old: str, new: str) -> Callable[[list[list[str]]], None]:
    def fn(rows: list[list[str]]) -> None:
        rows[0][rows[0].index(old)] = new

    return fn


def duplicate(column: str) -> Callable[[list[list[str]]], None]:
    def fn(rows: list[list[str]]) -> None:
        c = rows[0].index(column)
        for r in rows:
            r.append(r[c])

    return fn


def add_column(header: str, value: str) -> Callable[[list[list[str]]], None]:
    def fn(rows: list[list[str]]) -> None:
        rows[0].append(header)
        for r in rows[1:]:
            r.append(value)

    return fn


def scale_quaternion(line: int, f: float) -> Callable[[list[list[str]]], None]:
    def fn(rows: list[list[str]]) -> None:
        for c in ("qw", "qx", "qy", "qz"):
            k = rows[0].index(c)
            rows[line - 1][k] = repr(float(rows[line - 1][k]) * f)

    return fn


@pytest.fixture(scope="module")
def table2() -> tuple[Robot, np.ndarray]:
    return virtual_aria(3)


# -- success ---------------------------------------------------------------------------------
def test_calibrate_writes_record_and_model_that_validates(
    tmp_path: Path, table2: tuple[Robot, np.ndarray]
) -> None:
    """Noise-free Table 2 data of a virtual ARIA (paper sec. 4.1.2-4.1.4): exit 0;
    calibration.json holds, per method, the parameters by name with standard errors, the
    residual statistics before and after, the condition number and rank, the status, and the
    input's sha256 and the kincal version; model.yaml loads with --robot DIR/model.yaml, holds
    the truth, and `kincal validate` of it on held-out poses of the same arm gives ~0 error
    (on the calibration data itself it says the errors are in-sample)."""
    true, q = table2
    data = write_data(tmp_path / "data.csv", true, q)
    out = tmp_path / "cal"
    res = calibrate(data, out)
    assert res.exit_code == 0, res.output
    assert "best:" in res.stdout and "calibration.json" in res.stdout.replace("\n", "")
    assert {p.name for p in out.iterdir()} == OUT_FILES
    rec = json.loads((out / "calibration.json").read_text("utf-8"))
    assert rec["kincal_version"] == kincal.__version__
    # the numeric libraries it was computed with (constraints.txt pins them)
    assert rec["environment"]["numpy"] == np.__version__
    assert rec["input"]["sha256"] == hashlib.sha256(data.read_bytes()).hexdigest()
    assert rec["input"]["rows"] == 10 and rec["input"]["has_orientation"] is True
    assert rec["robot"] == "ARIA" and rec["units"].startswith("SI")
    assert set(rec["results"]) == {"ols", "opt1", "opt2"}
    assert rec["best_method"] in rec["results"]
    x_true = true.parameters[aria().identify_mask]
    for m, r in rec["results"].items():
        assert r["status"] == "converged" and r["success"] is True, m
        params = {p["name"]: p for p in r["parameters"]}
        assert tuple(params) == NAMES_24
        for n, xt in zip(NAMES_24, x_true, strict=True):
            assert params[n]["identified"] == pytest.approx(xt, abs=1e-9), (m, n)
            assert params[n]["standard_error"] >= 0.0
            assert params[n]["nominal"] == aria().parameter(n)
        ident = r["identifiability"]
        assert ident["rank"] == 24 and ident["n_parameters"] == 24
        assert 1.0 < ident["condition_number"] < 1e3
        for key in ("residuals_before", "residuals_after"):
            for part in ("position_m", "orientation_rad"):
                assert set(r[key][part]) == {"mean", "rms", "p95", "max"}
        assert r["residuals_before"]["position_m"]["max"] > 1e-3
        assert r["residuals_after"]["position_m"]["max"] < 1e-9
        assert r["dropped"] == [] and r["outliers"] == []
    # model.yaml: a loadable model with the truth and its provenance
    model = resolve_robot(str(out / "model.yaml"))
    np.testing.assert_allclose(model.parameters, true.parameters, rtol=0, atol=1e-9)
    assert model.identified_names == NAMES_24
    meta = model.metadata["calibration"]
    assert meta["input_sha256"] == rec["input"]["sha256"]
    assert meta["method"] == rec["best_method"]
    # held-out validation on other poses of the same arm
    rng = np.random.default_rng(31)
    held_out = write_data(tmp_path / "held_out.csv", true, random_joints(true, rng, 25))
    v = run("validate", held_out, "--robot", out / "model.yaml", "--json")
    assert v.exit_code == 0, v.output
    stats = json.loads(v.stdout)["statistics"]
    assert stats["position_m"]["max"] < 1e-9
    assert stats["orientation_rad"]["max"] < 1e-9
    # the nominal model does not validate: the data really are off nominal
    v0 = run("validate", held_out, "--robot", "aria", "--json")
    assert json.loads(v0.stdout)["statistics"]["position_m"]["max"] > 1e-3
    assert "calibrated on" not in v.stderr + v0.stderr
    # validating on the calibration data itself is said to be in-sample (stderr), not refused
    v1 = run("validate", data, "--robot", out / "model.yaml", "--json")
    assert v1.exit_code == 0, v1.output
    assert "is the data this model was calibrated on" in v1.stderr
    assert "not held-out errors" in v1.stderr
    assert json.loads(v1.stdout)["statistics"]["position_m"]["max"] < 1e-9
    assert json.loads(v1.stdout)["input"]["calibration_data"] is True
    assert json.loads(v.stdout)["input"]["calibration_data"] is False
    assert json.loads(v.stdout)["input"]["calibration_rows"] == 0
    # the calibration rows in another file (a comment line before them): said too, by rows
    copied = tmp_path / "copied.csv"
    copied.write_text("# the same rows\n" + data.read_text())
    v2 = run("validate", copied, "--robot", out / "model.yaml", "--json")
    assert v2.exit_code == 0, v2.output
    assert (
        f"{len(q)} of the {len(q)} rows of {copied} are rows of the data this model was "
        "calibrated on" in " ".join(v2.stderr.split())
    )
    assert json.loads(v2.stdout)["input"]["calibration_rows"] == len(q)


def test_calibrate_single_method_in_mm_deg(
    tmp_path: Path, table2: tuple[Robot, np.ndarray]
) -> None:
    """--method opt2 on a mm/deg CSV: only that method is run and recorded, and it finds the same
    parameters as the library call on the same data."""
    true, q = table2
    data = write_data(tmp_path / "mmdeg.csv", true, q, degrees=True, mm=True)
    out = tmp_path / "cal"
    res = calibrate(data, out, "--method", "opt2")
    assert res.exit_code == 0, res.output
    rec = json.loads((out / "calibration.json").read_text("utf-8"))
    assert list(rec["results"]) == ["opt2"] and rec["best_method"] == "opt2"
    lib = identify(aria(), Dataset.simulate(true, q), "opt2")
    got = [p["identified"] for p in rec["results"]["opt2"]["parameters"]]
    np.testing.assert_allclose(got, lib.x, rtol=0, atol=1e-9)


def test_unknown_column_is_a_warning_not_an_error(
    tmp_path: Path, table2: tuple[Robot, np.ndarray]
) -> None:
    """An extra column is ignored with a warning on stderr naming it; the run succeeds."""
    true, q = table2
    text = edit(dataset_to_csv_text(Dataset.simulate(true, q), true), add_column("temp_c", "21"))
    data = tmp_path / "extra.csv"
    data.write_text(text, "utf-8")
    res = calibrate(data, tmp_path / "cal", "--method", "ols")
    assert res.exit_code == 0, res.output
    assert "warning:" in res.stderr and "'temp_c'" in res.stderr


# -- bad input: exit 2, nothing written ------------------------------------------------------
BAD_CSV = [
    ("empty_cell", {}, set_cell(3, "q2_rad", ""), "line 3, column 'q2_rad': empty cell"),
    ("non_numeric", {}, set_cell(4, "x_m", "abc"), "line 4, column 'x_m': not a number: 'abc'"),
    ("nan", {}, set_cell(5, "z_m", "nan"), "line 5, column 'z_m': not finite: 'nan'"),
    ("inf", {}, set_cell(6, "roll_rad", "-inf"), "line 6, column 'roll_rad': not finite"),
    ("missing_column", {}, drop_column("y_m"), "missing position column y_m"),
    ("duplicated_column", {}, duplicate("q4_rad"), "column 'q4_rad' appears 2 times"),
    ("no_unit", {}, rename("q1_rad", "q1"), "column 'q1' has no unit"),
    ("five_joints", {}, drop_column("q6_rad"), "the model 'ARIA' has 6 joints"),
    ("seven_joints", {}, add_column("q7_rad", "0"), "joint column(s) beyond the model: q7_rad"),
    ("quaternion_norm", {"orientation": "quat"}, scale_quaternion(4, 1.01),
     "line 4, columns qw..qz: quaternion norm"),
    ("degrees_as_radians", {"degrees": True}, rename("q2_deg", "q2_rad"),
     "degrees given as radians?"),
    ("mm_as_m", {"mm": True},
     lambda rows: [rename(f"{s}_mm", f"{s}_m")(rows) for s in "xyz"],  # type: ignore[func-returns-value]
     "mm given as m?"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("kw", "mutate", "expected"), [c[1:] for c in BAD_CSV], ids=[c[0] for c in BAD_CSV]
)
def test_bad_dataset_exits_2_and_writes_nothing(
    tmp_path: Path,
    table2: tuple[Robot, np.ndarray],
    kw: dict[str, Any],
    mutate: Callable[[list[list[str]]], None],
    expected: str,
) -> None:
    """Each bad-input case of the dataset CSV exits 2 with an error naming the file and the
    problem (line and column where there is one), and writes nothing into --out."""
    true, q = table2
    data = tmp_path / "bad.csv"
    data.write_text(edit(dataset_to_csv_text(Dataset.simulate(true, q), true, **kw), mutate))
    out = tmp_path / "cal"
    res = calibrate(data, out)
    assert res.exit_code == 2, res.output
    assert "error:" in res.stderr and str(data) in res.stderr
    assert expected in res.stderr
    assert "Traceback" not in res.output
    assert_nothing_written(out)


def test_several_bad_cells_are_all_reported(
    tmp_path: Path, table2: tuple[Robot, np.ndarray]
) -> None:
    """Three bad cells in different rows: all three are printed, each with line and column."""
    true, q = table2
    text = dataset_to_csv_text(Dataset.simulate(true, q), true)
    for fn in (set_cell(2, "q1_rad", ""), set_cell(7, "y_m", "x"), set_cell(11, "yaw_rad", "nan")):
        text = edit(text, fn)
    data = tmp_path / "bad.csv"
    data.write_text(text)
    res = calibrate(data, tmp_path / "cal")
    assert res.exit_code == 2
    for s in ("line 2, column 'q1_rad'", "line 7, column 'y_m'", "line 11, column 'yaw_rad'"):
        assert s in res.stderr
    assert "3 problem(s)" in res.stderr
    assert_nothing_written(tmp_path / "cal")


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--method", "lm"], "--method: expected ols, opt1, opt2 or all, got 'lm'"),
        (["--sigma-pos-mm", "0"], "--sigma-pos-mm and --sigma-rot-deg must be > 0"),
        (["--sigma-rot-deg", "-1"], "must be > 0"),
        (["--identify", "theta1,d7"], "--identify: unknown parameter 'd7'"),
        (["--robot", "puma"], "puma"),
        (["--robot", "{missing}"], "cannot read model file"),
    ],
    ids=["method", "sigma_pos", "sigma_rot", "identify", "robot_name", "robot_file"],
)
def test_bad_options_exit_2_and_write_nothing(
    tmp_path: Path, table2: tuple[Robot, np.ndarray], args: list[str], expected: str
) -> None:
    """A bad option value (method, sigmas, parameter name, robot) exits 2 with a message
    saying what was expected, before anything is computed or written."""
    true, q = table2
    data = write_data(tmp_path / "data.csv", true, q)
    args = [a.replace("{missing}", str(tmp_path / "nope.yaml")) for a in args]
    out = tmp_path / "cal"
    res = calibrate(data, out, *args)
    assert res.exit_code == 2, res.output
    assert expected in res.stderr
    assert_nothing_written(out)


def test_missing_data_file_exits_2(tmp_path: Path) -> None:
    """A data file that does not exist: exit 2 naming it, nothing written."""
    res = calibrate(tmp_path / "nope.csv", tmp_path / "cal")
    assert res.exit_code == 2
    assert "nope.csv" in res.stderr and "cannot read dataset" in res.stderr
    assert_nothing_written(tmp_path / "cal")


def test_bad_model_file_exits_2(tmp_path: Path, table2: tuple[Robot, np.ndarray]) -> None:
    """A model YAML with a bad key: exit 2 naming the file, nothing written."""
    true, q = table2
    data = write_data(tmp_path / "data.csv", true, q)
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: X\nlinks: 3\n", "utf-8")
    res = calibrate(data, tmp_path / "cal", "--robot", bad)
    assert res.exit_code == 2, res.output
    assert str(bad) in res.stderr
    assert_nothing_written(tmp_path / "cal")


def test_validate_bad_input_exits_2(tmp_path: Path, table2: tuple[Robot, np.ndarray]) -> None:
    """`kincal validate` shares the dataset checks: a bad cell exits 2 naming it."""
    true, q = table2
    data = tmp_path / "bad.csv"
    data.write_text(edit(dataset_to_csv_text(Dataset.simulate(true, q), true),
                         set_cell(9, "pitch_rad", "?")))  # fmt: skip
    res = run("validate", data, "--robot", "aria")
    assert res.exit_code == 2
    assert "line 9, column 'pitch_rad': not a number" in res.stderr


# -- unidentifiable: exit 4, or 0 with --drop-unidentifiable ---------------------------------
def test_unidentifiable_exits_4_and_drop_unidentifiable_exits_0(
    tmp_path: Path, table2: tuple[Robot, np.ndarray]
) -> None:
    """Identifying d2 beside d3 (parallel joint axes 2 and 3, paper sec. 3.1): exit 4 with
    "only d2 + d3 is identifiable" and the --drop-unidentifiable hint, nothing written; with
    --drop-unidentifiable exit 0 and calibration.json and model.yaml record the dropped d2
    (the model's default mask keeps d3 and replaces d2 by beta2, paper sec. 5.2)."""
    true, q = table2
    data = write_data(tmp_path / "data.csv", true, q)
    names = ",".join([*NAMES_24, "d2"])
    out = tmp_path / "cal"
    res = calibrate(data, out, "--identify", names)
    assert res.exit_code == 4, res.output
    assert "only d2 + d3 is identifiable" in res.stderr
    assert "--drop-unidentifiable" in res.stderr
    assert_nothing_written(out)
    res = calibrate(data, out, "--identify", names, "--drop-unidentifiable")
    assert res.exit_code == 0, res.output
    rec = json.loads((out / "calibration.json").read_text("utf-8"))
    for m, r in rec["results"].items():
        assert r["dropped"] == ["d2"], m
        assert "d2" not in [p["name"] for p in r["parameters"]]
        assert r["residuals_after"]["position_m"]["max"] < 1e-9
    model = resolve_robot(str(out / "model.yaml"))
    assert model.metadata["calibration"]["dropped"] == ["d2"]
    assert model.parameter("d2") == aria().parameter("d2")


# -- not converged: exit 3, nothing written --------------------------------------------------
def test_not_converged_exits_3_and_writes_nothing(
    tmp_path: Path, table2: tuple[Robot, np.ndarray], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Identification limited to one iteration (the library's max_iter=1, patched into the
    command) does not converge: exit 3 with the solver's message, and neither calibration.json
    nor model.yaml is written; a previous calibration in --out is left as it was."""
    true, q = table2
    data = write_data(tmp_path / "data.csv", true, q)
    out = tmp_path / "cal"
    res = calibrate(data, out, "--method", "ols")
    assert res.exit_code == 0, res.output
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    # the CLI imports the library inside the command (lazy start-up): patch it at its home
    monkeypatch.setattr(kincal.identification, "identify", functools.partial(identify, max_iter=1))
    fresh = tmp_path / "fresh"
    res = calibrate(data, fresh, "--method", "ols")
    assert res.exit_code == 3, res.output
    assert "ols: iteration limit reached (1) before convergence" in res.stderr
    assert "no parameter file written" in res.stderr
    assert_nothing_written(fresh)
    res = calibrate(data, out, "--method", "ols")
    assert res.exit_code == 3
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


# -- atomic writing --------------------------------------------------------------------------
def _previous_run(
    tmp_path: Path, table2: tuple[Robot, np.ndarray]
) -> tuple[Path, Path, dict[str, bytes]]:
    """A successful calibration in DIR, and a second data set (another virtual ARIA)."""
    true, q = table2
    out = tmp_path / "cal"
    res = calibrate(write_data(tmp_path / "a.csv", true, q), out, "--method", "ols")
    assert res.exit_code == 0, res.output
    other, q2 = virtual_aria(4)
    return (
        out,
        write_data(tmp_path / "b.csv", other, q2),
        {p.name: p.read_bytes() for p in out.iterdir()},
    )


@pytest.mark.parametrize("exc", [OSError(28, "No space left on device"), KeyboardInterrupt()],
                         ids=["disk_full", "killed"])  # fmt: skip
def test_failed_write_leaves_the_previous_calibration_intact(
    tmp_path: Path,
    table2: tuple[Robot, np.ndarray],
    monkeypatch: pytest.MonkeyPatch,
    exc: BaseException,
) -> None:
    """A run that dies while writing (os.replace raising: a full disk, or an interrupt standing
    in for a kill) leaves the previous calibration.json and model.yaml byte for byte, and no
    temporary file behind; a full disk is reported with exit 2."""
    out, data, before = _previous_run(tmp_path, table2)

    def replace(src: Any, dst: Any) -> None:
        raise exc

    monkeypatch.setattr(os, "replace", replace)
    res = calibrate(data, out, "--method", "ols")
    assert res.exit_code != 0
    if isinstance(exc, OSError):
        assert res.exit_code == 2 and "cannot write into" in res.stderr
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_failure_in_the_middle_of_writing_leaves_no_partial_file(
    tmp_path: Path, table2: tuple[Robot, np.ndarray], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The writer failing after part of the text is on disk (fsync raising) leaves the old
    files intact and removes its temporary file."""
    out, data, before = _previous_run(tmp_path, table2)

    def fsync(fd: int) -> None:
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(os, "fsync", fsync)
    res = calibrate(data, out, "--method", "ols")
    assert res.exit_code == 2
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_failure_between_the_two_files_keeps_them_consistent(
    tmp_path: Path, table2: tuple[Robot, np.ndarray], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Dying after the first os.replace: the folder must still hold a matching pair (both
    old or both new: the model's input_sha256 equals the record's)."""
    out, data, _ = _previous_run(tmp_path, table2)
    real = os.replace
    calls = []

    def replace(src: Any, dst: Any) -> None:
        calls.append(dst)
        if len(calls) == 2:
            raise KeyboardInterrupt
        real(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    calibrate(data, out, "--method", "ols")
    monkeypatch.undo()
    assert {p.name for p in out.iterdir()} == OUT_FILES
    rec = json.loads((out / "calibration.json").read_text("utf-8"))
    model = resolve_robot(str(out / "model.yaml"))
    assert model.metadata["calibration"]["input_sha256"] == rec["input"]["sha256"]


def test_outputs_honour_the_umask(tmp_path: Path, table2: tuple[Robot, np.ndarray]) -> None:
    """calibration.json and model.yaml get the mode of an ordinary new file (0666 & ~umask),
    like the dataset they were made from."""
    true, q = table2
    old = os.umask(0o022)
    try:
        out = tmp_path / "cal"
        res = calibrate(write_data(tmp_path / "a.csv", true, q), out, "--method", "ols")
        assert res.exit_code == 0
        for name in OUT_FILES:
            assert stat.S_IMODE((out / name).stat().st_mode) == 0o644, name
    finally:
        os.umask(old)


def test_opt1_span_options(tmp_path: Path, table2: tuple[Robot, np.ndarray]) -> None:
    """--opt1-span-mm/--opt1-span-deg set OPT1's prior intervals: a 0.01 mm / 0.01 deg interval
    around nominal cannot hold the 5 mm / 5 deg errors, so OPT1 ends on its bounds and the
    result names the parameters held there; a non-positive span is bad input (exit 2)."""
    true, q = table2
    data = write_data(tmp_path / "data.csv", true, q)
    out = tmp_path / "cal"
    res = calibrate(data, out, "--method", "opt1", "--opt1-span-mm", "0", "--opt1-span-deg", "1")
    assert res.exit_code == 2 and "--opt1-span-mm" in res.stderr
    assert_nothing_written(out)
    res = calibrate(
        data, out, "--method", "opt1", "--opt1-span-mm", "0.01", "--opt1-span-deg", "0.01"
    )
    assert "held at an OPT1 bound" in res.output


def test_rich_markup_in_a_model_name_is_printed_as_text(tmp_path: Path) -> None:
    """A model named like rich markup (``[/bold] arm [red]``) is printed as text by calibrate
    and validate, never parsed (it used to end in a MarkupError traceback)."""
    true, q = virtual_aria(7)
    model = tmp_path / "odd.yaml"
    save_robot(dataclasses.replace(aria(), name="[/bold] arm [red]"), model)
    data = write_data(tmp_path / "data.csv", true, q)
    res = calibrate(data, tmp_path / "cal", "--robot", model, "--method", "ols")
    assert res.exit_code == 0, res.output
    val = run("validate", data, "--robot", model)
    assert val.exit_code == 0, val.output
    assert "[/bold] arm [red]" in val.stdout.replace("\n", "")


# -- one command line (issue 11) ----------------------------------------------------------------
def test_robot_is_required(tmp_path: Path, table2: tuple[Robot, np.ndarray]) -> None:
    """Without --robot, calibrate exits 2 naming the option (ARIA is no longer assumed)."""
    true, q = table2
    data = write_data(tmp_path / "data.csv", true, q)
    res = run("calibrate", data, "--out-dir", tmp_path / "cal")
    assert res.exit_code == 2 and "--robot" in res.output
    assert_nothing_written(tmp_path / "cal")


def test_method_name_in_capitals_and_the_robot_recorded(
    tmp_path: Path, table2: tuple[Robot, np.ndarray]
) -> None:
    """--method OLS (as every output prints it) is OLS; the output names the robot and the
    record holds its name and the model's sha256 (of the model as used)."""
    from kincal.io.model_file import dumps_robot

    true, q = table2
    data = write_data(tmp_path / "data.csv", true, q)
    res = calibrate(data, tmp_path / "cal", "--method", "OLS")
    assert res.exit_code == 0, res.output
    sha = hashlib.sha256(dumps_robot(aria()).encode("utf-8")).hexdigest()
    assert f"robot: ARIA (built-in); model sha256 {sha[:12]}" in res.stdout
    rec = json.loads((tmp_path / "cal" / "calibration.json").read_text("utf-8"))
    assert rec["best_method"] == "ols" and list(rec["results"]) == ["ols"]
    assert rec["nominal_model"]["name"] == "ARIA" and rec["nominal_model"]["sha256"] == sha
    assert "--out-dir" in rec["command"] and "--method OLS" in rec["command"]


def test_all_methods_end_with_one_table_and_say_what_best_means(
    tmp_path: Path, table2: tuple[Robot, np.ndarray]
) -> None:
    """--method all prints one compact table (a row per method: status, gate, fit RMS / max)
    and one sentence defining "best"; the per-method parameter tables only with --verbose."""
    true, q = table2
    data = write_data(tmp_path / "data.csv", true, q)
    res = calibrate(data, tmp_path / "cal")
    assert res.exit_code == 0, res.output
    out = res.stdout
    assert len(out.splitlines()) < 25, out
    assert "std. error" not in out and "per-pose error" not in out
    rows = [
        ln.split() for ln in out.splitlines() if ln.split()[:1] in (["OLS"], ["OPT1"], ["OPT2"])
    ]
    assert [r[0] for r in rows] == ["OLS", "OPT1", "OPT2"]
    assert all(r[1] == "converged" and r[2] == "ok" for r in rows)
    assert sum(r[-1] == "best" for r in rows) == 1
    best = next(r[0] for r in rows if r[-1] == "best")
    sentence = " ".join(out.split())
    assert (f"best: {best}, the converged method that passes the fit-quality gate "
            "(kincal.quality) with the lowest cost (eq. 19)") in sentence  # fmt: skip
    rec = json.loads((tmp_path / "cal" / "calibration.json").read_text("utf-8"))
    assert rec["best_method"] == best.lower()
    res = calibrate(data, tmp_path / "cal", "--verbose")
    assert res.exit_code == 0, res.output
    assert res.stdout.count("std. error") == 3 and res.stdout.count("per-pose error") == 3


def test_too_few_poses_states_the_counts_first(
    tmp_path: Path, table2: tuple[Robot, np.ndarray]
) -> None:
    """Three poses: exit 4; the error's first line is "3 poses give 18 equations for 24
    parameters", before any linear combination."""
    true, q = table2
    data = write_data(tmp_path / "data.csv", true, q[:3])
    res = calibrate(data, tmp_path / "cal", "--method", "ols")
    assert res.exit_code == 4, res.output
    err = res.stderr
    first = next(ln for ln in err.splitlines() if ln.startswith("error:"))
    assert first.startswith("error: 3 poses give 18 equations for 24 parameters"), first
    assert "at least 5 poses" in first
    assert err.index("18 equations") < err.index("not identifiable")
    assert_nothing_written(tmp_path / "cal")


def test_out_for_a_folder_is_deprecated_not_broken(
    tmp_path: Path, table2: tuple[Robot, np.ndarray]
) -> None:
    """The old --out DIR still writes the folder, with a warning naming --out-dir; --out and
    --out-dir together exit 2 writing nothing."""
    true, q = table2
    data = write_data(tmp_path / "data.csv", true, q)
    res = run("calibrate", data, "--robot", "aria", "--method", "ols", "--out", tmp_path / "old")
    assert res.exit_code == 0, res.output
    assert "use --out-dir" in res.stderr
    assert {p.name for p in (tmp_path / "old").iterdir()} == OUT_FILES
    res = run("calibrate", data, "--robot", "aria", "--out", tmp_path / "a",
              "--out-dir", tmp_path / "b")  # fmt: skip
    assert res.exit_code == 2
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_model_yaml_records_the_nominal_robot(
    tmp_path: Path, table2: tuple[Robot, np.ndarray]
) -> None:
    """model.yaml's metadata.calibration names the nominal robot and its model's sha256, the
    same as calibration.json's nominal_model."""
    true, q = table2
    data = write_data(tmp_path / "data.csv", true, q)
    res = calibrate(data, tmp_path / "cal", "--method", "opt2")
    assert res.exit_code == 0, res.output
    rec = json.loads((tmp_path / "cal" / "calibration.json").read_text("utf-8"))
    meta = resolve_robot(str(tmp_path / "cal" / "model.yaml")).metadata["calibration"]
    assert meta["nominal_model"] == {"name": "ARIA", "sha256": rec["nominal_model"]["sha256"]}
