"""Tests of kincal.io.export: YAML/JSON round trips, the parameter table, provenance, display."""

from __future__ import annotations

import json
import math
import re
from datetime import UTC, datetime, timedelta, timezone

import numpy as np
import pytest

import kincal
from kincal.io.export import (
    EXPORT_FORMATS,
    display_error_statistics,
    display_pose_accuracy,
    export_robot,
    parameter_table,
    provenance_record,
)
from kincal.io.model_file import loads_robot, robot_from_dict
from kincal.model import Robot
from kincal.robots import aria
from kincal.validation import error_statistics, pose_accuracy_repeatability

SHA = "0123456789abcdef" * 4

#: paper Table 1 in degrees and millimetres: theta^0, d, a, alpha
TABLE1_DEG_MM = np.array([
    [0.0, 205.0, 0.0, 90.0],
    [0.0, 0.0, 410.0, 0.0],
    [90.0, -4.8, 30.0, 90.0],
    [0.0, 336.0, 0.0, -90.0],
    [0.0, -49.0, 0.0, 90.0],
    [0.0, 202.0, 0.0, 0.0],
])  # fmt: skip


def _odd_robot() -> Robot:
    rng = np.random.default_rng(8)
    r = aria()
    p = r.parameters + rng.normal(scale=1e-3, size=r.n_parameters)
    p[-12:] = [0.1, -0.2, 1e-3, 0.3, -0.4, 3.0, 1e-7, 0.0, 0.25, -3.1, 0.2, 1.0]
    return r.with_parameters(p).with_identify(["theta1", "d1", "beta2", "tool_z"])


def _rows(table: str) -> list[list[str]]:
    return [ln.split() for ln in table.splitlines() if ln and not ln.startswith("#")][1:]


@pytest.mark.parametrize("fmt", ["yaml", "json"])
def test_model_round_trip_is_exact(fmt: str) -> None:
    """yaml and json exports load back to the same robot, bit for bit, with their provenance."""
    robot = _odd_robot()
    text = export_robot(robot, fmt, source="models/odd.yaml", calibration_sha256=SHA)  # type: ignore[arg-type]
    back = loads_robot(text) if fmt == "yaml" else robot_from_dict(json.loads(text))
    np.testing.assert_array_equal(back.parameters, robot.parameters)
    np.testing.assert_array_equal(back.limits, robot.limits)
    np.testing.assert_array_equal(back.identify_mask, robot.identify_mask)
    assert back.joint_names == robot.joint_names
    assert back.joint_types == robot.joint_types
    assert back.name == robot.name
    prov = back.metadata["provenance"]
    assert prov["kincal_version"] == kincal.__version__
    assert prov["source_model"] == "models/odd.yaml"
    assert prov["calibration_input_sha256"] == SHA
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", prov["date"])


def test_yaml_export_reads_back_as_json_mapping() -> None:
    """The json export is the same mapping as the yaml export."""
    robot = _odd_robot()
    kw = {"source": "s", "calibration_sha256": SHA, "date": "2026-01-01T00:00:00Z"}
    y = loads_robot(export_robot(robot, "yaml", **kw))  # type: ignore[arg-type]
    j = robot_from_dict(json.loads(export_robot(robot, "json", **kw)))  # type: ignore[arg-type]
    np.testing.assert_array_equal(y.parameters, j.parameters)
    assert dict(y.metadata) == dict(j.metadata)


def test_table_matches_paper_table1_in_deg_mm() -> None:
    """ARIA's table equals paper Table 1 (deg, mm); * marks d2 and beta1,3..6 as in Table 3/4."""
    table = export_robot(aria(), "table")
    rows = _rows(table)
    assert len(rows) == 6
    head = next(ln for ln in table.splitlines() if not ln.startswith("#"))
    assert head.split() == ["i", "theta", "[deg]", "d", "[mm]", "a", "[mm]", "alpha", "[deg]",
                            "beta", "[deg]"]  # fmt: skip
    for i, row in enumerate(rows):
        assert row[0] == str(i + 1)
        cells = row[1:]
        for j in range(4):
            if i == 1 and j == 1:
                assert cells[j] == "*"  # d2 replaced by beta2 (Table 3/4)
            else:
                assert float(cells[j]) == pytest.approx(TABLE1_DEG_MM[i, j], abs=1e-9)
        assert cells[4] == ("0.0000" if i == 1 else "*")
    full = _rows(parameter_table(aria(), mark_unidentified=False))
    values = np.array([[float(c) for c in r[1:]] for r in full])
    np.testing.assert_allclose(values[:, :4], TABLE1_DEG_MM, atol=1e-9)
    np.testing.assert_array_equal(values[:, 4], 0.0)


def test_table_of_table4_values_has_table4_layout() -> None:
    """Paper Table 4 (identified real ARIA, rad/m) printed in deg/mm with its * pattern."""
    t4 = np.array([
        [0.0068, 0.21, -0.0016, 1.58, 0.0],
        [-0.0024, 0.0, 0.41, -0.011, 0.0063],
        [1.54, -0.0066, 0.036, 1.59, 0.0],
        [-0.015, 0.34, -0.00081, -1.59, 0.0],
        [0.026, -0.049, 0.0018, 1.56, 0.0],
        [0.0093, 0.216, -0.0011, -0.0087, 0.0],
    ])  # fmt: skip
    r = aria()
    robot = r.with_parameters(np.r_[t4.ravel(), np.zeros(12)])
    rows = _rows(parameter_table(robot))
    stars = [[c == "*" for c in row[1:]] for row in rows]
    expected = [[False, False, False, False, True]] * 6
    expected[1] = [False, True, False, False, False]
    assert stars == expected
    assert float(rows[2][1]) == pytest.approx(math.degrees(1.54), abs=1e-4)
    assert float(rows[3][3]) == pytest.approx(-0.81, abs=1e-9)
    assert float(rows[1][5]) == pytest.approx(math.degrees(0.0063), abs=1e-4)


def test_every_export_records_provenance() -> None:
    """urdf, yaml, json and table all carry version, source, sha256 and date."""
    date = datetime(2026, 3, 4, 5, 6, 7, tzinfo=timezone(timedelta(hours=2)))
    for fmt in EXPORT_FORMATS:
        text = export_robot(aria(), fmt, source="aria", calibration_sha256=SHA.upper(), date=date)  # type: ignore[arg-type]
        assert kincal.__version__ in text, fmt
        assert "aria" in text, fmt
        assert SHA in text, fmt
        assert "2026-03-04T03:06:07Z" in text, fmt  # converted to UTC
    assert "<!-- kincal provenance" in export_robot(aria(), "urdf")


def test_provenance_falls_back_to_metadata_and_validates() -> None:
    """Source and sha256 come from the robot's metadata when not given; bad values are refused."""
    import dataclasses

    r = dataclasses.replace(aria(), metadata={"provenance": {"source_model": "m.yaml",
                                                             "calibration_input_sha256": SHA}})  # fmt: skip
    p = provenance_record(r)
    assert p["source_model"] == "m.yaml" and p["calibration_input_sha256"] == SHA
    assert provenance_record(r, source="other")["source_model"] == "other"
    with pytest.raises(ValueError, match="64 hex"):
        provenance_record(calibration_sha256="abc")
    with pytest.raises(ValueError, match="timezone"):
        provenance_record(date=datetime(2026, 1, 1))
    assert (
        provenance_record(date=datetime(2026, 1, 1, tzinfo=UTC))["date"] == "2026-01-01T00:00:00Z"
    )
    with pytest.raises(ValueError, match="fmt"):
        export_robot(aria(), "xml")  # type: ignore[arg-type]


def test_display_units_are_mm_and_deg() -> None:
    """display_* convert the SI statistics to millimetres and degrees."""
    e = np.array([[1e-3, 0, 0, np.deg2rad(1.0), 0, 0], [0, 2e-3, 0, 0, np.deg2rad(2.0), 0]])
    d = display_error_statistics(error_statistics(e))
    assert d["n"] == 2
    assert d["position_max_mm"] == pytest.approx(2.0)
    assert d["orientation_max_deg"] == pytest.approx(2.0)
    assert d["axis_mean"]["x_mm"] == pytest.approx(0.5)
    assert d["axis_mean"]["ry_deg"] == pytest.approx(1.0)
    T = np.repeat(np.eye(4)[None], 4, axis=0)
    Ta = T.copy()
    Ta[:, 0, 3] = [1e-3, 3e-3, 0.0, 0.0]
    res = pose_accuracy_repeatability(T, Ta, [1, 1, 2, 2])
    rows = display_pose_accuracy(res)
    assert [r["pose_id"] for r in rows] == [1, 2]
    assert rows[0]["AP_x_mm"] == pytest.approx(2.0)
    assert rows[0]["AP_P_mm"] == pytest.approx(2.0)
    assert rows[1]["RP_l_mm"] == 0.0


# -- every export checks itself; provenance from calibrate to every format --------------------
def test_export_refuses_a_corrupted_output(monkeypatch: pytest.MonkeyPatch) -> None:
    """A writer that corrupts its output (one URDF origin, one YAML/JSON number, one table cell)
    is caught by the read-back: ExportCheckError, for every format."""
    import kincal.io.export as export_mod
    from kincal.io.export import ExportCheckError

    robot = _odd_robot()
    render = export_mod._render

    def corrupt(robot: Robot, fmt: str, prov: object, mark: bool) -> str:
        text = render(robot, fmt, prov, mark)  # type: ignore[arg-type]
        if fmt == "table":  # d1 printed 1 um too large
            v = float(robot.links[0, 1]) * 1e3
            return text.replace(f"{v:.3f}", f"{v + 0.002:.3f}", 1)
        if fmt == "urdf":  # joint 2's origin x moved by 1 um
            m = re.search(r'name="arm_joint_2".*?xyz="([^ "]+)', text, re.S)
            assert m is not None
            return text[: m.start(1)] + repr(float(m.group(1)) + 1e-6) + text[m.end(1) :]
        shown = repr(float(robot.links[1, 2]))  # a2, exact in YAML and JSON
        assert shown in text
        return text.replace(shown, repr(float(robot.links[1, 2]) + 1e-6), 1)

    monkeypatch.setattr(export_mod, "_render", corrupt)
    for fmt in EXPORT_FORMATS:
        with pytest.raises(ExportCheckError, match="self-check failed"):
            export_robot(robot, fmt, calibration_sha256=SHA)  # type: ignore[arg-type]
    # without the corruption each passes
    monkeypatch.setattr(export_mod, "_render", render)
    for fmt in EXPORT_FORMATS:
        export_robot(robot, fmt, calibration_sha256=SHA)  # type: ignore[arg-type]


def test_table_check_tolerates_only_its_rounding() -> None:
    """check_export accepts the table as printed and refuses a cell off by one printed unit,
    a wrong '*' and a missing base line."""
    from kincal.io.export import ExportCheckError, check_export

    robot = _odd_robot()
    text = parameter_table(robot)
    check_export(robot, "table", text)
    lines = text.splitlines()
    row = lines[2].split()  # joint 1: theta, d identified; a, alpha, beta '*'
    assert row[0] == "1" and row[3] == "*"
    bad = text.replace(lines[2], lines[2].replace(row[1], f"{float(row[1]) + 1e-4:.4f}", 1))
    with pytest.raises(ExportCheckError, match="theta1"):
        check_export(robot, "table", bad)
    with pytest.raises(ExportCheckError, match=r"a1.*identify mask"):
        check_export(robot, "table", text.replace(lines[2], lines[2].replace("*", "0.000", 1)))
    with pytest.raises(ExportCheckError, match="no base line"):
        check_export(robot, "table", "\n".join(ln for ln in lines if "# base" not in ln))


def test_provenance_from_read_only_calibration_metadata() -> None:
    """The sha256 ``kincal calibrate`` records as metadata.calibration.input_sha256 (a read-only
    mapping on the Robot) reaches the provenance of every export."""
    import dataclasses

    r = dataclasses.replace(aria(), metadata={"calibration": {"input_sha256": SHA}})
    assert not isinstance(r.metadata, dict)
    assert provenance_record(r)["calibration_input_sha256"] == SHA
    for fmt in EXPORT_FORMATS:
        assert SHA in export_robot(r, fmt), fmt  # type: ignore[arg-type]
