"""Several full-pose bodies per row (pose columns and ``b2_x_m ..``): the CSV columns, the stacked
pose problem, the fit, its standard errors and the CLI."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from conftest import random_joints
from kincal.cli import app
from kincal.dataset import Dataset, dataset_to_csv_text, read_csv, write_csv
from kincal.errors import InputError
from kincal.identification import identify
from kincal.io.model_file import load_robot, save_robot
from kincal.io.motive import R_ZUP_YUP, MotiveRigidBody, MotiveTake, write_motive_csv
from kincal.kinematics import forward_kinematics
from kincal.markers import (
    MarkerProblem,
    body_parameter_names,
    identify_markers,
    initial_offsets,
    offset_transforms,
)
from kincal.model import Robot, default_identify_mask
from kincal.robots import aria
from kincal.spatial import pose_error, transform_from_xyz_rpy

#: offsets of bodies 1..3 from the tool frame, [x, y, z] [m] and a rotation vector [rad]; body 1
#: is the tool frame; body 3 is turned by about 150 deg (far from any small-angle regime)
OFFSETS = np.array(
    [
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.06, 0.015, -0.02, 0.3, -1.2, 0.5],
        [-0.035, 0.05, 0.012, 1.5, 1.2, -1.5],
    ]
)
SIGMA_POS = 1e-4  # [m]
SIGMA_ROT = math.radians(0.02)  # [rad]


def nominal(*, base: bool = True) -> Robot:
    """ARIA with the full-pose default mask, the tool frame and optionally the base frame."""
    r = aria()
    mask = default_identify_mask(r.links, r.joint_types, base=base, tool=True,
                                 frames=np.r_[r.base, r.tool])  # fmt: skip
    return r.with_identify(mask)


def virtual(rng: np.random.Generator, nom: Robot) -> Robot:
    """The nominal robot with every identified parameter perturbed (5 mm / 3 deg), base far off."""
    p = nom.parameters.copy()
    m = nom.identify_mask
    p[m] += rng.uniform(-1, 1, int(m.sum())) * np.where(nom.is_length, 5e-3, np.deg2rad(3))[m]
    true = nom.with_parameters(p)
    if nom.identify_mask[5 * nom.n_joints : 5 * nom.n_joints + 6].all():
        true = true.with_base([1.2, -0.7, 0.4, 0.6, -0.4, 2.0])  # a camera frame metres away
    return true.with_tool(np.r_[0.01, -0.02, 0.09, true.tool[3:]])


def body_poses(robot: Robot, q: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Exact body poses (N, K, 4, 4) of ``robot`` [m]."""
    out: np.ndarray = forward_kinematics(robot, q)[:, None] @ offset_transforms(offsets)[None]
    return out


def noisy(rng: np.random.Generator, B: np.ndarray) -> np.ndarray:
    """Body poses with Gaussian noise: SIGMA_POS per coordinate, SIGMA_ROT per rotation-vector
    component (a left perturbation, as the pose error)."""
    out = B.copy()
    out[..., :3, 3] += rng.normal(0, SIGMA_POS, (*B.shape[:-2], 3))
    dR = Rotation.from_rotvec(rng.normal(0, SIGMA_ROT, (B.shape[0] * B.shape[1], 3))).as_matrix()
    out[..., :3, :3] = dR.reshape((*B.shape[:2], 3, 3)) @ B[..., :3, :3]
    return out


def test_pose_jacobian_matches_central_differences() -> None:
    """The analytic Jacobian of every body pose (robot columns moved to the body origin, offset
    translation and rotation-vector columns) equals central differences on the manifold
    (``pose_error(T(x + h), T(x - h)) / 2h``), for every parameter of ARIA including base and
    tool frames, at a perturbed model; and the residual Jacobian (log-map rows through
    ``Jr^-1``) equals central differences of the residuals where the errors are not small."""
    rng = np.random.default_rng(3)
    r = aria()
    r = r.with_identify(np.ones(r.n_parameters, dtype=bool))
    r = r.with_parameters(r.parameters + rng.normal(0, 0.02, r.n_parameters))
    q = random_joints(r, rng, 7)
    B = body_poses(r, q, OFFSETS)
    B[2, 1] = np.nan  # a missing body
    B[4, 0] = np.nan
    prob = MarkerProblem(r, Dataset.from_bodies(q, B), SIGMA_POS, SIGMA_ROT)
    assert prob.n_obs == 7 * 3 - 2
    x = np.concatenate([r.parameters, OFFSETS[1:].ravel()])
    assert prob.names[-12:] == body_parameter_names(3)
    J = prob.model_jacobian(x)
    h = 1e-6
    for j in range(x.size):
        e = np.zeros(x.size)
        e[j] = h
        num = pose_error(prob.poses(x + e), prob.poses(x - e)) / (2 * h)
        np.testing.assert_allclose(J[:, :, j], num, atol=2e-8, err_msg=prob.names[j])
    # residual Jacobian at a point with errors of ~0.1 rad (the Jr^-1 factor matters there)
    x1 = x + rng.normal(0, 0.05, x.size)
    r0, Jr = prob.residuals_and_jacobian(x1)
    scale = np.abs(r0).max()
    for j in range(x.size):
        e = np.zeros(x.size)
        e[j] = h
        num = (prob.residuals(x1 + e) - prob.residuals(x1 - e)) / (2 * h)
        np.testing.assert_allclose(Jr[:, j] / scale, num / scale, atol=1e-6,
                                   err_msg=prob.names[j])  # fmt: skip


def test_noise_free_three_bodies_recover_robot_and_every_offset() -> None:
    """Noise-free virtual ARIA, 3 bodies (one the tool frame, two at unknown 6-D offsets, one
    turned by ~150 deg), the base in a frame metres away, the tool frame unknown too: every
    method recovers the robot's identified parameters and every body offset to 1e-9, from the
    closed-form start."""
    rng = np.random.default_rng(11)
    nom = nominal()
    true = virtual(rng, nom)
    q = random_joints(nom, rng, 30)
    ds = Dataset.from_bodies(q, body_poses(true, q, OFFSETS))
    for method in ("ols", "opt1", "opt2"):
        fit = identify_markers(nom, ds, method, sigma_pos=SIGMA_POS, sigma_rot=SIGMA_ROT)
        assert fit.success, (method, fit.result.message)
        assert fit.kind == "poses" and fit.n_bodies == 3
        np.testing.assert_allclose(fit.result.x, true.parameters[nom.identify_mask], atol=1e-9)
        np.testing.assert_allclose(fit.offsets, OFFSETS, atol=1e-9)
        assert fit.names == nom.identified_names + body_parameter_names(3)
        assert fit.result.errors.shape == (3 * 30, 6) and fit.result.has_orientation
        assert np.max(np.abs(fit.result.errors)) < 1e-9
        np.testing.assert_allclose(fit.offset_transforms(), offset_transforms(OFFSETS), atol=1e-9)
    rec = fit.to_dict()
    assert rec["bodies"]["n_bodies"] == 3 and len(rec["bodies"]["parameters"]) == 12


def test_closed_form_start_is_close() -> None:
    """The closed-form start (base registration on the body origins, least-squares origins and
    chordal-mean orientations in the flange frame) puts every body offset within 2 cm / 5 deg
    of the truth and the base within 3 cm, although the base is metres away."""
    rng = np.random.default_rng(12)
    nom = nominal()
    true = virtual(rng, nom)
    q = random_joints(nom, rng, 40)
    ds = Dataset.from_bodies(q, body_poses(true, q, OFFSETS))
    start, off = initial_offsets(nom, ds)
    assert off.shape == (3, 6)
    assert np.max(np.abs(off[:, :3] - OFFSETS[:, :3])) < 0.02
    err = pose_error(offset_transforms(off), offset_transforms(OFFSETS))
    assert np.max(np.linalg.norm(err[:, 3:], axis=1)) < np.deg2rad(5)
    np.testing.assert_allclose(start.base[:3], true.base[:3], atol=0.03)


def test_missing_bodies_drop_only_that_body() -> None:
    """A body whose pose is missing in a row (NaN, empty cells in the CSV) removes that body's
    six residuals only: one observation per measured body, body 1 (the tool frame) missing in
    some rows, and everything still recovered to 1e-9; a row without any body is refused."""
    rng = np.random.default_rng(31)
    nom = nominal(base=False)
    true = virtual(rng, nom)
    q = random_joints(nom, rng, 40)
    B = body_poses(true, q, OFFSETS)
    hide = rng.random((40, 3)) < 0.25
    hide[np.all(hide, axis=1), 1] = False
    hide[0] = [True, False, False]  # body 1 (the tool frame) missing in a row
    B[hide] = np.nan
    ds = Dataset.from_bodies(q, B)
    assert np.all(np.isnan(ds.T[0]))  # T is body 1, NaN where it is missing
    fit = identify_markers(nom, ds, sigma_pos=SIGMA_POS, sigma_rot=SIGMA_ROT)
    assert fit.success
    assert fit.observation_row.size == int((~hide).sum())
    np.testing.assert_allclose(fit.offsets, OFFSETS, atol=1e-9)
    np.testing.assert_allclose(fit.result.x, true.parameters[nom.identify_mask], atol=1e-9)
    assert any("missing body pose" in w for w in fit.result.warnings)
    bad = B.copy()
    bad[4] = np.nan
    with pytest.raises(ValueError, match="at least one measured body"):
        Dataset.from_bodies(q, bad)
    part = B.copy()
    part[5, 1, 0, 3] = np.nan
    with pytest.raises(ValueError, match="as a whole"):
        Dataset.from_bodies(q, part)


def test_two_bodies_reduce_standard_errors_vs_one() -> None:
    """A second body at an unknown offset (6 more unknowns, 6 more residuals per row) lowers
    the formal standard error of the robot's parameters: none grows, the median ratio is below
    0.8 (40 poses, default mask with base and tool frames)."""
    rng = np.random.default_rng(41)
    nom = nominal()
    true = virtual(rng, nom)
    q = random_joints(nom, rng, 40)
    B = noisy(rng, body_poses(true, q, OFFSETS[:2]))
    one = identify_markers(nom, Dataset.from_bodies(q, B[:, :1]), sigma_pos=SIGMA_POS,
                           sigma_rot=SIGMA_ROT)  # fmt: skip
    two = identify_markers(nom, Dataset.from_bodies(q, B), sigma_pos=SIGMA_POS,
                           sigma_rot=SIGMA_ROT)  # fmt: skip
    assert one.success and two.success and one.result.names == two.result.names
    ratio = two.result.standard_errors_formal / one.result.standard_errors_formal
    assert np.all(ratio <= 1.0 + 1e-9)
    assert np.median(ratio) < 0.8
    # one body is the ordinary problem: the same estimate and standard errors as identify()
    ref = identify(nom, Dataset(q=q, T=B[:, 0]), "ols", sigma_pos=SIGMA_POS, sigma_rot=SIGMA_ROT)
    np.testing.assert_allclose(one.result.x, ref.x, atol=1e-10)
    np.testing.assert_allclose(one.result.standard_errors_formal, ref.standard_errors_formal,
                               rtol=1e-6)  # fmt: skip


def test_monte_carlo_spread_matches_reported_standard_errors() -> None:
    """With noise (0.1 mm per coordinate, 0.02 deg per rotation component) the reported
    standard errors are honest: over 40 noisy repetitions the spread of every estimate (robot
    parameters and body offsets) is between 0.6 and 1.4 times the mean reported standard error
    (the sampling spread of a standard deviation from 40 runs is about 11 %), and the mean
    estimate is unbiased."""
    rng = np.random.default_rng(21)
    nom = nominal(base=False)
    true = virtual(rng, nom)
    q = random_joints(nom, rng, 20)
    exact = body_poses(true, q, OFFSETS[:2])
    xs, ses = [], []
    runs = 40
    for _ in range(runs):
        fit = identify_markers(nom, Dataset.from_bodies(q, noisy(rng, exact)),
                               sigma_pos=SIGMA_POS, sigma_rot=SIGMA_ROT)  # fmt: skip
        assert fit.success
        xs.append(fit.x)
        ses.append(fit.standard_errors)
    x_true = np.concatenate([true.parameters[nom.identify_mask], OFFSETS[1:2].ravel()])
    spread = np.std(xs, axis=0, ddof=1)
    se = np.mean(ses, axis=0)
    ratio = spread / se
    assert np.all((ratio > 0.6) & (ratio < 1.4)), dict(zip(fit.names, ratio.round(2), strict=True))
    bias = (np.mean(xs, axis=0) - x_true) / (se / math.sqrt(runs))
    assert np.all(np.abs(bias) < 4.5)


def test_csv_round_trip_with_missing_bodies_units_and_reference(tmp_path: Path) -> None:
    """Body columns round-trip through the CSV (RPY or quaternions, m/rad or mm/deg): missing
    bodies stay empty and read back as NaN (body 1 too), and with a reference body the bodies
    come back in the reference body's frame; a subset keeps the bodies."""
    rng = np.random.default_rng(51)
    r = aria()
    q = random_joints(r, rng, 12)
    B = body_poses(r, q, OFFSETS)
    B[3, 2] = np.nan
    B[5, 0] = np.nan
    ds = Dataset.from_bodies(q, B, ids=[f"p{i}" for i in range(12)])
    for orientation, mm, deg in (("rpy", False, False), ("quat", True, True), ("rpy", True, True)):
        path = tmp_path / f"b_{orientation}{mm}.csv"
        write_csv(path, ds, r, mm=mm, degrees=deg, orientation=orientation)
        header = path.read_text().splitlines()[0].split(",")
        unit = "mm" if mm else "m"
        assert header[7:10] == [f"{s}_{unit}" for s in "xyz"]
        assert f"b3_x_{unit}" in header and ("b2_qw" in header) == (orientation == "quat")
        back = read_csv(path, r)
        assert back.n_bodies == 3 and back.has_orientation and back.markers is None
        assert back.bodies is not None
        np.testing.assert_array_equal(np.isnan(back.bodies), np.isnan(B))
        np.testing.assert_allclose(back.bodies, B, atol=1e-13)
        np.testing.assert_allclose(back.q, q, rtol=1e-15, atol=0)
        assert back.ids == ds.ids
        line = path.read_text().splitlines()[1 + 5].split(",")  # row 5: body 1 missing
        assert line[7:13] == [""] * 6
    T_ref = transform_from_xyz_rpy(np.array([0.3, -0.2, 0.1]), np.array([0.2, -0.1, 0.7]))
    path = tmp_path / "ref.csv"
    path.write_text(dataset_to_csv_text(ds, r, reference=np.tile(T_ref, (12, 1, 1))))
    assert "ref_x_m" in path.read_text().splitlines()[0]
    back = read_csv(path, r)
    np.testing.assert_allclose(back.bodies, B, atol=1e-13)
    sub = back.subset([1, 3])
    assert sub.bodies is not None and sub.bodies.shape == (2, 3, 4, 4)


def test_csv_body_header_and_cell_errors(tmp_path: Path) -> None:
    """Bad body columns are refused with the line and the fix: ``b1_`` (body 1 is the pose
    columns), a gap in the numbering, a body without orientation, body 1 without orientation,
    body columns mixed with marker columns, a partly empty body; a row with every body empty."""
    r = aria()
    q = "q1_rad,q2_rad,q3_rad,q4_rad,q5_rad,q6_rad"
    pose = "x_m,y_m,z_m,qw,qx,qy,qz"
    zeros6 = ",".join(["0.1"] * 6)

    def refused(header: str, rows: list[str], match: str) -> None:
        path = tmp_path / "bad.csv"
        path.write_text("\n".join([header, *rows]) + "\n")
        with pytest.raises(InputError, match=match):
            read_csv(path, r)

    body = "0.3,0.1,0.5,1,0,0,0"
    refused(f"{q},{pose},b1_x_m,b1_y_m,b1_z_m,b1_qw,b1_qx,b1_qy,b1_qz",
            [f"{zeros6},{body},{body}"], "body 1 is the ordinary pose columns")  # fmt: skip
    refused(f"{q},{pose},b3_x_m,b3_y_m,b3_z_m,b3_qw,b3_qx,b3_qy,b3_qz",
            [f"{zeros6},{body},{body}"], "without gaps")  # fmt: skip
    refused(f"{q},{pose},b2_x_m,b2_y_m,b2_z_m", [f"{zeros6},{body},0.3,0.1,0.5"],
            "body 2 needs its orientation")  # fmt: skip
    refused(f"{q},x_m,y_m,z_m,b2_x_m,b2_y_m,b2_z_m,b2_qw,b2_qx,b2_qy,b2_qz",
            [f"{zeros6},0.3,0.1,0.5,{body}"], "body 1 is a full pose")  # fmt: skip
    refused(f"{q},b2_x_m,b2_y_m,b2_z_m,b2_qw,b2_qx,b2_qy,b2_qz,m1_x_m,m1_y_m,m1_z_m",
            [f"{zeros6},{body},0.3,0.1,0.5"], "cannot be mixed")  # fmt: skip
    header = f"{q},{pose},b2_x_m,b2_y_m,b2_z_m,b2_qw,b2_qx,b2_qy,b2_qz"
    refused(header, [f"{zeros6},{body},0.3,,0.5,1,0,0,0"], r"line 2, column 'b2_y_m': empty")
    refused(header, [f"{zeros6},{body},{body}", f"{zeros6},,,,,,,,,,,,,,"],
            "line 3: every body is missing")  # fmt: skip
    path = tmp_path / "ok.csv"
    path.write_text("\n".join([header, f"{zeros6},,,,,,,,{body}", f"{zeros6},{body},,,,,,,"]))
    ds = read_csv(path, r)
    assert ds.bodies is not None and np.isnan(ds.bodies[0, 0]).all()
    assert np.isnan(ds.bodies[1, 1]).all()


def test_identify_refuses_body_data_and_markers_refuse_ordinary_data() -> None:
    """``identify`` refuses a dataset of several bodies (pointing to identify_markers), and
    ``identify_markers`` refuses an ordinary one; an offsets argument of the wrong shape is
    named."""
    rng = np.random.default_rng(61)
    nom = nominal(base=False)
    q = random_joints(nom, rng, 10)
    ds = Dataset.from_bodies(q, body_poses(nom, q, OFFSETS))
    with pytest.raises(InputError, match="body columns"):
        identify(nom, ds)
    with pytest.raises(InputError, match="no body columns"):
        identify_markers(nom, Dataset(q=q, T=forward_kinematics(nom, q)))
    with pytest.raises(InputError, match=r"shape \(3, 6\)"):
        identify_markers(nom, ds, offsets=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="not both"):
        Dataset(q=q, T=ds.T, bodies=ds.bodies, markers=np.zeros((10, 1, 3)))


def test_cli_calibrate_and_validate_on_a_body_csv(tmp_path: Path) -> None:
    """``kincal calibrate`` on a CSV with two bodies (missing poses, noise) identifies the
    robot and body 2's offset: exit 0, calibration.json and model.yaml record the offset
    (metadata.calibration.bodies); ``kincal validate`` uses it (exit 0, errors at the noise
    level) and refuses a model without it (exit 2); --robust is refused for body data; kincal report
    refuses body data (exit 2, no file)."""
    rng = np.random.default_rng(81)
    nom = nominal(base=False)
    true = virtual(rng, nom)
    model_path = tmp_path / "nominal.yaml"
    save_robot(nom, model_path)
    q = random_joints(nom, rng, 40)
    B = noisy(rng, body_poses(true, q, OFFSETS[:2]))
    B[rng.random((40, 2)) < 0.1] = np.nan
    B[np.all(np.isnan(B), axis=(1, 2, 3)), 0] = body_poses(true, q, OFFSETS[:1])[
        np.all(np.isnan(B), axis=(1, 2, 3)), 0
    ]
    data = tmp_path / "bodies.csv"
    write_csv(data, Dataset.from_bodies(q, B), nom, mm=True, degrees=True)
    out = tmp_path / "cal"
    sig = ["--sigma-pos-mm", "0.1", "--sigma-rot-deg", "0.02"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = CliRunner().invoke(app, ["calibrate", str(data), "--robot", str(model_path), *sig,
                                       "--out-dir", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    rec = json.loads((out / "calibration.json").read_text())
    best = rec["results"][rec["best_method"]]
    table = best["bodies"]["offsets"]
    off = np.array([[*b["offset_m"], *b["offset_rotation_vector_rad"]] for b in table])
    se = np.array([b["standard_error"] for b in table])
    assert off.shape == (2, 6) and rec["input"]["n_bodies"] == 2
    assert np.all(np.abs(off - OFFSETS[:2]) < 5 * se + 1e-12)
    cal = load_robot(out / "model.yaml")
    np.testing.assert_allclose(cal.metadata["calibration"]["bodies"]["offsets"], off, atol=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = CliRunner().invoke(app, ["validate", str(data), "--robot", str(out / "model.yaml"),
                                       "--json"])  # fmt: skip
        assert res.exit_code == 0, res.output
        assert "the data this model was calibrated on" in res.stderr  # in-sample, and said so
        stats = json.loads(res.stdout)["statistics"]
        assert 1e-4 < stats["position_m"]["rms"] < 2.2e-4  # sqrt(3) x 0.1 mm, fitted
        assert np.deg2rad(0.02) < stats["orientation_rad"]["rms"] < np.deg2rad(0.045)
        res = CliRunner().invoke(app, ["validate", str(data), "--robot", str(model_path)])
        assert res.exit_code == 2 and "body offsets" in res.output
        res = CliRunner().invoke(app, ["calibrate", str(data), "--robot", str(model_path),
                                       "--robust", "--out-dir", str(tmp_path / "r")])  # fmt: skip
        assert res.exit_code == 2 and "several bodies per row" in res.output
        # the report refuses body data plainly (exit 2, nothing written) rather than guessing
        html = tmp_path / "report.html"
        res = CliRunner().invoke(app, ["report", str(out), "--out", str(html)])
        assert res.exit_code == 2 and "several bodies per row" in res.output, res.output
        assert not html.exists()


# ----------------------------------------------------------------------------------------
# Motive: a take with the probe and a second rigid body on the end effector
RATE_HZ = 100.0
HOLD_S, MOVE_S = 2.0, 1.0
POSES = 25


def _session(tmp_path: Path, seed: int) -> tuple[Robot, Robot, np.ndarray, Path, Path]:
    """A virtual ARIA holding 25 random poses, recorded by Motive (Y-up world, base body at an
    arbitrary pose, noise-free); the probe is the tool frame and a second rigid body
    ``second`` sits at OFFSETS[1] from it, hidden during the 5th hold. Returns the nominal and
    true robots, the joint values, the take and the joints file."""
    rng = np.random.default_rng(seed)
    nom = nominal(base=False)
    true = virtual(rng, nom)
    q_slots = random_joints(nom, rng, POSES)
    period = HOLD_S + MOVE_S
    t = np.arange(round((POSES * period - MOVE_S) * RATE_HZ)) / RATE_HZ
    k = np.clip(np.floor(t / period).astype(int), 0, POSES - 1)
    u = np.clip((t - k * period - HOLD_S) / MOVE_S, 0.0, 1.0)
    s = u**3 * (10 - 15 * u + 6 * u**2)
    q = q_slots[k] + s[:, None] * (q_slots[np.minimum(k + 1, POSES - 1)] - q_slots[k])
    T_bt = forward_kinematics(true, q)
    T_mb = np.eye(4)
    T_mb[:3, :3] = (Rotation.from_matrix(R_ZUP_YUP.T) * Rotation.from_euler("z", 0.7)).as_matrix()
    T_mb[:3, 3] = [0.8, 0.9, -1.3]
    T_mp = T_mb @ T_bt
    T_ms = T_mp @ offset_transforms(OFFSETS[1:2])[0]
    n_period = round(period * RATE_HZ)
    F = t.size

    def quat(T: np.ndarray) -> np.ndarray:
        xyzw = Rotation.from_matrix(T[:, :3, :3]).as_quat()
        return np.c_[xyzw[:, 3], xyzw[:, :3]]

    pos_s, quat_s = T_ms[:, :3, 3].copy(), quat(T_ms)
    pos_s[4 * n_period : 5 * n_period] = np.nan  # the whole 5th hold
    quat_s[4 * n_period : 5 * n_period] = np.nan
    take = MotiveTake(
        time=t,
        rigid_bodies=(
            MotiveRigidBody(name="robot_base", positions=np.repeat(T_mb[None, :3, 3], F, 0),
                            quat_wxyz=quat(np.repeat(T_mb[None], F, 0))),
            MotiveRigidBody(name="probe", positions=T_mp[:, :3, 3], quat_wxyz=quat(T_mp)),
            MotiveRigidBody(name="second", positions=pos_s, quat_wxyz=quat_s),
        ),
        frame_rate=RATE_HZ,
    )  # fmt: skip
    take_path = tmp_path / "take.csv"
    write_motive_csv(take_path, take)
    joints = tmp_path / "joints.csv"
    joints.write_text("\n".join([",".join(f"q{j}_rad" for j in range(1, 7))]
                                + [",".join(repr(float(v)) for v in row) for row in q_slots])
                      + "\n")  # fmt: skip
    return nom, true, q_slots, take_path, joints


def test_cli_import_motive_two_bodies_then_calibrate_and_validate(tmp_path: Path) -> None:
    """``kincal import motive --bodies second`` on a simulated 2-body Motive export writes the
    b2_* columns (body 2 missing in the row where it was hidden), equal to the true poses in the
    robot base; ``kincal calibrate`` on it recovers the robot and body 2's offset (exit 0, to
    1e-6: the export's float precision), and ``kincal validate`` uses the recorded offset."""
    nom, true, q_slots, take, joints = _session(tmp_path, 5)
    model = tmp_path / "nominal.yaml"
    save_robot(nom, model)
    data = tmp_path / "b.csv"
    runner = CliRunner()
    res = runner.invoke(app, ["import", "motive", str(take), "--base", "robot_base", "--probe",
                              "probe", "--joints", str(joints), "--out", str(data), "--robot",
                              str(model), "--bodies", "second"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "second" in res.output
    header = data.read_text().splitlines()[1]
    assert "b2_x_m" in header and "b2_yaw_rad" in header
    ds = read_csv(data, nom)
    assert ds.bodies is not None
    want = body_poses(true, q_slots, OFFSETS[:2])
    assert np.isnan(ds.bodies[4, 1]).all() and np.isfinite(np.delete(ds.bodies, 4, axis=0)).all()
    want[4, 1] = np.nan
    np.testing.assert_allclose(ds.bodies, want, atol=1e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = runner.invoke(app, ["calibrate", str(data), "--robot", str(model), "--method",
                                  "ols", "--out-dir", str(tmp_path / "cal")])  # fmt: skip
    assert res.exit_code == 0, res.output
    rec = json.loads((tmp_path / "cal" / "calibration.json").read_text())
    table = rec["results"]["ols"]["bodies"]["offsets"]
    off = np.array([[*b["offset_m"], *b["offset_rotation_vector_rad"]] for b in table])
    np.testing.assert_allclose(off, OFFSETS[:2], atol=1e-5)
    cal = load_robot(tmp_path / "cal" / "model.yaml")
    np.testing.assert_allclose(cal.parameters[nom.identify_mask],
                               true.parameters[nom.identify_mask], atol=1e-5)  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = runner.invoke(app, ["validate", str(data), "--robot",
                                  str(tmp_path / "cal" / "model.yaml"), "--json"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "the data this model was calibrated on" in res.stderr  # in-sample, and said so
    assert json.loads(res.stdout)["statistics"]["position_m"]["max"] < 1e-5
    res = runner.invoke(app, ["import", "motive", str(take), "--base", "robot_base", "--probe",
                              "probe", "--joints", str(joints), "--out", str(tmp_path / "x.csv"),
                              "--robot", str(model), "--bodies", "probe"])  # fmt: skip
    assert res.exit_code == 2 and "distinct rigid bodies" in res.output


def test_reference_body_columns_with_bodies_calibrate(tmp_path: Path) -> None:
    """Bodies measured in a world frame beside a reference body that moves from row to row
    (``ref_*`` columns): the CSV gives every body in the reference body's frame, and the fit
    recovers the robot and body 2's offset to 1e-9 (noise-free)."""
    rng = np.random.default_rng(91)
    nom = nominal(base=False)
    true = virtual(rng, nom)
    q = random_joints(nom, rng, 30)
    B = body_poses(true, q, OFFSETS[:2])
    B[7, 1] = np.nan
    T_ref = np.stack([transform_from_xyz_rpy(rng.normal(0, 1, 3), rng.normal(0, 1, 3))
                      for _ in range(30)])  # fmt: skip
    path = tmp_path / "ref.csv"
    path.write_text(dataset_to_csv_text(Dataset.from_bodies(q, B), nom, reference=T_ref,
                                        orientation="quat"))  # fmt: skip
    world = read_csv(path, nom)
    assert world.bodies is not None
    np.testing.assert_allclose(world.bodies, B, atol=1e-12)
    fit = identify_markers(nom, world, sigma_pos=SIGMA_POS, sigma_rot=SIGMA_ROT)
    assert fit.success
    np.testing.assert_allclose(fit.offsets, OFFSETS[:2], atol=1e-9)
    np.testing.assert_allclose(fit.result.x, true.parameters[nom.identify_mask], atol=1e-9)


def test_body_data_get_the_data_checks_on_body_1() -> None:
    """``diagnose_data`` on several bodies per row checks body 1 (the tool frame) in the rows
    that measure it: clean data with missing poses give no diagnosis; positions in metres under
    millimetre headers (all bodies scaled by 1e3) are named as a unit mistake."""
    from kincal.quality import diagnose_data

    rng = np.random.default_rng(5)
    nom = nominal(base=False)
    true = virtual(rng, nom)
    q = random_joints(nom, rng, 40)
    B = noisy(rng, body_poses(true, q, OFFSETS[:2]))
    B[rng.random((40, 2)) < 0.1] = np.nan
    lost = np.all(np.isnan(B), axis=(1, 2, 3))
    B[lost, 0] = body_poses(true, q, OFFSETS[:1])[lost, 0]
    assert np.isnan(B[:, 0]).any()  # body 1 is missing in some rows
    assert diagnose_data(nom, Dataset.from_bodies(q, B)) == ()
    scaled = B.copy()
    scaled[..., :3, 3] *= 1e3
    kinds = {d.name for d in diagnose_data(nom, Dataset.from_bodies(q, scaled))}
    assert "units" in kinds
