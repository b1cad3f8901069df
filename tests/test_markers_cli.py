"""Marker calibrations as first-class citizens: the data diagnostics, the outlier test and the
robust fit, the row bootstrap, the shared gate-and-best choice, and ``kincal report`` on a
marker calibration (virtual ARIA, three markers of one rigid body, position only)."""

from __future__ import annotations

import html
import json
import re
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import perturbed_aria, random_joints
from kincal.cli import app
from kincal.dataset import Dataset, write_csv
from kincal.io.model_file import save_robot
from kincal.kinematics import forward_kinematics
from kincal.markers import (
    bootstrap_markers,
    identify_markers,
    marker_outliers,
    robust_identify_markers,
)
from kincal.model import Robot, default_identify_mask
from kincal.quality import diagnose_data
from kincal.report.calibration_document import calibration_report
from kincal.report.calibration_figures import calibration_figures, render_pngs
from kincal.report.calibration_html import render_calibration_html
from kincal.robots import aria

#: offsets of markers 1..3 in the tool frame [m] (marker 1 is the tool point)
OFFSETS = np.array([[0.0, 0.0, 0.0], [0.06, 0.015, -0.02], [-0.035, 0.05, 0.012]])
SIGMA = 1e-4  # [m]
runner = CliRunner()


def nominal() -> Robot:
    """ARIA with the position-only default mask and the tool point (no base frame)."""
    r = aria()
    mask = default_identify_mask(r.links, r.joint_types, base=False, tool=True,
                                 position_only=True, frames=np.r_[r.base, r.tool])  # fmt: skip
    return r.with_identify(mask)


def virtual(rng: np.random.Generator, nom: Robot) -> Robot:
    """The nominal robot with every identified parameter perturbed by up to 1 mm / 0.1 deg."""
    p = nom.parameters.copy()
    m = nom.identify_mask
    p[m] += rng.uniform(-1, 1, int(m.sum())) * np.where(nom.is_length, 1e-3, np.deg2rad(0.1))[m]
    return nom.with_parameters(p).with_tool(np.r_[0.01, -0.02, 0.09, nom.tool[3:]])


def marker_points(robot: Robot, q: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Exact marker points (N, K, 3) of ``robot`` [m]."""
    T = forward_kinematics(robot, q)
    out: np.ndarray = T[:, None, :3, 3] + np.einsum("nij,kj->nki", T[:, :3, :3], offsets)
    return out


def simulated(seed: int, n: int) -> tuple[Robot, Robot, np.ndarray, np.ndarray]:
    """(nominal, true robot, q, noisy marker points with 10 % occluded cells)."""
    rng = np.random.default_rng(seed)
    nom = nominal()
    true = virtual(rng, nom)
    q = random_joints(nom, rng, n)
    M = marker_points(true, q, OFFSETS) + rng.normal(0.0, SIGMA, (n, 3, 3))
    hide = rng.random((n, 3)) < 0.1
    hide[:, 0] &= ~np.all(hide, axis=1)  # every row keeps a marker
    M[hide] = np.nan
    return nom, true, q, M


def run(*args: str | Path) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return runner.invoke(app, [str(a) for a in args])


def x_true(nom: Robot, true: Robot) -> np.ndarray:
    return np.concatenate([true.parameters[nom.identify_mask], OFFSETS[1:].ravel()])


# -- 1. the data diagnostics --------------------------------------------------------------------
def test_diagnose_data_finds_units_and_joint_sign_on_marker_data() -> None:
    """:func:`kincal.quality.diagnose_data` on marker data: clean data give no diagnosis;
    millimetres under ``_m`` headers are diagnosed ``units``; joint 2 reversed is diagnosed
    ``joint_sign`` naming q2 (the marker offsets started in closed form, as the fit starts);
    points in a frame 1.6 m away and turned 90 deg, with the base not identified, are diagnosed
    ``measurement_frame``."""
    nom, _, q, M = simulated(1, 30)
    assert diagnose_data(nom, Dataset.from_markers(q, M)) == ()
    found = diagnose_data(nom, Dataset.from_markers(q, M * 1e3))
    assert [d.name for d in found] == ["units"]
    assert "millimetres under _m headers" in found[0].message
    assert found[0].rms_if_fixed * 10 < found[0].rms_as_given
    flipped = q.copy()
    flipped[:, 1] *= -1
    found = diagnose_data(nom, Dataset.from_markers(flipped, M))
    assert "joint_sign" in [d.name for d in found]
    assert any("q2" in d.message for d in found)
    # in a camera frame metres away with base_* not identified: measurement_frame
    G = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    far = np.einsum("ij,nkj->nki", G, M) + np.array([1.5, -0.4, 0.3])
    found = diagnose_data(nom, Dataset.from_markers(q, far))
    assert "measurement_frame" in [d.name for d in found]


def test_cli_marker_files_with_wrong_position_units_exit_2(tmp_path: Path) -> None:
    """``kincal calibrate`` refuses marker CSVs whose positions are in the wrong unit, as it
    does pose CSVs: millimetres under ``_m`` headers exit 2 (the points lie far beyond the
    arm's reach, named by line), metres under ``_mm`` headers exit 2 with the units diagnosis
    of :func:`kincal.quality.diagnose_data`; nothing is written."""
    nom, _, q, M = simulated(2, 30)
    model = tmp_path / "nominal.yaml"
    save_robot(nom, model)
    mm_as_m = tmp_path / "mm_as_m.csv"
    write_csv(mm_as_m, Dataset.from_markers(q, M * 1e3), nom)  # _m headers, mm values
    assert "m1_x_m" in mm_as_m.read_text()
    res = run("calibrate", mm_as_m, "--robot", model, "--out-dir", tmp_path / "cal")
    assert res.exit_code == 2, res.output
    assert "beyond the arm's reach" in res.output
    m_as_mm = tmp_path / "m_as_mm.csv"
    write_csv(m_as_mm, Dataset.from_markers(q, M * 1e-3), nom, mm=True)  # _mm headers, m values
    assert "m1_x_mm" in m_as_mm.read_text()
    res = run("calibrate", m_as_mm, "--robot", model, "--out-dir", tmp_path / "cal")
    assert res.exit_code == 2, res.output
    assert "the data do not fit the model" in res.output
    assert "metres under _mm headers" in res.output
    assert not (tmp_path / "cal").exists()


def test_cli_marker_file_with_degrees_as_radians_exits_2(tmp_path: Path) -> None:
    """A marker CSV whose ``q<i>_rad`` columns hold degrees exits 2 naming the column, with the
    'degrees given as radians?' hint (the joint-limit check of the pose path)."""
    nom, _, q, M = simulated(3, 20)
    model = tmp_path / "nominal.yaml"
    save_robot(nom, model)
    data = tmp_path / "deg_as_rad.csv"
    write_csv(data, Dataset.from_markers(np.degrees(q), M), nom)
    res = run("calibrate", data, "--robot", model, "--out-dir", tmp_path / "cal")
    assert res.exit_code == 2, res.output
    assert "degrees given as radians?" in res.output
    assert not (tmp_path / "cal").exists()


# -- 2. outliers, the robust fit, the bootstrap --------------------------------------------------
def test_planted_outlier_row_is_found_and_the_robust_fit_recovers_the_robot() -> None:
    """Row 11 of 40 has its three markers moved by 8 mm (a marker-body swap): the outlier test
    names that row alone, the fit on all rows is pulled away from the truth (beyond 5 standard
    errors somewhere), the robust fit leaves the row out (weight 0 on its cells, named in
    ``outliers`` and a warning) and recovers every robot parameter and offset within 4.5 of its
    standard errors, with a variance factor near 1."""
    nom, true, q, M = simulated(4, 40)
    M[11] += np.array([0.008, -0.005, 0.004])
    ds = Dataset.from_markers(q, M)
    plain = identify_markers(nom, ds, sigma_pos=SIGMA)
    assert np.max(np.abs(plain.x - x_true(nom, true)) / plain.standard_errors) > 5
    test = marker_outliers(nom, ds, sigma_pos=SIGMA, fit=plain)
    assert test.rows.tolist() == [11] and not test.capped
    assert test.statistic[11] > test.threshold[11]
    fit, out = robust_identify_markers(nom, ds, sigma_pos=SIGMA)
    assert out.rows.tolist() == [11]
    assert fit.success and fit.result.outliers == (11,)
    assert fit.result.outlier_labels == ("row 11",)
    assert any("row 11" in w for w in fit.result.warnings)
    cells = fit.observation_row == 11
    assert np.all(fit.result.row_weights[cells] == 0) and np.all(
        fit.result.row_weights[~cells] == 1
    )
    assert fit.result.errors.shape[0] == int(np.isfinite(M[..., 0]).sum())  # every cell reported
    z = np.abs(fit.x - x_true(nom, true)) / fit.standard_errors
    assert np.all(z < 4.5), z.max()
    assert 0.5 < fit.result.variance_factor < 2.0


def test_clean_marker_data_name_no_outlier() -> None:
    """On clean data (noise as declared) the outlier test names no row."""
    nom, _, q, M = simulated(5, 40)
    assert marker_outliers(nom, Dataset.from_markers(q, M), sigma_pos=SIGMA).rows.size == 0


def test_bootstrap_standard_errors_agree_with_the_analytic_ones() -> None:
    """On simulated marker data with the declared noise, the row bootstrap (25 resamples,
    seeded) gives standard errors within a factor 2 of the analytic (scaled) ones for every
    robot parameter and marker offset, in the fit's parameter order, none failing."""
    nom, _, q, M = simulated(6, 30)
    ds = Dataset.from_markers(q, M)
    fit = identify_markers(nom, ds, sigma_pos=SIGMA)
    boot = bootstrap_markers(nom, ds, resamples=25, rng=0, sigma_pos=SIGMA)
    assert boot.names == fit.names and boot.failed == 0
    ratio = boot.standard_errors / fit.standard_errors
    assert np.all((ratio > 0.5) & (ratio < 2.0)), dict(zip(fit.names, ratio.round(2), strict=True))


def test_cli_without_robust_names_the_outlier_row_in_the_gate_failure(tmp_path: Path) -> None:
    """Without --robust the outlier test still runs: a marker CSV with one row 8 mm off fails
    the gate (exit 5, nothing written) and the hint names that row and --robust."""
    nom, _, q, M = simulated(10, 30)
    M[4] += np.array([0.008, -0.005, 0.004])
    model = tmp_path / "nominal.yaml"
    save_robot(nom, model)
    data = tmp_path / "m.csv"
    write_csv(data, Dataset.from_markers(q, M), nom)
    res = run("calibrate", data, "--robot", model, "--method", "ols", "--out-dir", tmp_path / "c")
    assert res.exit_code == 5, res.output
    text = " ".join(res.output.split())
    assert "hint: rows whose deleted residual is beyond the chi-square limit" in text
    assert "line 6, id '4'" in text and "--robust leaves them out" in text
    assert not (tmp_path / "c").exists()


# -- 3, 4. the CLI and the report ----------------------------------------------------------------
@pytest.fixture(scope="module")
def marker_calibration(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A marker calibration with --robust and --bootstrap (row 7 of 40 planted 8 mm off), a
    held-out marker file and a held-out pose file."""
    tmp = tmp_path_factory.mktemp("markercal")
    nom, true, q, M = simulated(7, 40)
    M[7] += np.array([0.008, -0.005, 0.004])
    model = tmp / "nominal.yaml"
    save_robot(nom, model)
    data = tmp / "markers.csv"
    write_csv(data, Dataset.from_markers(q, M), nom, mm=True)
    rng = np.random.default_rng(70)
    qh = random_joints(nom, rng, 15)
    held = tmp / "heldout_markers.csv"
    write_csv(held, Dataset.from_markers(qh, marker_points(true, qh, OFFSETS)), nom)
    held_pose = tmp / "heldout_poses.csv"
    write_csv(held_pose, Dataset.simulate(true, qh), nom)
    out = tmp / "cal"
    res = run("calibrate", data, "--robot", model, "--method", "all", "--sigma-pos-mm",
              "0.1", "--robust", "--bootstrap", "6", "--out-dir", out)  # fmt: skip
    assert res.exit_code == 0, res.output
    return {"out": out, "data": data, "held": held, "held_pose": held_pose, "model": model}


def test_cli_robust_and_bootstrap_on_marker_data(marker_calibration: dict[str, Path]) -> None:
    """``kincal calibrate --robust --bootstrap`` on a marker CSV (it was refused): exit 0, the
    planted row (CSV line 9) left out and named in calibration.json, the bootstrap block
    holding every robot parameter and marker offset, the shared choice text and the notes."""
    rec = json.loads((marker_calibration["out"] / "calibration.json").read_text())
    best = rec["results"][rec["best_method"]]
    assert best["outlier_rows"] == [7]
    assert best["outliers"] == ["line 9, id '7'"]  # the header, then rows from line 2
    assert rec["outlier_test"][rec["best_method"]]["rows"] == [7]
    names = [p["name"] for p in best["parameters"]] + [
        p["name"] for p in best["markers"]["parameters"]
    ]
    assert set(rec["bootstrap"]["standard_errors"]) == set(names)
    assert rec["bootstrap"]["resamples"] == 6
    assert rec["choice"].startswith("the converged method that passes the fit-quality gate")
    assert rec["accepted"] is None and rec["quality"][rec["best_method"]]["status"] == "ok"
    assert "--robust" in rec["command"]


def test_cli_marker_gate_failure_exits_5_and_accept_records_it(tmp_path: Path) -> None:
    """The marker path goes through the shared gate and choice: a declared sigma 20 times too
    small fails ``poor_fit`` for every method, exit 5 and nothing written; with --accept the
    model is written, calibration.json records the acceptance and the report says the result
    was accepted despite failing the fit-quality gate."""
    nom, _, q, M = simulated(8, 30)
    model = tmp_path / "nominal.yaml"
    save_robot(nom, model)
    data = tmp_path / "m.csv"
    write_csv(data, Dataset.from_markers(q, M), nom)
    args = ("calibrate", data, "--robot", model, "--method", "ols", "--sigma-pos-mm", "0.005")
    res = run(*args, "--out-dir", tmp_path / "no")
    assert res.exit_code == 5, res.output
    assert "the fit-quality gate failed for every converged method" in res.output
    assert not (tmp_path / "no").exists()
    out = tmp_path / "yes"
    res = run(*args, "--out-dir", out, "--accept", "sigma under study")
    assert res.exit_code == 0, res.output
    rec = json.loads((out / "calibration.json").read_text())
    assert rec["accepted"] == {"status": "poor_fit", "reason": "sigma under study"}
    res = run("report", out)
    assert res.exit_code == 0, res.output
    page = (out / "report.html").read_text()
    assert "accepted despite failing the fit-quality gate" in _text(page)
    assert "sigma under study" in page


def _text(page: str) -> str:
    return re.sub(r"\s+", " ", re.sub(r"<[^>]+>", "", page))


def test_report_of_a_marker_calibration(marker_calibration: dict[str, Path]) -> None:
    """``kincal report`` on a marker calibration (it exited 2): the document's numbers equal
    calibration.json's (per-marker RMS residual, offsets and their standard errors, robot
    parameters and marker offsets with scaled, formal and bootstrap standard errors, the gate,
    the outlier row), entries are marker observations without orientation, held-out marker
    data are judged on their points and held-out poses on position only."""
    out = marker_calibration["out"]
    rec = json.loads((out / "calibration.json").read_text())
    best = rec["results"][rec["best_method"]]
    rep = calibration_report(out, validate=[marker_calibration["held"],
                                            marker_calibration["held_pose"]])  # fmt: skip
    mk = rep.markers
    assert mk is not None and mk.n_markers == 3 and mk.n_rows == 40
    assert mk.n_observations == best["markers"]["observations"] == len(rep.calibration)
    for row, want, rms in zip(mk.markers, best["markers"]["offsets"],
                              best["markers"]["residual_rms_per_marker_m"], strict=True):  # fmt: skip
        np.testing.assert_allclose(row.offset_mm, np.array(want["offset_m"]) * 1e3, rtol=1e-12)
        np.testing.assert_allclose(row.standard_error_mm, np.array(want["standard_error_m"]) * 1e3,
                                   rtol=1e-12)  # fmt: skip
        assert row.observations == want["observations"]
        assert row.rms_after_mm == pytest.approx(rms * 1e3, rel=1e-9)
    assert "not part of the controller model" in mk.markers[1].role
    recorded = {p["name"]: p for p in [*best["parameters"], *best["markers"]["parameters"]]}
    assert [p.name for p in rep.parameters] == list(recorded)
    assert len(rep.parameters) == len(best["correlation"])
    boot = rec["bootstrap"]["standard_errors"]
    for p in rep.parameters:
        scale = 1e3 if p.unit == "mm" else 180 / np.pi
        assert p.identified == pytest.approx(recorded[p.name]["identified"] * scale, rel=1e-12)
        assert p.standard_error == pytest.approx(recorded[p.name]["standard_error"] * scale,
                                                 rel=1e-12)  # fmt: skip
        assert p.standard_error_formal == pytest.approx(
            recorded[p.name]["standard_error_formal"] * scale, rel=1e-12)  # fmt: skip
        assert p.standard_error_bootstrap == pytest.approx(boot[p.name] * scale, rel=1e-12)
    gate = rec["quality"][rec["best_method"]]
    assert rep.quality_status == gate["status"] == "ok"
    assert [c.value for c in rep.gate] == [c["value"] for c in gate["checks"]]
    assert rep.outlier_labels == ("line 9, id '7'",)
    assert {rep.calibration.row[k] for k in rep.calibration.outliers} == {7}
    assert not rep.calibration.has_orientation
    stats = rep.calibration.statistics("position", "after")
    assert stats.norm_rms * 1e-3 == pytest.approx(best["residuals_after"]["position_m"]["rms"],
                                                  rel=1e-9)  # fmt: skip
    held_markers, held_poses = rep.heldout
    assert held_markers.row is not None and held_markers.n_rows == 15
    assert not held_poses.has_orientation and np.all(held_poses.after[:, 3:] == 0)
    assert rep.verdict is not None
    assert {c.part for c in rep.verdict.checks} == {"position"}
    # the page: markers section with the fixture note, no rotation rows, no NaN
    page = render_calibration_html(rep, render_pngs(calibration_figures(rep)))
    text = _text(page)
    assert 'id="markers"' in page
    assert "measurement fixtures, not part of the controller model" in text
    assert "no rotation errors" in text
    assert "orientation before" not in text and "nan" not in text.lower().split()
    assert "rows were named outliers" in text and "line 9, id '7'" in _text(html.unescape(page))


def test_cli_report_on_a_marker_calibration(marker_calibration: dict[str, Path]) -> None:
    """``kincal report CAL_DIR --validate HELDOUT_MARKERS.csv`` exits 0 and writes the page with
    a verdict on the held-out marker points (exact data: PASS)."""
    out = marker_calibration["out"]
    target = out / "page.html"
    res = run("report", out, "--validate", marker_calibration["held"], "--out", target)
    assert res.exit_code == 0, res.output
    assert "PASS on the maximum" in res.output
    assert target.is_file() and "Markers" in target.read_text()


def test_held_out_markers_of_another_body_refused(
    marker_calibration: dict[str, Path], tmp_path: Path
) -> None:
    """A report on held-out marker data with a calibration whose markers differ in number is
    refused (exit 2, naming both counts): the offsets would be another body's."""
    nom = nominal()
    rng = np.random.default_rng(9)
    qh = random_joints(nom, rng, 5)
    two = tmp_path / "two_markers.csv"
    write_csv(two, Dataset.from_markers(qh, marker_points(nom, qh, OFFSETS[:2])), nom)
    res = run("report", marker_calibration["out"], "--validate", two, "--out", tmp_path / "x.html")
    assert res.exit_code == 2, res.output
    assert "need the offsets of a calibration on the same markers" in res.output


def test_pose_report_says_accepted_despite_failing_the_gate(tmp_path: Path) -> None:
    """The pose path (report/calibration_html.py had no test of this): a declared noise 50
    times too small fails the gate (exit 5 without --accept); with --accept the report's
    summary says the result was accepted despite failing the fit-quality gate, with the
    reason, and the chosen method's sentence says it FAILS the gate."""
    rng = np.random.default_rng(31)
    true = perturbed_aria(rng, length=1e-3, angle=np.deg2rad(0.5))
    q = random_joints(true, rng, 30)
    T = Dataset.simulate(true, q).T.copy()
    T[:, :3, 3] += rng.normal(0.0, 1e-4, (30, 3))
    data = tmp_path / "poses.csv"
    write_csv(data, Dataset(q=q, T=T), true)
    args = ("calibrate", data, "--robot", "aria", "--method", "ols", "--sigma-pos-mm", "0.002")
    res = run(*args, "--out-dir", tmp_path / "no")
    assert res.exit_code == 5, res.output
    out = tmp_path / "yes"
    res = run(*args, "--out-dir", out, "--accept", "bench test only")
    assert res.exit_code == 0, res.output
    assert json.loads((out / "calibration.json").read_text())["accepted"]["reason"] == (
        "bench test only"
    )
    res = run("report", out)
    assert res.exit_code == 0, res.output
    text = _text(html.unescape((out / "report.html").read_text()))
    assert "accepted despite failing the fit-quality gate: bench test only" in text
    assert "FAILS the fit-quality gate" in text
    # a calibration that passes the gate does not say so
    res = run("calibrate", data, "--robot", "aria", "--method", "ols", "--out-dir", tmp_path / "ok")
    assert res.exit_code == 0, res.output
    assert run("report", tmp_path / "ok").exit_code == 0
    text = _text((tmp_path / "ok" / "report.html").read_text())
    assert "accepted despite" not in text
