"""examples/calibrate_talos_mocap.py on the real TALOS Qualisys sessions (skipped without them).

Run with ``-s`` to see the tables the example prints (the figures of docs/workflow.md).
"""

from __future__ import annotations

import csv
import runpy
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import TALOS_MOCAP, TALOS_URDF, needs_talos

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "calibrate_talos_mocap.py"
MOCAP, URDF = TALOS_MOCAP, TALOS_URDF

pytestmark = needs_talos("the TALOS example")

#: the README of the data set: the 14 flipped rows of 1418 (upstream's rule re-run), none in 1354
README_FLIPPED_1418 = {9, 10, 11, 14, 20, 22, 23, 28, 30, 43, 52, 57, 58, 64}


@pytest.fixture(scope="module")
def example() -> dict[str, Any]:
    return runpy.run_path(str(EXAMPLE), run_name="example")


@pytest.fixture(scope="module")
def results(example: dict[str, Any], tmp_path_factory: pytest.TempPathFactory) -> Any:
    out = example["main"](tmp_path_factory.mktemp("talos"))
    return out


def test_flipped_rows_are_the_readmes(results: Any) -> None:
    """The rule (frames-only fit, rows the outlier machinery leaves out with an orientation
    residual over 45 deg) finds exactly the README's 14 rows of 1418 and none of 1354, each
    rotated by about 90 or 180 deg."""
    assert results["1354"]["flipped"] == []
    found = {int(s.removeprefix("plateau")) for s in results["1418"]["flipped"]}
    assert found == README_FLIPPED_1418
    for angle in results["1418"]["flipped_deg"]:
        assert 80.0 < angle < 100.0 or 165.0 < angle <= 180.0, angle


def test_conversion_is_waist_inverse_times_endeffector(
    example: dict[str, Any], tmp_path: Path
) -> None:
    """The dataset CSV holds T_waist^-1 T_ee, computed here independently with scipy's
    scalar-last quaternions, and the joints in the model's order."""
    side, path = example["SESSIONS"]["1418"]
    robot = example["talos_arm"](side)
    data = example["convert_session"](path, robot, tmp_path / "d.csv")
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(data) == len(rows) == 39
    rng = np.random.default_rng(3)
    for k in rng.choice(len(rows), 5, replace=False):
        r = rows[k]

        def pose(body: str, r: dict[str, str] = r) -> np.ndarray:
            T = np.eye(4)
            T[:3, :3] = Rotation.from_quat([float(r[f"{body}_q{a}"]) for a in "xyzw"]).as_matrix()
            T[:3, 3] = [float(r[f"{body}_{a}"]) for a in "xyz"]
            return T

        np.testing.assert_allclose(data.T[k], np.linalg.inv(pose("waist")) @ pose("endeffector"),
                                   atol=1e-12)  # fmt: skip
        assert data.q[k, 0] == float(r["torso_1_joint"])
        assert data.q[k, 2] == float(r["arm_right_1_joint"])
        assert data.q[k, 8] == float(r["arm_right_7_joint"])


def test_declared_noise_comes_from_the_files_columns(example: dict[str, Any]) -> None:
    """sigma_pos is the RMS over rows of sqrt(s_ee^2/n_ee + s_waist^2/n_waist) (recomputed)."""
    _, path = example["SESSIONS"]["1354"]
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    se = [
        (float(r["endeffector_std_mm"]) ** 2 / float(r["n_endeffector"])
         + float(r["waist_std_mm"]) ** 2 / float(r["n_waist"])) * 1e-6
        for r in rows
    ]  # fmt: skip
    noise = example["declared_noise"](path)
    assert noise.sigma_pos == pytest.approx(np.sqrt(np.mean(se)), rel=1e-12)
    assert noise.sigma_rot == pytest.approx(noise.sigma_pos / example["BODY_RADIUS"])


def test_kfold_figures(results: Any, example: dict[str, Any]) -> None:
    """Every fit and every fold converges; the joint offsets and the default set each lower the
    held-out position RMSE of the frames-only model; every step is timed; the tables print."""
    for session, r in results.items():
        print("\n" + example["report"](r))
        sets = r["sets"]
        assert list(sets) == ["a_frames", "b_offsets", "c_default"]
        for s in sets.values():
            assert s["status"] == "converged"
            assert s["kfold_statuses"] == ["converged"] * 5, session
            assert s["gate"] in ("ok", "poor_fit", "implausible_parameters", "ill_conditioned")
            assert np.isfinite(s["kfold_pos_mm"]) and np.isfinite(s["kfold_rot_deg"])
        assert sets["b_offsets"]["kfold_pos_mm"] < sets["a_frames"]["kfold_pos_mm"]
        assert sets["c_default"]["kfold_pos_mm"] < sets["a_frames"]["kfold_pos_mm"]
        assert sets["c_default"]["fit_pos_mm"] < sets["b_offsets"]["fit_pos_mm"]
        # the residuals of the frames-only model are far beyond the data's repeatability
        assert sets["a_frames"]["gate"] == "poor_fit"
        for step in ("import_urdf", "convert", "find_flipped", "fit_c_default", "kfold_c_default"):
            assert r["times_s"][step] >= 0.0
