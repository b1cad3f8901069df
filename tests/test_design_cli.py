"""``kincal design arbitrary | cluster | evaluate``: mm/deg options, outputs, exit code 2."""

from __future__ import annotations

import json
import os

import numpy as np
from typer.testing import CliRunner

from kincal.cli.design import app
from kincal.fixture import ARIA_TABLE2_XYZ_M, read_design_csv

runner = CliRunner()


def test_arbitrary_defaults_write_table2(tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """The defaults are paper Table 2: the CSV rounds to the printed mm; a figure is written."""
    monkeypatch.setenv("MPLBACKEND", "Agg")
    out, fig = tmp_path / "t2.csv", tmp_path / "t2.png"
    res = runner.invoke(app, ["arbitrary", "--robot", "aria", "--out", str(out), "--figure", str(fig),
                              "--check-robots", "3"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "O2" in res.output and "reachability" in res.output
    d = read_design_csv(out, n_joints=6)
    assert np.array_equal(np.round(d.xyz_m * 1e3), np.round(ARIA_TABLE2_XYZ_M * 1e3))
    assert d.q_design is not None
    assert fig.read_bytes()[:4] == b"\x89PNG"


def test_bad_input_exits_2_and_writes_nothing(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Negative radius, a missing folder, an unreachable circle, a bad CSV: exit 2, no files."""
    out = tmp_path / "d.csv"
    cases = [
        ["arbitrary", "--robot", "aria", "--radius-mm", "-5", "--out", str(out)],
        ["arbitrary", "--robot", "aria", "--count", "0", "--out", str(out)],
        ["arbitrary", "--robot", "aria", "--out", str(tmp_path / "nope" / "d.csv")],
        ["arbitrary", "--robot", "aria", "--center-mm", "3000", "0", "200", "--out", str(out), "--check-robots", "0"],
        ["cluster", "--robot", "aria", "--region-mm", "0", "0", "0", "100", "100", "100", "--cube-mm", "500",
         "--out", str(out)],
        ["cluster", "--robot", "aria", "--region-mm", "100", "0", "0", "0", "100", "100", "--cube-mm", "50",
         "--out", str(out)],
        ["arbitrary", "--robot", "aria", "--center-mm", "1", "2", "--out", str(out)],
    ]  # fmt: skip
    for args in cases:
        res = runner.invoke(app, args)
        assert res.exit_code == 2, (args, res.output)
    # the messages give the millimetres as typed (the library's corners are in metres)
    res = runner.invoke(app, cases[5])
    assert (
        "--region-mm: expected XMIN YMIN ZMIN below XMAX YMAX ZMAX in each axis [mm], got "
        "100 0 0 0 100 100" in " ".join(res.output.split())
    )
    res = runner.invoke(app, [*cases[4][:-3], "0", "--out", str(out)])
    assert res.exit_code == 2 and "--cube-mm: expected a side > 0 [mm], got 0" in res.output
    bad = tmp_path / "bad.csv"
    bad.write_text("slot,x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg\n1,a,2,3,0,0,0\n")
    res = runner.invoke(
        app, ["evaluate", str(bad), "--robot", "aria", "--out-dir", str(tmp_path / "ev")]
    )
    assert res.exit_code == 2
    assert "line 2" in res.output
    res = runner.invoke(app, ["evaluate", str(bad), "--robot", "aria", "--methods", "lsq"])
    assert res.exit_code == 2
    assert sorted(os.listdir(tmp_path)) == ["bad.csv"]


def test_cluster_writes_a_design_in_distinct_cubes(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Workspace clustering from the CLI: 10 slots, 10 cubes, reachable; CSV with configurations."""
    out = tmp_path / "c.csv"
    res = runner.invoke(app, ["cluster", "--robot", "aria", "--region-mm", "66", "116", "185", "566", "592", "335",
                              "--cube-mm", "100", "--count", "10", "--candidates", "800",
                              "--check-robots", "5", "--seed", "1", "--out", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    d = read_design_csv(out, n_joints=6)
    from kincal.fixture import cube_index

    cubes = cube_index(d.xyz_m, np.array([[0.066, 0.116, 0.185], [0.566, 0.592, 0.335]]), 0.1)
    assert np.unique(cubes).size == 10 and np.all(cubes >= 0)


def test_evaluate_prints_comparison_and_writes_json_and_figures(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """evaluate DESIGN.csv --robots K --seed S --jobs N: table, evaluation.json, errors.png."""
    out = tmp_path / "t2.csv"
    assert (
        runner.invoke(
            app, ["arbitrary", "--robot", "aria", "--out", str(out), "--check-robots", "0"]
        ).exit_code
        == 0
    )
    ev_dir = tmp_path / "ev"
    res = runner.invoke(app, ["evaluate", str(out), "--robot", "aria", "--robots", "4", "--seed", "3", "--jobs", "1",
                              "--methods", "ols,opt2", "--region-poses", "20",
                              "--workspace-poses", "30", "--out-dir", str(ev_dir)])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "OLS" in res.output and "workspace" in res.output
    record = json.loads((ev_dir / "evaluation.json").read_text())
    assert record["robots"] == 4 and record["methods"] == ["nom", "ols", "opt2"]
    assert record["summary"]["ols"]["region"]["position_median_mm"] < 1.0
    # the completion marker, written last, makes the folder a result kincal may replace (issue 14)
    assert sorted(os.listdir(ev_dir)) == [
        "design.png", "errors.png", "evaluation.json", "kincal-complete"
    ]  # fmt: skip


def test_design_files_record_the_robot_and_honour_the_umask(tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """Under umask 022 the design CSV, its figure and the evaluation folder's files are 0644;
    the CSV's robot, robot_sha256 columns and evaluation.json's robot record name the robot
    and the model's sha256; a design evaluated on another robot is said so (a warning)."""
    import hashlib

    from kincal.io.model_file import dumps_robot, save_robot
    from kincal.robots import aria

    monkeypatch.setenv("MPLBACKEND", "Agg")
    sha = hashlib.sha256(dumps_robot(aria()).encode("utf-8")).hexdigest()
    out, fig, ev = tmp_path / "d.csv", tmp_path / "d.png", tmp_path / "ev"
    old = os.umask(0o022)
    try:
        res = runner.invoke(app, ["arbitrary", "--robot", "aria", "--out", str(out),
                                  "--figure", str(fig), "--check-robots", "2"])  # fmt: skip
        assert res.exit_code == 0, res.output
        assert f"robot: ARIA (built-in); model sha256 {sha[:12]}" in res.output
        res = runner.invoke(app, ["evaluate", str(out), "--robot", "aria", "--robots", "2",
                                  "--methods", "OLS", "--region-poses", "10",
                                  "--workspace-poses", "10", "--out-dir", str(ev)])  # fmt: skip
        assert res.exit_code == 0, res.output
    finally:
        os.umask(old)
    for p in (out, fig, *ev.iterdir()):
        assert os.stat(p).st_mode & 0o777 == 0o644, p
    assert os.stat(ev).st_mode & 0o777 == 0o755
    d = read_design_csv(out, n_joints=6)
    assert d.info["robot"] == "ARIA" and d.info["robot_sha256"] == sha
    header = out.read_text().splitlines()[0].split(",")
    assert header[-2:] == ["robot", "robot_sha256"]
    record = json.loads((ev / "evaluation.json").read_text())
    assert record["robot"]["name"] == "ARIA" and record["robot"]["sha256"] == sha
    assert record["methods"] == ["nom", "ols"]
    other = aria().with_parameters({"d1": aria().parameter("d1") + 1e-3})
    save_robot(other, tmp_path / "other.yaml")
    res = runner.invoke(app, ["evaluate", str(out), "--robot", str(tmp_path / "other.yaml"),
                              "--robots", "1", "--methods", "ols", "--region-poses", "5",
                              "--workspace-poses", "5", "--out-dir", str(tmp_path / "ev2")])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "was designed for the robot 'ARIA'" in " ".join(res.output.split())


def test_progress_advances_per_robot_and_per_candidate_batch() -> None:
    """The reachability check reports after the nominal robot and each virtual robot (total
    robots + 1); clustering reports its candidates found, ending at the total."""
    from kincal.fixture import aria_table2, check_reachability, cluster_design
    from kincal.robots import aria

    seen: list[tuple[int, int]] = []
    check_reachability(aria_table2(), aria(), robots=3, rng=np.random.default_rng(0),
                       progress=lambda d, n: seen.append((d, n)))  # fmt: skip
    assert seen == [(1, 4), (2, 4), (3, 4), (4, 4)]
    found: list[tuple[int, int]] = []
    region = np.array([[0.066, 0.116, 0.185], [0.566, 0.592, 0.335]])
    cluster_design(aria(), region, 0.1, 5, candidates=300, check_robots=0,
                   rng=np.random.default_rng(1), progress=lambda d, n: found.append((d, n)))  # fmt: skip
    assert found and found[-1] == (300, 300)
    assert [d for d, _ in found] == sorted(d for d, _ in found)
