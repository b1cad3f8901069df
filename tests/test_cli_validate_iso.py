"""``kincal validate --iso9283`` on repeated visits of commanded poses (ISO 9283-style AP/RP)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from kincal.cli import app
from kincal.dataset import Dataset, write_csv
from kincal.fixture import aria_table2, reach
from kincal.kinematics import forward_kinematics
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
    rows = json.loads(res.output)["iso9283_style"]["per_pose"]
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
