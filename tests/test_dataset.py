"""Dataset and its CSV format: round trips (rad/m, deg/mm, quaternion, position only) and one
test per bad input, each checking that the message names the line and column (README,
"Dataset CSV"; paper sec. 4.1.2, "the measurements are stored in a computer memory in a CSV
format")."""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from conftest import perturbed_aria
from kincal.dataset import (
    Dataset,
    DatasetWarning,
    csv_comments,
    dataset_to_csv_text,
    read_csv,
    robot_comment,
    write_csv,
)
from kincal.errors import InputError, KincalError
from kincal.fixture import aria_table2, reach
from kincal.model import Robot
from kincal.robots import aria
from kincal.spatial import exp_so3, pose_error


# -- helpers ---------------------------------------------------------------------------------
def table2_dataset(seed: int) -> tuple[Robot, Dataset]:
    """A virtual ARIA (seeded) at the 10 fixture poses of paper Table 2, noise-free."""
    rng = np.random.default_rng(seed)
    true = perturbed_aria(rng)
    ik = reach(true, aria_table2())
    assert ik.all_success
    return true, Dataset.simulate(true, ik.q, ids=[f"slot{k + 1}" for k in range(10)])


def write(tmp_path: Path, text: str, name: str = "data.csv") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def table(text: str) -> list[list[str]]:
    return list(csv.reader(io.StringIO(text)))


def untable(rows: list[list[str]]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()


def set_cell(text: str, line: int, column: str, value: str) -> str:
    """``text`` with the cell at 1-based ``line`` (header = line 1) and ``column`` replaced."""
    rows = table(text)
    rows[line - 1][rows[0].index(column)] = value
    return untable(rows)


def drop_column(text: str, column: str) -> str:
    rows = table(text)
    c = rows[0].index(column)
    return untable([r[:c] + r[c + 1 :] for r in rows])


def add_column(text: str, header: str, value: str) -> str:
    rows = table(text)
    return untable([rows[0] + [header]] + [[*r, value] for r in rows[1:]])


def rename_column(text: str, old: str, new: str) -> str:
    rows = table(text)
    rows[0][rows[0].index(old)] = new
    return untable(rows)


def read_error(path: Path, robot: Robot | None = None) -> InputError:
    with pytest.raises(InputError) as info:
        read_csv(path, aria() if robot is None else robot)
    err = info.value
    assert isinstance(err, ValueError) and isinstance(err, KincalError)
    assert str(path) in str(err), "the message names the file"
    return err


def assert_same_poses(a: Dataset, b: Dataset, tol: float) -> None:
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=tol)
    np.testing.assert_allclose(a.T[:, :3, 3], b.T[:, :3, 3], rtol=0, atol=tol)
    assert np.max(np.abs(pose_error(a.T, b.T)[:, 3:])) < tol


# -- round trips -----------------------------------------------------------------------------
def test_csv_round_trip_rad_m_is_bitwise(tmp_path: Path) -> None:
    """write_csv (rad, m, roll/pitch/yaw) then read_csv gives the joint values bitwise and the
    poses to 1e-15; ids, CSV lines (header = line 1), source and the file's sha256 are kept."""
    robot, ds = table2_dataset(1)
    p = tmp_path / "rt.csv"
    write_csv(p, ds, robot)
    back = read_csv(p, aria())
    np.testing.assert_array_equal(back.q, ds.q)
    np.testing.assert_array_equal(back.T[:, :3, 3], ds.T[:, :3, 3])
    assert np.max(np.abs(pose_error(back.T, ds.T))) < 1e-15
    assert back.has_orientation
    assert back.ids == ds.ids
    assert back.lines == tuple(range(2, 12))
    assert back.source == str(p)
    assert back.sha256 == hashlib.sha256(p.read_bytes()).hexdigest()
    assert back.row_label(3) == "line 5, id 'slot4'"


def test_csv_round_trip_deg_mm(tmp_path: Path) -> None:
    """The deg/mm CSV has q*_deg, x_mm.., roll_deg.. columns and reads back to the same
    SI dataset (1e-12 rad / m)."""
    robot, ds = table2_dataset(2)
    text = dataset_to_csv_text(ds, robot, degrees=True, mm=True)
    header = table(text)[0]
    assert header[1:7] == [f"q{j}_deg" for j in range(1, 7)]
    assert header[7:13] == ["x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg", "yaw_deg"]
    back = read_csv(write(tmp_path, text), aria())
    assert_same_poses(back, ds, 1e-12)
    # the values in the file really are degrees and millimetres
    row = [float(v) for v in table(text)[1][1:]]
    np.testing.assert_allclose(row[:6], np.rad2deg(ds.q[0]), rtol=1e-15)
    np.testing.assert_allclose(row[6:9], ds.T[0, :3, 3] * 1e3, rtol=1e-15)


def test_csv_round_trip_quaternion(tmp_path: Path) -> None:
    """Orientation as a unit quaternion qw, qx, qy, qz reads back to the same rotations (1e-15)
    and the quaternion columns hold unit quaternions."""
    robot, ds = table2_dataset(3)
    text = dataset_to_csv_text(ds, robot, orientation="quat")
    header = table(text)[0]
    assert header[-4:] == ["qw", "qx", "qy", "qz"]
    quat = np.array([[float(v) for v in r[-4:]] for r in table(text)[1:]])
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-15)
    back = read_csv(write(tmp_path, text), aria())
    assert_same_poses(back, ds, 1e-15)


def test_csv_mixed_units_per_column(tmp_path: Path) -> None:
    """Each column carries its own unit: q1_deg beside q2_rad, x_mm beside y_m all read right."""
    robot, ds = table2_dataset(4)
    text = dataset_to_csv_text(ds, robot)
    rows = table(text)
    h = rows[0]
    for r in rows[1:]:
        r[h.index("q1_rad")] = repr(math.degrees(float(r[h.index("q1_rad")])))
        r[h.index("x_m")] = repr(float(r[h.index("x_m")]) * 1e3)
    text = rename_column(rename_column(untable(rows), "q1_rad", "q1_deg"), "x_m", "x_mm")
    back = read_csv(write(tmp_path, text), aria())
    assert_same_poses(back, ds, 1e-12)


def test_position_only_data(tmp_path: Path) -> None:
    """A CSV without orientation columns is position-only data: has_orientation is False, the
    positions are kept, the rotations are identity, and it writes back without orientation."""
    robot, ds = table2_dataset(5)
    pos_only = Dataset(q=ds.q, T=ds.T, has_orientation=False, ids=ds.ids)
    text = dataset_to_csv_text(pos_only, robot)
    assert table(text)[0] == ["id"] + [f"q{j}_rad" for j in range(1, 7)] + ["x_m", "y_m", "z_m"]
    back = read_csv(write(tmp_path, text), aria())
    assert not back.has_orientation
    np.testing.assert_array_equal(back.q, ds.q)
    np.testing.assert_array_equal(back.T[:, :3, 3], ds.T[:, :3, 3])
    np.testing.assert_array_equal(back.T[:, :3, :3], np.broadcast_to(np.eye(3), (10, 3, 3)))


def test_dataset_is_immutable_and_subset_keeps_provenance(tmp_path: Path) -> None:
    """Dataset arrays are read-only; subset() keeps ids, CSV lines, source and sha256."""
    robot, ds = table2_dataset(6)
    p = tmp_path / "d.csv"
    write_csv(p, ds, robot)
    back = read_csv(p, aria())
    with pytest.raises(ValueError):
        back.q[0, 0] = 1.0
    sub = back.subset([7, 2])
    assert sub.lines == (9, 4) and sub.ids == ("slot8", "slot3")
    assert sub.source == back.source and sub.sha256 == back.sha256
    np.testing.assert_array_equal(sub.q, back.q[[7, 2]])


def test_simulate_is_exact_forward_kinematics() -> None:
    """Dataset.simulate measures the robot's own forward kinematics: zero pose error."""
    robot, ds = table2_dataset(7)
    from kincal.kinematics import forward_kinematics

    np.testing.assert_array_equal(ds.T, forward_kinematics(robot, ds.q))


# -- bad input: one test per case ------------------------------------------------------------
@pytest.fixture
def good_text() -> str:
    robot, ds = table2_dataset(11)
    return dataset_to_csv_text(ds, robot)


def test_empty_cell(tmp_path: Path, good_text: str) -> None:
    """An empty cell is named by line and column."""
    err = read_error(write(tmp_path, set_cell(good_text, 3, "q2_rad", "")))
    assert err.problems == ["line 3, column 'q2_rad': empty cell"]


def test_non_numeric_cell(tmp_path: Path, good_text: str) -> None:
    """A cell that is not a number is named by line and column and quoted."""
    err = read_error(write(tmp_path, set_cell(good_text, 4, "x_m", "0,5x")))
    assert err.problems == ["line 4, column 'x_m': not a number: '0,5x'"]


@pytest.mark.parametrize("value", ["nan", "NaN", "inf", "-inf", "Infinity"])
def test_non_finite_cell(tmp_path: Path, good_text: str, value: str) -> None:
    """NaN and inf cells are rejected by line and column (they would poison the solver)."""
    err = read_error(write(tmp_path, set_cell(good_text, 5, "yaw_rad", value)))
    assert err.problems == [f"line 5, column 'yaw_rad': not finite: {value!r}"]


def test_missing_joint_column(tmp_path: Path, good_text: str) -> None:
    """A missing joint column is named (q3), with the model and its joint count."""
    err = read_error(write(tmp_path, drop_column(good_text, "q3_rad")))
    msg = str(err)
    assert "bad header" in msg and "line 1" in msg
    assert "q3" in msg and "6 joints" in msg and "'ARIA'" in msg


def test_missing_position_column(tmp_path: Path, good_text: str) -> None:
    """A missing position column is named with its accepted spellings."""
    err = read_error(write(tmp_path, drop_column(good_text, "y_m")))
    assert err.problems == ["line 1: missing position column y_m (or y_mm)"]


def test_missing_orientation_column(tmp_path: Path, good_text: str) -> None:
    """Two of three RPY angles is an error naming the missing one, not position-only data."""
    err = read_error(write(tmp_path, drop_column(good_text, "pitch_rad")))
    assert "pitch_rad" in str(err) and "missing orientation" in str(err)


def test_missing_quaternion_column(tmp_path: Path) -> None:
    """Three of four quaternion components is an error naming the missing one."""
    robot, ds = table2_dataset(12)
    text = drop_column(dataset_to_csv_text(ds, robot, orientation="quat"), "qz")
    err = read_error(write(tmp_path, text))
    assert "quaternion" in str(err) and "qz" in str(err)


def test_rpy_and_quaternion_together(tmp_path: Path, good_text: str) -> None:
    """Both orientation forms at once is ambiguous and rejected."""
    text = good_text
    for c in ("qw", "qx", "qy", "qz"):
        text = add_column(text, c, "0.5")
    err = read_error(write(tmp_path, text))
    assert "either roll/pitch/yaw or qw/qx/qy/qz" in str(err)


def test_duplicated_column(tmp_path: Path, good_text: str) -> None:
    """A column given twice is named with its count."""
    rows = table(good_text)
    c = rows[0].index("z_m")
    text = untable([[*r, r[c]] for r in rows])
    err = read_error(write(tmp_path, text))
    assert "line 1: column 'z_m' appears 2 times" in err.problems


def test_same_joint_in_two_units(tmp_path: Path, good_text: str) -> None:
    """q2_rad and q2_deg together: the joint is given twice."""
    err = read_error(write(tmp_path, add_column(good_text, "q2_deg", "10")))
    assert any("joint 2 is given twice" in p for p in err.problems)


def test_column_without_unit(tmp_path: Path, good_text: str) -> None:
    """'q1' without a unit suffix is rejected with the spellings that would be accepted."""
    err = read_error(write(tmp_path, rename_column(good_text, "q1_rad", "q1")))
    assert any("'q1' has no unit" in p and "q1_rad, q1_deg" in p for p in err.problems)


def test_position_column_without_unit(tmp_path: Path, good_text: str) -> None:
    """'x' without a unit is rejected too (metres or millimetres must be said)."""
    err = read_error(write(tmp_path, rename_column(good_text, "x_m", "x")))
    assert any("'x' has no unit" in p for p in err.problems)


@pytest.mark.parametrize(("old", "new"), [("q1_rad", "q1_mm"), ("x_m", "x_deg"),
                                          ("roll_rad", "roll_m"), ("q2_rad", "q2_grad")])  # fmt: skip
def test_wrong_unit_for_the_quantity(tmp_path: Path, good_text: str, old: str, new: str) -> None:
    """A unit that does not fit the quantity (a revolute joint in mm, a position in degrees)
    is named."""
    err = read_error(write(tmp_path, rename_column(good_text, old, new)))
    assert any(repr(new) in p for p in err.problems)


def test_fewer_joints_than_the_model(tmp_path: Path, good_text: str) -> None:
    """A 5-joint CSV for the 6-joint ARIA: the model's joint count and the missing q6."""
    err = read_error(write(tmp_path, drop_column(good_text, "q6_rad")))
    assert "has 6 joints" in str(err) and "q6" in str(err)


def test_more_joints_than_the_model(tmp_path: Path, good_text: str) -> None:
    """A 7-joint CSV for ARIA: q7 is named as beyond the model."""
    err = read_error(write(tmp_path, add_column(good_text, "q7_rad", "0.1")))
    assert "has 6 joints" in str(err) and "beyond the model: q7_rad" in str(err)


def test_quaternion_norm_off(tmp_path: Path) -> None:
    """A quaternion whose norm is off by more than 1e-3 is named by line; 5e-4 is accepted
    (and normalised)."""
    robot, ds = table2_dataset(13)
    text = dataset_to_csv_text(ds, robot, orientation="quat")
    rows = table(text)
    h = rows[0]
    qcols = [h.index(c) for c in ("qw", "qx", "qy", "qz")]
    bad, ok = rows[4], rows[6]  # lines 5 and 7
    for c in qcols:
        bad[c] = repr(float(bad[c]) * 1.002)
        ok[c] = repr(float(ok[c]) * 1.0005)
    err = read_error(write(tmp_path, untable(rows)))
    assert len(err.problems) == 1
    (p,) = err.problems
    assert p.startswith("line 5, columns qw..qz: quaternion norm 1.002")
    # within tolerance: accepted, the rotation is orthonormal
    for c in qcols:
        bad[c] = repr(float(bad[c]) / 1.002)
    back = read_csv(write(tmp_path, untable(rows)), aria())
    R = back.T[:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-12)  # fmt: skip
    assert np.max(np.abs(pose_error(back.T, ds.T)[:, 3:])) < 1e-12


def test_zero_quaternion(tmp_path: Path) -> None:
    """An all-zero quaternion is reported (norm 0), not turned into NaN."""
    robot, ds = table2_dataset(14)
    text = dataset_to_csv_text(ds, robot, orientation="quat")
    for c in ("qw", "qx", "qy", "qz"):
        text = set_cell(text, 3, c, "0")
    err = read_error(write(tmp_path, text))
    assert err.problems == ["line 3, columns qw..qz: quaternion norm 0 is not 1 (tolerance 1e-3)"]


def test_joint_values_outside_limits_hint_degrees(tmp_path: Path) -> None:
    """Degrees written under *_rad headers leave the joint limits (paper eq. 2): each bad cell
    is named with the limits and the hint "degrees given as radians?"."""
    robot, ds = table2_dataset(15)
    text = dataset_to_csv_text(ds, robot, degrees=True).replace("_deg", "_rad")
    err = read_error(write(tmp_path, text))
    q1 = [p for p in err.problems if "column 'q1_rad'" in p]
    assert q1, err.problems
    assert "outside the joint limits [-6.28319, 6.28319]" in q1[0]
    assert "degrees given as radians? name the column q1_deg" in q1[0]
    assert all(p.startswith("line ") for p in err.problems)


def test_joint_value_just_outside_limits_no_hint(tmp_path: Path, good_text: str) -> None:
    """One q2 just beyond its upper limit 3.615 rad (eq. 2) is named; no unit hint then."""
    err = read_error(write(tmp_path, set_cell(good_text, 6, "q2_rad", "3.7")))
    assert err.problems == [
        "line 6, column 'q2_rad': 3.7 rad is outside the joint limits [-0.97, 3.615]"
    ]


def test_positions_far_beyond_reach_hint_mm(tmp_path: Path) -> None:
    """Millimetres written under *_m headers put the tool hundreds of metres away: each row is
    named with the reach and the hint "mm given as m?"."""
    robot, ds = table2_dataset(16)
    text = dataset_to_csv_text(ds, robot, mm=True).replace("_mm", "_m")
    err = read_error(write(tmp_path, text))
    assert len(err.problems) == 10
    for line, p in zip(range(2, 12), err.problems, strict=True):
        assert p.startswith(f"line {line}, columns x/y/z:")
        assert "beyond the arm's reach" in p and "mm given as m?" in p


def test_single_position_beyond_reach_is_named(tmp_path: Path, good_text: str) -> None:
    """A single position 5 m away (a typo among good rows) is named by line as beyond reach."""
    err = read_error(write(tmp_path, set_cell(good_text, 2, "x_m", "5.0")))
    assert len(err.problems) == 1
    assert err.problems[0].startswith("line 2, columns x/y/z: position 5.01")
    assert "beyond the arm's reach" in err.problems[0]


def test_single_typo_beyond_reach_gets_no_mm_hint(tmp_path: Path, good_text: str) -> None:
    """One row 5 m away among nine good rows in metres is a typo, not a unit slip: no
    "mm given as m?" hint (that hint should need the rows to be plausible in mm)."""
    err = read_error(write(tmp_path, set_cell(good_text, 2, "x_m", "5.0")))
    assert "mm given as m" not in str(err)


def test_reach_is_not_checked_when_the_base_is_identified(tmp_path: Path) -> None:
    """With base_* identified the data may be in a camera frame metres away: no reach error."""
    robot, ds = table2_dataset(17)
    far = robot.with_base([2.0, -1.0, 0.5, 0.3, 0.2, 0.1])
    far_ds = Dataset.simulate(far, ds.q)
    model = aria()
    model = model.with_identify([*model.identified_names, "base_x", "base_y", "base_z"])
    back = read_csv(write(tmp_path, dataset_to_csv_text(far_ds, far)), model)
    assert len(back) == 10


def test_unknown_extra_column_warns(tmp_path: Path, good_text: str) -> None:
    """An unknown column is ignored with a DatasetWarning naming it; the data still read."""
    p = write(tmp_path, add_column(good_text, "temperature_c", "21.5"))
    with pytest.warns(DatasetWarning, match="'temperature_c'"):
        back = read_csv(p, aria())
    assert len(back) == 10


def test_unknown_column_warning_points_at_the_caller(tmp_path: Path, good_text: str) -> None:
    """The DatasetWarning is attributed to the caller of read_csv (stacklevel), not kincal."""
    p = write(tmp_path, add_column(good_text, "operator", "ab"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        read_csv(p, aria())
    (w,) = [w for w in caught if issubclass(w.category, DatasetWarning)]
    assert w.filename == __file__


@pytest.mark.parametrize("sep", [";", "\t"])
def test_a_file_separated_by_another_character_says_so(
    tmp_path: Path, good_text: str, sep: str
) -> None:
    """A file separated by ';' (European Excel, often with decimal commas) or tabs reads as a
    one-column header: the one problem reported is the separator, not a list of missing
    columns."""
    text = good_text.replace(",", sep)
    err = read_error(write(tmp_path, text))
    assert len(err.problems) == 1
    assert err.problems[0].startswith("line 1: the header is one column, 'id")
    assert err.problems[0].endswith(
        f"the file is separated by {sep!r}; kincal reads comma-separated values, with decimal "
        "points"
    )


def test_an_orientation_beyond_a_full_turn_is_named_with_the_degrees_hint(
    tmp_path: Path, good_text: str
) -> None:
    """A roll, pitch or yaw of more than a full turn (here degrees written into ``_rad``
    columns) is a bad cell, named by line and column with the hint; in a ``_deg`` column the
    limit is 360 and there is no hint; a full turn itself is read."""
    text = set_cell(set_cell(good_text, 3, "roll_rad", "-150.0"), 5, "yaw_rad", "7")
    err = read_error(write(tmp_path, text))
    assert err.problems == [
        "line 3, column 'roll_rad': -150 rad is more than a full turn (degrees given as "
        "radians? name the column roll_deg)",
        "line 5, column 'yaw_rad': 7 rad is more than a full turn (degrees given as radians? "
        "name the column yaw_deg)",
    ]
    assert (
        len(read_csv(write(tmp_path, set_cell(good_text, 3, "yaw_rad", repr(2 * math.pi))), aria()))
        == 10
    )
    deg = rename_column(rename_column(rename_column(good_text, "roll_rad", "roll_deg"),
                                      "pitch_rad", "pitch_deg"), "yaw_rad", "yaw_deg")  # fmt: skip
    err = read_error(write(tmp_path, set_cell(deg, 4, "pitch_deg", "400")))
    assert err.problems == ["line 4, column 'pitch_deg': 400 deg is more than a full turn"]


def test_shared_rows_finds_copied_rows_not_revisits(tmp_path: Path, good_text: str) -> None:
    """shared_rows pairs the rows of one dataset that are rows of another: the same rows
    re-saved in mm and degrees are found, each with its partner; a revisit of the same joint
    values with a measurement of its own (1 um apart) is not; marker rows with occlusions
    pair when the same cells are empty."""
    from kincal.dataset import shared_rows

    a = read_csv(write(tmp_path, good_text, "a.csv"), aria())
    b = Dataset(q=a.q[::-1], T=a.T[::-1])
    write_csv(tmp_path / "b.csv", b, aria(), degrees=True, mm=True)
    back = read_csv(tmp_path / "b.csv", aria())
    n = len(a)
    assert shared_rows(a, back) == [(r, n - 1 - r) for r in range(n)]
    T = a.T.copy()
    T[:, 0, 3] += 1e-6
    assert shared_rows(a, Dataset(q=a.q, T=T)) == []
    rng = np.random.default_rng(4)
    M = rng.uniform(-0.5, 0.5, (n, 3, 3))
    M[2, 1] = np.nan
    m = Dataset.from_markers(a.q, M)
    assert shared_rows(m, Dataset.from_markers(a.q[[2, 5]], M[[2, 5]])) == [(0, 2), (1, 5)]
    M2 = M.copy()
    M2[5, 2] = np.nan
    assert shared_rows(m, Dataset.from_markers(a.q, M2)) == [(r, r) for r in range(n) if r != 5]


def test_a_row_written_twice_warns_naming_both_lines(tmp_path: Path, good_text: str) -> None:
    """A data row equal to an earlier one in every value (a copy) is read with a
    DatasetWarning naming both lines: it would count one measurement twice and make the
    standard errors too small (rows equal to 1e-9, the test of shared_rows). A repeated
    visit of a pose, whose reading differs by its noise (1 urad here), is not one."""
    lines = good_text.splitlines()
    copied = "\n".join([*lines, lines[3], lines[5]]) + "\n"  # data lines 4 and 6, again
    with pytest.warns(
        DatasetWarning, match=r"2 row\(s\) repeat .*line 12 = line 4, line 13 = line 6"
    ):
        back = read_csv(write(tmp_path, copied), aria())
    assert len(back) == 12
    cells = lines[3].split(",")
    cells[-1] = repr(float(cells[-1]) + 1e-6)  # the same pose, its own reading (1 urad)
    revisit = "\n".join([*lines, ",".join(cells)]) + "\n"
    with warnings.catch_warnings():
        warnings.simplefilter("error", DatasetWarning)
        assert len(read_csv(write(tmp_path, revisit), aria())) == 11


def test_several_bad_cells_are_all_listed(tmp_path: Path, good_text: str) -> None:
    """Every bad cell is reported, each with its line and column, not only the first."""
    text = set_cell(good_text, 3, "q2_rad", "")
    text = set_cell(text, 5, "x_m", "abc")
    text = set_cell(text, 8, "yaw_rad", "inf")
    text = set_cell(text, 11, "q6_rad", "1.2.3")
    err = read_error(write(tmp_path, text))
    assert err.problems == [
        "line 3, column 'q2_rad': empty cell",
        "line 5, column 'x_m': not a number: 'abc'",
        "line 8, column 'yaw_rad': not finite: 'inf'",
        "line 11, column 'q6_rad': not a number: '1.2.3'",
    ]
    assert str(err).count("\n  line ") == 4
    assert "4 problem(s)" in str(err)


def test_several_header_problems_are_all_listed(tmp_path: Path, good_text: str) -> None:
    """Header problems are collected too: a unitless column and a missing one together."""
    text = drop_column(rename_column(good_text, "q4_rad", "q4"), "z_m")
    err = read_error(write(tmp_path, text))
    assert any("'q4' has no unit" in p for p in err.problems)
    assert any("missing position column z_m" in p for p in err.problems)


def test_many_bad_cells_message_is_truncated_but_problems_complete(
    tmp_path: Path, good_text: str
) -> None:
    """Beyond 50 problems the message says how many more, while ``problems`` keeps them all."""
    rows = table(good_text)
    h = rows[0]
    for r in rows[1:]:
        for c in range(1, len(h)):
            r[c] = "x"
    err = read_error(write(tmp_path, untable(rows)))
    assert len(err.problems) == 10 * 12
    assert "... and 70 more" in str(err)


def test_row_with_wrong_cell_count(tmp_path: Path, good_text: str) -> None:
    """A row with fewer cells than the header is named by line with both counts."""
    err = read_error(write(tmp_path, good_text + "99,1,2,3\n"))
    assert err.problems == ["line 12: 4 cells, the header has 13"]


def test_empty_file_and_header_only(tmp_path: Path, good_text: str) -> None:
    """An empty file and a header without data rows are input errors, not crashes."""
    assert "empty file" in str(read_error(write(tmp_path, "", "empty.csv")))
    header_only = good_text.splitlines()[0] + "\n"
    assert "no data rows" in str(read_error(write(tmp_path, header_only, "h.csv")))


def test_blank_lines_keep_line_numbers(tmp_path: Path, good_text: str) -> None:
    """Blank lines are skipped, and the lines named afterwards are still the file's lines."""
    lines = good_text.splitlines()
    text = "\n".join([*lines[:3], "", *lines[3:]]) + "\n"
    text = set_cell(text, 6, "x_m", "bad")
    err = read_error(write(tmp_path, text))
    assert err.problems == ["line 6, column 'x_m': not a number: 'bad'"]


def test_missing_file_and_not_utf8(tmp_path: Path) -> None:
    """A missing file and non-UTF-8 bytes are InputErrors naming the file."""
    missing = tmp_path / "nope.csv"
    assert "cannot read dataset" in str(read_error(missing))
    p = tmp_path / "latin1.csv"
    p.write_bytes("q1_rad\n\xe9\n".encode("latin-1"))
    assert "not UTF-8" in str(read_error(p))


def test_dataset_constructor_validates() -> None:
    """Dataset checks shapes and finiteness and names the argument."""
    with pytest.raises(ValueError, match="q: expected shape"):
        Dataset(q=np.zeros(6), T=np.zeros((1, 4, 4)))
    with pytest.raises(ValueError, match=r"T: expected shape \(2, 4, 4\)"):
        Dataset(q=np.zeros((2, 6)), T=np.zeros((3, 4, 4)))
    T = np.broadcast_to(np.eye(4), (2, 4, 4)).copy()
    q = np.zeros((2, 6))
    q[1, 2] = np.nan
    with pytest.raises(ValueError, match="finite"):
        Dataset(q=q, T=T)
    with pytest.raises(ValueError, match="ids: expected 2 entries"):
        Dataset(q=np.zeros((2, 6)), T=T, ids=("a",))


def test_noise_does_not_trip_validation(tmp_path: Path) -> None:
    """Realistic data (0.1 mm / 0.05 deg noise) at the fixture poses read without problems."""
    rng = np.random.default_rng(18)
    robot, ds = table2_dataset(18)
    T = ds.T.copy()
    T[:, :3, 3] += rng.normal(0, 1e-4, (10, 3))
    T[:, :3, :3] = exp_so3(rng.normal(0, np.deg2rad(0.05), (10, 3))) @ T[:, :3, :3]
    noisy = Dataset(q=ds.q, T=T)
    for kw in ({}, {"degrees": True, "mm": True}, {"orientation": "quat"}):
        back = read_csv(write(tmp_path, dataset_to_csv_text(noisy, robot, **kw)), aria())
        assert_same_poses(back, noisy, 1e-12)


# -- issue 14: line endings, long cells, stray characters: read, or refused with line and column
def write_bytes(tmp_path: Path, data: bytes, name: str = "data.csv") -> Path:
    """Write raw bytes (exact line endings) to ``tmp_path / name``."""
    p = tmp_path / name
    p.write_bytes(data)
    return p


@pytest.mark.parametrize("ending", ["\n", "\r\n", "\r"])
def test_every_line_ending_reads_the_same(tmp_path: Path, good_text: str, ending: str) -> None:
    """LF, CRLF and CR-only (classic Mac) files give the same dataset and line numbers.

    Audit case of issue 14: CR-only line endings raised ``_csv.Error`` (exit 1, traceback).
    """
    robot = aria()
    ref = read_csv(write(tmp_path, good_text, "lf.csv"), robot)
    ds = read_csv(write_bytes(tmp_path, good_text.replace("\n", ending).encode()), robot)
    np.testing.assert_array_equal(ds.q, ref.q)
    np.testing.assert_array_equal(ds.T, ref.T)
    assert ds.lines == ref.lines == tuple(range(2, 12))
    assert ds.ids == ref.ids


def test_stray_cr_inside_a_line_is_refused_with_line_and_column(
    tmp_path: Path, good_text: str
) -> None:
    """A CR inside an LF line is refused naming the line and the column it falls in.

    Audit case of issue 14: a stray CR raised ``_csv.Error``.
    """
    text = set_cell(good_text, 4, "x_m", "0.25\r1")
    err = read_error(write_bytes(tmp_path, text.encode()))
    assert err.problems == [
        "line 4, column 'x_m': a carriage return (CR) inside the line; save the file with LF "
        "or CRLF line endings"
    ]


def test_200000_character_cell_is_reported_not_a_traceback(tmp_path: Path, good_text: str) -> None:
    """A 200,000-character numeric cell is named by line and column, its text cut short.

    Audit case of issue 14: the csv module's field size limit raised ``_csv.Error``.
    """
    err = read_error(write(tmp_path, set_cell(good_text, 5, "q3_rad", "1" + "x" * 199_999)))
    assert len(err.problems) == 1
    problem = err.problems[0]
    assert problem.startswith("line 5, column 'q3_rad': not a number: '1xxx")
    assert problem.endswith("(200000 characters)")
    assert len(str(err)) < 500


def test_200000_character_id_is_read(tmp_path: Path, good_text: str) -> None:
    """A 200,000-character id (quoted or not) is read as it is: cell length is not limited."""
    long_id = "p" * 200_000
    rows = table(good_text)
    rows[1][rows[0].index("id")] = long_id
    text = untable(rows)
    quoted = text.replace(long_id, f'"{long_id}"')
    for t in (text, quoted):
        ds = read_csv(write(tmp_path, t), aria())
        assert ds.ids is not None and ds.ids[0] == long_id


def test_quoted_cells_follow_rfc4180(tmp_path: Path, good_text: str) -> None:
    """Quoted cells (with commas and doubled quotes) read as the csv module reads them."""
    rows = table(good_text)
    rows[1][rows[0].index("id")] = 'slot "1", left'
    ds = read_csv(write(tmp_path, untable(rows)), aria())
    assert ds.ids is not None and ds.ids[0] == 'slot "1", left'


@pytest.mark.parametrize(
    ("cell", "why"),
    [('"0.1', "a quoted cell is not closed on its line"),
     ('"0.1"x', "text after the closing quote of a cell"),
     ('0."1', "a quote inside an unquoted cell")],
)  # fmt: skip
def test_malformed_quotes_are_refused_with_line_and_column(
    tmp_path: Path, good_text: str, cell: str, why: str
) -> None:
    """A broken quoted cell is refused naming its line and column."""
    lines = good_text.split("\n")
    header = lines[0].split(",")
    cells = lines[2].split(",")
    cells[header.index("y_m")] = cell
    lines[2] = ",".join(cells)
    err = read_error(write(tmp_path, "\n".join(lines)))
    assert err.problems == [f"line 3, column 'y_m': not valid CSV: {why}"]


def test_nul_byte_is_refused_with_line_and_column(tmp_path: Path, good_text: str) -> None:
    """A NUL character (a binary or corrupted file) is refused naming line and column."""
    text = set_cell(good_text, 6, "z_m", "0.1\x002")
    err = read_error(write(tmp_path, text))
    assert err.problems == ["line 6, column 'z_m': a NUL character (a binary file?)"]


def test_bom_empty_and_header_only_files(tmp_path: Path, good_text: str) -> None:
    """A UTF-8 BOM is skipped; an empty file and a header alone keep their messages."""
    ds = read_csv(write_bytes(tmp_path, b"\xef\xbb\xbf" + good_text.encode()), aria())
    assert len(ds) == 10
    for data in (b"", b"\r\n\r\n", b"\r"):
        assert "empty file" in str(read_error(write_bytes(tmp_path, data)))
    header = good_text.split("\n")[0]
    for ending in ("", "\n", "\r\n", "\r"):
        err = read_error(write_bytes(tmp_path, (header + ending).encode()))
        assert "no data rows after the header" in str(err)


# -- issue 10: data as real setups produce it ------------------------------------------------
def lift_arm() -> Robot:
    """A 6-joint arm with a prismatic first joint (a torso lift, limits [0, 0.35] m) and named
    joints, like the arms of issue 10 (TALOS-style names)."""
    nominal = aria()
    links = np.vstack([[0.0, 0.1, 0.0, 0.0, 0.0], nominal.links[:5]])
    limits = np.vstack([[0.0, 0.35], nominal.limits[:5]])
    names = ["torso_lift_joint"] + [f"arm_left_{k}_joint" for k in range(1, 6)]
    return Robot(links=links, joint_types=("prismatic",) + ("revolute",) * 5, limits=limits,
                 name="lift arm", joint_names=names)  # fmt: skip


def lift_dataset(seed: int, N: int = 8) -> tuple[Robot, Dataset]:
    """The lift arm at ``N`` seeded joint values inside its limits, noise-free."""
    rng = np.random.default_rng(seed)
    robot = lift_arm()
    lo, hi = robot.limits[:, 0], np.minimum(robot.limits[:, 1], 3.0)
    return robot, Dataset.simulate(robot, rng.uniform(lo, hi, (N, 6)))


def test_joint_columns_by_name_round_trip(tmp_path: Path) -> None:
    """joint_columns="names" writes the model's joint names with their units (``_m`` for the
    prismatic lift, ``_rad`` / ``_deg`` for the revolute joints) and reads back to the same
    dataset: bitwise in rad/m, to 1e-12 in deg/mm."""
    robot, ds = lift_dataset(21)
    text = dataset_to_csv_text(ds, robot, joint_columns="names")
    assert table(text)[0][1:7] == ["torso_lift_joint_m"] + [
        f"arm_left_{k}_joint_rad" for k in range(1, 6)
    ]
    back = read_csv(write(tmp_path, text), robot)
    np.testing.assert_array_equal(back.q, ds.q)
    np.testing.assert_array_equal(back.T[:, :3, 3], ds.T[:, :3, 3])
    text = dataset_to_csv_text(ds, robot, joint_columns="names", degrees=True, mm=True)
    assert table(text)[0][1:3] == ["torso_lift_joint_mm", "arm_left_1_joint_deg"]
    assert_same_poses(read_csv(write(tmp_path, text), robot), ds, 1e-12)


def test_default_joint_names_and_column_order(tmp_path: Path) -> None:
    """The default joint names (joint1 .. joint6 of a model without names) work as columns
    (``joint3_deg``), in any column order and with units mixed per column; the values equal the
    positional file's."""
    robot, ds = table2_dataset(22)
    plain = dataclasses.replace(aria(), joint_names=None)
    assert plain.joint_names == tuple(f"joint{j}" for j in range(1, 7))
    positional = read_csv(write(tmp_path, dataset_to_csv_text(ds, robot), "q.csv"), plain)
    rows = table(dataset_to_csv_text(ds, plain, joint_columns="names"))
    h = rows[0]
    for r in rows[1:]:
        r[h.index("joint3_rad")] = repr(math.degrees(float(r[h.index("joint3_rad")])))
    text = rename_column(untable(rows), "joint3_rad", "joint3_deg")
    rows = table(text)
    order = [0, *range(len(rows[0]) - 1, 0, -1)]  # id first, the rest reversed
    text = untable([[r[c] for c in order] for r in rows])
    assert table(text)[0][-1] == "joint1_rad"
    back = read_csv(write(tmp_path, text), plain)
    assert_same_poses(back, positional, 1e-12)


def test_mixed_joint_column_forms_is_an_error_naming_the_columns(tmp_path: Path) -> None:
    """q1..qn and joint-name columns in one file: one error naming the columns of each form."""
    robot, ds = lift_dataset(23)
    text = rename_column(dataset_to_csv_text(ds, robot), "q3_rad", "arm_left_2_joint_rad")
    err = read_error(write(tmp_path, text), robot)
    assert err.problems == [
        "line 1: joint columns are given both by position (q1_m, q2_rad, q4_rad, q5_rad, q6_rad) "
        "and by joint name (arm_left_2_joint_rad); use one form for every joint"
    ]


def test_joint_by_name_given_twice(tmp_path: Path) -> None:
    """The same joint by name in two units is given twice (every joint exactly once)."""
    robot, ds = lift_dataset(24)
    text = add_column(dataset_to_csv_text(ds, robot, joint_columns="names"),
                      "arm_left_1_joint_deg", "10")  # fmt: skip
    err = read_error(write(tmp_path, text), robot)
    assert err.problems == [
        "line 1: joint 2 is given twice ('arm_left_1_joint_rad', 'arm_left_1_joint_deg')"
    ]


def test_hints_use_the_joints_own_type(tmp_path: Path) -> None:
    """A missing, mis-united or unit-less prismatic column is hinted with ``_m`` / ``_mm``, a
    revolute one with ``_rad`` / ``_deg``, in both column forms (issue 10: the hint for a
    prismatic column said ``q1_rad``)."""
    robot, ds = lift_dataset(25)
    by_q = dataset_to_csv_text(ds, robot)
    by_name = dataset_to_csv_text(ds, robot, joint_columns="names")
    cases = [
        (drop_column(by_q, "q1_m"), ["line 1: the model 'lift arm' has 6 joints; missing joint "
                                     "column(s) q1_m"]),
        (drop_column(by_name, "torso_lift_joint_m"),
         ["line 1: the model 'lift arm' has 6 joints; missing joint column(s) torso_lift_joint_m"]),
        (drop_column(by_name, "arm_left_4_joint_rad"),
         ["line 1: the model 'lift arm' has 6 joints; missing joint column(s) "
          "arm_left_4_joint_rad"]),
        (rename_column(by_q, "q1_m", "q1_rad"),
         ["line 1: column 'q1_rad': joint 1 is prismatic, expected unit m or mm",
          "line 1: the model 'lift arm' has 6 joints; missing joint column(s) q1_m"]),
        (rename_column(by_name, "torso_lift_joint_m", "torso_lift_joint_rad"),
         ["line 1: column 'torso_lift_joint_rad': joint 1 'torso_lift_joint' is prismatic, "
          "expected unit m or mm",
          "line 1: the model 'lift arm' has 6 joints; missing joint column(s) torso_lift_joint_m"]),
        (rename_column(by_q, "q1_m", "q1"),
         ["line 1: column 'q1' has no unit; write one of q1_m, q1_mm (joint 1 is prismatic)",
          "line 1: the model 'lift arm' has 6 joints; missing joint column(s) q1_m"]),
        (rename_column(by_name, "torso_lift_joint_m", "torso_lift_joint"),
         ["line 1: column 'torso_lift_joint' has no unit; write one of torso_lift_joint_m, "
          "torso_lift_joint_mm (joint 1 'torso_lift_joint' is prismatic)",
          "line 1: the model 'lift arm' has 6 joints; missing joint column(s) torso_lift_joint_m"]),
        (rename_column(by_name, "arm_left_2_joint_rad", "arm_left_2_joint_grad"),
         ["line 1: column 'arm_left_2_joint_grad': unknown unit 'grad'; write one of "
          "arm_left_2_joint_rad, arm_left_2_joint_deg (joint 3 'arm_left_2_joint' is revolute)",
          "line 1: the model 'lift arm' has 6 joints; missing joint column(s) "
          "arm_left_2_joint_rad"]),
    ]  # fmt: skip
    for text, problems in cases:
        assert read_error(write(tmp_path, text), robot).problems == problems


def test_no_joint_columns_names_both_forms(tmp_path: Path) -> None:
    """A file without any joint column lists both spellings, each with the joint's own unit."""
    robot, ds = lift_dataset(26)
    text = dataset_to_csv_text(ds, robot)
    for j in range(1, 7):
        text = drop_column(text, f"q{j}_{'m' if j == 1 else 'rad'}")
    err = read_error(write(tmp_path, text), robot)
    (p,) = err.problems
    assert "no joint columns" in p
    assert "q1_m, q2_rad" in p and "torso_lift_joint_m, arm_left_1_joint_rad" in p


def test_degrees_hint_names_the_joint_name_column(tmp_path: Path) -> None:
    """Degrees under joint-name ``_rad`` columns: the hint names the ``_deg`` spelling of that
    column."""
    robot, ds = table2_dataset(27)
    text = dataset_to_csv_text(ds, robot, degrees=True, joint_columns="names")
    err = read_error(write(tmp_path, text.replace("_deg", "_rad")))
    j1 = [p for p in err.problems if "column 'arm_joint_1_rad'" in p]
    assert j1, err.problems
    assert "degrees given as radians? name the column arm_joint_1_deg" in j1[0]


def test_joint_name_columns_need_the_robot() -> None:
    """joint_columns="names" without a robot, or an unknown joint_columns, is an InputError
    naming the argument."""
    robot, ds = table2_dataset(28)
    with pytest.raises(InputError) as info:
        dataset_to_csv_text(ds, joint_columns="names")
    assert info.value.key == "joint_columns"
    with pytest.raises(InputError) as info:
        dataset_to_csv_text(ds, robot, joint_columns="joint")
    assert info.value.key == "joint_columns"


# reference body moving with the base
def moving_reference(rng: np.random.Generator, N: int) -> np.ndarray:
    """``N`` poses ``T_world_ref`` of a reference body on a base that wanders by up to 0.2 m
    and 10 deg (the TALOS waist body of issue 10 wanders by about 0.2 m)."""
    T = np.broadcast_to(np.eye(4), (N, 4, 4)).copy()
    T[:, :3, :3] = exp_so3(rng.uniform(-1, 1, (N, 3)) * np.deg2rad(10.0))
    T[:, :3, 3] = np.array([1.5, -0.8, 0.3]) + rng.uniform(-0.1, 0.1, (N, 3))
    return T


def test_reference_body_moving_world_frame_calibrates_like_base_frame(tmp_path: Path) -> None:
    """A virtual ARIA measured in a world frame in which its base (and the reference body on it)
    moves from row to row: with the ``ref_*`` columns the dataset read is the base-frame data
    (``T_ref^-1 @ T_meas``, 1e-12), and OLS identification from it gives the parameters of the
    base-frame data (1e-9) and recovers the virtual robot (noise-free, 1e-9)."""
    from conftest import random_joints
    from kincal.identification import identify

    rng = np.random.default_rng(29)
    true = perturbed_aria(rng)
    q = random_joints(true, rng, 30)
    in_base = Dataset.simulate(true, q)
    T_world_ref = moving_reference(rng, 30)
    in_world = Dataset(q=q, T=T_world_ref @ in_base.T)
    # the world-frame data alone are far from the base-frame data: the reference matters
    assert np.min(np.linalg.norm(in_world.T[:, :3, 3] - in_base.T[:, :3, 3], axis=1)) > 0.5
    text = dataset_to_csv_text(in_world, true, reference=T_world_ref)
    assert table(text)[0][-6:] == ["ref_x_m", "ref_y_m", "ref_z_m",
                                   "ref_roll_rad", "ref_pitch_rad", "ref_yaw_rad"]  # fmt: skip
    back = read_csv(write(tmp_path, text), aria())
    assert_same_poses(back, in_base, 1e-12)
    direct = identify(aria(), in_base, "ols")
    via_ref = identify(aria(), back, "ols")
    assert direct.success and via_ref.success
    np.testing.assert_allclose(via_ref.x, direct.x, rtol=0, atol=1e-9)
    mask = aria().identify_mask
    np.testing.assert_allclose(via_ref.robot.parameters[mask], true.parameters[mask], rtol=0,
                               atol=1e-9)  # fmt: skip


@pytest.mark.parametrize("kw", [{"degrees": True, "mm": True}, {"orientation": "quat"}])
def test_reference_columns_in_mm_deg_and_quaternion(tmp_path: Path, kw: dict[str, object]) -> None:
    """The reference body's pose in mm and degrees, or as a quaternion ref_qw..ref_qz, gives the
    same base-frame dataset (1e-12)."""
    rng = np.random.default_rng(30)
    robot, ds = table2_dataset(30)
    T_world_ref = moving_reference(rng, 10)
    text = dataset_to_csv_text(Dataset(q=ds.q, T=T_world_ref @ ds.T), robot,
                               reference=T_world_ref, **kw)  # type: ignore[arg-type]  # fmt: skip
    header = table(text)[0]
    if kw.get("orientation") == "quat":
        assert header[-4:] == ["ref_qw", "ref_qx", "ref_qy", "ref_qz"]
    else:
        assert header[-6:-3] == ["ref_x_mm", "ref_y_mm", "ref_z_mm"]
    assert_same_poses(read_csv(write(tmp_path, text), aria()), ds, 1e-12)


def test_reference_with_position_only_data(tmp_path: Path) -> None:
    """Position-only measurements with a reference body: the positions are
    ``R_ref^T (p - p_ref)`` and the rotations stay identity."""
    rng = np.random.default_rng(31)
    robot, ds = table2_dataset(31)
    T_world_ref = moving_reference(rng, 10)
    world = Dataset(q=ds.q, T=T_world_ref @ ds.T, has_orientation=False)
    text = dataset_to_csv_text(world, robot, reference=T_world_ref)
    assert "roll_rad" not in table(text)[0] and "ref_roll_rad" in table(text)[0]
    back = read_csv(write(tmp_path, text), aria())
    assert not back.has_orientation
    np.testing.assert_allclose(back.T[:, :3, 3], ds.T[:, :3, 3], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(back.T[:, :3, :3], np.broadcast_to(np.eye(3), (10, 3, 3)))


def test_incomplete_reference_columns_are_named(tmp_path: Path) -> None:
    """A reference body without one position column, without orientation, with both orientation
    forms, or with three of four quaternion components is a header error naming the columns."""
    rng = np.random.default_rng(32)
    robot, ds = table2_dataset(32)
    T_world_ref = moving_reference(rng, 10)
    world = Dataset(q=ds.q, T=T_world_ref @ ds.T)
    rpy = dataset_to_csv_text(world, robot, reference=T_world_ref)
    quat = dataset_to_csv_text(world, robot, reference=T_world_ref, orientation="quat")
    assert read_error(write(tmp_path, drop_column(rpy, "ref_y_m"))).problems == [
        "line 1: missing reference body position column ref_y_m (or ref_y_mm)"
    ]
    text = rpy
    for c in ("ref_roll_rad", "ref_pitch_rad", "ref_yaw_rad"):
        text = drop_column(text, c)
    assert read_error(write(tmp_path, text)).problems == [
        "line 1: the reference body needs its orientation: ref_roll_rad, ref_pitch_rad, "
        "ref_yaw_rad (or _deg) or ref_qw, ref_qx, ref_qy, ref_qz"
    ]
    assert read_error(write(tmp_path, drop_column(rpy, "ref_pitch_rad"))).problems == [
        "line 1: missing orientation column(s) ref_pitch_rad"
    ]
    assert read_error(write(tmp_path, drop_column(quat, "ref_qx"))).problems == [
        "line 1: missing quaternion column(s) ref_qx"
    ]
    both = rpy
    for c in ("ref_qw", "ref_qx", "ref_qy", "ref_qz"):
        both = add_column(both, c, "0.5")
    assert read_error(write(tmp_path, both)).problems == [
        "line 1: give either ref_roll/pitch/yaw or ref_qw/qx/qy/qz, not both"
    ]


def test_reference_quaternion_norm_is_checked(tmp_path: Path) -> None:
    """A reference quaternion whose norm is off by more than 1e-3 is named by line and columns."""
    rng = np.random.default_rng(33)
    robot, ds = table2_dataset(33)
    T_world_ref = moving_reference(rng, 10)
    text = dataset_to_csv_text(Dataset(q=ds.q, T=T_world_ref @ ds.T), robot,
                               reference=T_world_ref, orientation="quat")  # fmt: skip
    for c in ("ref_qw", "ref_qx", "ref_qy", "ref_qz"):
        text = set_cell(text, 4, c, "0")
    assert read_error(write(tmp_path, text)).problems == [
        "line 4, columns ref_qw..ref_qz: quaternion norm 0 is not 1 (tolerance 1e-3)"
    ]


# joint values slightly outside the limits
def test_prismatic_reading_just_beyond_its_limit_warns(tmp_path: Path) -> None:
    """A prismatic reading of 0.35018 m against a 0.35 m limit (issue 10) is read as given with
    a DatasetWarning naming the column, the line and the margin (0.18 mm), not an error."""
    robot, ds = lift_dataset(34)
    text = set_cell(dataset_to_csv_text(ds, robot, joint_columns="names"), 3,
                    "torso_lift_joint_m", "0.35018")  # fmt: skip
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        back = read_csv(write(tmp_path, text), robot)
    (w,) = caught
    assert issubclass(w.category, DatasetWarning)
    assert w.filename == __file__, "attributed to the caller of read_csv"
    msg = str(w.message)
    assert msg.endswith(
        "column 'torso_lift_joint_m': 1 value(s) beyond the joint limits [0, 0.35] m by up to "
        "0.00018 m (0.18 mm), within the tolerance 0.0035 m; read as given: line(s) 3"
    )
    assert back.q[1, 0] == 0.35018


def test_slightly_beyond_limits_lists_every_row(tmp_path: Path, good_text: str) -> None:
    """Two ARIA rows with q2 beyond 3.615 rad by 0.01 and 0.025 rad (tolerance 1 % of the range
    4.585 rad, so 0.04585 rad): one warning naming both lines and the largest margin."""
    text = set_cell(set_cell(good_text, 4, "q2_rad", "3.625"), 9, "q2_rad", "3.64")
    with pytest.warns(DatasetWarning) as record:
        read_csv(write(tmp_path, text), aria())
    (w,) = record
    assert str(w.message).endswith(
        "column 'q2_rad': 2 value(s) beyond the joint limits [-0.97, 3.615] rad by up to 0.025 "
        "rad (1.43 deg), within the tolerance 0.0459 rad; read as given: line(s) 4, 9"
    )


@pytest.mark.parametrize(("value", "error"), [("0.3534", False), ("0.3536", True),
                                              ("-0.0034", False), ("-0.0036", True)])  # fmt: skip
def test_limit_tolerance_boundary(tmp_path: Path, value: str, error: bool) -> None:
    """The tolerance of the [0, 0.35] m lift is 1 % of its range, 3.5 mm (more than the 1 mm
    floor): 3.4 mm beyond either limit warns, 3.6 mm is an error with the existing message."""
    robot, ds = lift_dataset(35)
    text = set_cell(dataset_to_csv_text(ds, robot), 5, "q1_m", value)
    if error:
        err = read_error(write(tmp_path, text), robot)
        assert err.problems == [
            f"line 5, column 'q1_m': {float(value):.6g} m is outside the joint limits [0, 0.35]"
        ]
    else:
        with pytest.warns(DatasetWarning, match="within the tolerance 0.0035 m"):
            read_csv(write(tmp_path, text), robot)


def test_joint_limit_tolerance_rule() -> None:
    """The documented rule: the larger of 1 % of the range and 0.01 rad (revolute) / 1 mm
    (prismatic), per joint."""
    from kincal.dataset import (
        LIMIT_TOLERANCE_FRACTION,
        LIMIT_TOLERANCE_M,
        LIMIT_TOLERANCE_RAD,
        joint_limit_tolerance,
    )

    assert (LIMIT_TOLERANCE_FRACTION, LIMIT_TOLERANCE_RAD, LIMIT_TOLERANCE_M) == (0.01, 0.01, 1e-3)
    robot = Robot(links=np.zeros((4, 5)), limits=[[-0.2, 0.3], [-3.0, 3.0], [0.0, 0.05],
                                                  [0.0, 0.5]],
                  joint_types=("revolute", "revolute", "prismatic", "prismatic"))  # fmt: skip
    np.testing.assert_allclose(joint_limit_tolerance(robot), [0.01, 0.06, 1e-3, 5e-3],
                               rtol=1e-15)  # fmt: skip


def test_limit_warning_is_not_given_when_the_file_fails(tmp_path: Path, good_text: str) -> None:
    """A file refused for another cell gives the error only (no warning about a row that is
    slightly beyond a limit)."""
    text = set_cell(set_cell(good_text, 4, "q2_rad", "3.625"), 6, "x_m", "bad")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        err = read_error(write(tmp_path, text))
    assert err.problems == ["line 6, column 'x_m': not a number: 'bad'"]
    assert not caught


# -- comment lines before the header ----------------------------------------------------------
def test_comment_lines_before_the_header_are_skipped(tmp_path: Path) -> None:
    """A CSV with ``#`` lines (and a blank line) before the header reads the same data as
    without them, rows keep their own line numbers, the sha256 is the whole file's, and
    csv_comments returns the lines without their '# '."""
    rng = np.random.default_rng(11)
    robot, ds = table2_dataset(1)
    q = ds.q + rng.normal(0.0, 1e-3, ds.q.shape)
    ds = Dataset.simulate(robot, q, ids=ds.ids)
    plain = dataset_to_csv_text(ds, robot)
    lead = '# robot: ARIA; model sha256 00ff; source: aria\n  #, another, "comment\n\n'
    p0, p1 = write(tmp_path, plain, "plain.csv"), write(tmp_path, lead + plain, "comment.csv")
    a, b = read_csv(p0, robot), read_csv(p1, robot)
    np.testing.assert_array_equal(b.q, a.q)
    np.testing.assert_array_equal(b.T, a.T)
    assert b.ids == a.ids
    assert b.lines == tuple(k + 3 for k in a.lines)
    assert b.sha256 == hashlib.sha256(p1.read_bytes()).hexdigest() != a.sha256
    assert csv_comments(lead + plain) == ("robot: ARIA; model sha256 00ff; source: aria",
                                          ', another, "comment')  # fmt: skip
    assert csv_comments(plain) == ()


def test_data_recorded_for_another_robot_warn_naming_both(tmp_path: Path) -> None:
    """A robot line naming another robot than the model's (``kincal import``/``acquire`` write
    it) is read with a DatasetWarning naming both: the joint values belong to the arm they were
    recorded on. The same name (another model sha256: a changed identify list, a calibrated
    model) reads silently."""
    robot, ds = table2_dataset(1)
    plain = dataset_to_csv_text(ds, robot)
    other = "# " + robot_comment("UR5", "a" * 64, "ur5.yaml") + "\n"
    with pytest.warns(DatasetWarning, match="recorded for the robot 'UR5'.*model 'ARIA'"):
        read_csv(write(tmp_path, other + plain, "ur5.csv"), robot)
    same = "# " + robot_comment(robot.name, "b" * 64, "model.yaml") + "\n"
    with warnings.catch_warnings():
        warnings.simplefilter("error", DatasetWarning)
        assert len(read_csv(write(tmp_path, same + plain, "aria.csv"), robot)) == len(ds)


def test_a_comment_after_the_header_is_a_data_line(tmp_path: Path) -> None:
    """Only lines before the header are comments: a '#' line after it is refused as data."""
    robot, ds = table2_dataset(1)
    lines = dataset_to_csv_text(ds, robot).splitlines()
    text = "\n".join([lines[0], "# not a comment here", *lines[1:]]) + "\n"
    with pytest.raises(InputError, match="line 2"):
        read_csv(write(tmp_path, text), robot)


def test_write_csv_comment_round_trip(tmp_path: Path) -> None:
    """write_csv(comment=...) puts '# <line>' lines first, read_csv reads the same data as
    without them; a comment with a line break is refused naming the key."""
    robot, ds = table2_dataset(2)
    p = tmp_path / "c.csv"
    write_csv(p, ds, robot, comment=robot_comment("ARIA", "ab" * 32, "aria"))
    text = p.read_text()
    assert text.splitlines()[0] == f"# robot: ARIA; model sha256 {'ab' * 32}; source: aria"
    assert text.splitlines()[1:] == dataset_to_csv_text(ds, robot).splitlines()
    back = read_csv(p, robot)
    np.testing.assert_array_equal(back.q, ds.q)
    assert back.lines == tuple(range(3, 3 + len(ds)))
    with pytest.raises(InputError) as exc:
        dataset_to_csv_text(ds, robot, comment=["one", "two\nlines"])
    assert exc.value.key == "comment"
