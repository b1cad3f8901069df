"""examples/talos_compliance.py on the real TALOS Qualisys sessions (skipped without them): it
runs, every fold converges, and the figures and claims of its docstring are what it measures."""

from __future__ import annotations

import re
import runpy
from pathlib import Path
from typing import Any

import pytest

from conftest import TALOS_MOCAP, TALOS_URDF, needs_talos

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "talos_compliance.py"
MOCAP, URDF = TALOS_MOCAP, TALOS_URDF

pytestmark = needs_talos("the compliance example")

#: the docstring table's row labels -> the example's parameter sets
ROWS = {"frames": "a_frames", "+ offsets": "b_offsets", "default": "c_default"}
VARIANTS = ("geometry", "+torso c", "+all c")


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], dict[str, Any]]:
    example = runpy.run_path(str(EXAMPLE), run_name="example")
    return example, example["main"](tmp_path_factory.mktemp("talos_c"))


def test_docstring_table_is_what_the_example_measures(
    run: tuple[dict[str, Any], dict[str, Any]],
) -> None:
    """Each cell ``mm / deg`` of the docstring's table (two decimals) equals the 5-fold
    held-out RMS the example computes, and every fold of every variant converged."""
    example, results = run
    doc = example["__doc__"]
    cells = 0
    for label, key in ROWS.items():
        line = next(ln for ln in doc.splitlines() if ln.startswith(f"{label} "))
        pairs = re.findall(r"(\d+\.\d\d) / (\d+\.\d\d)", line)
        assert len(pairs) == 6, line
        for k, (mm, deg) in enumerate(pairs):
            v = results[("1354", "1418")[k // 3]]["sets"][key][VARIANTS[k % 3]]
            assert abs(v["pos_mm"] - float(mm)) <= 0.005 + 1e-9, (label, k, v["pos_mm"])
            assert abs(v["rot_deg"] - float(deg)) <= 0.005 + 1e-9, (label, k, v["rot_deg"])
            assert v["statuses"] == ["converged"] * 5, v["statuses"]
            cells += 1
    assert cells == 18


def test_docstring_claims_on_the_compliances(run: tuple[dict[str, Any], dict[str, Any]]) -> None:
    """``+torso c`` is ``c2`` alone (torso_1 carries no gravity torque); with frames + joint
    offsets c2 is 2.3e-4 .. 3.7e-4 rad/(N m) in every fold of both sessions; with the default
    set and every loaded joint's compliance, 1354's c2 is negative in every fold."""
    _, results = run
    for session in ("1354", "1418"):
        sets = results[session]["sets"]
        assert sets["b_offsets"]["+torso c"]["spec"].endswith("+c2")
        assert "+c1" not in sets["c_default"]["+all c"]["spec"]
        for c in sets["b_offsets"]["+torso c"]["c"]:
            assert len(c) == 1 and 2.25e-4 <= c[0] <= 3.75e-4, c
    assert all(c[0] < 0 for c in results["1354"]["sets"]["c_default"]["+all c"]["c"])
