"""The Robot model: the built-in ARIA against the paper, validation, copies and immutability."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from conftest import random_robot
from kincal.model import Robot, default_identify_mask, parameter_names
from kincal.robots import BUILTIN, aria, builtin, resolve_robot
from kincal.spatial import transform_from_xyz_rpy

PI = np.pi

#: Paper Table 1, "Nominal Denavit-Hartenberg parameters values of an ARIA manipulator":
#: theta_i^0 [rad], d_i [m], a_i [m], alpha_i [rad]
TABLE_1 = np.array(
    [
        [0.0, 0.205, 0.0, PI / 2],
        [0.0, 0.0, 0.41, 0.0],
        [PI / 2, -0.0048, 0.03, PI / 2],
        [0.0, 0.336, 0.0, -PI / 2],
        [0.0, -0.049, 0.0, PI / 2],
        [0.0, 0.202, 0.0, 0.0],
    ]
)

#: The 24 identified parameters of paper sec. 3.1 and 5.2: theta, d, a, alpha of each link,
#: with Hayati's beta2 instead of d2 (joint axes 2 and 3 are parallel).
PAPER_24 = (
    "theta1", "d1", "a1", "alpha1",
    "theta2", "a2", "alpha2", "beta2",
    "theta3", "d3", "a3", "alpha3",
    "theta4", "d4", "a4", "alpha4",
    "theta5", "d5", "a5", "alpha5",
    "theta6", "d6", "a6", "alpha6",
)  # fmt: skip


def make_robot(**kw: object) -> Robot:
    """ARIA's arrays with some fields replaced (for validation tests)."""
    a = aria()
    args: dict[str, object] = {"links": a.links, "joint_types": a.joint_types, "limits": a.limits}
    args.update(kw)
    return Robot(**args)  # type: ignore[arg-type]


# -- ARIA against the paper ----------------------------------------------------------------
def test_aria_link_table_equals_paper_table_1() -> None:
    """The built-in ARIA is paper Table 1 exactly (theta_i^0, d_i, a_i, alpha_i per link)."""
    r = aria()
    assert r.n_joints == 6
    np.testing.assert_array_equal(r.links[:, :4], TABLE_1)
    assert r.joint_types == ("revolute",) * 6


def test_aria_beta_is_zero_and_base_tool_identity() -> None:
    """Nominal Hayati beta_i = 0 for every link (paper sec. 2.1); base and tool are identity."""
    r = aria()
    np.testing.assert_array_equal(r.links[:, 4], 0.0)
    np.testing.assert_array_equal(r.T_base_0, np.eye(4))
    np.testing.assert_array_equal(r.T_n_tool, np.eye(4))


def test_aria_limits_are_paper_eq_2_with_q3_lower_minus_pi() -> None:
    """Joint limits of paper eq. 2: q1, q4, q6 in [-2 pi, 2 pi], q2 in [-0.97, 3.615],
    q5 in [-pi, pi], and q3 in [-pi, 1.69]: the printed lower bound "2 pi <= q3" is garbled
    (it exceeds the upper bound); -pi agrees with the maker's URDF (Joint_3 -3.143 .. 1.689)."""
    expected = np.array(
        [[-2 * PI, 2 * PI], [-0.97, 3.615], [-PI, 1.69], [-2 * PI, 2 * PI], [-PI, PI],
         [-2 * PI, 2 * PI]]
    )  # fmt: skip
    r = aria()
    np.testing.assert_array_equal(r.limits, expected)
    assert np.all(r.limits[:, 0] < r.limits[:, 1])
    assert abs(r.limits[2, 0] - (-3.143)) < 2e-3 and abs(r.limits[2, 1] - 1.689) < 2e-3


def test_aria_default_mask_is_the_papers_24_parameters() -> None:
    """The ARIA mask is the paper's 24 parameters (sec. 3.1, 5.2), beta2 replacing d2; the
    file's explicit identify list equals the default rule."""
    r = aria()
    assert r.identified_names == PAPER_24
    assert int(r.identify_mask.sum()) == 24
    assert "d2" not in r.identified_names and "beta2" in r.identified_names
    np.testing.assert_array_equal(default_identify_mask(r.links, r.joint_types), r.identify_mask)
    # d6 is kept although alpha6 = 0: the rule applies only to links i < n
    assert "d6" in r.identified_names and "beta6" not in r.identified_names


def test_builtin_lookup() -> None:
    """builtin/resolve_robot find ARIA by name (any case); unknown names are refused."""
    assert BUILTIN == ("aria",)
    np.testing.assert_array_equal(builtin("ARIA").links, aria().links)
    np.testing.assert_array_equal(resolve_robot("aria").links, aria().links)
    with pytest.raises(ValueError, match="unknown built-in robot 'puma'"):
        builtin("puma")


# -- names, sizes, frames -----------------------------------------------------------------
def test_parameter_names_order() -> None:
    """theta1, d1, a1, alpha1, beta1, ..., base_x..base_rz, tool_x..tool_rz (5 n + 12)."""
    names = parameter_names(2)
    assert names == (
        "theta1", "d1", "a1", "alpha1", "beta1", "theta2", "d2", "a2", "alpha2", "beta2",
        "base_x", "base_y", "base_z", "base_rx", "base_ry", "base_rz",
        "tool_x", "tool_y", "tool_z", "tool_rx", "tool_ry", "tool_rz",
    )  # fmt: skip
    r = aria()
    assert r.n_parameters == 42 == len(r.parameter_names)
    assert r.index("beta2") == 9
    assert r.index("tool_rz") == 41


def test_parameters_vector_layout(rng: np.random.Generator) -> None:
    """parameters = links.ravel() ++ base ++ tool, and parameter(name) reads one entry."""
    r = random_robot(rng)
    np.testing.assert_array_equal(r.parameters, np.r_[r.links.ravel(), r.base, r.tool])
    assert r.parameter("alpha3") == r.links[2, 3]
    assert r.parameter("base_ry") == r.base[4]
    assert r.parameter("tool_z") == r.tool[2]


def test_is_length_and_revolute() -> None:
    """is_length marks d, a and the x, y, z of base/tool; revolute follows joint_types."""
    r = random_robot(np.random.default_rng(3), prismatic=True)
    lengths = [n for n, m in zip(r.parameter_names, r.is_length, strict=True) if m]
    assert lengths == [f"{p}{i}" for i in range(1, 7) for p in ("d", "a")] + [
        "base_x", "base_y", "base_z", "tool_x", "tool_y", "tool_z",
    ]  # fmt: skip
    np.testing.assert_array_equal(r.revolute, [True, True, False, True, True, True])


def test_base_and_tool_transforms_are_xyz_rpy() -> None:
    """T_base_0 and T_n_tool are Trans(x, y, z) Rz(rz) Ry(ry) Rx(rx) of base / tool."""
    r = random_robot(np.random.default_rng(4))
    np.testing.assert_array_equal(r.T_base_0, transform_from_xyz_rpy(r.base[:3], r.base[3:]))
    np.testing.assert_array_equal(r.T_n_tool, transform_from_xyz_rpy(r.tool[:3], r.tool[3:]))


# -- default identify mask rule -----------------------------------------------------------
def test_default_mask_rule_parallel_axes_use_beta() -> None:
    """alpha_i = 0 or pi (mod pi) with i < n: beta_i replaces d_i; otherwise theta, d, a, alpha.

    The links have a = 0.1 m: with a = 0 the first three axes would coincide, theta1 and theta2
    would be one rotation, and the (now rank-checked) default rightly keeps only one of them.
    """
    links = np.zeros((4, 5))
    links[:, 2] = 0.1
    links[:, 3] = [0.0, PI, PI / 2, 0.0]
    mask = default_identify_mask(links, ["revolute"] * 4)
    names = [n for n, m in zip(parameter_names(4), mask, strict=True) if m]
    assert names == [
        "theta1", "a1", "alpha1", "beta1",
        "theta2", "a2", "alpha2", "beta2",
        "theta3", "d3", "a3", "alpha3",
        "theta4", "d4", "a4", "alpha4",
    ]  # fmt: skip
    assert not mask[20:].any()  # base and tool are not identified by default


def test_default_mask_rule_near_parallel_tolerance() -> None:
    """An alpha a hair away from 0 counts as parallel; 1e-3 rad does not."""
    links = np.zeros((2, 5))
    links[0, 3] = 1e-9
    assert default_identify_mask(links)[4]
    links[0, 3] = 1e-3
    assert not default_identify_mask(links)[4]
    assert default_identify_mask(links)[1]


def test_default_mask_rule_prismatic_parallel_gets_beta() -> None:
    """A prismatic joint followed by a parallel axis gets beta_i, and not both d_i and d_(i+1).

    (Changed by issue 10: the old rule kept d2 and left beta2 out, which is redundant with d3
    and misses the identifiable tilt of axis 3.) Links have a = 0.1 m (zeros would make every
    axis coincide).
    """
    links = np.zeros((3, 5))
    links[:, 2] = 0.1
    mask = default_identify_mask(links, ["revolute", "prismatic", "revolute"])
    names = [n for n, m in zip(parameter_names(3), mask, strict=True) if m]
    assert "beta1" in names and "d1" not in names  # revolute link 1: beta1 instead of d1
    assert "beta2" in names  # prismatic link 2 with a parallel axis 3: beta2
    assert not {"d2", "d3"} <= set(names)  # not both d's


# -- validation ----------------------------------------------------------------------------
def test_links_wrong_shape() -> None:
    """links must be (n, 5)."""
    with pytest.raises(
        ValueError, match=r"links: expected shape \(n, 5\) with n >= 1, got \(6, 4\)"
    ):
        make_robot(links=aria().links[:, :4])


def test_links_empty() -> None:
    """A robot needs at least one link."""
    with pytest.raises(ValueError, match=r"got \(0, 5\)"):
        Robot(links=np.zeros((0, 5)), joint_types=(), limits=np.zeros((0, 2)))


def test_links_non_finite() -> None:
    """Every link parameter must be finite."""
    links = aria().links.copy()
    links[2, 1] = np.nan
    with pytest.raises(ValueError, match="links: every value must be finite"):
        make_robot(links=links)


def test_joint_types_wrong_length() -> None:
    """One joint type per link."""
    with pytest.raises(ValueError, match="joint_types: expected 6 entries, got 5"):
        make_robot(joint_types=("revolute",) * 5)


def test_joint_types_unknown() -> None:
    """Only revolute and prismatic joints; the bad entry is named."""
    with pytest.raises(ValueError, match=r"joint_types\[5\]: expected 'revolute' or 'prismatic'"):
        make_robot(joint_types=("revolute",) * 5 + ("ball",))


def test_limits_wrong_shape() -> None:
    """limits must be (n, 2)."""
    with pytest.raises(ValueError, match=r"limits: expected shape \(6, 2\), got \(6, 3\)"):
        make_robot(limits=np.zeros((6, 3)))


def test_limits_lower_above_upper() -> None:
    """Lower > upper is refused and the (1-based) joints are listed."""
    lim = aria().limits.copy()
    lim[[1, 4]] = lim[[1, 4], ::-1]
    with pytest.raises(ValueError, match=r"limits: lower > upper for joint\(s\) \[2, 5\]"):
        make_robot(limits=lim)


def test_limits_equal_bounds_allowed() -> None:
    """A locked joint (lower == upper) is a valid model."""
    lim = aria().limits.copy()
    lim[3] = [0.5, 0.5]
    assert make_robot(limits=lim).limits[3, 0] == 0.5


def test_limits_non_finite() -> None:
    """Joint limits must be finite."""
    lim = aria().limits.copy()
    lim[0, 1] = np.inf
    with pytest.raises(ValueError, match="limits: every value must be finite"):
        make_robot(limits=lim)


def test_base_wrong_shape() -> None:
    """base is (6,)."""
    with pytest.raises(ValueError, match=r"base: expected shape \(6,\), got \(3,\)"):
        make_robot(base=np.zeros(3))


def test_tool_non_finite() -> None:
    """tool must be finite."""
    with pytest.raises(ValueError, match="tool: every value must be finite"):
        make_robot(tool=[0, 0, np.nan, 0, 0, 0])


def test_identify_wrong_shape() -> None:
    """The mask has one entry per parameter (5 n + 12)."""
    with pytest.raises(ValueError, match=r"identify: expected shape \(42,\), got \(41,\)"):
        make_robot(identify=np.ones(41, dtype=bool))


def test_joint_names_not_distinct() -> None:
    """Joint names must be n distinct strings."""
    with pytest.raises(ValueError, match="joint_names: expected 6 distinct names"):
        make_robot(joint_names=["j"] * 6)


def test_joint_names_wrong_count() -> None:
    """One name per joint."""
    with pytest.raises(ValueError, match="joint_names: expected 6 distinct names"):
        make_robot(joint_names=["a", "b"])


def test_index_unknown_name() -> None:
    """Unknown parameter names are refused with the list of valid ones."""
    with pytest.raises(ValueError, match=r"unknown parameter 'gamma1'; expected one of theta1"):
        aria().index("gamma1")


# -- copies: with_parameters / with_identified / with_identify ----------------------------
def test_with_parameters_vector(rng: np.random.Generator) -> None:
    """A full vector replaces every parameter; the original robot is unchanged."""
    r = aria()
    before = r.parameters.copy()
    p = before + rng.normal(scale=1e-3, size=before.shape)
    s = r.with_parameters(p)
    assert s is not r
    np.testing.assert_array_equal(s.parameters, p)
    np.testing.assert_array_equal(r.parameters, before)
    # everything else is kept
    np.testing.assert_array_equal(s.limits, r.limits)
    np.testing.assert_array_equal(s.identify_mask, r.identify_mask)
    assert (s.name, s.joint_names, s.joint_types) == (r.name, r.joint_names, r.joint_types)


def test_with_parameters_mapping() -> None:
    """A name -> value map changes exactly those parameters."""
    r = aria()
    s = r.with_parameters({"beta2": 1e-3, "tool_z": 0.1, "d1": 0.2})
    diff = np.nonzero(s.parameters != r.parameters)[0]
    assert [r.parameter_names[i] for i in diff] == ["d1", "beta2", "tool_z"]
    assert s.parameter("beta2") == 1e-3
    np.testing.assert_array_equal(s.T_n_tool[:3, 3], [0, 0, 0.1])


def test_with_parameters_bad_input() -> None:
    """Wrong length, unknown names and non-finite values are refused."""
    r = aria()
    with pytest.raises(ValueError, match=r"values: expected shape \(42,\), got \(41,\)"):
        r.with_parameters(np.zeros(41))
    with pytest.raises(ValueError, match="unknown parameter 'gamma'"):
        r.with_parameters({"gamma": 1.0})
    with pytest.raises(ValueError, match="finite"):
        r.with_parameters({"d2": np.nan})


def test_with_parameters_copies_its_input() -> None:
    """Changing the array passed to with_parameters afterwards does not change the robot."""
    p = aria().parameters.copy()
    s = aria().with_parameters(p)
    p[:] = 7.0
    np.testing.assert_array_equal(s.parameters, aria().parameters)


def test_with_identified_replaces_only_identified(rng: np.random.Generator) -> None:
    """with_identified writes the identified parameters in identified_names order."""
    r = aria()
    vals = rng.normal(size=24)
    s = r.with_identified(vals)
    mask = r.identify_mask
    np.testing.assert_array_equal(s.parameters[mask], vals)
    np.testing.assert_array_equal(s.parameters[~mask], r.parameters[~mask])
    assert s.parameter("beta2") == vals[PAPER_24.index("beta2")]
    with pytest.raises(ValueError, match=r"values: expected shape \(24,\), got \(23,\)"):
        r.with_identified(vals[:23])


def test_with_identify_names_and_mask() -> None:
    """with_identify takes names (in any order) or a full boolean mask; parameters are kept."""
    r = aria()
    s = r.with_identify(["tool_x", "theta1", "base_rz"])
    assert s.identified_names == ("theta1", "base_rz", "tool_x")
    np.testing.assert_array_equal(s.parameters, r.parameters)
    assert r.identified_names == PAPER_24
    mask = np.zeros(42, dtype=bool)
    mask[[0, 41]] = True
    t = r.with_identify(mask)
    assert t.identified_names == ("theta1", "tool_rz")
    mask[1] = True  # the robot keeps its own copy
    assert t.identified_names == ("theta1", "tool_rz")
    with pytest.raises(ValueError, match="unknown parameter 'gamma'"):
        r.with_identify(["theta1", "gamma"])
    assert r.with_identify([]).identified_names == ()


def test_with_base_and_tool() -> None:
    """with_base / with_tool replace base and tool only."""
    r = aria()
    s = r.with_base([1, 2, 3, 0.1, 0.2, 0.3]).with_tool([0, 0, 0.1, 0, 0, 0])
    np.testing.assert_array_equal(s.base, [1, 2, 3, 0.1, 0.2, 0.3])
    np.testing.assert_array_equal(s.tool, [0, 0, 0.1, 0, 0, 0])
    np.testing.assert_array_equal(s.links, r.links)


def test_equals() -> None:
    """equals compares parameters (to atol), limits, mask, types and name."""
    r = aria()
    assert r.equals(aria())
    s = r.with_parameters({"d1": 0.205 + 1e-9})
    assert not r.equals(s)
    assert r.equals(s, atol=1e-8)
    assert not r.equals(r.with_identify(["d2"]))


# -- immutability --------------------------------------------------------------------------
@pytest.mark.parametrize("field", ["links", "limits", "base", "tool", "identify"])
def test_arrays_are_not_writeable(field: str) -> None:
    """Every array of a Robot is read-only; writing raises."""
    arr = getattr(aria(), field)
    assert not arr.flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        arr[0] = arr[0]


def test_fields_cannot_be_reassigned() -> None:
    """Robot is a frozen dataclass."""
    r = aria()
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.name = "other"  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.links = np.zeros((6, 5))  # type: ignore[misc]


def test_construction_copies_input_arrays() -> None:
    """Arrays passed to Robot are copied: changing them afterwards does not change the robot."""
    a = aria()
    links, limits, base = a.links.copy(), a.limits.copy(), np.zeros(6)
    mask = a.identify_mask.copy()
    r = Robot(links=links, joint_types=a.joint_types, limits=limits, base=base, identify=mask)
    links[:] = 1.0
    limits[:] = 0.0
    base[:] = 1.0
    mask[:] = False
    np.testing.assert_array_equal(r.links, a.links)
    np.testing.assert_array_equal(r.limits, a.limits)
    np.testing.assert_array_equal(r.base, 0.0)
    assert r.identified_names == PAPER_24


def test_derived_arrays_are_fresh_copies() -> None:
    """parameters, T_base_0 and the copies' arrays do not alias the robot's storage."""
    r = aria()
    p = r.parameters
    p[:] = 0.0
    np.testing.assert_array_equal(r.links[:, :4], TABLE_1)
    T = r.T_base_0
    T[0, 3] = 5.0
    assert r.T_base_0[0, 3] == 0.0
    s = r.with_parameters({"d1": 0.3})
    assert not s.links.flags.writeable
    assert not np.shares_memory(s.links, r.links)


def test_metadata_is_immutable() -> None:
    """The metadata of a frozen Robot cannot be changed in place."""
    r = dataclasses.replace(aria(), metadata={"source": "a"})
    with pytest.raises(TypeError):
        r.metadata["source"] = "b"  # type: ignore[index]


def test_metadata_is_copied() -> None:
    """The metadata mapping passed in is copied, so the caller's dict does not leak in."""
    meta = {"source": "a"}
    r = dataclasses.replace(aria(), metadata=meta)
    meta["source"] = "b"
    assert r.metadata["source"] == "a"


# -- joint values ----------------------------------------------------------------------------
def test_check_joints_and_within_limits() -> None:
    """check_joints makes (N, n) float64; within_limits tests every joint with a tolerance."""
    r = aria()
    q = r.check_joints([0, 0, 0, 0, 0, 0])
    assert q.shape == (1, 6) and q.dtype == np.float64
    q_bad = np.array([[0, 0, -PI - 1e-6, 0, 0, 0], [0, 0, -PI, 0, 0, 0]])
    np.testing.assert_array_equal(r.within_limits(q_bad), [False, True])
    with pytest.raises(ValueError, match=r"q: expected shape \(N, 6\), got \(2, 5\)"):
        r.check_joints(np.zeros((2, 5)))
    with pytest.raises(ValueError, match="q: every value must be finite"):
        r.check_joints([0, 0, np.inf, 0, 0, 0])


def test_with_identify_accepts_one_name_and_equals_compares_names() -> None:
    """with_identify("theta1") means that one parameter; equals() sees joint names and metadata."""
    r = aria()
    assert r.with_identify("theta1").identified_names == ("theta1",)
    renamed = dataclasses.replace(r, joint_names=tuple(f"j{i}" for i in range(6)))
    assert not r.equals(renamed)
    assert not r.equals(dataclasses.replace(r, metadata={"k": 1}))
    assert r.equals(aria())


# -- the default mask: maximal and full rank for any chain (issue 10) ------------------------
def _rank_of(
    robot: Robot, mask: np.ndarray, position_only: bool = False, allowed: np.ndarray | None = None
) -> tuple[int, int]:
    """(rank of the masked columns, of the ``allowed`` ones, default all) at 80 random poses."""
    from kincal.jacobian import identification_jacobian

    q = np.random.default_rng(3).uniform(-np.pi, np.pi, (80, robot.n_joints))
    q[:, ~robot.revolute] *= 0.1
    J = identification_jacobian(robot, q, "all")
    J = (J[:, :3] if position_only else J).reshape(-1, robot.n_parameters)
    norms = np.linalg.norm(J, axis=0)
    seen = norms > 1e-9 * norms.max()
    Js = J / np.where(seen, norms, 1.0)
    Js[:, ~seen] = 0.0

    def rank(A: np.ndarray) -> int:
        s = np.linalg.svd(A, compute_uv=False)
        return int((s > 1e-9 * s[0]).sum()) if s.size else 0

    return rank(Js[:, mask]), rank(Js if allowed is None else Js[:, allowed])


def _lift_arm() -> Robot:
    """The issue's 8-joint arm: a vertical prismatic lift, then seven revolute joints.

    Axis 2 is parallel to the lift; joints 6-8 are a wrist of intersecting axes.
    """
    links = np.array([
        [0.0, 0.597, 0.1, 0.0, 0.0],  # lift along z0; axis 2 parallel, 0.1 m off
        [0.3, 0.15, 0.25, PI / 2, 0.0],
        [0.0, 0.0, 0.3, 0.0, 0.0],  # axes 3 and 4 parallel
        [PI / 2, 0.05, 0.02, PI / 2, 0.0],
        [0.0, 0.3, 0.0, -PI / 2, 0.0],
        [0.0, 0.0, 0.0, PI / 2, 0.0],  # wrist: axes 6, 7, 8 meet in one point
        [0.0, 0.0, 0.0, -PI / 2, 0.0],
        [0.0, 0.1, 0.0, 0.0, 0.0],
    ])  # fmt: skip
    types = ("prismatic",) + ("revolute",) * 7
    limits = np.array([[0.0, 0.35]] + [[-PI, PI]] * 7)
    return Robot(links=links, joint_types=types, limits=limits,
                 base=[0.1, -0.2, 0.05, 0.1, 0.2, 0.3], tool=[0.01, 0.02, 0.08, 0.0, 0.0, 0.0])  # fmt: skip


@pytest.mark.parametrize(
    ("base", "tool"), [(False, False), (True, False), (False, True), (True, True)]
)
def test_default_mask_lift_arm_full_rank_and_maximal(base: bool, tool: bool) -> None:
    """Prismatic lift + parallel axis + wrist: full rank; with base and tool 4 R + 2 P + 6 = 36.

    The lift followed by a parallel axis gets beta1 and not both d1 and d2. With base and tool
    the set is maximal among all 5 n + 12 parameters; otherwise among the link parameters and
    the frames asked for, except that with a known tool beta8 of the last link (the paper's
    omission) would add one.
    """
    r = _lift_arm()
    mask = default_identify_mask(r.links, r.joint_types, base=base, tool=tool,
                                 frames=np.concatenate([r.base, r.tool]))  # fmt: skip
    names = {n for n, m in zip(r.parameter_names, mask, strict=True) if m}
    assert "beta1" in names and not {"d1", "d2"} <= names
    allowed = np.zeros(r.n_parameters, dtype=bool)
    allowed[: 5 * r.n_joints] = True
    allowed[5 * r.n_joints : 5 * r.n_joints + 6] = base
    allowed[5 * r.n_joints + 6 :] = tool
    got, full = _rank_of(r, mask, allowed=allowed)
    assert got == int(mask.sum())
    if base and tool:
        assert got == full == 4 * 7 + 2 * 1 + 6
    else:
        assert full - got == (0 if tool else 1)  # beta8 with a known tool


def test_default_mask_position_only_full_rank() -> None:
    """Position-only ranks: full rank; the tool orientation is never in the set."""
    r = _lift_arm()
    mask = default_identify_mask(r.links, r.joint_types, base=True, tool=True,
                                 position_only=True, frames=np.concatenate([r.base, r.tool]))  # fmt: skip
    got, full = _rank_of(r, mask, position_only=True)
    assert got == full == int(mask.sum())
    assert not mask[r.index("tool_rx") : r.index("tool_rz") + 1].any()


def test_default_mask_base_tool_drops_the_redundant_link_parameters() -> None:
    """ARIA with base and tool: theta1, d1 and link 6 give way to the frames (30 parameters)."""
    r = aria()
    mask = default_identify_mask(r.links, r.joint_types, base=True, tool=True)
    names = [n for n, m in zip(r.parameter_names, mask, strict=True) if m]
    assert len(names) == 4 * 6 + 6
    assert not {"theta1", "d1", "theta6", "d6", "a6", "alpha6"} & set(names)
    assert set(r.parameter_names[30:]) <= set(names)


# -- identify specs ----------------------------------------------------------------------------
def test_identify_spec_forms() -> None:
    """default, default+base+tool, +name, -name and comma lists give the expected masks."""
    from kincal.model import identify_mask_from_spec

    r = aria()
    np.testing.assert_array_equal(identify_mask_from_spec("default", r), r.identify_mask)
    full = identify_mask_from_spec("default+base+tool", r)
    np.testing.assert_array_equal(
        full, default_identify_mask(r.links, r.joint_types, base=True, tool=True)
    )
    m = identify_mask_from_spec(" default + base + tool - a1 + beta6 ", r)
    assert not m[r.index("a1")] and m[r.index("beta6")]
    np.testing.assert_array_equal(np.delete(m, [r.index("a1"), r.index("beta6")]),
                                  np.delete(full, [r.index("a1"), r.index("beta6")]))  # fmt: skip
    base_only = identify_mask_from_spec("default+base", r)
    assert base_only[30:36].all() and not base_only[36:].any() and not base_only[0]
    names = [n for n, x in zip(r.parameter_names, identify_mask_from_spec("theta1,d1+tool", r),
                               strict=True) if x]  # fmt: skip
    assert names == ["theta1", "d1", *r.parameter_names[36:]]
    minus = identify_mask_from_spec("default-base", r)  # removing what is not there: no-op
    np.testing.assert_array_equal(minus, r.identify_mask)


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("default+d7", r"unknown parameter 'd7'"),
        ("theta1+default", r"'default' must be the first term"),
        ("-default", r"'default' must be the first term"),
        ("default*2", r"cannot read"),
        ("", r"empty identify spec"),
    ],
)
def test_identify_spec_errors(spec: str, match: str) -> None:
    """Malformed specs raise InputError saying what is wrong."""
    from kincal.errors import InputError
    from kincal.model import identify_mask_from_spec

    with pytest.raises(InputError, match=match):
        identify_mask_from_spec(spec, aria())


def test_identify_spec_in_model_file() -> None:
    """``identify: default+base+tool-theta2`` in a model file loads as that mask."""
    from kincal.io.model_file import dumps_robot, loads_robot
    from kincal.model import identify_mask_from_spec

    r = aria()
    text = dumps_robot(r)
    start = text.index("identify:")
    end = text.index("\n", start)
    while text[end + 1 : end + 3] == "  ":  # a wrapped flow list
        end = text.index("\n", end + 1)
    spec_text = text[:start] + "identify: default+base+tool-theta2" + text[end:]
    back = loads_robot(spec_text)
    np.testing.assert_array_equal(back.identify_mask,
                                  identify_mask_from_spec("default+base+tool-theta2", r))  # fmt: skip
    with pytest.raises(
        ValueError, match=r"identify: expected .* got 'default\+zeta1' \(unknown parameter 'zeta1'"
    ):
        loads_robot(text[:start] + "identify: default+zeta1" + text[end:])
