"""``kincal validate --iso9283`` on repeated visits of commanded poses (ISO 9283-style AP/RP)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
from typer.testing import CliRunner

from kincal.cli import app
from kincal.dataset import Dataset, write_csv
from kincal.fixture import aria_table2, reach
from kincal.io.model_file import save_robot
from kincal.kinematics import forward_kinematics
from kincal.markers import offset_transforms
from kincal.model import Robot
from kincal.robots import aria


def _repeated(tmp_path: Path, bias_m: np.ndarray, visits: int = 5) -> Path:
    """Each Table 2 slot visited ``visits`` times; the measured position is the model's plus a
    fixed bias, and one visit per slot is displaced by +-0.2 mm along z (spread)."""
    robot = aria()
    q = reach(robot, aria_table2()).q
    Q = np.repeat(q, visits, axis=0)
    T = forward_kinematics(robot, Q)
    T[:, :3, 3] += bias_m
    spread = np.tile(np.array([0.2e-3, -0.2e-3] + [0.0] * (visits - 2)), q.shape[0])
    T[:, 2, 3] += spread
    ids = [f"slot{k + 1}" for k in range(q.shape[0]) for _ in range(visits)]
    path = tmp_path / "repeated.csv"
    write_csv(path, Dataset(q=Q, T=T, ids=ids), robot)
    return path


def test_iso9283_reports_the_bias_and_the_repeatability(tmp_path: Path) -> None:
    """AP_P is the distance of the mean attained position to the commanded one (the bias, here
    0.3 mm); RP_l = mean(l) + 3 S_l of the distances to the mean attained position, by hand:
    l = (0.2, 0.2, 0, 0, 0) mm, mean 0.08 mm, S_l = sqrt(0.048 / 4) mm -> RP_l = 0.4086 mm."""
    bias = np.array([0.3e-3, 0.0, 0.0])
    data = _repeated(tmp_path, bias)
    res = CliRunner().invoke(app, ["validate", str(data), "--robot", "aria", "--iso9283", "--json"])
    assert res.exit_code == 0, res.output
    # three visits per slot read exactly alike here (no noise): flagged, and read as given
    assert "repeat an earlier row in every value" in res.stderr
    rows = json.loads(res.stdout)["iso9283_style"]["per_pose"]
    assert len(rows) == 10
    l = np.array([0.2, 0.2, 0.0, 0.0, 0.0])
    rp = l.mean() + 3 * l.std(ddof=1)
    for r in rows:
        assert abs(r["AP_P_mm"] - 0.3) < 1e-9
        assert abs(r["RP_l_mm"] - rp) < 1e-9
        assert abs(r["AP_a_deg"]) < 1e-9
    table = CliRunner().invoke(app, ["validate", str(data), "--robot", "aria", "--iso9283"],
                               terminal_width=200)  # fmt: skip
    assert (
        table.exit_code == 0
        and "AP_P [mm]" in table.output
        and "not a certification" in table.output
    )


def test_iso9283_needs_repeated_ids(tmp_path: Path) -> None:
    """Without repeated ids the option is a bad-input error (exit 2)."""
    robot = aria()
    q = reach(robot, aria_table2()).q
    path = tmp_path / "once.csv"
    write_csv(path, Dataset.simulate(robot, q), robot)
    res = CliRunner().invoke(app, ["validate", str(path), "--robot", "aria", "--iso9283"])
    assert res.exit_code == 2
    assert "repeated visits" in res.stderr


# -- marker, body and position-only data ---------------------------------------------------
#: offsets of markers 1..3 (marker 1 is the tool point) and of bodies 1..2 (body 1 is the tool
#: frame; [x, y, z] [m] and a rotation vector [rad]) in the tool frame
MARKERS = np.array([[0.0, 0.0, 0.0], [0.06, 0.015, -0.02], [-0.035, 0.05, 0.012]])
BODIES = np.array([[0.0] * 6, [0.06, 0.015, -0.02, 0.3, -1.2, 0.5]])
VISITS = 5


def _model(tmp_path: Path, calibration: dict[str, object]) -> tuple[Robot, Path]:
    """ARIA with the offsets a calibration on marker or body data records in its model.yaml."""
    robot = dataclasses.replace(aria(), metadata={"calibration": calibration})
    path = tmp_path / "model.yaml"
    save_robot(robot, path)
    return robot, path


def _visits(robot: Robot) -> tuple[np.ndarray, list[str]]:
    """Each Table 2 slot visited VISITS times: joints (50, 6) and ids."""
    q = np.repeat(reach(robot, aria_table2()).q, VISITS, axis=0)
    return q, [f"slot{k + 1}" for k in range(q.shape[0] // VISITS) for _ in range(VISITS)]


def _iso(data: Path, model: Path) -> tuple[int, dict[str, Any], str]:
    res = CliRunner().invoke(app, ["validate", str(data), "--robot", str(model), "--iso9283",
                                   "--json"])  # fmt: skip
    return res.exit_code, (json.loads(res.stdout) if res.exit_code == 0 else {}), res.stderr


ANGLES = ("AP_a_deg", "AP_b_deg", "AP_c_deg", "RP_a_deg", "RP_b_deg", "RP_c_deg")


def test_iso9283_on_markers_uses_marker_1_where_it_is_visible(tmp_path: Path) -> None:
    """On marker data AP/RP are those of marker 1, the tool point, on the rows where it is
    visible (here marker 1 is biased 0.3 mm along x and occluded in one visit; markers 2 and 3,
    off by 5 mm, do not enter): AP_P = 0.3 mm, that id counts 4 visits, the occluded row is named,
    and there are no angles (marker data have no orientation; before, marker 1's identity
    placeholder rotation gave AP_a of about 150 deg, and an occluded marker 1 failed with
    "T_attained: every value must be finite")."""
    robot, model = _model(tmp_path, {"markers": {"offsets_m": MARKERS.tolist()}})
    q, ids = _visits(robot)
    T = forward_kinematics(robot, q)
    M = T[:, None, :3, 3] + np.einsum("nij,kj->nki", T[:, :3, :3], MARKERS)
    M[:, 0, 0] += 0.3e-3
    M[:, 1:, 1] += 5e-3
    M[3, 0] = np.nan  # slot1, visit 4: marker 1 occluded
    data = tmp_path / "markers.csv"
    write_csv(data, Dataset.from_markers(q, M, ids=ids), robot)
    code, out, err = _iso(data, model)
    assert code == 0, err
    iso = out["iso9283_style"]
    assert iso["rows_used"] == 49 and iso["left_out"] == ["line 5, id 'slot1'"]
    assert iso["measured"].startswith("marker 1 (the tool point)")
    assert {r["pose_id"]: r["n"] for r in iso["per_pose"] if r["n"] != VISITS} == {"slot1": 4}
    for r in iso["per_pose"]:
        assert abs(r["AP_P_mm"] - 0.3) < 1e-9 and abs(r["RP_l_mm"]) < 1e-9
        assert all(r[k] is None for k in ANGLES)
    table = CliRunner().invoke(app, ["validate", str(data), "--robot", str(model), "--iso9283"],
                               terminal_width=200)  # fmt: skip
    assert table.exit_code == 0 and "marker 1 (the tool point)" in table.output


def test_iso9283_on_markers_refuses_an_id_with_marker_1_seen_once(tmp_path: Path) -> None:
    """An id whose marker 1 is visible in fewer than 2 visits has no repeatability: exit 2,
    naming the id and its lines."""
    robot, model = _model(tmp_path, {"markers": {"offsets_m": MARKERS.tolist()}})
    q, ids = _visits(robot)
    T = forward_kinematics(robot, q)
    M = T[:, None, :3, 3] + np.einsum("nij,kj->nki", T[:, :3, :3], MARKERS)
    M[6:10, 0] = np.nan  # slot2: marker 1 visible in its first visit only
    data = tmp_path / "markers.csv"
    write_csv(data, Dataset.from_markers(q, M, ids=ids), robot)
    code, _, err = _iso(data, model)
    assert code == 2
    assert "id 'slot2' has 1 visit(s)" in err and "lines 7, 8, 9, 10, 11" in err, err


def test_iso9283_on_bodies_uses_body_1_where_it_is_measured(tmp_path: Path) -> None:
    """On body data AP/RP are those of body 1, the tool frame, on the rows where it is measured:
    body 1 biased by 0.3 mm along x and 0.01 rad about the base z axis, missing in one visit,
    body 2 off by 0.1 rad (not used): AP_P = 0.3 mm and AP_c = 0.01 rad."""
    robot, model = _model(tmp_path, {"bodies": {"offsets": BODIES.tolist()}})
    q, ids = _visits(robot)
    B = forward_kinematics(robot, q)[:, None] @ offset_transforms(BODIES)[None]
    c, s = np.cos(0.01), np.sin(0.01)
    B[:, 0, :3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ B[:, 0, :3, :3]
    B[:, 0, 0, 3] += 0.3e-3
    B[:, 1, :3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(0.1), -np.sin(0.1)],
                                [0.0, np.sin(0.1), np.cos(0.1)]]) @ B[:, 1, :3, :3]  # fmt: skip
    B[12, 0] = np.nan  # slot3, visit 3: body 1 missing
    data = tmp_path / "bodies.csv"
    write_csv(data, Dataset.from_bodies(q, B, ids=ids), robot)
    code, out, err = _iso(data, model)
    assert code == 0, err
    iso = out["iso9283_style"]
    assert iso["rows_used"] == 49 and iso["left_out"] == ["line 14, id 'slot3'"]
    assert iso["measured"].startswith("body 1 (the tool frame)")
    assert {r["pose_id"]: r["n"] for r in iso["per_pose"] if r["n"] != VISITS} == {"slot3": 4}
    for r in iso["per_pose"]:
        assert abs(r["AP_P_mm"] - 0.3) < 1e-9
        assert abs(r["AP_c_deg"] - np.degrees(0.01)) < 1e-9
        assert abs(r["AP_a_deg"]) < 1e-9 and abs(r["AP_b_deg"]) < 1e-9


def test_iso9283_on_position_only_poses_has_no_angles(tmp_path: Path) -> None:
    """Position-only pose data (x_m, y_m, z_m) give AP_P and RP_l, and no angles (before, the
    placeholder rotation gave angles of up to 180 deg at exit 0)."""
    robot = aria()
    q, ids = _visits(robot)
    T = forward_kinematics(robot, q)
    T[:, 0, 3] += 0.3e-3
    data = tmp_path / "points.csv"
    write_csv(data, Dataset(q=q, T=T, has_orientation=False, ids=ids), robot)
    code, out, err = _iso(data, Path("aria"))
    assert code == 0, err
    assert out["iso9283_style"]["measured"] == "the measured position"
    for r in out["iso9283_style"]["per_pose"]:
        assert abs(r["AP_P_mm"] - 0.3) < 1e-9
        assert all(r[k] is None for k in ANGLES)


def test_iso9283_names_an_id_visited_once(tmp_path: Path) -> None:
    """On pose data an id visited once among repeated ones is refused (exit 2) naming the id
    and its line."""
    robot = aria()
    q, ids = _visits(robot)
    ids[7:10] = ["slot2b"] * 3
    ids[10] = "once"
    data = tmp_path / "poses.csv"
    write_csv(data, Dataset.simulate(robot, q, ids=ids), robot)
    code, _, err = _iso(data, Path("aria"))
    assert code == 2
    assert "id 'once' has 1 visit(s) where it is measured (lines 12)" in err, err
