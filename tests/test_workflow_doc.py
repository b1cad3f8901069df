"""Every command of docs/workflow.md runs, with the exit code the page says.

The ``bash`` blocks are read from the page; ``kincal ...`` lines run through typer's CliRunner on
``kincal.cli.app`` in a temporary folder, ``python examples/...`` lines through runpy. The
arm is a small UR5-like URDF written here; ``data.csv`` and ``held_out.csv`` are simulated at
the designed joint values (the "record" step). The block marked ``# needs: ../shared/data/real``
runs on the real TALOS data where they exist. Run with ``-s`` to see the outputs.
"""

from __future__ import annotations

import csv
import re
import runpy
import shlex
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import SHARED, needs_talos
from kincal.cli import app
from kincal.dataset import Dataset, write_csv
from kincal.identification import identify
from kincal.io.model_file import load_robot
from kincal.io.urdf import import_urdf
from kincal.kinematics import forward_kinematics
from kincal.model import Robot, identify_mask_from_spec
from kincal.spatial import exp_so3

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "workflow.md"
NEEDS_REAL = "# needs: ../shared/data/real"
runner = CliRunner()

#: a UR5-like arm (the joint origins of UR's URDF; y axes as well as z), no meshes
ROBOT_URDF = """<?xml version="1.0"?>
<robot name="arm6">
  <link name="base_link"/><link name="shoulder_link"/><link name="upper_arm_link"/>
  <link name="forearm_link"/><link name="wrist_1_link"/><link name="wrist_2_link"/>
  <link name="wrist_3_link"/><link name="tool0"/>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/><child link="shoulder_link"/>
    <origin rpy="0 0 0" xyz="0 0 0.089159"/><axis xyz="0 0 1"/>
    <limit effort="150" lower="-6.28318530718" upper="6.28318530718" velocity="3.15"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/><child link="upper_arm_link"/>
    <origin rpy="0 1.57079632679 0" xyz="0 0.13585 0"/><axis xyz="0 1 0"/>
    <limit effort="150" lower="-6.28318530718" upper="6.28318530718" velocity="3.15"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/><child link="forearm_link"/>
    <origin rpy="0 0 0" xyz="0 -0.1197 0.425"/><axis xyz="0 1 0"/>
    <limit effort="150" lower="-3.14159265359" upper="3.14159265359" velocity="3.15"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/><child link="wrist_1_link"/>
    <origin rpy="0 1.57079632679 0" xyz="0 0 0.39225"/><axis xyz="0 1 0"/>
    <limit effort="28" lower="-6.28318530718" upper="6.28318530718" velocity="3.2"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/><child link="wrist_2_link"/>
    <origin rpy="0 0 0" xyz="0 0.093 0"/><axis xyz="0 0 1"/>
    <limit effort="28" lower="-6.28318530718" upper="6.28318530718" velocity="3.2"/>
  </joint>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/><child link="wrist_3_link"/>
    <origin rpy="0 0 0" xyz="0 0 0.09465"/><axis xyz="0 1 0"/>
    <limit effort="28" lower="-6.28318530718" upper="6.28318530718" velocity="3.2"/>
  </joint>
  <joint name="tool0_fixed_joint" type="fixed">
    <parent link="wrist_3_link"/><child link="tool0"/>
    <origin rpy="-1.57079632679 0 0" xyz="0 0.0823 0"/>
  </joint>
</robot>
"""


def doc_blocks() -> list[list[str]]:
    """The ``bash`` blocks of the page, each a list of its non-empty lines."""
    text = DOC.read_text(encoding="utf-8")
    blocks = re.findall(r"^```bash\n(.*?)^```", text, flags=re.S | re.M)
    return [[ln.strip() for ln in b.splitlines() if ln.strip()] for b in blocks]


def _split(line: str) -> tuple[list[str], int]:
    """A command line's words (``../shared`` resolved) and its expected exit code."""
    expected = 0
    m = re.search(r"\s+#\s*exit\s+(\d+)\s*$", line)
    if m:
        expected = int(m.group(1))
        line = line[: m.start()]
    words = [w.replace("../shared", str(SHARED)) for w in shlex.split(line)]
    return words, expected


def _true_arm(nominal: Robot, rng: np.random.Generator) -> Robot:
    """The arm as built: identified parameters off by up to 2 mm / 0.3 deg; an unknown mocap
    frame (base) and probe mount (tool)."""
    p = nominal.parameters.copy()
    m = nominal.identify_mask
    span = np.where(nominal.is_length, 2e-3, np.deg2rad(0.3))
    p[m] += rng.uniform(-1, 1, m.sum()) * span[m]
    return (nominal.with_parameters(p).with_base([0.8, -0.4, 0.1, 0.02, -0.03, 1.2])
            .with_tool([0.01, -0.02, 0.12, 0.3, 0.1, -0.2]))  # fmt: skip


def _record(design: Path, out: Path, nominal: Robot, true: Robot, rng: np.random.Generator) -> None:
    """Simulated measurements at a design's joint values: 0.05 mm / 0.02 deg noise."""
    with design.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    n = nominal.n_joints
    q = np.deg2rad([[float(r[f"q{j}_deg"]) for j in range(1, n + 1)] for r in rows])
    T = forward_kinematics(true, q).copy()
    T[:, :3, 3] += rng.normal(0.0, 5e-5, (len(q), 3))
    dR = exp_so3(rng.normal(0.0, np.deg2rad(0.02), (len(q), 3)))
    T[:, :3, :3] = dR @ T[:, :3, :3]
    write_csv(out, Dataset(q=q, T=T), nominal, orientation="quat")


def _run(words: list[str], expected: int) -> str:
    if words[0] == "kincal":
        res = runner.invoke(app, words[1:])
        print(f"$ {shlex.join(words)}\n{res.output}")
        assert res.exit_code == expected, (words, res.output, res.exception)
        return str(res.output)
    assert words[:2] == ["python", words[1]] and words[1].startswith("examples/"), words
    argv = [str(ROOT / words[1]), *words[2:]]
    old = sys.argv
    sys.argv = argv
    try:
        runpy.run_path(argv[0], run_name="__main__")
    finally:
        sys.argv = old
    return ""


def test_every_block_line_is_a_command() -> None:
    """The page's bash blocks hold only commands this test runs (kincal or an example) and
    the one marker comment; nothing in a block is left unrun."""
    blocks = doc_blocks()
    assert len(blocks) >= 6
    for block in blocks:
        for line in block:
            assert line == NEEDS_REAL or line.startswith(("kincal ", "python examples/")), line


def test_workflow_commands_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Import, design, (simulated) record, calibrate with its honesty checks, validate and
    export: every command exits as the page says; the patched URDF's chain is the calibrated
    one up to the constant mocap and probe frames."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "robot.urdf").write_text(ROBOT_URDF, encoding="utf-8")
    rng = np.random.default_rng(2024)
    outputs: dict[str, str] = {}
    true: Robot | None = None
    for block in doc_blocks():
        if block[0] == NEEDS_REAL:
            continue
        for line in block:
            words, expected = _split(line)
            for name, design in (
                ("data.csv", "design.csv"),
                ("held_out.csv", "held_out_design.csv"),
            ):
                if name in words and not (tmp_path / name).exists():
                    nominal = load_robot(tmp_path / "model.yaml")
                    true = _true_arm(nominal, rng) if true is None else true
                    _record(tmp_path / design, tmp_path / name, nominal, true, rng)
            outputs[line] = _run(words, expected)
    text = "\n".join(outputs.values())
    assert "the measurement frame is not the model's base frame" in " ".join(text.split())
    assert not (tmp_path / "cal-no-frames").exists()
    assert not (tmp_path / "cal-optimistic" / "model.yaml").exists()
    assert "PASS" in text
    assert (tmp_path / "calibrated.urdf").is_file() and (tmp_path / "robot.urdf.bak").is_file()
    # the patched URDF chain equals the calibrated model up to constant base and tool frames
    cal = load_robot(tmp_path / "cal" / "model.yaml")
    patched = import_urdf(tmp_path / "robot.urdf", base="base_link", tip="tool0")
    q = np.random.default_rng(5).uniform(-2.0, 2.0, (40, 6))
    frames = patched.with_identify(identify_mask_from_spec("base+tool", patched))
    fit = identify(frames, Dataset.simulate(cal, q), "ols", detect_outliers=False)
    assert fit.success
    assert np.abs(fit.errors[:, :3]).max() < 1e-9 and np.abs(fit.errors[:, 3:]).max() < 1e-9


@needs_talos("TALOS block")
def test_talos_block_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The TALOS block: the example writes the dataset CSVs, the URDF imports, and the gate
    refuses the default+base+tool fit of session 1354 (exit 5, poor_fit) at the data's noise."""
    monkeypatch.chdir(tmp_path)
    blocks = [b for b in doc_blocks() if b[0] == NEEDS_REAL]
    assert len(blocks) == 1
    out = ""
    for line in blocks[0][1:]:
        out += _run(*_split(line))
    assert (tmp_path / "talos" / "talos_1354.csv").is_file()
    assert "poor_fit" in out
    assert not (tmp_path / "talos-cal" / "model.yaml").exists()
