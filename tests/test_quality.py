"""The fit-quality gate (kincal.quality) and the audit's cases of issue 14 through the CLI.

Each case is a mistake that used to exit 0 with a wrong model ("converged", no warning):
metres under _mm headers, quaternions in x, y, z, w order, noise 100 times the declared sigma,
data from a base 10 cm off, a controller reporting -q4, zero degrees of freedom. Each now
exits non-zero with the diagnosis, and writes no model.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from kincal.cli import app
from kincal.dataset import Dataset, dataset_to_csv_text
from kincal.fixture import aria_table2, reach
from kincal.identification import bootstrap, identify
from kincal.kinematics import forward_kinematics
from kincal.model import Robot
from kincal.quality import assess_fit, coverage_notes, diagnose_data
from kincal.robots import aria
from kincal.simulation import SimulationConfig, perturb_parameters, perturb_poses, virtual_robot
from kincal.spatial import matrix_from_quat_wxyz, quat_wxyz_from_matrix, transform_from_xyz_rpy

runner = CliRunner()
SIGMA_POS, SIGMA_ROT = 1e-4, float(np.deg2rad(0.05))


def table2_data(seed: int, noise: float = 1.0) -> tuple[Robot, Dataset]:
    """A virtual ARIA (sec. 2.4 tolerances) at the Table 2 slots, measured with noise."""
    rng = np.random.default_rng(seed)
    true = perturb_parameters(aria(), rng=rng)
    ik = reach(true, aria_table2())
    assert ik.all_success
    T = perturb_poses(forward_kinematics(true, ik.q), SIGMA_POS * noise, SIGMA_ROT * noise, rng)
    return true, Dataset(q=ik.q, T=T)


def calibrate_csv(tmp_path: Path, ds: Dataset, *extra: str, quat: bool = False) -> Any:
    data = tmp_path / "data.csv"
    text = dataset_to_csv_text(ds, aria(), orientation="quat" if quat else "rpy")
    data.write_text(text, encoding="utf-8")
    out = tmp_path / "cal"
    res = runner.invoke(app, ["calibrate", str(data), "--robot", "aria", "--out", str(out), *extra])
    return res, out


def test_clean_data_passes_and_writes(tmp_path: Path) -> None:
    """Clean noisy Table 2 data: exit 0, calibration.json records the gate's checks as passed."""
    _, ds = table2_data(0)
    res, out = calibrate_csv(tmp_path, ds, "--method", "ols")
    assert res.exit_code == 0, res.output
    record = json.loads((out / "calibration.json").read_text())
    assert record["quality"]["ols"]["status"] == "ok"
    assert {c["name"] for c in record["quality"]["ols"]["checks"]} == {
        "poor_fit", "implausible_parameters", "ill_conditioned",
    }  # fmt: skip
    p = record["results"]["ols"]["parameters"][0]
    assert p["standard_error"] > 0 and p["standard_error_formal"] > 0


def test_metres_under_mm_headers_is_diagnosed(tmp_path: Path) -> None:
    """Positions written in metres under x_mm, y_mm, z_mm: exit 2 naming the mistake, no file."""
    _, ds = table2_data(1)
    T = ds.T.copy()
    T[:, :3, 3] *= 1e-3  # what the reader makes of metres under _mm headers
    res, out = calibrate_csv(tmp_path, replace(ds, T=T))
    assert res.exit_code == 2, res.output
    assert "metres under _mm headers" in res.output
    assert not out.exists()


def test_quaternion_order_is_diagnosed(tmp_path: Path) -> None:
    """Quaternions written x, y, z, w under qw, qx, qy, qz: exit 2 with the diagnosis."""
    _, ds = table2_data(2)
    wxyz = quat_wxyz_from_matrix(ds.T[:, :3, :3])
    T = ds.T.copy()
    T[:, :3, :3] = matrix_from_quat_wxyz(wxyz[:, [1, 2, 3, 0]])  # x, y, z, w read as w, x, y, z
    res, out = calibrate_csv(tmp_path, replace(ds, T=T), quat=True)
    assert res.exit_code == 2, res.output
    assert "quaternion order looks like x, y, z, w" in res.output
    assert not out.exists()


FRAME_HINT = "identifying base_* and tool_* brings every link parameter back within 3"


@pytest.mark.parametrize(
    ("case", "status", "hint"),
    [("noise_100x", "poor_fit", None), ("base_10cm", "implausible_parameters", FRAME_HINT),
     ("tool_5cm", "implausible_parameters", FRAME_HINT),
     ("minus_q4", "implausible_parameters", None)],
)  # fmt: skip
def test_gate_refuses_a_bad_fit(tmp_path: Path, case: str, status: str, hint: str | None) -> None:
    """100x noise, a base 10 cm off (base_* not identified), a probe 5 cm off the flange (tool_*
    not identified), -q4: exit 5, no model written. The frame cases, whose offsets the link
    lengths took up, get the hint to identify (or register) the frames; the others do not.

    With ``--accept REASON`` the model is written and the reason recorded in both files, and
    ``kincal export`` of it warns that the gate failed.
    """
    _, ds = table2_data(3, noise=100.0 if case == "noise_100x" else 1.0)
    if case == "base_10cm":
        ds = replace(ds, T=transform_from_xyz_rpy([0.1, 0.0, 0.0], [0.0, 0.0, 0.0]) @ ds.T)
    if case == "tool_5cm":
        ds = replace(ds, T=ds.T @ transform_from_xyz_rpy([0.05, 0.0, 0.02], [0.0, 0.0, 0.0]))
    if case == "minus_q4":
        q = ds.q.copy()
        q[:, 3] = -q[:, 3]
        ds = replace(ds, q=q)
    res, out = calibrate_csv(tmp_path, ds)
    assert res.exit_code == 5, res.output
    assert status in res.output and "nothing written" in res.output
    assert (hint is not None) == ("identifying base_* and tool_*" in res.output)
    if hint is not None:
        assert hint in " ".join(res.output.split())
    assert not out.exists()
    res, out = calibrate_csv(tmp_path, ds, "--accept", "bench test, not for a patient")
    assert res.exit_code == 0, res.output
    record = json.loads((out / "calibration.json").read_text())
    assert record["accepted"]["reason"] == "bench test, not for a patient"
    assert "bench test" in (out / "model.yaml").read_text()
    # its export goes on (exit 0), and says the gate failed before it reaches a controller
    res = runner.invoke(app, ["export", "--robot", str(out / "model.yaml"), "--format", "urdf",
                              "--out", str(tmp_path / "accepted.urdf")])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert (f"its calibration failed the fit-quality gate ({status}) and was written with "
            "--accept ('bench test, not for a patient')") in " ".join(res.stderr.split())  # fmt: skip


def test_zero_degrees_of_freedom_is_exit_4(tmp_path: Path) -> None:
    """Four poses give 24 residuals for 24 parameters: exit 4 stating the counts."""
    _, ds = table2_data(4)
    res, out = calibrate_csv(tmp_path, ds.subset(np.arange(4)), "--drop-unidentifiable")
    assert res.exit_code == 4, res.output
    assert "4 poses give 24 residuals for 24 parameters" in res.output
    assert not out.exists()


def test_false_alarm_rate_on_clean_table2_data() -> None:
    """The gate's false alarms on clean simulated Table 2 data, 200 virtual robots: under 1 %.

    Counted: any diagnosis before solving, or a failed check after (OLS, declared sigmas).
    """
    alarms = []
    for seed in range(200):
        _, ds = table2_data(1000 + seed)
        if diagnose_data(aria(), ds):
            alarms.append(seed)
            continue
        res = identify(aria(), ds, "ols", sigma_pos=SIGMA_POS, sigma_rot=SIGMA_ROT)
        if not (res.success and assess_fit(res).ok):
            alarms.append(seed)
    print(f"\n  gate false alarms on clean Table 2 data: {len(alarms)} / 200 {alarms}")
    assert len(alarms) < 2


def test_scaled_standard_errors_against_a_pose_bootstrap() -> None:
    """With joint compliance fitted by a geometric model (residuals 2.4x the declared noise),
    the scaled standard errors follow a pose bootstrap; the formal ones are far too small.

    Per parameter the ratio scatters (0.4-2.7 in this case); the median over the 24
    parameters is within 30 % of the bootstrap, the formal ones' median about half of it.
    """
    nominal = aria()
    vr = virtual_robot(nominal, SimulationConfig(), rng=1)
    rng = np.random.default_rng(2)
    lo, hi = nominal.limits[:, 0], nominal.limits[:, 1]
    q = rng.uniform(np.maximum(lo, -2.5), np.minimum(hi, 2.5), (60, 6))
    ds = vr.measure(q, rng, registration=np.eye(4))
    res = identify(nominal, ds, "ols", sigma_pos=SIGMA_POS, sigma_rot=SIGMA_ROT)
    assert res.success and res.variance_factor > 4.0
    boot = bootstrap(nominal, ds, "ols", resamples=100, rng=3, sigma_pos=SIGMA_POS,
                     sigma_rot=SIGMA_ROT)  # fmt: skip
    assert boot.failed == 0 and boot.names == res.names
    scaled = float(np.median(res.standard_errors / boot.standard_errors))
    formal = float(np.median(res.standard_errors_formal / boot.standard_errors))
    print(f"\n  median SE / bootstrap: scaled {scaled:.3f}, formal {formal:.3f}")
    assert 0.7 <= scaled <= 1.3
    assert formal < 0.7


def test_validate_requirement_verdict_flips(tmp_path: Path) -> None:
    """validate --requirement-mm/--requirement-deg: PASS exit 0 under the maximum error, FAIL
    exit 6 when the requirement is tighter than the measured maximum."""
    true, ds = table2_data(5)
    data = tmp_path / "held_out.csv"
    data.write_text(dataset_to_csv_text(ds, aria()), encoding="utf-8")
    model = tmp_path / "true.yaml"
    from kincal.io.model_file import save_robot

    save_robot(true, model)
    base = ["validate", str(data), "--robot", str(model)]
    ok = runner.invoke(app, [*base, "--requirement-mm", "1", "--requirement-deg", "0.66"])
    assert ok.exit_code == 0, ok.output
    assert "requirement position: max" in ok.output and "PASS" in ok.output
    bad = runner.invoke(app, [*base, "--requirement-mm", "0.01", "--requirement-deg", "0.66"])
    assert bad.exit_code == 6, bad.output
    assert "FAIL" in bad.output
    nominal = runner.invoke(
        app, ["validate", str(data), "--robot", "aria", "--requirement-mm", "1", "--json"]
    )
    assert nominal.exit_code == 6
    assert json.loads(nominal.stdout)["requirement"]["passed"] is False


def test_poses_around_one_configuration_are_noted(tmp_path: Path) -> None:
    """60 poses within +-5 deg of one configuration (issue 14: "no warning"): the fit passes
    the gate (standard errors within half a tolerance, condition number under 1000: the data
    do determine the model near there), and calibrate notes, for every joint, that the model
    is calibrated near those joint values only; clean Table 2 data get no such note."""
    true, ds = table2_data(6)
    rng = np.random.default_rng(6)
    q = ds.q[0] + rng.uniform(-np.deg2rad(5), np.deg2rad(5), (60, 6))
    T = perturb_poses(forward_kinematics(true, q), SIGMA_POS, SIGMA_ROT, rng)
    res, out = calibrate_csv(tmp_path, Dataset(q=q, T=T), "--method", "ols")
    assert res.exit_code == 0, res.output
    notes = json.loads((out / "calibration.json").read_text())["notes"]
    assert len(notes) == 6 and all("calibrated near those values only" in n for n in notes)
    assert coverage_notes(aria(), ds) == ()
