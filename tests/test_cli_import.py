"""`kincal import motive` on bad input: exit code 2, a message naming the file and the problem,
and nothing written."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from kincal.cli import app
from kincal.io.motive import MotiveRigidBody, MotiveTake, write_motive_csv

RATE_HZ = 100.0
N_HOLDS = 3
Q_HOLDS = np.array(
    [
        [0.1, 0.8, -1.2, 0.6, -1.0, 0.0],
        [0.3, 0.9, -1.3, 0.5, -0.9, 0.2],
        [0.5, 1.0, -1.4, 0.4, -0.8, 0.4],
    ]
)


def _write_take(path: Path) -> Path:
    """A take with a static base body ("base"), a probe ("probe") holding three poses for
    1.5 s each with 0.5 s moves in between, and a wand; written in millimetres."""
    rng = np.random.default_rng(2024)
    hold, move = round(1.5 * RATE_HZ), round(0.5 * RATE_HZ)
    p_holds = np.array([[0.40, 0.20, 0.10], [0.45, 0.25, 0.10], [0.50, 0.20, 0.15]])
    parts = []
    for k in range(N_HOLDS):
        parts.append(np.repeat(p_holds[k][None], hold, axis=0))
        if k + 1 < N_HOLDS:
            s = (1.0 - np.cos(np.pi * np.arange(1, move + 1) / (move + 1))) / 2.0
            parts.append(p_holds[k] + s[:, None] * (p_holds[k + 1] - p_holds[k]))
    probe_pos = np.concatenate(parts)
    F = probe_pos.shape[0]
    identity = np.tile([1.0, 0.0, 0.0, 0.0], (F, 1))
    wand = Rotation.random(F, random_state=rng).as_quat()
    take = MotiveTake(
        time=np.arange(F) / RATE_HZ,
        rigid_bodies=(
            MotiveRigidBody(
                name="base", positions=np.tile([0.1, 0.0, -0.2], (F, 1)), quat_wxyz=identity
            ),
            MotiveRigidBody(name="probe", positions=probe_pos, quat_wxyz=identity),
            MotiveRigidBody(
                name="wand",
                positions=rng.uniform(-1.0, 1.0, (F, 3)),
                quat_wxyz=np.c_[wand[:, 3], wand[:, :3]],
            ),
        ),
        frame_rate=RATE_HZ,
    )
    write_motive_csv(path, take, length_units="Millimeters", decimals=6)
    return path


def _write_joints(path: Path, q: np.ndarray, header: list[str] | None = None) -> Path:
    names = header or [f"q{j + 1}_rad" for j in range(q.shape[1])]
    rows = [",".join(names)] + [",".join(repr(float(x)) for x in r) for r in q]
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")
    return path


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    """A good take and joints file, and where the dataset would go."""
    return {
        "take": _write_take(tmp_path / "take.csv"),
        "joints": _write_joints(tmp_path / "joints.csv", Q_HOLDS),
        "out": tmp_path / "out" / "dataset.csv",
    }


def _run(
    take: Path, joints: Path, out: Path, base: str = "base", probe: str = "probe"
) -> tuple[int, str]:
    """Run `kincal import motive` with --up-axis z; exit code and stderr."""
    out.parent.mkdir(exist_ok=True)
    args = ["import", "motive", str(take), "--robot", "aria", "--base", base, "--probe", probe]
    args += ["--joints", str(joints), "--out", str(out), "--up-axis", "z"]
    result = CliRunner().invoke(app, args)
    return result.exit_code, result.stderr


def _assert_nothing_written(out: Path) -> None:
    assert not out.exists()
    assert list(out.parent.iterdir()) == []  # no temporary file left either


def test_good_input_is_imported(files: dict[str, Path]) -> None:
    """The reference files of the other tests import: exit 0, three rows written (after the
    robot line and the header)."""
    code, err = _run(files["take"], files["joints"], files["out"])
    assert code == 0, err
    assert len(files["out"].read_text(encoding="utf-8").splitlines()) == 2 + N_HOLDS


def test_the_csv_starts_with_the_robot_line(files: dict[str, Path]) -> None:
    """The dataset CSV's first line names the robot, its model sha256 (robot_record's, of the
    model as used) and the --robot value; it reads back with the same rows."""
    from kincal.cli._common import robot_record
    from kincal.dataset import read_csv
    from kincal.robots import aria

    code, err = _run(files["take"], files["joints"], files["out"])
    assert code == 0, err
    rec = robot_record("aria", aria())
    first = files["out"].read_text(encoding="utf-8").splitlines()[0]
    assert first == f"# robot: ARIA; model sha256 {rec['sha256']}; source: aria"
    assert len(rec["sha256"]) == 64
    ds = read_csv(files["out"], aria())
    assert len(ds) == N_HOLDS and ds.lines == (3, 4, 5)


@pytest.mark.parametrize("which", ["base", "probe"])
def test_unknown_rigid_body_lists_available_names(files: dict[str, Path], which: str) -> None:
    """An unknown --base or --probe name exits 2 naming the take, the name asked for and the
    rigid bodies the take has."""
    names = {"base": "base", "probe": "probe", which: "device02"}
    code, err = _run(files["take"], files["joints"], files["out"], **names)
    assert code == 2
    assert str(files["take"]) in err and "'device02'" in err
    assert "available: ['base', 'probe', 'wand']" in err
    _assert_nothing_written(files["out"])


@pytest.mark.parametrize("rows", [N_HOLDS - 1, N_HOLDS + 1])
def test_joints_file_with_wrong_number_of_rows(
    files: dict[str, Path], tmp_path: Path, rows: int
) -> None:
    """An untimed joints file whose row count differs from the number of static probe poses
    exits 2 naming the joints file, both counts and the plateau times."""
    q = np.resize(Q_HOLDS, (rows, 6))
    joints = _write_joints(tmp_path / "joints_bad.csv", q)
    code, err = _run(files["take"], joints, files["out"])
    assert code == 2
    assert str(joints) in err
    assert f"{rows} joint rows but {N_HOLDS} static probe poses" in err
    assert err.count(" s,") == N_HOLDS - 1  # "a-b s, c-d s, e-f s"
    _assert_nothing_written(files["out"])


def test_joints_file_with_wrong_number_of_joints(files: dict[str, Path], tmp_path: Path) -> None:
    """Five joint columns for the six-joint ARIA exits 2 naming the joints file and both
    counts."""
    joints = _write_joints(tmp_path / "joints5.csv", Q_HOLDS[:, :5])
    code, err = _run(files["take"], joints, files["out"])
    assert code == 2
    assert str(joints) in err and "5 joint columns" in err and "has 6" in err
    _assert_nothing_written(files["out"])


def test_joints_file_with_bad_header_shows_expected_columns(
    files: dict[str, Path], tmp_path: Path
) -> None:
    """A joints header with an unknown column exits 2 naming the file, the line, the column,
    and the expected header ``[id,] [t_s,] q1_rad .. qn_rad`` verbatim (not eaten as rich
    markup)."""
    joints = _write_joints(tmp_path / "joints_hdr.csv", Q_HOLDS, ["q1_rad", "q2", *"3456"])
    code, err = _run(files["take"], joints, files["out"])
    assert code == 2
    _assert_nothing_written(files["out"])
    assert str(joints) in err and "line 1" in err and "'q2'" in err
    assert "expected columns [id,] [t_s,] q1_rad .. qn_rad" in err


def _truncate_after(take: Path, n_lines: int, tmp_path: Path) -> Path:
    lines = take.read_text(encoding="utf-8").splitlines()
    bad = tmp_path / "truncated.csv"
    bad.write_text("\r\n".join(lines[:n_lines]) + "\r\n", encoding="utf-8")
    return bad


@pytest.mark.parametrize(
    ("n_lines", "problem"),
    [
        (4, "no axis row 'Frame,Time (Seconds),X,Y,Z,...' found"),  # cut after the Name row
        (5, "no axis row 'Frame,Time (Seconds),X,Y,Z,...' found"),  # after the ID row
        (7, "no data rows after the header"),  # after the axis row
    ],
)
def test_truncated_motive_header(
    files: dict[str, Path], tmp_path: Path, n_lines: int, problem: str
) -> None:
    """A Motive file cut inside or right after its header exits 2 naming the file, the line
    and what is missing."""
    bad = _truncate_after(files["take"], n_lines, tmp_path)
    code, err = _run(bad, files["joints"], files["out"])
    assert code == 2
    assert f"{bad}, line {n_lines}" in err and problem in err
    _assert_nothing_written(files["out"])


def test_truncated_metadata_line(files: dict[str, Path], tmp_path: Path) -> None:
    """A first line cut before 'Rotation Type' exits 2 naming the file, line 1 and the key."""
    first = files["take"].read_text(encoding="utf-8").splitlines()[0]
    bad = tmp_path / "cut.csv"
    bad.write_text(first.split(",Rotation Type")[0] + "\r\n", encoding="utf-8")
    code, err = _run(bad, files["joints"], files["out"])
    assert code == 2
    assert f"{bad}, line 1" in err and "header has no 'Rotation Type'" in err
    _assert_nothing_written(files["out"])


def test_not_a_motive_file(files: dict[str, Path]) -> None:
    """The joints file given as the take exits 2 naming it and the expected first line."""
    code, err = _run(files["joints"], files["joints"], files["out"])
    assert code == 2
    assert f"{files['joints']}, line 1" in err and "Format Version" in err
    _assert_nothing_written(files["out"])


@pytest.mark.parametrize("missing", ["take", "joints"])
def test_non_existent_file(files: dict[str, Path], tmp_path: Path, missing: str) -> None:
    """A take or joints file that does not exist exits 2 naming it."""
    absent = tmp_path / f"no_such_{missing}.csv"
    paths = {"take": files["take"], "joints": files["joints"], missing: absent}
    code, err = _run(paths["take"], paths["joints"], files["out"])
    assert code == 2
    assert str(absent) in err and "cannot read" in err and "No such file" in err
    _assert_nothing_written(files["out"])


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (
            ["--tool-xyz-mm", "1", "nan", "2"],
            "--tool-xyz-mm: every value must be finite, got 1 nan 2",
        ),
        (["--tool-rpy-deg", "0", "0", "inf"], "--tool-rpy-deg: every value must be finite"),
        (["--time-offset-s", "nan"], "--time-offset-s: expected a finite value [s], got nan"),
    ],
)
def test_non_finite_options_are_refused_in_their_units(
    files: dict[str, Path], extra: list[str], message: str
) -> None:
    """A non-finite probe offset or clock offset is exit 2 naming the option, in its unit,
    before anything is read or written."""
    files["out"].parent.mkdir(exist_ok=True)
    args = ["import", "motive", str(files["take"]), "--robot", "aria", "--base", "base",
            "--probe", "probe", "--joints", str(files["joints"]), "--out", str(files["out"]),
            *extra]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2
    assert message in result.stderr
    _assert_nothing_written(files["out"])


def test_bag_tolerance_is_checked_in_milliseconds(tmp_path: Path) -> None:
    """``--tolerance-ms 0`` is exit 2 in the option's unit (the library checks seconds)."""
    bag = tmp_path / "take.bag"
    bag.write_bytes(b"")
    out = tmp_path / "out.csv"
    result = CliRunner().invoke(app, ["import", "bag", str(bag), "--robot", "aria", "--pose", "/p",
                                      "--tolerance-ms", "0", "--out", str(out)])  # fmt: skip
    assert result.exit_code == 2
    assert "--tolerance-ms: expected a finite value > 0 [ms], got 0" in result.stderr
    assert not out.exists()
