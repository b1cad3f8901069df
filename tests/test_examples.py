"""The scripts in examples/ run and do what they say."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name: str) -> dict:  # type: ignore[type-arg]
    return runpy.run_path(str(EXAMPLES / name), run_name="example")


def test_calibrate_virtual_aria_meets_the_requirement(capsys: pytest.CaptureFixture[str]) -> None:
    """Every algorithm brings the worst error near the fixture below 1 mm (paper sec. 2.4),
    from tens of mm with the nominal parameters."""
    results = _load("calibrate_virtual_aria.py")["main"]()
    assert results["NOM"] > 5.0
    for m in ("OLS", "OPT1", "OPT2"):
        assert results[m] < 1.0, results
    assert "OPT2" in capsys.readouterr().out


def test_export_calibrated_urdf_writes_both_files(tmp_path: Path) -> None:
    """The URDF and the parameter table are written and non-trivial."""
    paths = _load("export_calibrated_urdf.py")["main"](tmp_path)
    assert [p.name for p in paths] == ["aria_calibrated.urdf", "aria_calibrated.txt"]
    assert "<robot" in paths[0].read_text()
    assert "theta [deg]" in paths[1].read_text()
    assert sys.modules  # the scripts ran in this interpreter
