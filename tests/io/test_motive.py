"""Tests of kincal.io.motive: Motive CSV reading/writing, axis conversion, poses in the base."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from kincal.errors import InputError
from kincal.io.motive import (
    R_ZUP_YUP,
    MotiveRigidBody,
    MotiveTake,
    import_motive,
    pose_from_markers,
    probe_pose_in_base,
    read_motive_csv,
    write_motive_csv,
)

REAL = (
    Path(__file__).resolve().parents[3]
    / "shared/data/real/motive_csv_pathviewr/pathviewr_motive_example_first300.csv"
)
if not REAL.exists():  # the repository may live elsewhere; the data folder is a sibling
    REAL = Path("/work/shared/data/real/motive_csv_pathviewr/pathviewr_motive_example_first300.csv")
needs_real = pytest.mark.skipif(not REAL.exists(), reason="real Motive export not available")


def _quat_wxyz(rot: Rotation) -> np.ndarray:
    xyzw = rot.as_quat()
    return np.c_[xyzw[..., 3], xyzw[..., :3]]


def _random_take(rng: np.random.Generator, n: int = 40, **kwargs: object) -> MotiveTake:
    """Two rigid bodies with measured and solved markers, a free marker, some occlusions."""
    bodies = []
    for k, name in enumerate(("base", "probe")):
        pos = rng.uniform(-1.0, 1.0, size=(n, 3))
        quat = _quat_wxyz(Rotation.random(n, random_state=rng))
        err = rng.uniform(0.0, 3e-4, size=n)
        markers = {f"Marker{i + 1}": rng.uniform(-1.0, 1.0, size=(n, 3)) for i in range(3)}
        solved = {f"Marker{i + 1}": rng.uniform(-1.0, 1.0, size=(n, 3)) for i in range(3)}
        occluded = rng.choice(n, size=3, replace=False)
        pos[occluded] = np.nan
        quat[occluded] = np.nan
        err[occluded] = np.nan
        markers["Marker2"][occluded[:2]] = np.nan
        bodies.append(
            MotiveRigidBody(
                name=name,
                id=f"ID{k}",
                positions=pos,
                quat_wxyz=quat,
                mean_marker_error=err,
                markers=markers,
                solved_markers=solved,
            )
        )
    free = rng.uniform(-1.0, 1.0, size=(n, 3))
    free[n // 2] = np.nan
    return MotiveTake(
        time=np.arange(n) / 120.0 + 3.0,
        frames=np.arange(n) + 360,
        frame_rate=120.0,
        rigid_bodies=tuple(bodies),
        markers={"Unlabeled 1001": free},
        metadata={"Take Name": "synthetic", "Capture Start Time": "2024-01-01 10.00.00.000 AM"},
        **kwargs,  # type: ignore[arg-type]
    )


def _assert_takes_equal(a: MotiveTake, b: MotiveTake, atol: float = 0.0) -> None:
    def close(x: np.ndarray, y: np.ndarray) -> None:
        np.testing.assert_allclose(x, y, rtol=0.0, atol=atol, equal_nan=True)

    np.testing.assert_array_equal(a.frames, b.frames)
    close(a.time, b.time)
    assert a.frame_rate == pytest.approx(b.frame_rate)
    assert a.rigid_body_names == b.rigid_body_names
    for ba, bb in zip(a.rigid_bodies, b.rigid_bodies, strict=True):
        assert ba.id == bb.id
        close(ba.positions, bb.positions)
        close(ba.quat_wxyz, bb.quat_wxyz)
        close(ba.mean_marker_error, bb.mean_marker_error)
        for attr in ("markers", "solved_markers"):
            ma, mb = getattr(ba, attr), getattr(bb, attr)
            assert list(ma) == list(mb)
            for key in ma:
                close(ma[key], mb[key])
    assert list(a.markers or {}) == list(b.markers or {})
    for key in a.markers or {}:
        close((a.markers or {})[key], (b.markers or {})[key])


HEADER = (
    "Format Version,1.23,Take Name,t,Take Notes,,Capture Frame Rate,100.000000,"
    "Export Frame Rate,100.000000,Capture Start Time,x,Total Frames in Take,2,"
    "Total Exported Frames,2,Rotation Type,{rot},Length Units,{unit},Coordinate Space,Global"
)
BODY_ROWS = [
    ",Type,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body",
    ",Name,rb,rb,rb,rb,rb,rb,rb,rb",
    ',ID,"1","1","1","1","1","1","1","1"',
    ",,Rotation,Rotation,Rotation,Rotation,Position,Position,Position,Mean Marker Error",
    "Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,",
]


def _write_text(path: Path, lines: list[str]) -> Path:
    path.write_bytes(("\r\n".join(lines) + "\r\n").encode())
    return path


def _one_body_file(
    path: Path,
    data: list[str],
    *,
    rot: str = "Quaternion",
    unit: str = "Meters",
    rows: list[str] | None = None,
) -> Path:
    return _write_text(path, [HEADER.format(rot=rot, unit=unit), "", *(rows or BODY_ROWS), *data])


# ------------------------------------------------------------------------------------ real file


@needs_real
def test_real_export_structure() -> None:
    """The real Motive 1.23 export: three rigid bodies, 300 frames counted from the rows
    (the header claims 190951), 100 Hz, metres, IDs and first-row values in wxyz order."""
    take = read_motive_csv(REAL)
    assert take.rigid_body_names == ("device02", "device03", "device05")
    assert take.n_frames == 300
    assert take.metadata["Total Exported Frames"] == "190951"
    assert take.frame_rate == 100.0
    assert take.metadata["Length Units"] == "Meters"
    assert take.metadata["Format Version"] == "1.23"
    np.testing.assert_array_equal(take.frames, np.arange(72210, 72510))
    np.testing.assert_allclose(take.time, take.frames / 100.0, atol=1e-9)
    np.testing.assert_array_equal(take.R_world_motive, np.eye(3))
    d02 = take.rigid_body("device02")
    assert d02.id == "9E207518D8A311E969D7AB6B1FACE49B"
    # first data row: X,Y,Z,W = 0.134648,-0.97705,-0.111668,0.121543
    np.testing.assert_array_equal(d02.quat_wxyz[0], [0.121543, 0.134648, -0.97705, -0.111668])
    np.testing.assert_array_equal(d02.positions[0], [0.142319, 0.160392, 2.000101])
    assert d02.mean_marker_error[0] == 0.000113
    assert not d02.markers and not d02.solved_markers and not take.markers
    for body in take.rigid_bodies:
        assert body.positions.shape == (300, 3)
        assert body.quat_wxyz.shape == (300, 4)
        assert body.mean_marker_error.shape == (300,)


@needs_real
def test_real_export_occlusions_are_nan_and_quaternions_unit() -> None:
    """The 16 empty cells (device05 at frame 72229, device02 at frame 72294) are NaN, no
    other value is, and every visible quaternion has norm 1 +- 1e-6."""
    take = read_motive_csv(REAL)
    n_nan = 0
    for body in take.rigid_bodies:
        n_nan += int(np.isnan(body.positions).sum() + np.isnan(body.quat_wxyz).sum())
        n_nan += int(np.isnan(body.mean_marker_error).sum())
        visible = ~np.isnan(body.quat_wxyz).any(axis=1)
        norms = np.linalg.norm(body.quat_wxyz[visible], axis=1)
        np.testing.assert_allclose(norms, 1.0, atol=1e-6)
    assert n_nan == 16
    i05 = int(np.flatnonzero(take.frames == 72229)[0])
    i02 = int(np.flatnonzero(take.frames == 72294)[0])
    assert np.all(np.isnan(take.rigid_body("device05").positions[i05]))
    assert np.all(np.isnan(take.rigid_body("device02").quat_wxyz[i02]))
    assert np.isnan(take.rigid_body("device02").mean_marker_error[i02])
    T = take.rigid_body("device02").transforms()
    assert np.all(np.isnan(T[i02, :3, :]))
    np.testing.assert_allclose(T[0, :3, :3] @ T[0, :3, :3].T, np.eye(3), atol=1e-12)


@needs_real
def test_real_export_y_up_conversion() -> None:
    """up_axis='y' maps positions (x, y, z) -> (x, -z, y) and rotations R -> A R A^T."""
    raw = read_motive_csv(REAL)
    zup = read_motive_csv(REAL, up_axis="y")
    np.testing.assert_array_equal(zup.R_world_motive, R_ZUP_YUP)
    for b_raw, b_z in zip(raw.rigid_bodies, zup.rigid_bodies, strict=True):
        p = b_raw.positions
        np.testing.assert_array_equal(b_z.positions, np.c_[p[:, 0], -p[:, 2], p[:, 1]])
        T_raw, T_z = b_raw.transforms(), b_z.transforms()
        expected = np.einsum("ij,fjk,lk->fil", R_ZUP_YUP, T_raw[:, :3, :3], R_ZUP_YUP)
        np.testing.assert_allclose(T_z[:, :3, :3], expected, atol=1e-12)


@needs_real
def test_real_export_rewrite_round_trip(tmp_path: Path) -> None:
    """Writing the real take with 6 decimals and reading it back gives the same numbers."""
    take = read_motive_csv(REAL)
    out = tmp_path / "rewritten.csv"
    write_motive_csv(out, take, decimals=6)
    _assert_takes_equal(read_motive_csv(out), take, atol=1e-12)


# --------------------------------------------------------------------------- synthetic round trip


def test_round_trip_exact_in_metres(tmp_path: Path) -> None:
    """write -> read reproduces every array bit for bit (shortest-repr floats), NaN
    occlusions as empty cells, markers attached to their bodies, metadata kept."""
    rng = np.random.default_rng(11)
    take = _random_take(rng)
    path = tmp_path / "take.csv"
    write_motive_csv(path, take)
    back = read_motive_csv(path)
    _assert_takes_equal(back, take)
    assert back.metadata["Take Name"] == "synthetic"
    assert back.metadata["Total Exported Frames"] == str(take.n_frames)
    text = path.read_text()
    assert ",,," in text  # occlusions are empty cells
    assert "nan" not in text.lower()
    assert path.read_bytes().count(b"\r\n") == take.n_frames + 7
    assert [p.name for p in tmp_path.iterdir()] == ["take.csv"]  # no temporary left


def test_round_trip_millimetres(tmp_path: Path) -> None:
    """Lengths written in millimetres read back in metres; the file holds mm values."""
    rng = np.random.default_rng(12)
    take = _random_take(rng)
    path = tmp_path / "take_mm.csv"
    write_motive_csv(path, take, length_units="Millimeters")
    back = read_motive_csv(path)
    assert back.metadata["Length Units"] == "Millimeters"
    _assert_takes_equal(back, take, atol=1e-15)
    body = take.rigid_body("base")
    i = int(np.flatnonzero(~np.isnan(body.positions[:, 0]))[0])
    row = path.read_text().splitlines()[7 + i].split(",")
    assert float(row[6]) == pytest.approx(body.positions[i, 0] * 1000.0, rel=1e-15)


def test_round_trip_centimetres_fixed_decimals(tmp_path: Path) -> None:
    """Centimetres with Motive's 6 decimals round-trip to within the rounding."""
    rng = np.random.default_rng(13)
    take = _random_take(rng)
    path = tmp_path / "take_cm.csv"
    write_motive_csv(path, take, length_units="centimeters", decimals=6)
    _assert_takes_equal(read_motive_csv(path), take, atol=1e-6)


def test_zup_take_written_y_up_reads_back(tmp_path: Path) -> None:
    """A take in a Z-up world with R_world_motive=R_ZUP_YUP is written in Motive's Y-up
    frame and read back identically with up_axis='y' (and axes=R_ZUP_YUP)."""
    rng = np.random.default_rng(14)
    take = _random_take(rng, R_world_motive=R_ZUP_YUP)
    path = tmp_path / "yup.csv"
    write_motive_csv(path, take)
    _assert_takes_equal(read_motive_csv(path, up_axis="y"), take, atol=1e-15)
    _assert_takes_equal(read_motive_csv(path, axes=R_ZUP_YUP), take, atol=1e-15)
    raw = read_motive_csv(path)
    p = take.rigid_body("probe").positions
    np.testing.assert_allclose(
        raw.rigid_body("probe").positions, np.c_[p[:, 0], p[:, 2], -p[:, 1]], atol=1e-15
    )


def test_y_up_conversion_of_known_pose(tmp_path: Path) -> None:
    """A body at (1, 2, 3) m in Motive's Y-up frame, yawed +90 deg about the up axis (Y),
    is at (1, -3, 2) m and yawed +90 deg about Z in the Z-up world."""
    s = np.sqrt(0.5)
    path = _one_body_file(tmp_path / "known.csv", [f"0,0.0,0,{s},0,{s},1,2,3,0.0001"])
    take = read_motive_csv(path, up_axis="y")
    body = take.rigid_body("rb")
    np.testing.assert_allclose(body.positions[0], [1.0, -3.0, 2.0], atol=1e-15)
    np.testing.assert_allclose(body.quat_wxyz[0], [s, 0.0, 0.0, s], atol=1e-15)
    R = body.transforms()[0, :3, :3]
    np.testing.assert_allclose(
        R, Rotation.from_euler("z", 90, degrees=True).as_matrix(), atol=1e-12
    )
    # the Motive up axis (0, 1, 0) is the world's z axis
    np.testing.assert_allclose(R_ZUP_YUP @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])
    # raw: the rotation is about Motive's Y
    raw = read_motive_csv(path).rigid_body("rb").transforms()[0, :3, :3]
    np.testing.assert_allclose(
        raw, Rotation.from_euler("y", 90, degrees=True).as_matrix(), atol=1e-12
    )


def test_explicit_axes_option(tmp_path: Path) -> None:
    """An explicit signed permutation maps positions and rotations like R_world_motive."""
    s = np.sqrt(0.5)
    path = _one_body_file(tmp_path / "axes.csv", [f"0,0.0,{s},0,0,{s},1,2,3,"])
    A = np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0]])  # cyclic: x' = y, y' = z, z' = x
    body = read_motive_csv(path, axes=A).rigid_body("rb")
    np.testing.assert_allclose(body.positions[0], [2.0, 3.0, 1.0])
    raw = Rotation.from_euler("x", 90, degrees=True).as_matrix()
    np.testing.assert_allclose(body.transforms()[0, :3, :3], A @ raw @ A.T, atol=1e-12)
    assert np.isnan(body.mean_marker_error[0])


@pytest.mark.parametrize(
    ("axes", "match"),
    [
        (np.diag([1.0, 1.0, -1.0]), "det"),
        (np.eye(3) * 2.0, "signed permutation"),
        (np.ones((3, 3)), "signed permutation"),
        (np.eye(4), r"shape \(3, 3\)"),
    ],
)
def test_bad_axes_rejected(tmp_path: Path, axes: np.ndarray, match: str) -> None:
    """Reflections, non-permutations and wrong shapes are rejected for axes."""
    path = _one_body_file(tmp_path / "a.csv", ["0,0.0,0,0,0,1,1,2,3,"])
    with pytest.raises(InputError, match=match):
        read_motive_csv(path, axes=axes)


def test_up_axis_and_axes_exclusive_and_validated(tmp_path: Path) -> None:
    """up_axis and axes cannot both be given; up_axis accepts only 'y', 'z' or None."""
    path = _one_body_file(tmp_path / "a.csv", ["0,0.0,0,0,0,1,1,2,3,"])
    with pytest.raises(InputError, match="not both"):
        read_motive_csv(path, up_axis="y", axes=np.eye(3))
    with pytest.raises(InputError, match="up_axis"):
        read_motive_csv(path, up_axis="x")  # type: ignore[arg-type]
    np.testing.assert_array_equal(read_motive_csv(path, up_axis="z").R_world_motive, np.eye(3))


def test_parent_row_and_marker_types(tmp_path: Path) -> None:
    """A newer export with a Parent row: Rigid Body Marker columns become solved markers,
    labelled Marker columns measured markers of their parent body, others free markers,
    and Marker Quality columns are skipped."""
    rows = [
        ",Type,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,"
        "Rigid Body Marker,Rigid Body Marker,Rigid Body Marker,Rigid Body Marker,"
        "Marker,Marker,Marker,Marker,Marker,Marker",
        ",Name,rb,rb,rb,rb,rb,rb,rb,rb:M1,rb:M1,rb:M1,rb:M1,M1,M1,M1,Unlabeled 7,Unlabeled 7,"
        "Unlabeled 7",
        ",ID,1,1,1,1,1,1,1,2,2,2,2,3,3,3,4,4,4",
        ",Parent,,,,,,,,rb,rb,rb,rb,rb,rb,rb,,,",
        ",,Rotation,Rotation,Rotation,Rotation,Position,Position,Position,Position,Position,"
        "Position,Marker Quality,Position,Position,Position,Position,Position,Position",
        "Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,X,Y,Z,,X,Y,Z,X,Y,Z",
    ]
    data = [
        "5,0.05,0,0,0,1,1,2,3,4,5,6,0.9,7,8,9,10,11,12",
        "6,0.06,0,0,0,1,1,2,3,4,5,6,0.9,,,,1,1,1",
    ]
    take = read_motive_csv(_one_body_file(tmp_path / "p.csv", data, unit="Centimeters", rows=rows))
    body = take.rigid_body("rb")
    np.testing.assert_allclose(body.solved_markers["M1"][0], [0.04, 0.05, 0.06])
    np.testing.assert_allclose(body.markers["M1"][0], [0.07, 0.08, 0.09])
    assert np.all(np.isnan(body.markers["M1"][1]))
    assert list(take.markers) == ["Unlabeled 7"]
    np.testing.assert_allclose(take.markers["Unlabeled 7"][1], [0.01, 0.01, 0.01])
    assert np.all(np.isnan(body.mean_marker_error))


def test_transforms_match_scipy_and_keep_occlusions_nan() -> None:
    """Rigid-body transforms equal scipy's matrices for random, unnormalised, negative-w and
    (near) 180-degree quaternions; NaN and zero quaternions (occlusions) give NaN frames."""
    rng = np.random.default_rng(18)
    q = rng.normal(size=(12, 4))
    q[1] *= 7.3  # not normalised
    q[2] = -np.abs(q[2])  # w < 0: the same rotation as -q
    q[3, 0] = 0.0  # exactly 180 degrees
    q[4, 0] = 1e-9  # almost 180 degrees
    q[5] = [0.0, 0.0, 0.0, 1.0]  # 180 degrees about z
    q[6] = np.nan  # occluded
    q[7, 2] = np.nan  # one empty cell
    q[8] = 0.0  # no rotation at all
    body = MotiveRigidBody(name="b", positions=rng.normal(size=(12, 3)), quat_wxyz=q)
    T = body.transforms()
    gone = np.zeros(12, dtype=bool)
    gone[6:9] = True
    assert np.all(np.isnan(T[gone, :3, :3]))
    np.testing.assert_array_equal(T[gone, 3], np.tile([0.0, 0.0, 0.0, 1.0], (3, 1)))
    want = Rotation.from_quat(q[~gone][:, [1, 2, 3, 0]]).as_matrix()
    np.testing.assert_allclose(T[~gone, :3, :3], want, atol=1e-14)
    minus = MotiveRigidBody(name="b", positions=np.zeros((1, 3)), quat_wxyz=-q[2:3])
    np.testing.assert_allclose(minus.transforms()[0, :3, :3], T[2, :3, :3], atol=1e-15)
    np.testing.assert_allclose(T[5, :3, :3], np.diag([-1.0, -1.0, 1.0]), atol=1e-15)


def test_rigid_body_unknown_name_lists_available() -> None:
    """Asking for a missing rigid body names the ones that exist."""
    take = _random_take(np.random.default_rng(15))
    with pytest.raises(InputError, match=r"no rigid body 'tool'.*\['base', 'probe'\]"):
        take.rigid_body("tool")


def test_take_arrays_are_read_only_and_validated() -> None:
    """Arrays of a take are immutable copies; inconsistent shapes are InputErrors."""
    take = _random_take(np.random.default_rng(16))
    with pytest.raises(ValueError, match="read-only"):
        take.rigid_bodies[0].positions[0, 0] = 1.0
    with pytest.raises(InputError, match="quat_wxyz"):
        MotiveRigidBody(name="x", positions=np.zeros((3, 3)), quat_wxyz=np.zeros((2, 4)))
    body = MotiveRigidBody(name="x", positions=np.zeros((3, 3)), quat_wxyz=np.ones((3, 4)))
    with pytest.raises(InputError, match="frames"):
        MotiveTake(time=np.arange(4.0), rigid_bodies=(body,))
    with pytest.raises(InputError, match="strictly increasing"):
        MotiveTake(time=np.array([0.0, 1.0, 1.0]), rigid_bodies=(body,))
    with pytest.raises(InputError, match="duplicate"):
        MotiveTake(time=np.arange(3.0), rigid_bodies=(body, body))
    assert MotiveTake(time=np.arange(3.0) / 50.0, rigid_bodies=(body,)).frame_rate == pytest.approx(
        50
    )


# ------------------------------------------------------------------------------------ bad input


def _error(path: Path) -> InputError:
    with pytest.raises(InputError) as info:
        read_motive_csv(path)
    assert isinstance(info.value, ValueError)
    assert info.value.file == str(path)
    return info.value


def test_non_numeric_cell_names_file_line_column(tmp_path: Path) -> None:
    """A non-numeric cell is reported with file, line and the column's asset/axis label;
    every bad cell is listed in problems."""
    path = _one_body_file(
        tmp_path / "bad.csv",
        ["0,0.00,0,0,0,1,1,2,3,", "1,0.01,0,0,0,1,1,abc,3,", "2,0.02,x,0,0,1,1,2,3,"],
    )
    err = _error(path)
    assert err.line == 9
    assert err.column == "rb Position Y (column 8)"
    assert "abc" in str(err) and "line 9" in str(err) and "bad.csv" in str(err)
    assert len(err.problems) == 2
    assert "line 10" in err.problems[1] and "rb Rotation X" in err.problems[1]


def test_euler_rotation_type_rejected(tmp_path: Path) -> None:
    """Euler-angle exports (Rotation Type XYZ) are rejected on line 1, naming the key."""
    err = _error(_one_body_file(tmp_path / "e.csv", ["0,0.0,0,0,0,1,1,2,3,"], rot="XYZ"))
    assert err.line == 1 and err.key == "Rotation Type"
    assert "Quaternion" in str(err)


def test_unknown_length_unit_rejected(tmp_path: Path) -> None:
    """An unsupported Length Units value is an error naming the key."""
    err = _error(_one_body_file(tmp_path / "u.csv", ["0,0.0,0,0,0,1,1,2,3,"], unit="Furlongs"))
    assert err.key == "Length Units" and "Furlongs" in str(err)


def test_missing_header_rows_rejected(tmp_path: Path) -> None:
    """Without the Name row, or without the axis row, reading fails naming the line."""
    rows = [BODY_ROWS[0], BODY_ROWS[2], BODY_ROWS[3], BODY_ROWS[4]]
    err = _error(_one_body_file(tmp_path / "n.csv", ["0,0.0,0,0,0,1,1,2,3,"], rows=rows))
    assert "Name" in str(err) and err.line == 6
    err = _error(
        _write_text(tmp_path / "f.csv", [HEADER.format(rot="Quaternion", unit="Meters"), ""])
    )
    assert "Frame" in str(err)
    err = _error(_write_text(tmp_path / "x.csv", ["Frame,Time,X", "0,0,1"]))
    assert err.line == 1 and "Format Version" in str(err)


def test_missing_quaternion_component_rejected(tmp_path: Path) -> None:
    """A rigid body without its Rotation W column is an error naming the body."""
    rows = [
        ",Type,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body",
        ",Name,rb,rb,rb,rb,rb,rb",
        ",ID,1,1,1,1,1,1",
        ",,Rotation,Rotation,Rotation,Position,Position,Position",
        "Frame,Time (Seconds),X,Y,Z,X,Y,Z",
    ]
    err = _error(_one_body_file(tmp_path / "w.csv", ["0,0.0,0,0,0,1,2,3"], rows=rows))
    assert "rb" in str(err) and "W" in str(err)


def test_wrong_row_length_and_time_order_rejected(tmp_path: Path) -> None:
    """A truncated data row, or time that does not increase, is reported at its line."""
    err = _error(_one_body_file(tmp_path / "t.csv", ["0,0.0,0,0,0,1,1,2,3,", "1,0.01,0,0,0"]))
    assert err.line == 9 and "cells" in str(err)
    err = _error(
        _one_body_file(tmp_path / "o.csv", ["0,0.01,0,0,0,1,1,2,3,", "1,0.01,0,0,0,1,1,2,3,"])
    )
    assert err.line == 9 and err.column == "Time (Seconds)"
    err = _error(_one_body_file(tmp_path / "i.csv", ["0.5,0.01,0,0,0,1,1,2,3,"]))
    assert err.line == 8 and err.column == "Frame"
    err = _error(_one_body_file(tmp_path / "d.csv", []))
    assert "no data rows" in str(err)


def test_write_is_atomic_and_validates(tmp_path: Path) -> None:
    """Writing replaces an existing file completely and leaves no temporary behind; bad
    arguments are rejected before anything is written."""
    path = tmp_path / "take.csv"
    path.write_text("old content that is longer than nothing\n" * 1000)
    take = _random_take(np.random.default_rng(17), n=5)
    write_motive_csv(path, take)
    assert path.read_text().startswith("Format Version,1.23,")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["take.csv"]
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask  # as an ordinary open() gives
    with pytest.raises(InputError, match="length_units"):
        write_motive_csv(tmp_path / "other.csv", take, length_units="Inches")
    assert not (tmp_path / "other.csv").exists()


# ---------------------------------------------------------------------------- poses in the base


def _random_T(rng: np.random.Generator, n: int) -> np.ndarray:
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=rng).as_matrix()
    T[:, :3, 3] = rng.uniform(-1.0, 1.0, size=(n, 3))
    return T


def test_probe_pose_in_base_composes_transforms() -> None:
    """T_base_ee = inv(T_mocap_base) T_mocap_probe T_probe_ee, batched, with a single base
    pose broadcast, NaN (occluded) frames kept NaN; per-frame equals batched."""
    rng = np.random.default_rng(21)
    F = 7
    base, probe = _random_T(rng, F), _random_T(rng, F)
    ee = _random_T(rng, 1)[0]
    out = probe_pose_in_base(base, probe, ee)
    for f in range(F):
        np.testing.assert_allclose(out[f], np.linalg.inv(base[f]) @ probe[f] @ ee, atol=1e-12)
        single = probe_pose_in_base(base[f], probe[f], ee)
        np.testing.assert_allclose(single[0], out[f], atol=1e-15)
    static = probe_pose_in_base(base[0], probe)
    np.testing.assert_allclose(static, np.linalg.inv(base[0]) @ probe, atol=1e-12)
    probe[3] = np.nan
    out = probe_pose_in_base(base, probe)
    assert np.all(np.isnan(out[3, :3])) and np.all(np.isfinite(out[[0, 1, 2, 4, 5, 6]]))


def test_probe_pose_in_base_rejects_bad_transforms() -> None:
    """Shapes, non-rigid matrices and frame-count mismatches are InputErrors."""
    rng = np.random.default_rng(22)
    probe = _random_T(rng, 3)
    with pytest.raises(InputError, match="T_mocap_base"):
        probe_pose_in_base(np.eye(3), probe)
    with pytest.raises(InputError, match="not rigid"):
        probe_pose_in_base(2.0 * np.eye(4), probe)
    with pytest.raises(InputError, match="3"):
        probe_pose_in_base(_random_T(rng, 2), probe)
    with pytest.raises(InputError, match="T_probe_ee"):
        probe_pose_in_base(probe, probe, np.full((4, 4), np.nan))


def test_pose_from_markers_recovers_poses_with_occlusion() -> None:
    """Poses from noisy markers of a known 4-marker layout are recovered within the noise;
    one occluded marker is tolerated; two (fewer than 3 left) give a NaN pose."""
    rng = np.random.default_rng(23)
    layout = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.08, 0.0], [0.03, 0.02, 0.05]])
    F = 20
    T = _random_T(rng, F)
    meas = np.einsum("fij,mj->fmi", T[:, :3, :3], layout) + T[:, None, :3, 3]
    sigma = 1e-5
    meas += rng.normal(0.0, sigma, size=meas.shape)
    meas[4, 1] = np.nan
    meas[9, [0, 2]] = np.nan
    fit = pose_from_markers(meas, layout)
    assert fit.T_world_body.shape == (F, 4, 4)
    ok = np.ones(F, dtype=bool)
    ok[9] = False
    assert np.all(np.isnan(fit.T_world_body[9, :3])) and np.all(np.isnan(fit.residuals[9]))
    np.testing.assert_allclose(fit.T_world_body[ok, :3, 3], T[ok, :3, 3], atol=10 * sigma)
    np.testing.assert_allclose(fit.T_world_body[ok, :3, :3], T[ok, :3, :3], atol=1e-3)
    assert np.isnan(fit.residuals[4, 1]) and np.all(np.isfinite(fit.residuals[4, [0, 2, 3]]))
    assert fit.n_visible.tolist()[4] == 3 and fit.n_visible.tolist()[9] == 2
    assert np.all(fit.rms[ok] < 5 * sigma) and np.isnan(fit.rms[9])


def test_pose_from_markers_by_name_from_a_take(tmp_path: Path) -> None:
    """End to end, simulated: base and probe bodies with measured markers are written Y-up,
    read back Z-up; poses built from the markers give the probe pose in the base exactly."""
    rng = np.random.default_rng(24)
    F = 6
    layouts = {
        "base": {f"B{i}": rng.uniform(-0.2, 0.2, 3) for i in range(4)},
        "probe": {f"P{i}": rng.uniform(-0.05, 0.05, 3) for i in range(4)},
    }
    truth = {"base": np.repeat(_random_T(rng, 1), F, axis=0), "probe": _random_T(rng, F)}
    bodies = []
    for name, T in truth.items():
        markers = {m: T[:, :3, :3] @ p + T[:, :3, 3] for m, p in layouts[name].items()}
        bodies.append(
            MotiveRigidBody(
                name=name,
                positions=T[:, :3, 3],
                quat_wxyz=_quat_wxyz(Rotation.from_matrix(T[:, :3, :3])),
                markers=markers,
            )
        )
    take = MotiveTake(
        time=np.arange(F) / 100.0, rigid_bodies=tuple(bodies), R_world_motive=R_ZUP_YUP
    )
    path = tmp_path / "sim.csv"
    write_motive_csv(path, take)
    back = read_motive_csv(path, up_axis="y")
    fits = {n: pose_from_markers(back.rigid_body(n).markers, layouts[n]) for n in truth}
    for n, fit in fits.items():
        np.testing.assert_allclose(fit.T_world_body, truth[n], atol=1e-12)
        assert np.all(fit.rms < 1e-12)
    T_base_ee = probe_pose_in_base(fits["base"].T_world_body, fits["probe"].T_world_body)
    expected = np.linalg.inv(truth["base"]) @ truth["probe"]
    np.testing.assert_allclose(T_base_ee, expected, atol=1e-12)
    via_bodies = probe_pose_in_base(
        back.rigid_body("base").transforms(), back.rigid_body("probe").transforms()
    )
    np.testing.assert_allclose(via_bodies, expected, atol=1e-12)


def test_pose_from_markers_rejects_bad_layouts() -> None:
    """Collinear or too small layouts, and missing marker names, are InputErrors."""
    line = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    with pytest.raises(InputError, match="collinear"):
        pose_from_markers(line[None], line)
    with pytest.raises(InputError, match="M >= 3"):
        pose_from_markers(np.zeros((1, 2, 3)), np.eye(3)[:2])
    with pytest.raises(InputError, match=r"'c'.*available"):
        pose_from_markers(
            {"a": np.zeros((1, 3)), "b": np.zeros((1, 3))},
            {"a": [0, 0, 0], "b": [1, 0, 0], "c": [0, 1, 0]},
        )


def test_timecode_column_is_skipped(tmp_path: Path) -> None:
    """An optional TimeCode column after the time (no asset type) is not parsed as data."""
    rows = [
        ",Type,," + BODY_ROWS[0].split(",Type,", 1)[1],
        ",Name,," + BODY_ROWS[1].split(",Name,", 1)[1],
        ",ID,," + BODY_ROWS[2].split(",ID,", 1)[1],
        ",,," + BODY_ROWS[3][2:],
        "Frame,Time (Seconds),TimeCode," + BODY_ROWS[4].split("Time (Seconds),", 1)[1],
    ]
    path = _one_body_file(tmp_path / "tc.csv", ["3,0.03,00:00:00:03,0,0,0,1,1,2,3,"], rows=rows)
    take = read_motive_csv(path)
    np.testing.assert_array_equal(take.rigid_body("rb").positions, [[1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(take.frames, [3])


# ------------------------------------------------------------------------- import to a dataset


def _simulated_session(
    rng: np.random.Generator, tmp_path: Path, n_holds: int = 5, base_drift_m: float = 0.0
) -> dict[str, object]:
    """A step-and-hold run: static base body, probe following T_base_ee, written Y-up."""
    rate = 100.0
    T_base_hold = _random_T(rng, n_holds)
    T_base_hold[:, :3, 3] *= 0.5
    q_hold = rng.uniform(-2.0, 2.0, size=(n_holds, 6))
    rots = Rotation.from_matrix(T_base_hold[:, :3, :3])
    T_list, q_list, holds = [], [], []
    count = 0
    for h in range(n_holds):
        nh = 150
        T_list.append(np.repeat(T_base_hold[h][None], nh, axis=0))
        q_list.append(np.repeat(q_hold[h][None], nh, axis=0))
        holds.append((count, count + nh))
        count += nh
        if h + 1 < n_holds:
            nm = 80
            s = (1.0 - np.cos(np.pi * np.arange(1, nm + 1) / (nm + 1))) / 2.0
            T = np.tile(np.eye(4), (nm, 1, 1))
            T[:, :3, :3] = Slerp([0.0, 1.0], rots[[h, h + 1]])(s).as_matrix()
            T[:, :3, 3] = T_base_hold[h, :3, 3] + s[:, None] * (
                T_base_hold[h + 1, :3, 3] - T_base_hold[h, :3, 3]
            )
            T_list.append(T)
            q_list.append(q_hold[h] + s[:, None] * (q_hold[h + 1] - q_hold[h]))
            count += nm
    T_base_ee = np.concatenate(T_list)
    q = np.concatenate(q_list)
    F = T_base_ee.shape[0]
    t = np.arange(F) / rate
    T_mocap_base = _random_T(rng, 1)[0]
    T_probe_ee = np.eye(4)
    T_probe_ee[:3, :3] = Rotation.from_euler("x", 30, degrees=True).as_matrix()
    T_probe_ee[:3, 3] = [0.0, 0.02, 0.05]
    base_T = np.repeat(T_mocap_base[None], F, axis=0)
    base_T[:, 0, 3] += base_drift_m * (t / t[-1])  # the whole robot drifts in the mocap frame
    T_mocap_probe = base_T @ T_base_ee @ np.linalg.inv(T_probe_ee)
    sp, sr = 2e-5, 5e-5

    def body(name: str, T: np.ndarray) -> MotiveRigidBody:
        noisy = Rotation.from_rotvec(rng.normal(0.0, sr, (F, 3))) * Rotation.from_matrix(
            T[:, :3, :3]
        )
        pos = T[:, :3, 3] + rng.normal(0.0, sp, (F, 3))
        quat = _quat_wxyz(noisy)
        return MotiveRigidBody(name=name, positions=pos, quat_wxyz=quat)

    probe_body = body("probe", T_mocap_probe)
    probe_pos = np.array(probe_body.positions)
    probe_quat = np.array(probe_body.quat_wxyz)
    occl = holds[2][0] + 70
    probe_pos[occl : occl + 3] = np.nan
    probe_quat[occl : occl + 3] = np.nan
    take = MotiveTake(
        time=t + 100.0,
        rigid_bodies=(
            body("base", base_T),
            MotiveRigidBody(name="probe", positions=probe_pos, quat_wxyz=probe_quat),
            body("other", _random_T(rng, F)),
        ),
        frame_rate=rate,
        # the file holds these poses as they are; reading it Y-up re-expresses every body,
        # and the probe in the base must come out the same (import_motive undoes the axes)
        R_world_motive=np.eye(3),
    )
    take_path = tmp_path / "session.csv"
    write_motive_csv(take_path, take, length_units="Millimeters", decimals=6)
    return {
        "take_path": take_path,
        "t": t + 100.0,
        "q": q,
        "q_hold": q_hold,
        "T_base_hold": T_base_hold,
        "T_probe_ee": T_probe_ee,
        "sigma": (sp, sr),
    }


def _write_joints(
    path: Path, header: list[str], rows: np.ndarray, ids: list[str] | None = None
) -> Path:
    lines = [",".join(header)]
    for k, r in enumerate(rows):
        cells = [repr(float(x)) for x in r]
        lines.append(",".join(([ids[k]] if ids else []) + cells))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_import_motive_with_ordered_joints(tmp_path: Path) -> None:
    """One joints row per commanded pose (degrees): every hold becomes a dataset row with
    the commanded q and the mean probe pose in the base, within the mocap noise; the
    dataset CSV is written."""
    rng = np.random.default_rng(41)
    sim = _simulated_session(rng, tmp_path)
    q_hold = np.asarray(sim["q_hold"])
    ids = [f"pose{k}" for k in range(q_hold.shape[0])]
    joints = _write_joints(
        tmp_path / "joints.csv",
        ["id"] + [f"q{j}_deg" for j in range(1, 7)],
        np.rad2deg(q_hold),
        ids,
    )
    out = tmp_path / "dataset.csv"
    result = import_motive(
        sim["take_path"],  # type: ignore[arg-type]
        base="base",
        probe="probe",
        joints_path=joints,
        out_path=out,
        T_probe_ee=sim["T_probe_ee"],  # type: ignore[arg-type]
    )
    ds = result.dataset
    assert len(ds) == q_hold.shape[0] and ds.ids == tuple(ids)
    np.testing.assert_allclose(ds.q, q_hold, atol=1e-12)
    T_true = np.asarray(sim["T_base_hold"])
    # base noise (averaged over the take) and probe noise over >= 100 samples per hold
    np.testing.assert_allclose(ds.T[:, :3, 3], T_true[:, :3, 3], atol=2e-5)
    ang = Rotation.from_matrix(np.swapaxes(T_true[:, :3, :3], 1, 2) @ ds.T[:, :3, :3]).magnitude()
    assert np.all(ang < 5e-5)
    assert result.base_spread_m < 2e-4
    assert len(result.plateaus) == q_hold.shape[0]
    assert np.all(result.poses.n_samples >= 100)
    np.testing.assert_array_equal(result.poses.n_samples, result.plateaus.n_samples)
    occluded = ~np.isfinite(result.take.rigid_body("probe").positions[:, 0])
    assert occluded.sum() == 3 and not np.any(result.plateaus.used[occluded])
    header = out.read_text().splitlines()[0]
    assert header.startswith("id,q1_rad") and "x_m" in header


def test_import_motive_with_timed_joints_and_offset(tmp_path: Path) -> None:
    """A continuous joint recording on another clock (t_s, radians) is matched by time
    overlap after time_offset_s; q is the mean over the joint plateau."""
    rng = np.random.default_rng(42)
    sim = _simulated_session(rng, tmp_path)
    t = np.asarray(sim["t"])
    q = np.asarray(sim["q"]) + rng.normal(0.0, 1e-6, np.shape(sim["q"]))
    joints = _write_joints(
        tmp_path / "joints_t.csv",
        ["t_s"] + [f"q{j}_rad" for j in range(1, 7)],
        np.c_[t[::2] - 90.0, q[::2]],  # 50 Hz, clock 90 s behind the take
    )
    result = import_motive(
        sim["take_path"],  # type: ignore[arg-type]
        base="base",
        probe="probe",
        joints_path=joints,
        T_probe_ee=sim["T_probe_ee"],  # type: ignore[arg-type]
        time_offset_s=90.0,
    )
    q_hold = np.asarray(sim["q_hold"])
    np.testing.assert_allclose(result.dataset.q, q_hold, atol=1e-6)
    np.testing.assert_array_equal(result.matched, np.arange(q_hold.shape[0]))
    np.testing.assert_allclose(
        result.dataset.T[:, :3, 3], np.asarray(sim["T_base_hold"])[:, :3, 3], atol=2e-5
    )
    with pytest.raises(InputError, match="time_offset_s"):
        import_motive(
            sim["take_path"],  # type: ignore[arg-type]
            base="base",
            probe="probe",
            joints_path=joints,
        )


def test_import_motive_reports_mismatch_moving_base_and_names(tmp_path: Path) -> None:
    """Too few joint rows, a base that moves, or unknown body names are InputErrors that
    say what was found."""
    rng = np.random.default_rng(43)
    sim = _simulated_session(rng, tmp_path, base_drift_m=5e-3)
    q_hold = np.asarray(sim["q_hold"])
    joints = _write_joints(tmp_path / "j.csv", [f"q{j}_rad" for j in range(1, 7)], q_hold[:-1])
    kw = {"base": "base", "probe": "probe", "joints_path": joints}
    with pytest.raises(InputError, match="moves by up to"):
        import_motive(sim["take_path"], **kw)  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"4 joint rows but 5 static probe poses.*s\)"):
        import_motive(sim["take_path"], static_base=False, **kw)  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"'robot_base'.*\['base', 'probe', 'other'\]"):
        import_motive(
            sim["take_path"],  # type: ignore[arg-type]
            base="robot_base",
            probe="probe",
            joints_path=joints,
        )
    bad = tmp_path / "bad.csv"
    bad.write_text("q1_rad,q2,q3_rad\n0,0,0\n")
    with pytest.raises(InputError, match="q2") as info:
        import_motive(sim["take_path"], base="base", probe="probe", joints_path=bad)  # type: ignore[arg-type]
    assert info.value.line == 1


def test_missing_file_is_an_input_error(tmp_path: Path) -> None:
    """A file that cannot be opened is an InputError naming it, not a bare OSError."""
    path = tmp_path / "absent.csv"
    err = _error(path)
    assert "cannot read" in str(err)


# ------------------------------------------------------------- issue 14: zeros are occlusions
def test_rigid_body_at_exactly_zero_is_an_occlusion(tmp_path: Path) -> None:
    """A rigid body written at 0, 0, 0 (or with an all-zero quaternion) is NaN, not a pose.

    Audit case of issue 14: some Motive exports write 0, 0, 0 for an occluded probe, and the
    import took it for a real pose at the world origin.
    """
    path = _one_body_file(
        tmp_path / "zeros.csv",
        [
            "0,0.00,0.0,0.0,0.0,1.0,0.1,0.2,0.3,0.0001",
            "1,0.01,0.0,0.0,0.0,1.0,0.0,0.0,0.0,0.0",  # occluded: position 0, 0, 0
            "2,0.02,0.0,0.0,0.0,0.0,0.1,0.2,0.3,0.0",  # occluded: quaternion 0, 0, 0, 0
            "3,0.03,0.0,0.0,0.0,1.0,0.0,0.2,0.0,0.0001",  # one zero axis is a real pose
        ],
    )
    body = read_motive_csv(path, up_axis="y").rigid_body("rb")
    hidden = np.array([False, True, True, False])
    assert np.all(np.isnan(body.positions[hidden]))
    assert np.all(np.isnan(body.quat_wxyz[hidden]))
    assert body.mean_marker_error is not None
    assert np.all(np.isnan(body.mean_marker_error[hidden]))
    assert np.all(np.isnan(body.transforms()[hidden, :3, :]))
    np.testing.assert_array_equal(body.positions[0], [0.1, -0.3, 0.2])
    np.testing.assert_array_equal(body.positions[3], [0.0, 0.0, 0.2])
    T_base = np.eye(4)
    T = probe_pose_in_base(T_base, body.transforms(), np.eye(4))
    assert np.all(np.isfinite(T[~hidden])) and np.all(np.isnan(T[hidden, :3, :]))


def test_zeros_are_kept_when_asked(tmp_path: Path) -> None:
    """``zeros_are_occlusions=False`` keeps a body that really sits at the world origin."""
    path = _one_body_file(
        tmp_path / "origin.csv",
        ["0,0.00,0.0,0.0,0.0,1.0,0.0,0.0,0.0,0.0", "1,0.01,0.0,0.0,0.0,1.0,0.0,0.0,0.0,0.0"],
    )
    body = read_motive_csv(path, zeros_are_occlusions=False).rigid_body("rb")
    np.testing.assert_array_equal(body.positions, np.zeros((2, 3)))
    np.testing.assert_array_equal(body.quat_wxyz, np.tile([1.0, 0.0, 0.0, 0.0], (2, 1)))


def test_marker_at_exactly_zero_is_an_occlusion(tmp_path: Path) -> None:
    """A measured marker written at 0, 0, 0 is NaN (the same export convention)."""
    rng = np.random.default_rng(14)
    take = _random_take(rng, n=6)
    path = tmp_path / "markers.csv"
    write_motive_csv(path, take)
    lines = path.read_text().splitlines()
    header = next(i for i, ln in enumerate(lines) if ln.startswith("Frame,"))
    names = lines[header - 3].split(",")  # the Name row (ID and component rows follow)
    comps = lines[header - 1].split(",")
    col = next(
        j for j, (n, c) in enumerate(zip(names, comps, strict=False))
        if n == "base:Marker1" and c == "Position" and lines[header - 4].split(",")[j] == "Marker"
    )  # fmt: skip
    cells = lines[header + 2].split(",")
    cells[col : col + 3] = ["0", "0", "0"]
    lines[header + 2] = ",".join(cells)
    path.write_text("\r\n".join(lines) + "\r\n")
    back = read_motive_csv(path)
    marker = back.rigid_body("base").markers["Marker1"]
    assert np.all(np.isnan(marker[1]))
    assert np.isfinite(marker[[0, 2]]).all()
