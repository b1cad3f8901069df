"""``kincal.fixture.sheet``: the manufacturing sheet (slot table CSV, dimensioned plan view SVG)."""

from __future__ import annotations

import csv
import io
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from kincal.fixture import aria_table2, circle_design
from kincal.fixture.sheet import plate_outline, sheet_csv_text, sheet_rows, sheet_svg_text
from kincal.spatial import xyz_rpy_from_transform
from kincal.units import DEG, MM

SVG = "{http://www.w3.org/2000/svg}"


def _design():  # type: ignore[no-untyped-def]
    """Slots at different heights and yaws (the plan view's arrows differ)."""
    d = circle_design([0.3, 0.35, 0.2], 0.2, 6, np.deg2rad([-150.0, 0.0, 35.0]),
                      np.deg2rad([-160.0, 10.0, -70.0]), phase=0.3)  # fmt: skip
    poses = d.poses.copy()
    poses[:, 2, 3] += np.linspace(0.0, 0.05, 6)
    return type(d)(poses=poses, seed=d.seed, name="test-plate")


def test_svg_slot_coordinates_match_the_design() -> None:
    """Parsed with xml.etree: every slot's written coordinates (attributes and circle centre,
    from the datum corner, y up) and its dimension texts are the design's, to the 0.001 mm
    written; arrows point along the tool x axis projected on the plate; text >= 9."""
    design = _design()
    root = ET.fromstring(sheet_svg_text(design, 0.1 * MM, 0.05 * DEG))
    datum, size = plate_outline(design)
    rel = (design.xyz_m - datum) * 1e3
    plate = root.find(f".//{SVG}rect[@id='plate']")
    assert plate is not None
    x0 = float(plate.get("x", "nan"))
    y0 = float(plate.get("y", "nan")) + float(plate.get("height", "nan"))  # datum: lower left
    assert float(plate.get("width", "nan")) == pytest.approx(size[0] * 1e3, abs=1e-3)
    groups = root.findall(f".//{SVG}g[@class='slot']")
    assert len(groups) == design.m
    dims = {axis: {t.text: t.get("data-slots", "").split()
                   for t in root.findall(f".//{SVG}g[@id='dimensions-{axis}']/{SVG}text")}
            for axis in ("x", "y")}  # fmt: skip
    _, rpy = xyz_rpy_from_transform(design.poses)
    for g in groups:
        k = int(g.get("data-slot", "0")) - 1
        assert g.get("id") == f"slot-{k + 1}"
        assert float(g.get("data-x-mm", "nan")) == pytest.approx(rel[k, 0], abs=5e-4)
        assert float(g.get("data-y-mm", "nan")) == pytest.approx(rel[k, 1], abs=5e-4)
        assert float(g.get("data-z-mm", "nan")) == pytest.approx(design.xyz_m[k, 2] * 1e3, abs=5e-4)
        assert float(g.get("data-yaw-deg", "nan")) == pytest.approx(
            math.degrees(rpy[k, 2]), abs=5e-4
        )
        c = g.find(f"{SVG}circle")
        assert c is not None
        assert float(c.get("cx", "nan")) - x0 == pytest.approx(rel[k, 0], abs=2e-3)
        assert y0 - float(c.get("cy", "nan")) == pytest.approx(rel[k, 1], abs=2e-3)
        assert 0 < rel[k, 0] < size[0] * 1e3 and 0 < rel[k, 1] < size[1] * 1e3
        assert str(k + 1) in dims["x"][g.get("data-x-mm")]
        assert str(k + 1) in dims["y"][g.get("data-y-mm")]
        line = g.find(f"{SVG}line[@class='orientation']")
        assert line is not None
        v = np.array([float(line.get("x2", "0")) - float(line.get("x1", "0")),
                      -(float(line.get("y2", "0")) - float(line.get("y1", "0")))])  # fmt: skip
        ex = design.poses[k, :2, 0]
        assert v @ ex / (np.linalg.norm(v) * np.linalg.norm(ex)) == pytest.approx(1.0, abs=1e-6)
    assert float(root.get("font-size", "0")) >= 9
    tol = root.find(f".//{SVG}text[@id='tolerance']")
    assert (
        tol is not None and "+-0.1000 mm" in (tol.text or "") and "+-0.0500 deg" in (tol.text or "")
    )


def test_slots_sharing_a_coordinate_get_one_dimension() -> None:
    """Table 2's slots pair up in y (3 and 4 at the same y): one dimension text names both."""
    root = ET.fromstring(sheet_svg_text(aria_table2(), 0.1 * MM, 0.05 * DEG))
    texts = root.findall(f".//{SVG}g[@id='dimensions-y']/{SVG}text")
    assert len(texts) == 5
    assert any(t.get("data-slots") == "3 4" for t in texts)


def test_csv_table_matches_the_design() -> None:
    """The CSV (after its # lines) holds each slot's pose from the datum and in the base frame,
    and the tolerance; refused: a negative tolerance."""
    design = _design()
    text = sheet_csv_text(design, 0.12 * MM, 0.06 * DEG)
    assert text.startswith("# manufacturing sheet")
    body = "\n".join(ln for ln in text.splitlines() if not ln.startswith("#"))
    rows = list(csv.DictReader(io.StringIO(body)))
    datum, _ = plate_outline(design)
    xyz, rpy = xyz_rpy_from_transform(design.poses)
    assert len(rows) == design.m
    for k, r in enumerate(rows):
        assert int(r["slot"]) == k + 1
        np.testing.assert_allclose([float(r["x_datum_mm"]), float(r["y_datum_mm"])],
                                   (xyz[k, :2] - datum[:2]) * 1e3, atol=5e-4)  # fmt: skip
        np.testing.assert_allclose([float(r[c]) for c in ("x_mm", "y_mm", "z_mm")], xyz[k] * 1e3,
                                   atol=5e-4)  # fmt: skip
        np.testing.assert_allclose([float(r[c]) for c in ("roll_deg", "pitch_deg", "yaw_deg")],
                                   np.degrees(rpy[k]), atol=5e-4)  # fmt: skip
        assert float(r["position_tolerance_mm"]) == 0.12
        assert float(r["rotation_tolerance_deg"]) == 0.06
    with pytest.raises(ValueError, match="position_tolerance"):
        sheet_rows(design, -1e-4, 0.0)
