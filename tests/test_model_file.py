"""Model files (YAML): exact round trips, units, and one test per kind of bad input.

Every bad input raises :class:`kincal.errors.InputError` (also a ``ValueError``) whose message
starts with the file name and names the key path (``links[2].d``), as the house style asks.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from conftest import random_robot
from kincal.errors import InputError, KincalError
from kincal.io.model_file import (
    dumps_robot,
    load_robot,
    loads_robot,
    robot_from_dict,
    robot_to_dict,
    save_robot,
)
from kincal.model import Robot
from kincal.robots import aria

ARIA_YAML = Path(__file__).resolve().parents[1] / "src" / "kincal" / "robots" / "aria.yaml"


# -- helpers ------------------------------------------------------------------------------
def _bits(a: np.ndarray) -> np.ndarray:
    """The IEEE-754 bit patterns of a float64 array (so -0.0 != 0.0 and nothing is rounded)."""
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


def assert_robots_identical(a: Robot, b: Robot) -> None:
    """Every field bitwise equal: parameters, limits, mask, types, names, metadata."""
    np.testing.assert_array_equal(_bits(a.links), _bits(b.links))
    np.testing.assert_array_equal(_bits(a.base), _bits(b.base))
    np.testing.assert_array_equal(_bits(a.tool), _bits(b.tool))
    np.testing.assert_array_equal(_bits(a.limits), _bits(b.limits))
    np.testing.assert_array_equal(a.identify_mask, b.identify_mask)
    assert a.joint_types == b.joint_types
    assert a.joint_names == b.joint_names
    assert a.name == b.name
    assert dict(a.metadata) == dict(b.metadata)


def assert_robots_close(a: Robot, b: Robot, atol: float) -> None:
    """Parameters and limits to ``atol``; everything else exactly."""
    np.testing.assert_allclose(b.parameters, a.parameters, rtol=0, atol=atol)
    np.testing.assert_allclose(b.limits, a.limits, rtol=0, atol=atol)
    np.testing.assert_array_equal(a.identify_mask, b.identify_mask)
    assert a.joint_types == b.joint_types
    assert a.joint_names == b.joint_names
    assert a.name == b.name
    assert dict(a.metadata) == dict(b.metadata)


def rich_random_robot(seed: int) -> Robot:
    """A random 6-joint robot with a prismatic joint, beta != 0, base/tool, names, metadata."""
    rng = np.random.default_rng(seed)
    r = random_robot(rng, beta_max=0.2, prismatic=True)
    mask = rng.uniform(size=r.n_parameters) < 0.5
    return dataclasses.replace(
        r,
        identify=mask,
        name="random arm",
        joint_names=tuple(f"j{i}_{seed}" for i in range(6)),
        metadata={
            "source": "test_model_file",
            "date": "2024-05-01",
            "calibration": {"rms_mm": 0.123, "poses": [1, 2, 3], "ok": True},
        },
    )


def aria_dict() -> dict[str, Any]:
    """The parsed ARIA model file (rad/m), to be edited into bad inputs."""
    data = yaml.safe_load(ARIA_YAML.read_text(encoding="utf-8"))
    assert isinstance(data, dict)
    return data


def write(tmp_path: Path, data: Any, name: str = "model.yaml") -> Path:
    """Write a mapping (dumped with PyYAML) or raw text to ``tmp_path / name``."""
    path = tmp_path / name
    text = data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False)
    path.write_text(text, encoding="utf-8")
    return path


def load_error(path: Path) -> InputError:
    """Load ``path``, expecting an InputError that is a ValueError and names the file."""
    with pytest.raises(InputError) as info:
        load_robot(path)
    err = info.value
    assert isinstance(err, ValueError)
    assert isinstance(err, KincalError)
    assert err.file == str(path)
    assert str(err).startswith(f"{path}")
    return err


# -- round trips --------------------------------------------------------------------------
def test_aria_file_round_trip_is_bitwise(tmp_path: Path) -> None:
    """load(aria.yaml) -> save -> load keeps every parameter, limit, name and the mask bitwise."""
    first = load_robot(ARIA_YAML)
    path = tmp_path / "aria.yaml"
    save_robot(first, path)
    second = load_robot(path)
    assert_robots_identical(first, second)
    assert_robots_identical(aria(), second)
    # and once more: the written file is a fixed point
    save_robot(second, tmp_path / "again.yaml")
    assert (tmp_path / "again.yaml").read_text() == path.read_text()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_robot_round_trip_is_bitwise(tmp_path: Path, seed: int) -> None:
    """A random robot (prismatic joint, beta, base/tool, custom mask, metadata) round-trips
    through a rad/m file bitwise, names and metadata included."""
    robot = rich_random_robot(seed)
    save_robot(robot, tmp_path / "r.yaml")
    back = load_robot(tmp_path / "r.yaml")
    assert_robots_identical(robot, back)
    assert_robots_identical(back, loads_robot(dumps_robot(back)))


def test_round_trip_keeps_negative_zero_and_tiny_values(tmp_path: Path) -> None:
    """-0.0, subnormal-scale and 17-digit values survive the text form bit for bit."""
    r = aria().with_parameters({"theta1": -0.0, "d2": 5e-324, "a1": 1e-300, "beta3": 0.1 + 0.2})
    save_robot(r, tmp_path / "r.yaml")
    back = load_robot(tmp_path / "r.yaml")
    assert_robots_identical(r, back)
    assert math.copysign(1.0, back.parameter("theta1")) == -1.0


@pytest.mark.parametrize("seed", [0, 1])
def test_deg_mm_round_trip_within_1e12(tmp_path: Path, seed: int) -> None:
    """save(degrees=True, mm=True) -> load agrees with the robot to 1e-12 (m, rad)."""
    for robot in (aria(), rich_random_robot(seed)):
        path = tmp_path / "r_deg_mm.yaml"
        save_robot(robot, path, degrees=True, mm=True)
        data = yaml.safe_load(path.read_text())
        assert (data["angle_unit"], data["length_unit"]) == ("deg", "mm")
        back = load_robot(path)
        assert_robots_close(robot, back, atol=1e-12)
        # deg/mm file -> load -> save deg/mm -> load: still within 1e-12
        save_robot(back, path, degrees=True, mm=True)
        assert_robots_close(robot, load_robot(path), atol=1e-12)


def test_deg_mm_file_loaded_then_saved_in_si_is_bitwise(tmp_path: Path) -> None:
    """A robot read from a deg/mm file round-trips bitwise through a rad/m file."""
    save_robot(rich_random_robot(7), tmp_path / "mm.yaml", degrees=True, mm=True)
    from_mm = load_robot(tmp_path / "mm.yaml")
    save_robot(from_mm, tmp_path / "si.yaml")
    assert_robots_identical(from_mm, load_robot(tmp_path / "si.yaml"))


def test_hand_written_deg_mm_aria_equals_builtin() -> None:
    """ARIA typed in degrees and millimetres (Table 1: d1 = 205 mm, alpha1 = 90 deg, ...)
    loads to the built-in SI model."""
    text = """\
name: ARIA
convention: hayati
angle_unit: deg
length_unit: mm
links:
  - {name: arm_joint_1, theta: 0, d: 205, a: 0, alpha: 90, limits: [-360, 360]}
  - {name: arm_joint_2, theta: 0, d: 0, a: 410, alpha: 0,
     limits: [-55.57690612768985, 207.12424293979262]}
  - {name: arm_joint_3, theta: 90, d: -4.8, a: 30, alpha: 90, limits: [-180, 96.82986737710912]}
  - {name: arm_joint_4, theta: 0, d: 336, a: 0, alpha: -90, limits: [-360, 360]}
  - {name: arm_joint_5, theta: 0, d: -49, a: 0, alpha: 90, limits: [-180, 180]}
  - {name: arm_joint_6, theta: 0, d: 202, a: 0, alpha: 0, limits: [-360, 360]}
"""
    r = loads_robot(text, file="aria_deg_mm.yaml")
    assert_robots_close(aria(), r, atol=1e-12)


def test_robot_to_dict_is_plain_yaml_data() -> None:
    """robot_to_dict gives plain Python floats/strings that robot_from_dict reads back."""
    robot = rich_random_robot(3)
    data = robot_to_dict(robot)
    assert all(type(v) is float for v in data["links"][0].values() if not isinstance(v, str | list))
    assert_robots_identical(robot, robot_from_dict(data))


def test_save_robot_writes_atomically_and_leaves_no_temporary(tmp_path: Path) -> None:
    """save_robot replaces an existing file in one step and leaves no temporary file behind."""
    path = tmp_path / "r.yaml"
    path.write_text("old contents")
    save_robot(aria(), path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.yaml"]
    assert_robots_identical(aria(), load_robot(path))


# -- number syntax and defaults -----------------------------------------------------------
def test_scientific_notation_without_dot_loads_as_number() -> None:
    """``1e-3`` (a string to plain YAML 1.1 / PyYAML) is read as the number 0.001."""
    assert yaml.safe_load("x: 1e-3") == {"x": "1e-3"}  # why the loader needs its own resolver
    data = aria_dict()
    text = yaml.safe_dump(data, sort_keys=False)
    text = text.replace("d: 0.205", "d: 1e-3").replace("d: 0.336", "d: -2E+2")
    text = text.replace("xyz: [0, 0, 0]", "xyz: [1e-3, 5e1, 1e0]")
    text = text.replace("xyz:\n  - 0\n  - 0\n  - 0", "xyz: [1e-3, 5e1, 1e0]")
    r = loads_robot(text, file="sci.yaml")
    assert r.parameter("d1") == 0.001
    assert r.parameter("d4") == -200.0
    np.testing.assert_array_equal(r.base[:3], [0.001, 50.0, 1.0])


def test_scientific_notation_in_limits_and_deg_mm_file() -> None:
    """Exponents without a dot work inside flow lists and with unit scaling (mm -> m)."""
    text = """\
convention: hayati
angle_unit: rad
length_unit: mm
links:
  - {theta: 0, d: 2e2, a: 1e-3, alpha: 0, type: prismatic, limits: [-1e2, 3E2]}
"""
    r = loads_robot(text)
    assert r.parameter("d1") == pytest.approx(0.2, abs=1e-15)
    assert r.parameter("a1") == pytest.approx(1e-6, abs=1e-20)
    np.testing.assert_allclose(r.limits, [[-0.1, 0.3]], rtol=0, atol=1e-15)


def test_optional_keys_default() -> None:
    """beta defaults to 0, type to revolute, names to joint<i>, base/tool to identity,
    identify to the default mask and name to 'robot'."""
    text = """\
convention: hayati
angle_unit: rad
length_unit: m
links:
  - {theta: 0, d: 0.1, a: 0.2, alpha: 0, limits: [-1, 1]}
  - {theta: 0, d: 0.0, a: 0.3, alpha: 0, limits: [-2, 2]}
"""
    r = loads_robot(text)
    assert r.name == "robot"
    assert r.joint_types == ("revolute", "revolute")
    assert r.joint_names == ("joint1", "joint2")
    np.testing.assert_array_equal(r.links[:, 4], 0.0)
    np.testing.assert_array_equal(r.base, 0.0)
    np.testing.assert_array_equal(r.tool, 0.0)
    assert r.identified_names == ("theta1", "a1", "alpha1", "beta1", "theta2", "d2", "a2", "alpha2")
    explicit = loads_robot(text + "identify: default\n")
    np.testing.assert_array_equal(explicit.identify_mask, r.identify_mask)


def test_description_is_kept_in_metadata() -> None:
    """A top-level ``description`` is kept (as metadata) through a round trip."""
    text = ARIA_YAML.read_text() + "description: ARIA on the calibration bench\n"
    r = loads_robot(text)
    assert r.metadata["description"] == "ARIA on the calibration bench"
    assert loads_robot(dumps_robot(r)).metadata == r.metadata


def test_empty_identify_list_is_refused(tmp_path: Path) -> None:
    """``identify: []`` (nothing to identify) is an InputError naming ``identify``.

    Changed by issue 14: it used to load as an all-False mask and crash a calibration later.
    """
    data = aria_dict()
    data["identify"] = []
    err = load_error(write(tmp_path, data))
    assert err.key == "identify"
    assert "empty list identifies nothing" in str(err)


# -- bad input: missing required keys ----------------------------------------------------
def _drop_top(key: str) -> Any:
    def edit(d: dict[str, Any]) -> None:
        del d[key]

    return edit


def _drop_link(i: int, key: str) -> Any:
    def edit(d: dict[str, Any]) -> None:
        del d["links"][i][key]

    return edit


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (_drop_top("convention"), "convention"),
        (_drop_top("angle_unit"), "angle_unit"),
        (_drop_top("length_unit"), "length_unit"),
        (_drop_top("links"), "links"),
        (_drop_link(2, "d"), "links[2].d"),
        (_drop_link(0, "theta"), "links[0].theta"),
        (_drop_link(1, "a"), "links[1].a"),
        (_drop_link(5, "alpha"), "links[5].alpha"),
        (_drop_link(4, "limits"), "links[4].limits"),
    ],
    ids=lambda v: v if isinstance(v, str) else "",
)
def test_missing_required_key(tmp_path: Path, edit: Any, key: str) -> None:
    """A missing required key is reported with its key path."""
    data = aria_dict()
    edit(data)
    path = write(tmp_path, data)
    err = load_error(path)
    assert err.key == key
    assert str(err) == f"{path}, {key}: required key is missing"


# -- bad input: wrong types and values ---------------------------------------------------
def test_wrong_type_link_parameter(tmp_path: Path) -> None:
    """``links[2].d: abc`` -> ``<file>, links[2].d: expected a number, got 'abc'``."""
    data = aria_dict()
    data["links"][2]["d"] = "abc"
    path = write(tmp_path, data)
    err = load_error(path)
    assert err.key == "links[2].d"
    assert str(err) == f"{path}, links[2].d: expected a number, got 'abc'"


def test_an_angle_of_more_than_a_full_turn_is_refused_with_the_degrees_hint(
    tmp_path: Path,
) -> None:
    """An angle parameter (theta, alpha, beta, base/tool rpy) beyond a full turn is never needed:
    with ``angle_unit: rad`` the error names the key and asks whether degrees were meant
    (such a model used to reach the data check, which blamed the measurement frame); with
    ``angle_unit: deg`` the limit is 360; a full turn itself loads."""
    data = aria_dict()
    data["links"][0]["alpha"] = 90
    path = write(tmp_path, data)
    err = load_error(path)
    assert err.key == "links[0].alpha"
    assert str(err) == (
        f"{path}, links[0].alpha: 90 rad is more than a full turn (degrees given as radians? "
        "write angle_unit: deg)"
    )
    data = aria_dict()
    data["tool"] = {"xyz": [0, 0, 0], "rpy": [0, 0, -7.0]}
    assert load_error(write(tmp_path, data)).key == "tool.rpy[2]"
    data = aria_dict()
    data["links"][2]["theta"] = 2 * math.pi
    assert load_robot(write(tmp_path, data)).links[2, 0] == 2 * math.pi
    data = aria_dict()
    data["angle_unit"] = "deg"
    for link in data["links"]:
        for k in ("theta", "alpha", "beta"):
            link[k] = math.degrees(link[k])
        link["limits"] = [math.degrees(v) for v in link["limits"]]
    data["links"][1]["beta"] = -400
    err = load_error(write(tmp_path, data))
    assert err.key == "links[1].beta" and str(err).endswith("-400 deg is more than a full turn")


def test_wrong_type_boolean_is_not_a_number(tmp_path: Path) -> None:
    """YAML ``true`` is not accepted as a number (bool is an int in Python)."""
    data = aria_dict()
    data["links"][1]["a"] = True
    err = load_error(write(tmp_path, data))
    assert err.key == "links[1].a"
    assert "expected a number, got bool True" in str(err)


def test_wrong_type_null_value(tmp_path: Path) -> None:
    """An empty value (null) names the key and says it got nothing."""
    path = write(tmp_path, ARIA_YAML.read_text().replace("a: 0.41,", "a: ,"))
    err = load_error(path)
    assert err.key == "links[1].a"
    assert "expected a number, got nothing (null)" in str(err)


def test_wrong_type_limit_entry(tmp_path: Path) -> None:
    """A non-number inside limits names the list element: ``links[3].limits[1]``."""
    data = aria_dict()
    data["links"][3]["limits"] = [-1.0, "big"]
    err = load_error(write(tmp_path, data))
    assert err.key == "links[3].limits[1]"
    assert "expected a number, got 'big'" in str(err)


def test_wrong_length_limits(tmp_path: Path) -> None:
    """limits must be a list of exactly 2 numbers."""
    data = aria_dict()
    data["links"][0]["limits"] = [-1.0, 0.0, 1.0]
    err = load_error(write(tmp_path, data))
    assert err.key == "links[0].limits"
    assert "expected a list of 2 numbers" in str(err)


def test_wrong_type_base_xyz(tmp_path: Path) -> None:
    """base.xyz entries are numbers; the element is named (``base.xyz[1]``)."""
    data = aria_dict()
    data["base"] = {"xyz": [0.0, "x", 0.0], "rpy": [0, 0, 0]}
    err = load_error(write(tmp_path, data))
    assert err.key == "base.xyz[1]"


def test_wrong_type_name(tmp_path: Path) -> None:
    """The robot name must be a string."""
    data = aria_dict()
    data["name"] = 5
    err = load_error(write(tmp_path, data))
    assert err.key == "name"
    assert "expected a string, got int 5" in str(err)


def test_unknown_parameter_in_identify(tmp_path: Path) -> None:
    """An unknown name in identify is reported by its list index: ``identify[3]``."""
    data = aria_dict()
    data["identify"] = ["theta1", "d1", "a1", "gamma1", "alpha1"]
    path = write(tmp_path, data)
    err = load_error(path)
    assert err.key == "identify[3]"
    assert str(err).startswith(f"{path}, identify[3]: unknown parameter 'gamma1'; expected")
    assert "beta6" in str(err)  # the message shows the valid range of names


def test_identify_parameter_of_a_missing_link(tmp_path: Path) -> None:
    """``theta7`` on a 6-joint arm is an unknown parameter."""
    data = aria_dict()
    data["identify"] = ["theta7"]
    assert load_error(write(tmp_path, data)).key == "identify[0]"


def test_identify_not_a_list(tmp_path: Path) -> None:
    """identify is a list of names or the word 'default'."""
    data = aria_dict()
    data["identify"] = "all"
    err = load_error(write(tmp_path, data))
    assert err.key == "identify"
    assert "expected a list of parameter names or 'default', got 'all'" in str(err)


@pytest.mark.parametrize("literal", [".nan", ".NaN", ".inf", "-.inf", "1e400"])
def test_non_finite_number(tmp_path: Path, literal: str) -> None:
    """.nan, +-.inf and overflowing literals are rejected with the key path."""
    text = ARIA_YAML.read_text().replace("d: -0.0048,", f"d: {literal},")
    path = write(tmp_path, text)
    err = load_error(path)
    assert err.key == "links[2].d"
    assert f"{path}, links[2].d: expected a finite number, got " in str(err)


def test_non_finite_limit(tmp_path: Path) -> None:
    """A non-finite joint limit names the element."""
    text = ARIA_YAML.read_text().replace("limits: [-0.97, 3.615]", "limits: [-.inf, 3.615]")
    err = load_error(write(tmp_path, text))
    assert err.key == "links[1].limits[0]"
    assert "finite" in str(err)


def test_limits_lower_above_upper(tmp_path: Path) -> None:
    """Lower > upper joint limit is reported for that link, with both values."""
    data = aria_dict()
    data["links"][3]["limits"] = [1.5, -1.5]
    path = write(tmp_path, data)
    err = load_error(path)
    assert err.key == "links[3].limits"
    assert str(err) == f"{path}, links[3].limits: lower limit 1.5 > upper limit -1.5"


def test_unknown_top_level_key(tmp_path: Path) -> None:
    """A misspelt top-level key (``lenght_unit``) is named, with the keys that are known."""
    data = aria_dict()
    data["lenght_unit"] = "m"
    err = load_error(write(tmp_path, data))
    assert err.key == "lenght_unit"
    assert "unknown key; expected one of angle_unit, base" in str(err)


def test_unknown_link_key(tmp_path: Path) -> None:
    """A misspelt link key is named with its link index."""
    data = aria_dict()
    data["links"][4]["alhpa"] = 0.0
    err = load_error(write(tmp_path, data))
    assert err.key == "links[4].alhpa"
    assert "unknown key" in str(err)


def test_unknown_base_key(tmp_path: Path) -> None:
    """base/tool accept only xyz and rpy."""
    data = aria_dict()
    data["tool"] = {"xyz": [0, 0, 0], "quat": [1, 0, 0, 0]}
    err = load_error(write(tmp_path, data))
    assert err.key == "tool.quat"


def test_bad_convention(tmp_path: Path) -> None:
    """Only the Hayati/mDH convention (paper eq. 8) is accepted."""
    data = aria_dict()
    data["convention"] = "dh"
    path = write(tmp_path, data)
    err = load_error(path)
    assert err.key == "convention"
    assert str(err) == f"{path}, convention: expected one of hayati, got 'dh'"


def test_bad_angle_unit(tmp_path: Path) -> None:
    """angle_unit is rad or deg."""
    data = aria_dict()
    data["angle_unit"] = "grad"
    path = write(tmp_path, data)
    err = load_error(path)
    assert err.key == "angle_unit"
    assert str(err) == f"{path}, angle_unit: expected one of rad, deg, got 'grad'"


def test_bad_length_unit(tmp_path: Path) -> None:
    """length_unit is m or mm."""
    data = aria_dict()
    data["length_unit"] = "inch"
    path = write(tmp_path, data)
    err = load_error(path)
    assert err.key == "length_unit"
    assert str(err) == f"{path}, length_unit: expected one of m, mm, got 'inch'"


def test_bad_joint_type(tmp_path: Path) -> None:
    """A joint type other than revolute/prismatic is named."""
    data = aria_dict()
    data["links"][0]["type"] = "spherical"
    err = load_error(write(tmp_path, data))
    assert err.key == "links[0].type"


def test_duplicate_joint_names(tmp_path: Path) -> None:
    """Joint names must be distinct."""
    data = aria_dict()
    data["links"][1]["name"] = data["links"][0]["name"]
    err = load_error(write(tmp_path, data))
    assert err.key == "links"
    assert "distinct" in str(err)


def test_top_level_not_a_mapping(tmp_path: Path) -> None:
    """A YAML list at the top level is not a model."""
    path = write(tmp_path, "- 1\n- 2\n")
    err = load_error(path)
    assert err.key == "(top level)"
    assert str(err) == f"{path}, (top level): expected a mapping, got list [1, 2]"


def test_empty_file_not_a_mapping(tmp_path: Path) -> None:
    """An empty file is reported as a missing mapping, not a crash."""
    err = load_error(write(tmp_path, ""))
    assert "expected a mapping, got nothing (null)" in str(err)


def test_link_not_a_mapping(tmp_path: Path) -> None:
    """Each link is a mapping; ``links[1]`` is named."""
    data = aria_dict()
    data["links"][1] = [0.0, 0.0, 0.41, 0.0]
    err = load_error(write(tmp_path, data))
    assert err.key == "links[1]"
    assert "expected a mapping, got list" in str(err)


def test_links_not_a_list(tmp_path: Path) -> None:
    """links is a non-empty list."""
    data = aria_dict()
    data["links"] = []
    err = load_error(write(tmp_path, data))
    assert err.key == "links"
    assert "expected a non-empty list of links" in str(err)


def test_base_not_a_mapping(tmp_path: Path) -> None:
    """base is a mapping with xyz and rpy."""
    data = aria_dict()
    data["base"] = [0, 0, 0, 0, 0, 0]
    assert load_error(write(tmp_path, data)).key == "base"


def test_metadata_not_a_mapping(tmp_path: Path) -> None:
    """metadata is a mapping."""
    data = aria_dict()
    data["metadata"] = ["a", "b"]
    assert load_error(write(tmp_path, data)).key == "metadata"


def test_invalid_yaml_syntax_reports_line(tmp_path: Path) -> None:
    """A YAML syntax error gives the 1-based line of the problem."""
    lines = ARIA_YAML.read_text().splitlines()
    idx = next(i for i, ln in enumerate(lines) if ln.startswith("angle_unit"))
    lines[idx] = "angle_unit: rad\n  length_unit: m"  # a mapping value where none is allowed
    path = write(tmp_path, "\n".join(lines) + "\n")
    err = load_error(path)
    assert err.line == idx + 2
    assert str(err).startswith(f"{path}, line {idx + 2}: not valid YAML")


def test_invalid_yaml_unclosed_flow_list(tmp_path: Path) -> None:
    """An unclosed ``[`` is a syntax error with a line number."""
    path = write(tmp_path, "convention: hayati\nlinks: [\n  {d: 1}\n")
    err = load_error(path)
    assert err.line is not None
    assert "not valid YAML" in str(err)


def test_python_tags_are_refused(tmp_path: Path) -> None:
    """The loader is safe: a python/object tag is an input error, never executed."""
    err = load_error(write(tmp_path, "name: !!python/object/apply:os.getcwd []\n"))
    assert "not valid YAML" in str(err)
    assert err.line == 1


def test_missing_file(tmp_path: Path) -> None:
    """A file that does not exist is an InputError naming it."""
    path = tmp_path / "nope.yaml"
    err = load_error(path)
    assert "cannot read model file" in str(err)


def test_directory_instead_of_file(tmp_path: Path) -> None:
    """A directory is not readable as a model file."""
    err = load_error(tmp_path)
    assert "cannot read model file" in str(err)


def test_non_utf8_file(tmp_path: Path) -> None:
    """A file that is not UTF-8 text is an InputError naming the file."""
    path = tmp_path / "binary.yaml"
    path.write_bytes(b"\xff\xfe\x00name: ARIA\n")
    load_error(path)


def test_loads_robot_without_file_has_no_file_prefix() -> None:
    """Parsing text without a file name gives the key path first."""
    with pytest.raises(InputError, match=r"^convention: required key is missing$") as info:
        loads_robot("angle_unit: rad\nlength_unit: m\nlinks: []\n")
    assert info.value.file is None


def test_duplicate_key_is_an_error(tmp_path: Path) -> None:
    """A key given twice is an error with its line, not a silent last-one-wins."""
    path = tmp_path / "dup.yaml"
    text = ARIA_YAML.read_text(encoding="utf-8")
    path.write_text(text.replace("name: ARIA\n", "name: ARIA\nname: other\n", 1))
    err = load_error(path)
    assert "duplicate key 'name'" in str(err)
    expected_line = text.splitlines().index("name: ARIA") + 2
    assert err.line == expected_line


# -- issue 14: YAML 1.1 / 1.2 ambiguities, aliases, depth, size, shapes ---------------------
def _aria_text_with(old: str, new: str) -> str:
    """The ARIA model file text with the first ``old`` replaced by ``new``."""
    text = ARIA_YAML.read_text(encoding="utf-8")
    assert old in text
    return text.replace(old, new, 1)


@pytest.mark.parametrize(
    ("literal", "why"),
    [
        ("0410", "leading zero"),
        ("-007", "leading zero"),
        ("0x1A", "hex, octal or binary"),
        ("0o17", "hex, octal or binary"),
        ("1:30", "base 60"),
        ("1_000", "underscores"),
        ("yes", "boolean in YAML 1.1"),
        ("on", "boolean in YAML 1.1"),
        ("Off", "boolean in YAML 1.1"),
    ],
)
def test_yaml11_number_forms_are_refused_with_the_key_path(
    tmp_path: Path, literal: str, why: str
) -> None:
    """A plain scalar that YAML 1.1 and 1.2 read differently (``0410`` is 264 in 1.1) is refused.

    Audit case of issue 14: ``a: 0410`` loaded as 264 mm, ``0x1A`` as 26, ``1:30`` as 90 rad.
    """
    data = aria_dict()
    data["links"][1]["a"] = "PLACEHOLDER"
    text = yaml.safe_dump(data, sort_keys=False).replace("PLACEHOLDER", literal)
    path = write(tmp_path, text)
    err = load_error(path)
    assert err.key == "links[1].a"
    assert why in str(err)
    assert err.line == text.splitlines().index(f"  a: {literal}") + 1


def test_yaml11_forms_in_metadata_are_refused_and_quoted_forms_are_text(tmp_path: Path) -> None:
    """``metadata.flag: yes`` is refused with its key path; quoted, the same values are strings."""
    err = load_error(write(tmp_path, ARIA_YAML.read_text() + "metadata: {flag: yes}\n"))
    assert err.key == "metadata.flag"
    text = ARIA_YAML.read_text() + "metadata: {flag: 'yes', a: '0410', t: '1:30'}\n"
    assert dict(loads_robot(text).metadata) == {"flag": "yes", "a": "0410", "t": "1:30"}


def test_explicit_int_tag_with_hex_is_refused(tmp_path: Path) -> None:
    """``!!int 0x1A`` would be 26 through PyYAML's constructor: refused, core decimal only."""
    err = load_error(write(tmp_path, _aria_text_with("a: 0.41", "a: !!int 0x1A")))
    assert err.key is not None and err.key.endswith(".a")
    assert "core form" in str(err)


def test_core_numbers_still_load() -> None:
    """Decimal forms of YAML 1.2 keep loading: 0, -0.0, 00.5, .5, 1., +3, 1e-3, 1.5E+2."""
    for literal, value in [("0", 0.0), ("-0.0", 0.0), ("00.5", 0.5), (".5", 0.5), ("1.", 1.0),
                           ("+3", 3.0), ("1e-3", 1e-3), ("1.5E+2", 150.0)]:  # fmt: skip
        r = loads_robot(_aria_text_with("a: 0.41", f"a: {literal}"))
        assert r.links[1, 2] == value, literal


def test_on_key_is_a_string_not_true() -> None:
    """A plain ``on:`` key is the string ``"on"`` (YAML 1.1 made it the boolean True)."""
    r = loads_robot(ARIA_YAML.read_text() + "metadata: {on: 1, yes: 2}\n")
    assert dict(r.metadata) == {"on": 1, "yes": 2}


def test_on_key_at_top_level_is_an_unknown_key(tmp_path: Path) -> None:
    """``on:`` at the top level is reported as the unknown key ``on``, not a traceback."""
    err = load_error(write(tmp_path, ARIA_YAML.read_text() + "on: 1\n"))
    assert err.key == "on"
    assert "unknown key" in str(err)


@pytest.mark.parametrize(("key", "shown"), [("1", "!!int '1'"), ("[a]", "a list"), ("~", "null")])
def test_non_string_keys_are_refused(tmp_path: Path, key: str, shown: str) -> None:
    """A number, a list or null as a key is an InputError naming the mapping and line."""
    text = ARIA_YAML.read_text() + f"metadata:\n  ok: 1\n  ? {key}\n  : 2\n"
    err = load_error(write(tmp_path, text))
    assert err.key == "metadata"
    assert "keys must be strings" in str(err) and shown in str(err)
    assert err.line == len(text.splitlines()) - 1


def test_alias_bomb_fails_fast(tmp_path: Path) -> None:
    """A billion-laughs alias bomb under ``metadata:`` is refused at the first alias.

    Audit case of issue 14: it ran until killed, over 1 GB in 30 s.
    """
    lines = ["metadata:", '  a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, 10):
        prev, cur = chr(ord("a") + i - 1), chr(ord("a") + i)
        lines.append(f"  {cur}: &{cur} [{', '.join(['*' + prev] * 9)}]")
    base_lines = len(ARIA_YAML.read_text().splitlines())
    err = load_error(write(tmp_path, ARIA_YAML.read_text() + "\n".join(lines) + "\n"))
    assert "aliases" in str(err)
    assert err.line == base_lines + 3


def test_a_single_alias_is_refused() -> None:
    """Even one harmless alias is refused: a model file is written out in full."""
    with pytest.raises(InputError, match="aliases"):
        loads_robot(ARIA_YAML.read_text() + "metadata: {a: &x 1, b: *x}\n")


@pytest.mark.parametrize("opening", ["[", "{a: ", "- "])
def test_deep_nesting_is_refused(tmp_path: Path, opening: str) -> None:
    """20,000-deep nesting (flow lists, flow mappings, block lists) is an InputError."""
    if opening == "- ":
        nest = "\n" + "".join(" " * (i + 2) + "- \n" for i in range(400))  # 1 MiB bounds it
    else:
        closing = {"[": "]", "{a: ": "}"}[opening]
        nest = opening * 20_000 + "1" + closing * 20_000 + "\n"
    err = load_error(write(tmp_path, ARIA_YAML.read_text() + "metadata: " + nest))
    assert "nested deeper than 32 levels" in str(err)
    assert err.line is not None


def test_nesting_up_to_the_limit_loads() -> None:
    """Metadata nested just inside the bound loads (the top level is level 1)."""
    from kincal.io.model_file import MAX_DEPTH

    inner = "[" * (MAX_DEPTH - 2) + "1" + "]" * (MAX_DEPTH - 2)
    r = loads_robot(ARIA_YAML.read_text() + f"metadata: {{a: {inner}}}\n")
    assert "a" in r.metadata


def test_file_size_is_bounded(tmp_path: Path) -> None:
    """A model file over MAX_FILE_BYTES is refused before it is parsed."""
    from kincal.io.model_file import MAX_FILE_BYTES

    text = ARIA_YAML.read_text() + "description: " + "x" * MAX_FILE_BYTES + "\n"
    err = load_error(write(tmp_path, text))
    assert f"{MAX_FILE_BYTES} bytes" in str(err)
    with pytest.raises(InputError, match="bytes a model file may hold"):
        loads_robot(text)


@pytest.mark.parametrize(
    "metadata",
    ["{date: 2024-05-01}", "{when: 2024-05-01T10:00:00Z}", "{d: !!timestamp 2024-05-01}"],
)
def test_dates_in_metadata_never_become_datetimes(metadata: str) -> None:
    """A date in metadata is a string (YAML 1.2) or refused (explicit tag), never a datetime.

    Audit case of issue 14: a datetime in metadata crashed the JSON export.
    """
    text = ARIA_YAML.read_text() + f"metadata: {metadata}\n"
    if "!!timestamp" in metadata:
        with pytest.raises(InputError, match="tag '!!timestamp' is not allowed") as info:
            loads_robot(text)
        assert info.value.key == "metadata.d"
        return
    (value,) = loads_robot(text).metadata.values()
    assert isinstance(value, str)


def test_a_date_where_a_number_belongs_is_an_input_error(tmp_path: Path) -> None:
    """``a: 2024-05-01`` is ``expected a number, got '2024-05-01'`` with the key path."""
    err = load_error(write(tmp_path, _aria_text_with("a: 0.41", "a: 2024-05-01")))
    assert err.key is not None and err.key.endswith(".a")
    assert "expected a number, got '2024-05-01'" in str(err)


def test_a_mapping_where_a_number_belongs(tmp_path: Path) -> None:
    """``a: {x: 1}`` is an InputError naming the key, not a traceback."""
    err = load_error(write(tmp_path, _aria_text_with("a: 0.41", "a: {x: 1}")))
    assert err.key is not None and err.key.endswith(".a")
    assert "expected a number, got dict" in str(err)


@pytest.mark.parametrize(
    ("field", "value", "key"),
    [("links", "{a: 1}", "links"), ("base", "[[0, 0, 0]]", "base"), ("tool", "x", "tool"),
     ("identify", "{theta1: true}", "identify"), ("metadata", "[1, 2]", "metadata")],
)  # fmt: skip
def test_a_list_or_scalar_where_a_mapping_belongs(
    tmp_path: Path, field: str, value: str, key: str
) -> None:
    """Each top-level key with the wrong shape is an InputError naming it (exit 2 in the CLI)."""
    data = aria_dict()
    data.pop(field, None)
    text = yaml.safe_dump(data, sort_keys=False) + f"{field}: {value}\n"
    assert load_error(write(tmp_path, text)).key == key


def test_dumped_strings_that_look_like_numbers_round_trip() -> None:
    """Metadata strings such as '1e3', 'on' or '0410' are quoted on save and come back as text."""
    r = dataclasses.replace(
        aria(), metadata={"a": "1e3", "b": "on", "c": "0410", "d": "1:30", "e": "2024-05-01"}
    )
    assert dict(loads_robot(dumps_robot(r)).metadata) == dict(r.metadata)


def test_cli_exits_2_on_a_yaml11_number(tmp_path: Path) -> None:
    """``kincal calibrate --robot`` with ``a: 0410`` in the model exits 2 naming the key path."""
    from typer.testing import CliRunner

    from kincal.cli import app
    from kincal.dataset import Dataset, dataset_to_csv_text

    rng = np.random.default_rng(14)
    robot = aria()
    q = rng.uniform(robot.limits[:, 0], robot.limits[:, 1], size=(30, robot.n_joints))
    data = tmp_path / "data.csv"
    data.write_text(dataset_to_csv_text(Dataset.simulate(robot, q), robot), "utf-8")
    bad = write(tmp_path, _aria_text_with("a: 0.41", "a: 0410"))
    res = CliRunner().invoke(app, ["calibrate", str(data), "--out", str(tmp_path / "cal"),
                                   "--robot", str(bad)])  # fmt: skip
    assert res.exit_code == 2, res.output
    assert "links[1].a" in res.stderr


def test_non_printable_character_is_an_input_error() -> None:
    """A control character (found by the fuzz test) is ``not valid YAML``, not a ReaderError."""
    with pytest.raises(InputError, match="not valid YAML"):
        loads_robot("\x1f" + ARIA_YAML.read_text())


def test_a_urdf_given_as_model_file_says_how_to_convert_it(tmp_path: Path) -> None:
    """A URDF passed where a model file is expected (``--robot arm.urdf``, the likeliest mix-up)
    is an InputError naming the file and ``kincal import urdf``, not a YAML parse error; the CLI
    exits 2."""
    urdf = tmp_path / "arm.urdf"
    urdf.write_text('<?xml version="1.0"?>\n<robot name="arm">\n  <link name="base"/>\n</robot>\n',
                    encoding="utf-8")  # fmt: skip
    with pytest.raises(InputError, match=r"is a URDF.*kincal import urdf") as info:
        load_robot(urdf)
    assert info.value.file == str(urdf)
    from typer.testing import CliRunner

    from kincal.cli import app

    res = CliRunner().invoke(app, ["validate", str(urdf), "--robot", str(urdf)])
    assert res.exit_code == 2 and "kincal import urdf" in res.output
