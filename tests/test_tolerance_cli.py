"""``kincal design tolerance``: the result folder, the sheet, exit code 2 naming the option."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import xml.etree.ElementTree as ET
from importlib import resources

import pytest
from typer.testing import CliRunner

from kincal.cli.design import app
from kincal.fixture import aria_table2, reach, write_design_csv
from kincal.robots import aria

runner = CliRunner()


@pytest.fixture
def table2_csv(tmp_path):  # type: ignore[no-untyped-def]
    """Paper Table 2 as a design CSV with its design configurations."""
    design = aria_table2()
    design = design.with_configurations(reach(aria(), design).q)
    path = tmp_path / "t2.csv"
    write_design_csv(path, design)
    return path


def test_end_to_end_with_sheet(tmp_path, table2_csv, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """A small run writes the CSV (# lines with the robot and the model's sha256), the JSON, the
    PNG and the sheet at the limit found, as one complete folder; the numbers agree."""
    monkeypatch.setenv("MPLBACKEND", "Agg")
    out = tmp_path / "out"
    res = runner.invoke(app, ["tolerance", str(table2_csv), "--robot", "aria", "--robots", "4",
                              "--check-robots", "1", "--region-poses", "20", "--seed", "3",
                              "--slot-pos-mm", "0,0.1,0.6", "--slot-rot-deg", "0,0.05,0.2",
                              "--sheet", "--out-dir", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "must be made to +-" in res.output
    assert sorted(os.listdir(out)) == ["kincal-complete", "sheet.csv", "sheet.svg",
                                       "tolerance.csv", "tolerance.json", "tolerance.png"]  # fmt: skip
    text = (out / "tolerance.csv").read_text()
    sha = hashlib.sha256(resources.files("kincal.robots").joinpath("aria.yaml").read_bytes())
    head = [ln for ln in text.splitlines() if ln.startswith("#")]
    assert head[0].startswith("# robot: ARIA") and sha.hexdigest() in head[0]
    rows = list(csv.DictReader(io.StringIO("\n".join(ln for ln in text.splitlines()
                                                     if not ln.startswith("#")))))  # fmt: skip
    assert [float(r["slot_position_tolerance_mm"]) for r in rows] == [0.0, 0.1, 0.6]
    assert [float(r["slot_rotation_tolerance_deg"]) for r in rows] == [0.0, 0.05, 0.2]
    rec = json.loads((out / "tolerance.json").read_text())
    assert rec["robots"] == 4 and rec["model_sha256"] == sha.hexdigest()
    for r, s in zip(rows, rec["summary"], strict=True):
        assert float(r["position_max_p95_mm"]) == pytest.approx(s["position_p95"] * 1e3, rel=1e-5)
    assert (out / "tolerance.png").read_bytes()[:4] == b"\x89PNG"
    lim = rec["limit"]
    assert lim["status"] == "interpolated" and 0.1 <= lim["position_mm"] <= 0.6
    root = ET.fromstring((out / "sheet.svg").read_text())
    slots = root.findall(".//{http://www.w3.org/2000/svg}g[@class='slot']")
    assert len(slots) == 10
    sheet = [ln for ln in (out / "sheet.csv").read_text().splitlines() if not ln.startswith("#")]
    tol = float(next(csv.DictReader(io.StringIO("\n".join(sheet))))["position_tolerance_mm"])
    assert tol <= lim["position_mm"] and tol > 0.9 * lim["position_mm"]  # rounded down
    # the same command replaces its own result
    res = runner.invoke(app, ["tolerance", str(table2_csv), "--robot", "aria", "--robots", "2",
                              "--check-robots", "0", "--region-poses", "10",
                              "--out-dir", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "sheet.svg" not in os.listdir(out)


def test_sheet_without_a_limit_exits_6(tmp_path, table2_csv, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """``--sheet`` when no level meets the requirement: the results are written, no sheet, exit 6."""
    monkeypatch.setenv("MPLBACKEND", "Agg")
    out = tmp_path / "out"
    res = runner.invoke(app, ["tolerance", str(table2_csv), "--robot", "aria", "--robots", "3",
                              "--check-robots", "0", "--region-poses", "10",
                              "--slot-pos-mm", "1,2", "--slot-rot-deg", "0.5,1", "--sheet",
                              "--out-dir", str(out)])  # fmt: skip
    assert res.exit_code == 6, res.output
    assert "cannot meet" in res.output
    assert "sheet.svg" not in os.listdir(out) and "tolerance.csv" in os.listdir(out)


def test_bad_input_exits_2_naming_the_option(tmp_path, table2_csv) -> None:  # type: ignore[no-untyped-def]
    """Negative or mismatched tolerances, a bad requirement, distribution, method, count, an
    unknown design file or robot: exit 2, the option named, nothing written."""
    out = str(tmp_path / "out")
    base = [str(table2_csv), "--robot", "aria", "--out-dir", out]
    cases = [
        (["--slot-pos-mm", "0,-0.1"], "--slot-pos-mm"),
        (["--slot-rot-deg", "a"], "--slot-rot-deg"),
        (["--slot-pos-mm", "0,0.1,0.2", "--slot-rot-deg", "0,0.1"], "--slot-rot-deg"),
        (["--slot-pos-mm", "0.2,0.1"], "--slot-pos-mm"),
        (["--plate-scale-ppm", "-3"], "--plate-scale-ppm"),
        (["--requirement-mm", "0"], "--requirement-mm"),
        (["--requirement-deg", "nan"], "--requirement-deg"),
        (["--distribution", "beta"], "--distribution"),
        (["--method", "ols"], "--method"),
        (["--robots", "0"], "--robots"),
        (["--sigma-joint-deg", "-1"], "--sigma-joint-deg"),
    ]
    for extra, option in cases:
        res = runner.invoke(app, ["tolerance", *base, *extra])
        assert res.exit_code == 2, (extra, res.output)
        assert option in res.output, (extra, res.output)
    res = runner.invoke(app, ["tolerance", str(tmp_path / "nope.csv"), "--robot", "aria",
                              "--out-dir", out])  # fmt: skip
    assert res.exit_code == 2 and "DESIGN_CSV" in res.output and "nope.csv" in res.output
    res = runner.invoke(app, ["tolerance", str(table2_csv), "--robot", str(tmp_path / "r.yaml"),
                              "--out-dir", out])  # fmt: skip
    assert res.exit_code == 2 and "r.yaml" in res.output
    res = runner.invoke(app, ["tolerance", str(table2_csv), "--out-dir", out])
    assert res.exit_code == 2 and "--robot" in res.output
    assert sorted(os.listdir(tmp_path)) == ["t2.csv"]
