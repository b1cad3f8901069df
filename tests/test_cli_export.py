"""``kincal export`` through the CLI: every format, provenance, ``--into`` with a backup."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from conftest import REAL_DATA, perturbed_aria
from kincal.cli import app
from kincal.io.model_file import robot_from_dict, save_robot
from kincal.robots import aria

MAKER = REAL_DATA / "aria_ros_urdf" / "aria_v2.urdf"


@pytest.fixture
def model_file(tmp_path: Path) -> Path:
    path = tmp_path / "model.yaml"
    save_robot(perturbed_aria(np.random.default_rng(5)), path)
    return path


@pytest.mark.parametrize("fmt", ["yaml", "json", "table", "urdf"])
def test_each_format_carries_provenance(tmp_path: Path, model_file: Path, fmt: str) -> None:
    """Each format is written atomically to --out and names the kincal version and the source."""
    out = tmp_path / f"export.{fmt}"
    res = CliRunner().invoke(
        app, ["export", "--robot", str(model_file), "--format", fmt, "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    text = out.read_text()
    assert "kincal_version" in text and str(model_file) in text
    if fmt == "json":
        back = robot_from_dict(json.loads(text))
        np.testing.assert_array_equal(
            back.parameters, perturbed_aria(np.random.default_rng(5)).parameters
        )
    if fmt == "yaml":
        assert yaml.safe_load(text)["convention"] == "hayati"


def test_bad_format_and_missing_model_exit_2(tmp_path: Path, model_file: Path) -> None:
    """A wrong --format or an unreadable model: exit 2, message, nothing written."""
    out = tmp_path / "x.txt"
    res = CliRunner().invoke(
        app, ["export", "--robot", str(model_file), "--format", "sdf", "--out", str(out)]
    )
    assert res.exit_code == 2 and "--format" in res.stderr and not out.exists()
    res = CliRunner().invoke(
        app, ["export", "--robot", str(tmp_path / "none.yaml"), "--out", str(out)]
    )
    assert res.exit_code == 2 and "cannot read model file" in res.stderr and not out.exists()


@pytest.mark.skipif(not MAKER.exists(), reason="the maker's URDF is not in ../shared/data/real")
def test_into_maker_urdf_keeps_a_backup(tmp_path: Path, model_file: Path) -> None:
    """--into rewrites the named joints of a copy of the maker's URDF, keeps the original as
    .bak, and leaves the meshes in place."""
    target = tmp_path / "aria_v2.urdf"
    shutil.copy(MAKER, target)
    joints = ",".join(f"Joint_{i}" for i in range(1, 7))
    res = CliRunner().invoke(
        app, ["export", "--robot", str(model_file), "--into", str(target), "--joints", joints]
    )
    assert res.exit_code == 0, res.output
    assert (tmp_path / "aria_v2.urdf.bak").read_bytes() == MAKER.read_bytes()
    new = target.read_text()
    assert new != MAKER.read_text()
    assert new.count("package://aria_description/meshes") == MAKER.read_text().count(
        "package://aria_description/meshes"
    )
    res = CliRunner().invoke(
        app, ["export", "--robot", "aria", "--into", str(target), "--joints", "Joint_1"]
    )
    assert res.exit_code == 2 and "6 joints" in res.stderr
    assert aria().n_joints == 6


def test_a_model_edited_after_calibration_is_not_exported(tmp_path: Path) -> None:
    """``kincal calibrate`` records every parameter in model.yaml's ``metadata.calibration``;
    a model file edited afterwards (d1 by 10 mm here) is refused by ``export`` (exit 2, the
    parameter named, nothing written: the export would carry the calibration's provenance),
    and ``validate`` says its errors are those of the edited model. The unedited file
    exports, and so does the edited one once its calibration record is deleted."""
    from kincal.dataset import Dataset, write_csv
    from kincal.fixture import aria_table2
    from kincal.io.provenance import edits_since_calibration
    from kincal.simulation import virtual_robot

    robot, design = aria(), aria_table2()
    ds, _ = virtual_robot(robot, rng=7).place(design.poses, design.seed, rng=8)
    data = tmp_path / "data.csv"
    write_csv(data, Dataset.simulate(perturbed_aria(np.random.default_rng(3)), ds.q), robot)
    runner = CliRunner()
    res = runner.invoke(app, ["calibrate", str(data), "--robot", "aria", "--out-dir",
                              str(tmp_path / "cal"), "--method", "ols"])  # fmt: skip
    assert res.exit_code == 0, res.output
    model = tmp_path / "cal" / "model.yaml"
    doc = yaml.safe_load(model.read_text())
    loaded = robot_from_dict(doc)
    recorded = doc["metadata"]["calibration"]["parameters"]
    assert list(recorded) == list(loaded.parameter_names)
    assert list(recorded.values()) == loaded.parameters.tolist()
    assert edits_since_calibration(loaded) == ()
    assert runner.invoke(app, ["export", "--robot", str(model), "--format", "urdf",
                               "--out", str(tmp_path / "a.urdf")]).exit_code == 0  # fmt: skip
    d1 = doc["links"][0]["d"]
    doc["links"][0]["d"] = d1 + 0.01
    model.write_text(yaml.safe_dump(doc, sort_keys=False))
    out = tmp_path / "b.urdf"
    res = runner.invoke(
        app, ["export", "--robot", str(model), "--format", "urdf", "--out", str(out)]
    )
    assert res.exit_code == 2
    assert f"edited after its calibration (d1: {d1!r} -> {d1 + 0.01!r})" in " ".join(
        res.stderr.split()
    )
    assert not out.exists()
    res = runner.invoke(app, ["validate", str(data), "--robot", str(model)])
    assert res.exit_code == 0 and "these errors are those of the edited model" in res.stderr
    del doc["metadata"]["calibration"]
    model.write_text(yaml.safe_dump(doc, sort_keys=False))
    res = runner.invoke(
        app, ["export", "--robot", str(model), "--format", "urdf", "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
