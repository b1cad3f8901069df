"""Observability indices O1..O5 (Sun & Hollerbach 2008; paper eq. 17), scaling, per-pose form."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from conftest import perturbed_aria, random_joints
from kincal.dataset import Dataset
from kincal.fixture import aria_table2, reach
from kincal.identification import identify
from kincal.jacobian import identification_jacobian
from kincal.kinematics import forward_kinematics
from kincal.model import default_identify_mask
from kincal.observability import (
    INDICES,
    RANK_RTOL,
    analyze_columns,
    column_scales,
    index_from_singular_values,
    keep_order,
    observability,
    observability_index,
    pose_indices,
    stack_jacobian,
)
from kincal.robots import aria


def _jacobian_with_singular_values(rng: np.random.Generator, s: np.ndarray, m: int) -> np.ndarray:
    """A (m, 6, P) Jacobian whose stacked (6 m, P) matrix has singular values ``s``."""
    P = s.size
    U, _ = np.linalg.qr(rng.standard_normal((6 * m, P)))
    V, _ = np.linalg.qr(rng.standard_normal((P, P)))
    return (U @ np.diag(s) @ V.T).reshape(m, 6, P)


def test_indices_match_their_formulas_on_a_hand_built_jacobian() -> None:
    """Each index equals its formula (O1 Borm-Menq, O2 eq. 17, O3, O4 Nahvi-Hollerbach, O5)."""
    rng = np.random.default_rng(1)
    s = np.array([9.0, 5.0, 4.0, 2.0, 1.5, 0.5])
    m = 3
    J = _jacobian_with_singular_values(rng, s, m)
    expected = {
        "O1": np.prod(s) ** (1 / s.size) / np.sqrt(m),
        "O2": 0.5 / 9.0,
        "O3": 0.5,
        "O4": 0.25 / 9.0,
        "O5": 1.0 / np.sum(1.0 / s),
    }
    for name, value in expected.items():
        assert observability_index(J, name) == pytest.approx(value, rel=1e-12)
        assert float(index_from_singular_values(s[::-1], m, name)) == pytest.approx(
            value, rel=1e-12
        )


def test_indices_are_zero_for_a_rank_deficient_jacobian() -> None:
    """A zero singular value gives 0 for every index (no division warning)."""
    s = np.array([3.0, 1.0, 0.0])
    for name in INDICES:
        assert float(index_from_singular_values(s, 2, name)) == 0.0


def test_o1_is_stable_for_many_tiny_singular_values() -> None:
    """The geometric mean of 24 values of 1e-20 does not underflow to 0."""
    s = np.full(24, 1e-20)
    assert float(index_from_singular_values(s, 1, "O1")) == pytest.approx(1e-20, rel=1e-12)


def test_indices_are_invariant_to_pose_order() -> None:
    """Permuting the poses of a set leaves every index unchanged; repeating it keeps O1, O2."""
    rng = np.random.default_rng(2)
    robot = aria()
    q = random_joints(robot, rng, 12)
    perm = rng.permutation(12)
    for name in INDICES:
        a = observability(robot, q, name)
        assert observability(robot, q[perm], name) == pytest.approx(a, rel=1e-10)
        assert observability(robot, q, name, scaling="range") == pytest.approx(
            observability(robot, q[perm], name, scaling="range"), rel=1e-10
        )
    twice = np.concatenate([q, q])
    for name in ("O1", "O2"):
        assert observability(robot, twice, name) == pytest.approx(
            observability(robot, q, name), rel=1e-10
        )
    assert observability(robot, twice, "O3") == pytest.approx(
        np.sqrt(2) * observability(robot, q, "O3"), rel=1e-10
    )


def test_range_scaling_multiplies_length_and_angle_columns() -> None:
    """``scaling="range"`` is the Jacobian times 5 mm (lengths) / 5 deg (angles) per column."""
    rng = np.random.default_rng(3)
    robot = aria()
    q = random_joints(robot, rng, 10)
    sc = column_scales(robot)
    names = robot.identified_names
    assert sc[names.index("d1")] == 5e-3
    assert sc[names.index("theta1")] == pytest.approx(np.deg2rad(5.0))
    from kincal.jacobian import identification_jacobian

    J = identification_jacobian(robot, q)
    assert observability(robot, q, "O2", scaling="range") == pytest.approx(
        observability_index(J * sc, "O2"), rel=1e-12
    )
    assert observability(robot, q, "O2", scaling=sc) == observability(
        robot, q, "O2", scaling="range"
    )


def test_per_pose_index_is_zero_for_24_parameters_but_not_over_its_nonzero_part() -> None:
    """One pose's 6 x 24 Jacobian has rank <= 6: its per-pose indices are 0 (docs/design.md)."""
    rng = np.random.default_rng(4)
    robot = aria()
    q = random_joints(robot, rng, 5)
    assert np.all(pose_indices(robot, q, "O2") == 0.0)
    nz = pose_indices(robot, q, "O2", nonzero=True)
    from kincal.jacobian import identification_jacobian

    J = identification_jacobian(robot, q)
    for k in range(5):
        s = np.linalg.svd(J[k], compute_uv=False)
        assert nz[k] == pytest.approx(s[5] / s[0], rel=1e-12)
    # stacked over one pose: the same zero
    assert observability(robot, q[:1], "O2") == 0.0


def test_stack_and_input_validation() -> None:
    """Bad index names, scalings and shapes are rejected with the argument named."""
    J = np.arange(24.0).reshape(2, 3, 4)
    assert stack_jacobian(J).shape == (6, 4)
    robot = aria()
    q = np.zeros((5, 6))
    with pytest.raises(ValueError, match="index"):
        observability(robot, q, "O9")
    with pytest.raises(ValueError, match="scaling"):
        observability(robot, q, "O2", scaling="bogus")
    with pytest.raises(ValueError, match="scaling"):
        observability(robot, q, "O2", scaling=np.ones(3))
    with pytest.raises(ValueError, match="J: expected shape"):
        observability_index(np.zeros((6, 24)))
    with pytest.raises(ValueError, match="finite"):
        observability_index(np.full((1, 6, 2), np.nan))
    with pytest.raises(ValueError, match="s: singular values"):
        index_from_singular_values([-1.0, 2.0], 1)


def test_table2_o2_on_nominal_aria() -> None:
    """O2 of paper Table 2 on nominal ARIA (stacked, 24 parameters): the values in docs/design.md.

    Paper Table 2 poses, reached on one branch from the Table 2 seed.
    """
    robot = aria()
    q = reach(robot, aria_table2()).q
    unscaled = observability(robot, q, "O2")
    scaled = observability(robot, q, "O2", scaling="range")
    print(f"Table 2 O2: unscaled {unscaled:.5g}, range-scaled {scaled:.5g}")
    assert unscaled == pytest.approx(0.015839, rel=1e-3)
    assert scaled == pytest.approx(0.0011094, rel=1e-3)


def test_keep_order_of_a_perturbed_copy_follows_the_nominal_structure() -> None:
    """A perturbed ARIA's own default mask is not the nominal's (link 2's axes, 5 deg off
    parallel, fail the 1e-4 rad test: ``d2`` replaces ``beta2``), so ``keep_order`` of the copy
    alone demotes ``beta2`` to the end; with ``structure=`` the nominal ranks it, the order is
    the nominal's, and a model of another joint structure is refused."""
    nominal = aria()
    copy = perturbed_aria(np.random.default_rng(7))
    names = np.array(nominal.parameter_names)
    own = default_identify_mask(copy.links, copy.joint_types)
    base = default_identify_mask(nominal.links, nominal.joint_types)
    assert set(names[base & ~own]) == {"beta2"} and set(names[own & ~base]) == {"d2"}
    ident = nominal.identified_names
    assert [ident[i] for i in keep_order(copy)][-1] == "beta2"
    assert np.array_equal(keep_order(copy, nominal), keep_order(nominal))
    assert np.array_equal(keep_order(nominal, nominal), keep_order(nominal))
    other = dataclasses.replace(nominal, joint_types=("prismatic", *nominal.joint_types[1:]))
    with pytest.raises(ValueError, match="structure"):
        keep_order(copy, other)


def test_identify_from_a_warm_start_with_the_nominal_structure_is_unchanged() -> None:
    """On full-rank data the ranking decides nothing: identify from a warm start (a nearby
    calibrated copy) gives bit for bit the same fit with ``structure=nominal`` as without,
    and recovers the true parameters (noise-free data)."""
    rng = np.random.default_rng(3)
    nominal = aria()
    true = perturbed_aria(rng)
    q = random_joints(nominal, rng, 30)
    data = Dataset(q=q, T=forward_kinematics(true, q))
    warm = identify(nominal, data, "ols").robot
    for method in ("ols", "opt1", "opt2"):
        a = identify(warm, data, method)
        b = identify(warm, data, method, structure=nominal)
        assert a.status == b.status == "converged"
        assert np.array_equal(a.x, b.x) and np.array_equal(a.errors, b.errors)
        assert a.identifiability.unidentifiable == b.identifiability.unidentifiable == ()
        err = np.abs(b.robot.parameters - true.parameters)[nominal.identify_mask]
        assert np.max(err) < 1e-9


def _greedy_reference(Js: np.ndarray, seq: list[int], tol: float) -> list[int]:
    """The greedy pass written plainly: Gram-Schmidt twice, column by column."""
    Q = np.zeros((Js.shape[0], 0))
    kept = []
    for j in seq:
        if np.linalg.norm(Js[:, j]) == 0.0:
            continue
        res = Js[:, j] - Q @ (Q.T @ Js[:, j])
        res = res - Q @ (Q.T @ res)
        if np.linalg.norm(res) > tol:
            kept.append(j)
            Q = np.column_stack([Q, res / np.linalg.norm(res)])
    return sorted(kept)


def test_analyze_columns_keeps_what_the_plain_greedy_pass_keeps() -> None:
    """Its QR fast path (every column kept) and its loop keep the columns the plain greedy
    pass keeps, on Jacobians with one column a combination of three others plus a relative
    perturbation from 1e-12 to 1e-5 (around the 1e-7 threshold: both sides occur), with and
    without a priority order, and on ARIA's 42 columns (rank deficient)."""
    rng = np.random.default_rng(11)
    r = aria()
    outcomes = set()
    for t in range(200):
        q = random_joints(r, rng, int(rng.integers(4, 12)))
        J = identification_jacobian(r, q).reshape(-1, 24)
        j = int(rng.integers(0, 24))
        pick = rng.choice([i for i in range(24) if i != j], 3, replace=False)
        comb = J[:, pick] @ rng.standard_normal(3)
        eps = 10 ** rng.uniform(-12, -5)
        J[:, j] = comb + eps * np.linalg.norm(comb) * rng.standard_normal(J.shape[0])
        order = rng.permutation(24) if t % 2 else np.arange(24)
        ident = analyze_columns(J, r.identified_names, order=order)
        R = np.linalg.qr(J, mode="r") if J.shape[0] > 48 else J
        Js = R / np.linalg.norm(R, axis=0)
        tol = max(RANK_RTOL * np.linalg.svd(Js, compute_uv=False)[0], 1e-12) * 10
        kept = _greedy_reference(Js, [int(i) for i in order], tol)
        assert [n for i, n in enumerate(r.identified_names) if i not in kept] == list(
            ident.unidentifiable
        )
        outcomes.add(ident.deficient)
    assert outcomes == {True, False}
    J = identification_jacobian(r, random_joints(r, rng, 12), "all").reshape(-1, 42)
    ident = analyze_columns(J, r.parameter_names)
    R = np.linalg.qr(J, mode="r")
    norms = np.linalg.norm(R, axis=0)
    zero = norms <= RANK_RTOL * norms.max()
    Js = np.where(zero, 0.0, R / np.where(zero, 1.0, norms))
    tol = max(RANK_RTOL * np.linalg.svd(Js, compute_uv=False)[0], 1e-12) * 10
    kept = _greedy_reference(Js, list(range(42)), tol)
    assert ident.rank == len(kept) < 42


def test_weakest_direction_is_the_last_right_singular_vector_read_when_asked() -> None:
    """The weakest direction, worked out on first reading, is the combination of the last
    right singular vector of the scaled Jacobian (largest four terms above 0.05), the same
    text on every reading; the analysis keeps the scaled Jacobian read-only."""
    rng = np.random.default_rng(21)
    robot = aria()
    q = random_joints(robot, rng, 5)  # 30 rows: analysed as they are (no QR first)
    J = identification_jacobian(robot, q).reshape(-1, robot.identify_mask.sum())
    ident = analyze_columns(J, robot.identified_names)
    Js = J / np.linalg.norm(J, axis=0)
    np.testing.assert_allclose(ident.scaled_jacobian, Js, rtol=1e-15, atol=0.0)
    assert not ident.scaled_jacobian.flags.writeable
    v = np.linalg.svd(ident.scaled_jacobian, full_matrices=False)[2][-1]
    top = [i for i in np.argsort(-np.abs(v))[:4] if abs(v[i]) > 0.05]
    text = ident.weakest_direction
    assert text.endswith(" (scaled)") and text == ident.weakest_direction
    for i in top:
        assert robot.identified_names[i] in text
    assert ident.to_dict()["weakest_direction"] == text
