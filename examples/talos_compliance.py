"""Does joint compliance help on real data? TALOS torso + arm, Qualisys, k-fold with and without.

The data and the steps are those of ``calibrate_talos_mocap.py`` (FIGAROH's two real sessions,
read from ``shared/data/real/figaroh_talos_mocap/``, never copied into the project; the flipped
end-effector orientations found by the same rule and left out). The model is imported with
its link masses (``import_urdf(..., masses=True)``: every URDF ``<inertial>``, the other arm,
the head and the grippers lumped on the torso links at their zero joint values), gravity
``(0, 0, -9.81)`` in ``base_link`` (the waist: the robot stands upright, an assumption).

For each parameter set of that example (frames only; + joint offsets; the default set) the
5-fold held-out RMS error is computed three ways: (1) geometry only, as there; (2) + the
compliance of the torso joints the gravity loads (``torso_1`` turns about the vertical and
carries no gravity torque, so this is ``c2``, ``torso_2``); (3) + the compliance of every loaded
joint (``c2 .. c9``). The folds and the fit are the base example's (its ``kfold``), the same
for the three.

Measured (this script, 2026-12-16, and again 2026-12-24 with the same figures: the fits are
OLS, so OPT1's bound ``c >= 0`` does not enter; 5-fold held-out RMS position [mm] / angle [deg],
every fold converged):

=========  ===========  ===========  ===========  ===========  ===========  ===========
session    1354 geom.   + torso c    + all c      1418 geom.   + torso c    + all c
=========  ===========  ===========  ===========  ===========  ===========  ===========
frames     8.04 / 2.17  8.01 / 2.09  4.47 / 1.18  4.42 / 1.18  4.46 / 1.19  4.36 / 1.29
+ offsets  3.16 / 1.01  2.58 / 1.05  2.62 / 1.08  3.02 / 1.08  2.86 / 1.05  3.58 / 1.04
default    1.36 / 0.76  1.43 / 0.77  0.93 / 0.57  2.29 / 0.71  2.32 / 0.70  2.48 / 0.65
=========  ===========  ===========  ===========  ===========  ===========  ===========

Honestly: with frames + joint offsets, ``c2`` (torso_2) lowers the held-out error a little in
both sessions (3.16 -> 2.58 mm, 3.02 -> 2.86 mm) with a consistent, physical value (2.3e-4 ..
3.7e-4 rad/(N m) over the folds and sessions, a stiffness near 3e3 N m/rad). With the full
geometric set (the calibration one would use) the torso compliance does not help (1.36 ->
1.43 mm, 2.29 -> 2.32 mm): its estimate drops to 0.5e-4 .. 1.6e-4 (1354) and changes sign
between folds (1418), so it aliases with the geometry at these 56 / 25 postures. The
compliance of every loaded joint lowers 1354's error (1.36 -> 0.93 mm) but with a *negative*
``c2`` in every fold (unphysical: the fit absorbs something else, e.g. the lumped masses of the
other arm, or joint-side readings that already include the deflection) and raises 1418's
(2.29 -> 2.48 mm). On these data compliance is not a reliable improvement.

Run: ``python examples/talos_compliance.py`` (prints the table, about 6 s of CPU;
``tests/test_talos_compliance_example.py`` runs it when the data are there and checks this
table and the compliance claims above against what it measures). The numbers are what they
are: the script reports them, it does not assert that compliance helps.
"""

from __future__ import annotations

import runpy
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from kincal.compliance import loaded_joints
from kincal.dataset import Dataset
from kincal.io.urdf import import_urdf
from kincal.model import Robot

_BASE = runpy.run_path(str(Path(__file__).resolve().with_name("calibrate_talos_mocap.py")),
                       run_name="talos_base")  # fmt: skip
URDF: Path = _BASE["URDF"]
SESSIONS: dict[str, tuple[str, Path]] = _BASE["SESSIONS"]


def talos_arm_with_masses(side: str) -> Robot:
    """TALOS ``base_link`` -> ``arm_<side>_7_link`` with the URDF's masses (compliances 0)."""
    return import_urdf(URDF, base="base_link", tip=f"arm_{side}_7_link", name=f"talos_{side}",
                       masses=True)  # fmt: skip


def compliance_terms(robot: Robot, joints: list[int]) -> str:
    """``+c<i>`` for the listed joints (1-based) that gravity loads."""
    loaded = loaded_joints(robot)
    return "".join(f"+c{i}" for i in joints if loaded[i - 1])


def kfold(robot: Robot, data: Dataset, spec: str, noise: Any) -> dict[str, Any]:
    """The base example's k-fold (same folds, same OLS fit): held-out RMS position [mm] and
    angle [deg], each fold's status, and each fold's compliances ``c`` [rad/(N m)]."""
    cv = _BASE["kfold"](robot, data, spec, noise)
    fits = cv.pop("fits")
    cv["c"] = [[float(v) for n, v in zip(r.names, r.x, strict=True) if n.startswith("c")]
               for r in fits]  # fmt: skip
    return dict(cv)


def session_table(session: str, tmp: Path) -> dict[str, Any]:
    """The k-fold errors of one session, per parameter set and compliance variant."""
    side, path = SESSIONS[session]
    robot = talos_arm_with_masses(side)
    data = _BASE["convert_session"](path, robot, tmp / f"talos_{session}.csv")
    noise = _BASE["declared_noise"](path)
    flipped, _ = _BASE["flipped_rows"](robot, data, noise)
    clean = data.subset(np.setdiff1d(np.arange(len(data)), flipped))
    n = robot.n_joints
    variants = {
        "geometry": "",
        "+torso c": compliance_terms(robot, [1, 2]),
        "+all c": compliance_terms(robot, list(range(1, n + 1))),
    }
    out: dict[str, Any] = {"session": session, "side": side, "rows": len(clean),
                           "mass_kg": 0.0 if robot.masses is None else float(robot.masses.sum()),
                           "sets": {}}  # fmt: skip
    for label, spec in _BASE["parameter_sets"](robot).items():
        out["sets"][label] = {
            name: {"spec": spec + extra, **kfold(robot, clean, spec + extra, noise)}
            for name, extra in variants.items()
        }
    return out


def report(r: dict[str, Any]) -> str:
    """A plain-text table of one session's k-fold figures."""
    lines = [f"session {r['session']} ({r['side']} arm): {r['rows']} rows after the flipped "
             f"ones, moving mass {r['mass_kg']:.1f} kg",
             f"  {'set':<10} {'variant':<9} {'5-fold mm':>9} {'5-fold deg':>10}  "
             "c [rad/(N m)] per fold (first c)"]  # fmt: skip
    for label, variants in r["sets"].items():
        for name, v in variants.items():
            cs = ", ".join(f"{c[0]:.2e}" for c in v["c"] if c) or "-"
            bad = [s for s in v["statuses"] if s != "converged"]
            lines.append(f"  {label:<10} {name:<9} {v['pos_mm']:>9.2f} {v['rot_deg']:>10.2f}  "
                         f"{cs}" + (f"  (not converged: {bad})" if bad else ""))  # fmt: skip
    return "\n".join(lines)


def main(tmp: Path | None = None) -> dict[str, dict[str, Any]]:
    """Both sessions; prints the tables and returns the figures."""
    if tmp is None:
        tmp = Path(tempfile.mkdtemp(prefix="talos-c-"))
    results = {}
    for session in SESSIONS:
        results[session] = session_table(session, tmp)
        print(report(results[session]), flush=True)
    return results


if __name__ == "__main__":
    main()
