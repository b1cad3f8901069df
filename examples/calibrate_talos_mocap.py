"""Calibrate a real humanoid arm from motion capture: TALOS torso + arm, Qualisys, end to end.

The data are two real sessions of FIGAROH (Apache-2.0; FIGAROH, Copyright 2021-2025 Thanh
Nguyen; 2022-2023 CNRS; Toward SAS; recorded by Thanh Nguyen at LAAS-CNRS), read from
``shared/data/real/figaroh_talos_mocap/`` beside the checkout and never copied into the
project; the model is imported from ``example_robot_data_urdf/talos_full_v2.urdf``.

Steps, each timed:

1. import the URDF chain ``base_link`` -> ``arm_<side>_7_link`` (torso_1, torso_2, arm 1-7):
   ``base_link`` carries the ``waist`` body, ``arm_<side>_7_link`` the ``endeffector`` body;
2. convert the session to the kincal dataset CSV: the measurement is the end-effector body in
   the waist body's frame, ``T_waist^-1 T_endeffector`` (the Qualisys quaternions are scalar
   last; the CSV's are ``qw, qx, qy, qz``); the unknown body mounts are the model's ``base_*``
   (waist body -> ``base_link``) and ``tool_*`` (``arm_<side>_7_link`` -> body) parameters;
3. find the rows whose end-effector orientation Qualisys reported rotated (a marker relabel) by
   a stated rule, after a fit of the frames to the positions alone (:func:`flipped_rows`);
4. calibrate three parameter sets with :func:`kincal.identification.identify` and the
   fit-quality gate :func:`kincal.quality.assess_fit`: (a) frames only, (b) frames + joint
   offsets, (c) ``default+base+tool``; and their 5-fold held-out RMSE.

Run: ``python examples/calibrate_talos_mocap.py [--out-dir DIR]`` (prints the tables, writes the
dataset CSVs ``talos_1354.csv``, ``talos_1418.csv`` into DIR; a test runs it).
"""

from __future__ import annotations

import csv
import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from kincal.dataset import Dataset, read_csv, write_csv
from kincal.identification import CalibrationResult, identify
from kincal.io.urdf import import_urdf
from kincal.kinematics import forward_kinematics
from kincal.model import Robot, identify_mask_from_spec
from kincal.quality import assess_fit
from kincal.spatial import (
    invert_transform,
    matrix_from_quat_wxyz,
    pose_error,
    transform_from_rotation_translation,
)

_HERE = Path(__file__).resolve()
SHARED = _HERE.parents[2] / "shared"  # ../shared beside the checkout
if not SHARED.exists():  # a clone elsewhere on this machine
    SHARED = Path("/work/shared")
REAL = SHARED / "data" / "real"
URDF = REAL / "example_robot_data_urdf" / "talos_full_v2.urdf"
MOCAP = REAL / "figaroh_talos_mocap"
SESSIONS = {
    "1354": ("left", MOCAP / "qualisys_2022-03-15-1354_left_static_postures.csv"),
    "1418": ("right", MOCAP / "qualisys_2022-03-15-1418_right_static_postures.csv"),
}
FLIP_DEG = 45.0  # the rule's threshold on the orientation residual [deg]
K_FOLDS = 5
SEED = 0

T = TypeVar("T")


def timed(times: dict[str, float], step: str, fn: Callable[[], T]) -> T:
    """``fn()``, its wall time [s] added to ``times[step]``."""
    t0 = time.perf_counter()
    out = fn()
    times[step] = times.get(step, 0.0) + time.perf_counter() - t0
    return out


def talos_arm(side: str) -> Robot:
    """TALOS torso + one arm from the URDF: ``base_link`` (waist body) -> ``arm_<side>_7_link``."""
    return import_urdf(URDF, base="base_link", tip=f"arm_{side}_7_link", name=f"talos_{side}")


def _body_poses(rows: list[dict[str, str]], body: str) -> np.ndarray:
    p = np.array([[float(r[f"{body}_{a}"]) for a in "xyz"] for r in rows])
    # Qualisys: qx, qy, qz, qw (scalar last) -> kincal's w, x, y, z
    quat = np.array([[float(r[f"{body}_q{a}"]) for a in "wxyz"] for r in rows])
    return transform_from_rotation_translation(matrix_from_quat_wxyz(quat), p)


def convert_session(session_csv: Path, robot: Robot, out_csv: Path) -> Dataset:
    """Write the kincal dataset CSV of one session; returns it as read back by ``read_csv``.

    Joints ``q1_rad .. q9_rad`` in the model's order (its URDF joint names), the pose
    ``T_waist^-1 T_endeffector`` as ``x_m, y_m, z_m, qw, qx, qy, qz``, ``id`` the plateau.
    """
    with session_csv.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    names = robot.joint_names
    if names is None:
        raise ValueError("the model has no joint names: import it from the URDF")
    q = np.array([[float(r[name]) for name in names] for r in rows])
    T_rel = invert_transform(_body_poses(rows, "waist")) @ _body_poses(rows, "endeffector")
    ids = tuple(f"plateau{r['plateau']}" for r in rows)
    write_csv(out_csv, Dataset(q=q, T=T_rel, ids=ids), robot, orientation="quat")
    return read_csv(out_csv, robot)


def repeatability(session_csv: Path) -> dict[str, float]:
    """The data's own noise figures [m]: the spread of a plateau's mean, from the file's columns.

    Per row, the standard error of the relative position is taken as
    ``sqrt(s_ee^2 / n_ee + s_waist^2 / n_waist)`` with ``s`` the largest per-axis standard
    deviation of the body in the averaging window (``*_std_mm``) and ``n`` its sample count.
    """
    with session_csv.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    se = np.array([
        math.hypot(float(r["endeffector_std_mm"]) / math.sqrt(float(r["n_endeffector"])),
                   float(r["waist_std_mm"]) / math.sqrt(float(r["n_waist"])))
        for r in rows
    ]) * 1e-3  # fmt: skip
    return {"median_m": float(np.median(se)), "rms_m": float(np.sqrt(np.mean(se**2))),
            "max_m": float(se.max())}  # fmt: skip


# ----------------------------------------------------------------------------------------
# the three parameter sets
FRAMES = "base+tool"


def parameter_sets(robot: Robot) -> dict[str, str]:
    """The identify specs of (a) frames only, (b) + joint offsets, (c) the default set.

    ``theta1`` and ``theta9`` are left out of (b): a constant rotation about the first (last)
    joint axis is absorbed exactly by the 6-D base (tool) frame, so with both frames free they
    are structurally unidentifiable (``identify`` would refuse them).
    """
    n = robot.n_joints
    offsets = "+".join(f"theta{i}" for i in range(2, n))
    return {
        "a_frames": FRAMES,
        "b_offsets": f"{FRAMES}+{offsets}",
        "c_default": "default+base+tool",
    }


def _rms_mm_deg(errors: np.ndarray) -> tuple[float, float]:
    pos = np.linalg.norm(errors[:, :3], axis=1)
    ang = np.linalg.norm(errors[:, 3:], axis=1)
    return float(np.sqrt(np.mean(pos**2)) * 1e3), float(np.degrees(np.sqrt(np.mean(ang**2))))


@dataclass(frozen=True)
class Noise:
    """Declared measurement noise [m], [rad] and how it was chosen."""

    sigma_pos: float
    sigma_rot: float
    how: str


#: lever arm turning the position noise into an orientation noise [m]: the file gives no
#: orientation spread, and the marker layout is not documented (an assumption, stated)
BODY_RADIUS = 0.05


def declared_noise(session_csv: Path) -> Noise:
    """sigma_pos = RMS over rows of the plateau-mean standard error (:func:`repeatability`);
    sigma_rot = sigma_pos / :data:`BODY_RADIUS` (the file has no orientation spread)."""
    rep = repeatability(session_csv)
    sp = rep["rms_m"]
    return Noise(sp, sp / BODY_RADIUS,
                 f"sigma_pos = RMS plateau-mean standard error {sp * 1e3:.3f} mm; sigma_rot = "
                 f"sigma_pos / {BODY_RADIUS * 1e3:g} mm = {math.degrees(sp / BODY_RADIUS):.3f} deg")  # fmt: skip


def fit(robot: Robot, data: Dataset, spec: str, noise: Noise) -> CalibrationResult:
    """OLS identification of ``spec`` with the declared noise (outlier detection on)."""
    return identify(robot.with_identify(identify_mask_from_spec(spec, robot)), data, "ols",
                    sigma_pos=noise.sigma_pos, sigma_rot=noise.sigma_rot)  # fmt: skip


def flipped_rows(robot: Robot, data: Dataset, noise: Noise) -> tuple[np.ndarray, np.ndarray]:
    """The rows whose end-effector orientation is reported rotated, and every row's angle [deg].

    The rule: fit the frames alone (``base+tool``, 12 parameters) to every row with
    :func:`identify`'s outlier machinery (deleted residuals; at 30 % named rows its robust fit
    takes over); a row is flipped when that fit leaves it out or down-weights it (row weight
    below 0.5) **and** its orientation residual exceeds :data:`FLIP_DEG` (45 deg). No row
    number is given by hand.
    """
    res = fit(robot, data, FRAMES, noise)
    if res.status != "converged":
        raise RuntimeError(f"frames-only fit: {res.message}")
    angle = np.degrees(np.linalg.norm(res.errors[:, 3:], axis=1))
    return np.nonzero((res.row_weights < 0.5) & (angle > FLIP_DEG))[0], angle


def kfold(
    robot: Robot, data: Dataset, spec: str, noise: Noise, k: int = K_FOLDS, seed: int = SEED
) -> dict[str, Any]:
    """Row-wise k-fold: held-out RMS position [mm] and orientation [deg] over all rows, each
    fold's status, and each fold's fit (``fits``, for ``talos_compliance.py``'s compliances)."""
    folds = np.array_split(np.random.default_rng(seed).permutation(len(data)), k)
    err = np.zeros((len(data), 6))
    fits = []
    for test in folds:
        train = np.setdiff1d(np.arange(len(data)), test)
        res = fit(robot, data.subset(train), spec, noise)
        fits.append(res)
        sub = data.subset(test)
        err[test] = pose_error(sub.T, forward_kinematics(res.robot, sub.q))
    pos, ang = _rms_mm_deg(err)
    return {"pos_mm": pos, "rot_deg": ang, "statuses": [r.status for r in fits], "fits": fits}


def calibrate_session(session: str, tmp: Path) -> dict[str, Any]:
    """Steps 1-4 for one session; the figures as a dict (the printed tables' numbers)."""
    side, path = SESSIONS[session]
    times: dict[str, float] = {}
    robot = timed(times, "import_urdf", lambda: talos_arm(side))
    data = timed(
        times, "convert", lambda: convert_session(path, robot, tmp / f"talos_{session}.csv")
    )
    noise = declared_noise(path)
    flipped, angle = timed(times, "find_flipped", lambda: flipped_rows(robot, data, noise))
    assert data.ids is not None
    clean = data.subset(np.setdiff1d(np.arange(len(data)), flipped))
    out: dict[str, Any] = {
        "session": session, "side": side, "rows": len(data), "noise": noise,
        "flipped": [data.ids[k] for k in flipped], "flipped_deg": angle[flipped].tolist(),
        "sets": {}, "times_s": times,
    }  # fmt: skip
    for label, spec in parameter_sets(robot).items():
        res = timed(times, f"fit_{label}", partial(fit, robot, clean, spec, noise))
        gate = assess_fit(res)
        live = res.row_weights > 0.5
        pos, ang = _rms_mm_deg(res.errors[live])
        cv = timed(times, f"kfold_{label}", partial(kfold, robot, clean, spec, noise))
        out["sets"][label] = {
            "spec": spec, "n_params": len(res.names), "status": res.status,
            "gate": gate.status, "gate_message": gate.message(),
            "variance_factor": res.variance_factor,
            "fit_pos_mm": pos, "fit_rot_deg": ang,
            "outliers": list(res.outlier_labels),
            "kfold_pos_mm": cv["pos_mm"], "kfold_rot_deg": cv["rot_deg"],
            "kfold_statuses": cv["statuses"],
        }  # fmt: skip
    return out


def report(r: dict[str, Any]) -> str:
    """A plain-text table of one session's figures."""
    lines = [
        f"session {r['session']} ({r['side']} arm): {r['rows']} rows, "
        f"{len(r['flipped'])} flipped end-effector orientations found: {', '.join(r['flipped']) or '-'}",
        f"  declared noise: {r['noise'].how}",
        f"  {'set':<10} {'P':>3} {'fit mm':>7} {'fit deg':>7} {'chi2/dof':>8} {'gate':<16}"
        f" {'5-fold mm':>9} {'5-fold deg':>10}  status",
    ]
    for label, s in r["sets"].items():
        lines.append(
            f"  {label:<10} {s['n_params']:>3} {s['fit_pos_mm']:>7.2f} {s['fit_rot_deg']:>7.2f}"
            f" {s['variance_factor']:>8.3g} {s['gate']:<16} {s['kfold_pos_mm']:>9.2f}"
            f" {s['kfold_rot_deg']:>10.2f}  {s['status']}"
            + (f"; outliers named: {'; '.join(s['outliers'])}" if s["outliers"] else "")
        )
    lines.append("  time [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in r["times_s"].items()))
    return "\n".join(lines)


def main(tmp: Path | None = None) -> dict[str, dict[str, Any]]:
    """Both sessions end to end; prints the tables and returns the figures."""
    if tmp is None:
        tmp = Path(tempfile.mkdtemp(prefix="talos-"))
    results = {}
    for session in SESSIONS:
        results[session] = calibrate_session(session, tmp)
        print(report(results[session]), flush=True)
    return results


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out-dir", type=Path, help="folder for talos_1354.csv, talos_1418.csv")
    parser.add_argument("--out", type=Path, dest="out_dir", help=argparse.SUPPRESS)  # old name
    args = parser.parse_args()
    if args.out_dir is not None:
        args.out_dir.mkdir(parents=True, exist_ok=True)
    main(args.out_dir)
