"""Several markers per row (``m1_x_m .. mK_z_m``): the CSV columns, the stacked problem, the fit."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import random_joints
from kincal.cli import app
from kincal.dataset import Dataset, dataset_to_csv_text, read_csv, write_csv
from kincal.errors import IdentifiabilityError, InputError
from kincal.identification import identify
from kincal.io.model_file import load_robot, save_robot
from kincal.kinematics import forward_kinematics
from kincal.markers import (
    MarkerProblem,
    identify_markers,
    initial_offsets,
    marker_parameter_names,
)
from kincal.model import Robot, default_identify_mask, identify_mask_from_spec
from kincal.robots import aria
from kincal.spatial import transform_from_xyz_rpy

#: offsets of markers 1..3 in the tool frame [m] (marker 1 is the tool point)
OFFSETS = np.array([[0.0, 0.0, 0.0], [0.06, 0.015, -0.02], [-0.035, 0.05, 0.012]])
SIGMA = 1e-4  # [m]


def nominal(*, base: bool = True) -> Robot:
    """ARIA with the position-only default mask, the tool point and optionally the base frame."""
    r = aria()
    mask = default_identify_mask(r.links, r.joint_types, base=base, tool=True,
                                 position_only=True, frames=np.r_[r.base, r.tool])  # fmt: skip
    return r.with_identify(mask)


def virtual(rng: np.random.Generator, nom: Robot) -> Robot:
    """The nominal robot with every identified parameter perturbed (5 mm / 5 deg), base far off."""
    p = nom.parameters.copy()
    m = nom.identify_mask
    p[m] += rng.uniform(-1, 1, int(m.sum())) * np.where(nom.is_length, 5e-3, np.deg2rad(5))[m]
    true = nom.with_parameters(p)
    if nom.identify_mask[5 * nom.n_joints : 5 * nom.n_joints + 6].all():
        true = true.with_base([1.2, -0.7, 0.4, 0.6, -0.4, 2.0])  # a camera frame metres away
    return true.with_tool(np.r_[0.01, -0.02, 0.09, true.tool[3:]])


def marker_points(robot: Robot, q: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Exact marker points (N, K, 3) of ``robot`` [m]."""
    T = forward_kinematics(robot, q)
    out: np.ndarray = T[:, None, :3, 3] + np.einsum("nij,kj->nki", T[:, :3, :3], offsets)
    return out


def test_point_jacobian_matches_central_differences() -> None:
    """The analytic Jacobian of every marker point (robot columns moved to the marker through
    the tool's rotation rows, and the offset columns) equals central differences, for every
    parameter of ARIA including the tool's rotation, base and tool frames, at a perturbed model."""
    rng = np.random.default_rng(3)
    r = aria()
    r = r.with_identify(np.ones(r.n_parameters, dtype=bool))
    r = r.with_parameters(r.parameters + rng.normal(0, 0.02, r.n_parameters))
    q = random_joints(r, rng, 7)
    M = marker_points(r, q, OFFSETS)
    M[2, 1] = np.nan  # an occluded cell
    prob = MarkerProblem(r, Dataset.from_markers(q, M), SIGMA)
    x = np.concatenate([r.parameters, OFFSETS[1:].ravel()])
    J = prob.point_jacobian(x)
    h = 1e-6
    for j in range(x.size):
        e = np.zeros(x.size)
        e[j] = h
        num = (prob.points(x + e) - prob.points(x - e)) / (2 * h)
        np.testing.assert_allclose(J[:, :, j], num, atol=2e-8, err_msg=prob.names[j])
    assert prob.n_obs == 7 * 3 - 1


def test_noise_free_three_markers_recover_robot_and_every_offset() -> None:
    """Noise-free virtual ARIA, 3 markers at different unknown offsets, position only, the base
    in a frame metres away: every method recovers the robot's identified parameters and every
    marker offset to 1e-9, starting from the closed-form frames and offsets."""
    rng = np.random.default_rng(11)
    nom = nominal()
    true = virtual(rng, nom)
    q = random_joints(nom, rng, 60)
    ds = Dataset.from_markers(q, marker_points(true, q, OFFSETS))
    for method in ("ols", "opt1", "opt2"):
        fit = identify_markers(nom, ds, method, sigma_pos=SIGMA)
        assert fit.success, (method, fit.result.message)
        np.testing.assert_allclose(fit.result.x, true.parameters[nom.identify_mask], atol=1e-9)
        np.testing.assert_allclose(fit.offsets, OFFSETS, atol=1e-9)
        assert fit.names == nom.identified_names + marker_parameter_names(3)
        assert fit.result.errors.shape == (3 * 60, 6)
        assert np.max(np.abs(fit.result.errors)) < 1e-9
        np.testing.assert_allclose(fit.robot.tool[:3], true.tool[:3], atol=1e-9)


def test_closed_form_start_is_close() -> None:
    """The closed-form start (base registration and least-squares offsets from the nominal FK)
    puts the offsets within a few mm of the truth, although the base is metres away."""
    rng = np.random.default_rng(12)
    nom = nominal()
    true = virtual(rng, nom)
    q = random_joints(nom, rng, 60)
    ds = Dataset.from_markers(q, marker_points(true, q, OFFSETS))
    start, off = initial_offsets(nom, ds)
    assert np.max(np.abs(off - OFFSETS)) < 0.02
    np.testing.assert_allclose(start.base[:3], true.base[:3], atol=0.03)


def test_monte_carlo_spread_matches_reported_standard_errors() -> None:
    """With noise (0.1 mm per coordinate) the reported standard errors are honest: over 60
    noisy repetitions the spread of every estimate (robot parameters and marker offsets) is
    within 30 % of the mean reported standard error, and the mean estimate is unbiased."""
    rng = np.random.default_rng(21)
    nom = nominal(base=False)
    true = virtual(rng, nom)
    q = random_joints(nom, rng, 50)
    exact = marker_points(true, q, OFFSETS)
    xs, ses = [], []
    for _ in range(60):
        ds = Dataset.from_markers(q, exact + rng.normal(0, SIGMA, exact.shape))
        fit = identify_markers(nom, ds, sigma_pos=SIGMA)
        assert fit.success
        xs.append(fit.x)
        ses.append(fit.standard_errors)
    x_true = np.concatenate([true.parameters[nom.identify_mask], OFFSETS[1:].ravel()])
    spread = np.std(xs, axis=0, ddof=1)
    se = np.mean(ses, axis=0)
    ratio = spread / se
    assert np.all((ratio > 0.7) & (ratio < 1.3)), dict(zip(fit.names, ratio.round(2), strict=True))
    bias = (np.mean(xs, axis=0) - x_true) / (se / math.sqrt(60))
    assert np.all(np.abs(bias) < 4.5)


def test_occluded_cells_drop_only_that_marker() -> None:
    """Occluded cells (empty in the CSV) remove that marker's residuals, not the pose: a file
    with 20 % of the cells empty reads with NaN there, gives one observation per visible cell,
    and still recovers everything to 1e-9; a row where every marker is occluded is refused."""
    rng = np.random.default_rng(31)
    nom = nominal(base=False)
    true = virtual(rng, nom)
    q = random_joints(nom, rng, 50)
    M = marker_points(true, q, OFFSETS)
    hide = rng.random((50, 3)) < 0.2
    hide[np.all(hide, axis=1), 1] = False
    hide[0] = [True, False, False]  # marker 1 (the tool point) occluded in a row
    M[hide] = np.nan
    ds = Dataset.from_markers(q, M)
    fit = identify_markers(nom, ds, sigma_pos=SIGMA)
    assert fit.success
    assert fit.observation_row.size == int((~hide).sum())
    np.testing.assert_allclose(fit.offsets, OFFSETS, atol=1e-9)
    np.testing.assert_allclose(fit.result.x, true.parameters[nom.identify_mask], atol=1e-9)
    assert np.all(np.isnan(ds.T[0, :3, 3]))  # T is marker 1, NaN where it is occluded
    assert any("occluded" in w for w in fit.result.warnings)
    bad = M.copy()
    bad[4] = np.nan
    with pytest.raises(ValueError, match="at least one visible marker"):
        Dataset.from_markers(q, bad)


def test_csv_round_trip_with_occlusions_units_and_reference(tmp_path: Path) -> None:
    """Marker columns round-trip through the CSV exactly (metres, millimetres), occluded cells
    stay empty and read back as NaN, and with a reference body the markers come back in the
    reference body's frame."""
    rng = np.random.default_rng(41)
    r = aria()
    q = random_joints(r, rng, 12)
    M = marker_points(r, q, OFFSETS)
    M[3, 2] = np.nan
    M[5, 0] = np.nan
    ds = Dataset.from_markers(q, M, ids=[f"p{i}" for i in range(12)])
    for mm in (False, True):
        path = tmp_path / f"m{mm}.csv"
        write_csv(path, ds, r, mm=mm)
        header = path.read_text().splitlines()[0].split(",")
        unit = "mm" if mm else "m"
        assert header[7:] == [f"m{k}_{s}_{unit}" for k in (1, 2, 3) for s in "xyz"]
        back = read_csv(path, r)
        assert back.n_markers == 3 and not back.has_orientation
        np.testing.assert_array_equal(np.isnan(back.markers), np.isnan(M))
        np.testing.assert_allclose(back.markers, M, rtol=1e-15, atol=1e-15)
        np.testing.assert_array_equal(back.q, q)
        assert back.ids == ds.ids
    T_ref = transform_from_xyz_rpy(np.array([0.3, -0.2, 0.1]), np.array([0.2, -0.1, 0.7]))
    T_refs = np.tile(T_ref, (12, 1, 1))
    path = tmp_path / "ref.csv"
    path.write_text(dataset_to_csv_text(ds, r, reference=T_refs))
    assert "ref_x_m" in path.read_text().splitlines()[0]
    back = read_csv(path, r)
    np.testing.assert_allclose(back.markers, M, atol=1e-14)
    sub = back.subset([1, 3])
    assert sub.markers is not None and sub.markers.shape == (2, 3, 3)


def test_csv_marker_header_and_cell_errors(tmp_path: Path) -> None:
    """Bad marker columns are refused with line and column: a missing coordinate, a gap in the
    numbering, a missing unit, marker columns mixed with the pose columns, a partly empty
    marker and a row where every marker is occluded."""
    r = aria()
    q = "0.1,0.2,0.3,0.1,0.2,0.3"
    head = ",".join(f"q{j}_rad" for j in range(1, 7))

    def problems(header: str, *rows: str) -> str:
        p = tmp_path / "bad.csv"
        p.write_text("\n".join([f"{head},{header}", *(f"{q},{row}" for row in rows)]) + "\n")
        with pytest.raises(InputError) as exc:
            read_csv(p, r)
        return str(exc.value)

    assert "m2_z_m" in problems("m1_x_m,m1_y_m,m1_z_m,m2_x_m,m2_y_m", "0.1,0.2,0.3,0.1,0.2")
    assert "missing marker(s) m2_x_m" in problems("m1_x_m,m1_y_m,m1_z_m,m3_x_m,m3_y_m,m3_z_m",
                                                  "0.1,0.2,0.3,0.1,0.2,0.3")  # fmt: skip
    assert "has no unit" in problems("m1_x,m1_y_m,m1_z_m", "0.1,0.2,0.3")
    assert "replace the measured pose" in problems("m1_x_m,m1_y_m,m1_z_m,x_m,y_m,z_m",
                                                   "0.1,0.2,0.3,0.1,0.2,0.3")  # fmt: skip
    msg = problems("m1_x_m,m1_y_m,m1_z_m,m2_x_mm,m2_y_mm,m2_z_mm", "0.1,0.2,0.3,100,,200")
    assert "line 2, column 'm2_y_mm': empty cell" in msg
    msg = problems("m1_x_m,m1_y_m,m1_z_m,m2_x_mm,m2_y_mm,m2_z_mm", ",,,,,")
    assert "line 2: every marker is occluded" in msg


def test_identify_refuses_marker_data_and_markers_refuse_pose_data() -> None:
    """The single-body ``identify`` refuses a marker dataset (it would fit marker 1 alone), and
    ``identify_markers`` refuses a dataset without markers, each naming the right function."""
    rng = np.random.default_rng(51)
    r = aria()
    q = random_joints(r, rng, 30)
    ds = Dataset.from_markers(q, marker_points(r, q, OFFSETS))
    with pytest.raises(InputError, match="identify_markers"):
        identify(r, ds)
    with pytest.raises(InputError, match=r"kincal.identification.identify"):
        identify_markers(r, Dataset.simulate(r, q))


def test_marker_never_seen_is_named_and_one_seen_once_is_warned() -> None:
    """A marker occluded in every row leaves its offset unidentifiable: the rank check raises
    naming it. A marker seen in one row is fitted exactly by its own offset (it adds nothing):
    the fit says so in a warning."""
    rng = np.random.default_rng(61)
    nom = nominal(base=False)
    q = random_joints(nom, rng, 40)
    M = marker_points(nom, q, OFFSETS)
    M[:, 2] = np.nan
    with pytest.raises(IdentifiabilityError, match="marker3"):
        identify_markers(nom, Dataset.from_markers(q, M), sigma_pos=SIGMA)
    M[0, 2] = marker_points(nom, q[:1], OFFSETS)[0, 2]
    fit = identify_markers(nom, Dataset.from_markers(q, M), sigma_pos=SIGMA)
    assert any("marker 3 is seen in 1 row" in w for w in fit.result.warnings)


def test_tool_rotation_is_named_redundant_and_dropped_on_request() -> None:
    """With ``default+base+tool`` the tool's rotation is redundant with the marker offsets for
    points: the rank check raises naming ``tool_rx``; with ``drop_unidentifiable`` the rotation
    is fixed at nominal and the rest (offsets included) recovered to 1e-9."""
    rng = np.random.default_rng(65)
    r = aria()
    nom = r.with_identify(identify_mask_from_spec("default+base+tool", r))
    true = virtual(rng, nom).with_tool(np.r_[0.01, -0.02, 0.09, 0.0, 0.0, 0.0])
    q = random_joints(nom, rng, 40)
    ds = Dataset.from_markers(q, marker_points(true, q, OFFSETS))
    with pytest.raises(IdentifiabilityError, match="tool_r"):
        identify_markers(nom, ds, sigma_pos=SIGMA)
    fit = identify_markers(nom, ds, sigma_pos=SIGMA, drop_unidentifiable=True)
    assert {"tool_rx", "tool_ry", "tool_rz"} <= set(fit.result.dropped)
    assert not any(n.startswith("marker") for n in fit.result.dropped)
    assert fit.success
    np.testing.assert_allclose(fit.offsets, OFFSETS, atol=1e-9)
    kept = fit.result.robot.identify_mask
    np.testing.assert_allclose(fit.result.robot.parameters[kept], true.parameters[kept], atol=1e-9)


@pytest.mark.parametrize("spec", ["default", "default+tool_rx"])
def test_rank_check_names_robot_parameters_not_offsets(spec: str, tmp_path: Path) -> None:
    """Points carry the turn of the end-effector body only through the marker offsets, so with
    the full-pose ``default`` mask (``theta6``, ``alpha6``, ..., and here ``tool_rx``) some
    robot parameters are aliased with the offsets. The rank check keeps the offsets (unknown,
    with no nominal value to fall back on) and names the robot's parameters, ``tool_rx`` with the
    reason; before, it named ``marker3_y, marker3_z``, which nobody can drop (and
    ``drop_unidentifiable`` refused). With ``drop_unidentifiable`` the named parameters are
    fixed at nominal, and on a truth where they are nominal every other parameter and offset
    is recovered to 1e-9."""
    rng = np.random.default_rng(67)
    r = aria()
    nom = r.with_identify(identify_mask_from_spec(spec, r))
    true = virtual(rng, nom).with_tool(r.tool)
    q = random_joints(nom, rng, 40)
    ds = Dataset.from_markers(q, marker_points(true, q, OFFSETS))
    with pytest.raises(IdentifiabilityError) as info:
        identify_markers(nom, ds, sigma_pos=SIGMA)
    lost = info.value.identifiability.unidentifiable
    assert lost and not any(n.startswith("marker") for n in lost), lost
    assert ("tool_rx" in lost) == (spec == "default+tool_rx")
    if spec == "default+tool_rx":
        assert "rotation of the tool is redundant with the marker offsets" in str(info.value)
    assert "only turn the end-effector body about the tool point" in str(info.value)
    # kincal calibrate --identify SPEC says the same (exit 4, the robot's names, no offset)
    data = tmp_path / "markers.csv"
    write_csv(data, ds, nom)
    res = CliRunner().invoke(app, ["calibrate", str(data), "--robot", "aria", "--identify", spec,
                                   "--out-dir", str(tmp_path / "cal")])  # fmt: skip
    assert res.exit_code == 4, res.output
    assert all(f"{n} is not identifiable" in res.output for n in lost), res.output
    assert "marker3_y is not identifiable" not in res.output
    # a truth the data can tell from nominal (the named parameters nominal): dropping them
    # recovers every kept parameter and every offset
    true = true.with_parameters({n: nom.parameter(n) for n in lost})
    ds = Dataset.from_markers(q, marker_points(true, q, OFFSETS))
    fit = identify_markers(nom, ds, sigma_pos=SIGMA, drop_unidentifiable=True)
    assert set(fit.result.dropped) == set(lost) and fit.success
    np.testing.assert_allclose(fit.offsets, OFFSETS, atol=1e-9)
    kept = fit.result.robot.identify_mask
    np.testing.assert_allclose(fit.result.robot.parameters[kept], true.parameters[kept], atol=1e-9)


def test_three_markers_reduce_standard_errors_vs_one() -> None:
    """Information only adds: with the same 40 poses, 3 markers give a formal standard error no
    larger than marker 1 alone for every robot parameter (the offsets of markers 2 and 3 are
    extra unknowns), and a clearly smaller one for most (the numbers go in docs/conventions.md)."""
    rng = np.random.default_rng(71)
    nom = nominal()
    true = virtual(rng, nom)
    q = random_joints(nom, rng, 40)
    M = marker_points(true, q, OFFSETS)
    one = identify_markers(nom, Dataset.from_markers(q, M[:, :1]), sigma_pos=SIGMA)
    three = identify_markers(nom, Dataset.from_markers(q, M), sigma_pos=SIGMA)
    assert one.success and three.success and one.result.names == three.result.names
    ratio = three.result.standard_errors_formal / one.result.standard_errors_formal
    assert np.all(ratio <= 1.0 + 1e-9)
    assert np.median(ratio) < 0.8


def test_cli_calibrate_on_a_marker_csv(tmp_path: Path) -> None:
    """``kincal calibrate`` on a marker CSV (with occluded cells and 0.05 mm noise) identifies
    the robot and the offsets: exit 0, calibration.json records every marker offset with its
    standard error and the fixture note, model.yaml carries the tool = marker 1 and the note;
    ``kincal validate`` of that model on marker data uses the recorded offsets (exit 0, the
    noise level), and refuses a model without them (exit 2)."""
    rng = np.random.default_rng(81)
    nom = nominal(base=False)
    true = virtual(rng, nom)
    model_path = tmp_path / "nominal.yaml"
    save_robot(nom, model_path)
    q = random_joints(nom, rng, 50)
    M = marker_points(true, q, OFFSETS) + rng.normal(0, 5e-5, (50, 3, 3))
    M[rng.random((50, 3)) < 0.1] = np.nan
    M[np.all(np.isnan(M), axis=(1, 2)), 0] = marker_points(true, q, OFFSETS)[
        np.all(np.isnan(M), axis=(1, 2)), 0
    ]
    data = tmp_path / "markers.csv"
    write_csv(data, Dataset.from_markers(q, M), nom, mm=True)
    out = tmp_path / "cal"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = CliRunner().invoke(app, ["calibrate", str(data), "--robot", str(model_path),
                                       "--sigma-pos-mm", "0.05", "--out-dir", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    rec = json.loads((out / "calibration.json").read_text())
    assert rec["environment"]["numpy"] == np.__version__  # what it was computed with
    best = rec["results"][rec["best_method"]]
    offsets = np.array([m["offset_m"] for m in best["markers"]["offsets"]])
    se = np.array([m["standard_error_m"] for m in best["markers"]["offsets"]])
    assert offsets.shape == (3, 3)
    assert np.all(np.abs(offsets - OFFSETS) < 5 * se + 1e-12)
    assert "measurement fixtures" in rec["markers_note"]
    cal = load_robot(out / "model.yaml")
    assert np.max(np.abs(cal.tool[:3] - true.tool[:3])) < 1e-3
    assert "not part of the controller model" in cal.metadata["calibration"]["markers"]["note"]
    # kincal validate on marker data: the recorded offsets; per-pose RMS over visible markers
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = CliRunner().invoke(app, ["validate", str(data), "--robot", str(out / "model.yaml"),
                                       "--json"])  # fmt: skip
        assert res.exit_code == 0, res.output
        assert "the data this model was calibrated on" in res.stderr  # in-sample, and said so
        rms = json.loads(res.stdout)["statistics"]["position_m"]["rms"]
        assert 5e-5 < rms < 1.2e-4  # the 0.05 mm noise per coordinate, fitted
        res = CliRunner().invoke(app, ["validate", str(data), "--robot", str(model_path)])
        assert res.exit_code == 2 and "marker offsets" in res.output
        # --robust is available on marker data now (it was refused, exit 2): clean data, no row
        # is left out
        res = CliRunner().invoke(app, ["calibrate", str(data), "--robot", str(model_path),
                                       "--sigma-pos-mm", "0.05", "--method", "ols", "--robust",
                                       "--out-dir", str(tmp_path / "r")])  # fmt: skip
        assert res.exit_code == 0, res.output
        robust = json.loads((tmp_path / "r" / "calibration.json").read_text())
        assert robust["outlier_test"]["ols"]["rows"] == []
