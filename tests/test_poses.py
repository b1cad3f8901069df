"""Optimal pose selection (paper eq. 18): bounded optimiser and exchange algorithm."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from kincal.jacobian import identification_jacobian
from kincal.observability import INDICES, observability
from kincal.poses import (
    _Objective,
    exchange_poses,
    optimize_poses,
    random_configurations,
    select_poses,
)
from kincal.robots import aria


@pytest.fixture(scope="module")
def selections():  # type: ignore[no-untyped-def]
    robot = aria()
    exchange_poses(robot, 10, rng=0, starts=1, refine_sweeps=1)  # warm-up (numba, BLAS)
    opt = optimize_poses(robot, 10, index="O2", starts=8, rng=11)
    exc = exchange_poses(robot, 10, index="O2", rng=11)
    return robot, opt, exc


def test_gradient_matches_finite_differences() -> None:
    """The semi-analytic gradient of -log O (SVD perturbation) equals central differences."""
    robot = aria()
    rng = np.random.default_rng(5)
    for name in INDICES:
        obj = _Objective(robot, 5, name, "identified", np.ones(24), 1e-6)
        x = random_configurations(robot, 5, rng).ravel()
        _, g = obj(x)
        num = np.zeros_like(x)
        for i in range(x.size):
            e = np.zeros_like(x)
            e[i] = 1e-6
            num[i] = (obj(x + e)[0] - obj(x - e)[0]) / 2e-6
        assert np.max(np.abs(num - g)) < 1e-5 * np.max(np.abs(g)), name


def test_optimiser_beats_1000_random_pose_sets(selections) -> None:  # type: ignore[no-untyped-def]
    """Eq. 18: the optimised 10 poses have a higher O2 than each of 1,000 random 10-pose sets."""
    robot, opt, _ = selections
    rng = np.random.default_rng(6)
    q = random_configurations(robot, 10_000, rng)
    J = identification_jacobian(robot, q).reshape(1000, 60, 24)
    s = np.linalg.svd(J, compute_uv=False)
    random_o2 = s[:, -1] / s[:, 0]
    print(f"optimiser O2 {opt.value:.4f}; random sets: median {np.median(random_o2):.4f}, "
          f"max {random_o2.max():.4f}")  # fmt: skip
    assert opt.value > random_o2.max()
    assert opt.value == pytest.approx(observability(robot, opt.q, "O2"), rel=1e-12)
    assert np.all(robot.within_limits(opt.q))
    assert np.all(np.diff(opt.history) >= 0) and opt.history[-1] == pytest.approx(opt.value)


def test_exchange_reaches_95_percent_in_a_fraction_of_the_time(selections) -> None:  # type: ignore[no-untyped-def]
    """The exchange algorithm gets >= 95 % of the optimiser's O2, faster (both printed)."""
    robot, opt, exc = selections
    ratio = exc.value / opt.value
    print(f"optimiser O2 {opt.value:.4f} in {opt.elapsed_s:.2f} s; exchange O2 {exc.value:.4f} "
          f"({100 * ratio:.1f} %) in {exc.elapsed_s:.2f} s")  # fmt: skip
    assert ratio >= 0.95
    assert exc.elapsed_s < opt.elapsed_s
    assert exc.value == pytest.approx(observability(robot, exc.q, "O2"), rel=1e-12)
    assert np.all(robot.within_limits(exc.q))
    assert np.all(np.diff(exc.history) >= 0)


def test_results_are_frozen_and_reproducible() -> None:
    """Same rng seed, same selection; the result record cannot be changed."""
    robot = aria()
    a = exchange_poses(robot, 6, n_candidates=300, rng=3, refine_sweeps=2)
    b = exchange_poses(robot, 6, n_candidates=300, rng=3, refine_sweeps=2)
    assert np.array_equal(a.q, b.q) and a.value == b.value
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.value = 0.0  # type: ignore[misc]
    c = select_poses(robot, 6, method="optimize", starts=1, max_iter=20, rng=3)
    assert c.method == "optimize" and c.m == 6


def test_exchange_respects_groups() -> None:
    """With group labels at most one selected pose per group (used by workspace clustering)."""
    robot = aria()
    rng = np.random.default_rng(7)
    pool = random_configurations(robot, 400, rng)
    groups = rng.integers(0, 12, size=400)
    sel = exchange_poses(robot, 10, candidates=pool, groups=groups, rng=1)
    assert sel.candidates is not None
    assert np.unique(groups[sel.candidates]).size == 10
    with pytest.raises(ValueError, match="groups"):
        exchange_poses(robot, 10, candidates=pool, groups=np.zeros(400, dtype=int))


def test_input_validation() -> None:
    """Too few poses for the parameters, bad index or method are rejected by name."""
    robot = aria()
    with pytest.raises(ValueError, match="m: 3 poses give 18 equations for 24"):
        optimize_poses(robot, 3)
    with pytest.raises(ValueError, match="index"):
        exchange_poses(robot, 10, index="O7")
    with pytest.raises(ValueError, match="method"):
        select_poses(robot, 10, method="anneal")
    with pytest.raises(ValueError, match="q0"):
        optimize_poses(robot, 5, q0=np.zeros((4, 6)), starts=0)
