"""``kincal.fixture.tolerance``: calibrated accuracy against the slots' manufacturing tolerance."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from kincal.errors import InputError
from kincal.fixture import aria_table2, evaluate_design
from kincal.fixture.tolerance import (
    ToleranceLevel,
    largest_tolerance,
    required_tolerance,
    slot_poses_with_errors,
    tolerance_figure,
    tolerance_levels,
    tolerance_study,
)
from kincal.robots import aria
from kincal.spatial import pose_error, transform_from_xyz_rpy
from kincal.units import DEG, MM


def test_zero_tolerance_is_design_evaluate_noise_free() -> None:
    """A perfect fixture: the full calibration (exact) and its linearisation reach the accuracy
    of ``design evaluate`` without noise on the same virtual robots and region poses (~0)."""
    robot, design = aria(), aria_table2()
    ev = evaluate_design(design, robot, robots=3, seed=5, methods=("ols",), noise_pos=0.0,
                         noise_rot=0.0, noise_joint=0.0, region_poses=30, workspace_poses=5)  # fmt: skip
    pos_ev, rot_ev = ev.errors("ols", "region")
    st = tolerance_study(design, robot, levels=[ToleranceLevel(0.0, 0.0)], robots=3, seed=5,
                         method="exact", check_robots=3, region_poses=30)  # fmt: skip
    assert st.position_max.shape == (1, 3)
    np.testing.assert_allclose(st.position_max[0], pos_ev.max(axis=1), rtol=0, atol=1e-9)
    np.testing.assert_allclose(st.rotation_max[0], rot_ev.max(axis=1), rtol=0, atol=1e-9)
    assert np.all(st.position_max < 1e-8) and np.all(st.rotation_max < 1e-8)
    linear = np.array(st.check["linear_position_max_m"])
    assert linear.shape == (3, 1) and np.all(linear < 1e-12)
    assert st.summary[0]["fraction_meeting"] == 1.0 and st.limit.status == "all_meet"


def test_accuracy_worsens_monotonically_with_the_tolerance() -> None:
    """Full calibrations on 6 seeded robots: the median largest error grows with the tolerance
    (position and rotation), and so does the 95th percentile."""
    levels = tolerance_levels([0.0, 0.05 * MM, 0.1 * MM, 0.3 * MM], [0.0, 0.02 * DEG, 0.05 * DEG,
                              0.1 * DEG])  # fmt: skip
    st = tolerance_study(aria_table2(), aria(), levels=levels, robots=6, seed=3, method="exact",
                         check_robots=0, region_poses=40)  # fmt: skip
    for key in ("position_median", "rotation_median", "position_p95", "rotation_p95"):
        v = [s[key] for s in st.summary]
        assert all(b > a for a, b in itertools.pairwise(v)), (key, v)
    assert st.summary[0]["position_median"] < 1e-8
    assert all(s["failed"] == 0 for s in st.summary)


def test_linearisation_converges_to_the_full_calibration() -> None:
    """The linear method against full calibrations (IK on the real slots, ``identify``) on the
    same draws: the relative difference shrinks with the tolerance (first order: ~ tol) and is
    a few per cent at 0.5 mm / 0.2 deg."""
    robot, design = aria(), aria_table2()
    small = tolerance_study(design, robot, levels=[ToleranceLevel(0.005 * MM, 0.002 * DEG)],
                            robots=3, seed=11, check_robots=3, region_poses=40)  # fmt: skip
    large = tolerance_study(design, robot, levels=[ToleranceLevel(0.5 * MM, 0.2 * DEG)],
                            robots=3, seed=11, check_robots=3, region_poses=40)  # fmt: skip
    for key in ("position_rel_diff", "rotation_rel_diff"):
        assert small.check[key] < 2e-3, small.check
        assert large.check[key] < 0.1, large.check
        assert small.check[key] < large.check[key] / 10
    # the error is of the size the tolerance implies (not ~0: the slot errors do reach it)
    assert np.all(small.position_max > 1e-6) and np.all(large.position_max > 1e-4)


def test_normal_errors_are_smaller_than_uniform_within_the_same_tolerance() -> None:
    """Normal slot errors (sigma tol/3, truncated) give a smaller median than uniform ones
    (variance tol^2/9 against tol^2/3); a plate scale alone also degrades the calibration."""
    kw = dict(robots=8, seed=2, check_robots=0, region_poses=40)
    lv = [ToleranceLevel(0.2 * MM, 0.1 * DEG)]
    uni = tolerance_study(aria_table2(), aria(), levels=lv, distribution="uniform", **kw)
    nor = tolerance_study(aria_table2(), aria(), levels=lv, distribution="normal", **kw)
    assert nor.summary[0]["position_median"] < 0.8 * uni.summary[0]["position_median"]
    scale = tolerance_study(aria_table2(), aria(), levels=[ToleranceLevel(0, 0, 1e-3)], **kw)
    assert scale.summary[0]["position_median"] > 1e-5


def test_largest_tolerance_on_synthetic_ratios() -> None:
    """Interpolation in the P95 ratio between the last level meeting and the first failing;
    every level meeting; none meeting; a ratio of exactly 1 meets; inf (failures) fails."""
    levels = tolerance_levels([0.0, 0.1 * MM, 0.2 * MM, 0.4 * MM],
                              [0.0, 0.05 * DEG, 0.1 * DEG, 0.2 * DEG])  # fmt: skip
    lim = largest_tolerance(levels, [0.0, 0.5, 1.5, 3.0])
    assert lim.status == "interpolated" and lim.between == (1, 2)
    assert lim.position == pytest.approx(0.15 * MM) and lim.rotation == pytest.approx(0.075 * DEG)
    assert lim.drawing_values() == (0.15, 0.075)
    assert lim.sentence("the Table 2 fixture") == (
        "the Table 2 fixture must be made to +-0.15 mm / +-0.075 deg per slot"
    )
    lim = largest_tolerance(levels, [0.0, 0.2, 1.0, 1.2])
    assert lim.status == "interpolated" and lim.between == (2, 3)
    assert lim.position == pytest.approx(0.2 * MM)
    lim = largest_tolerance(levels, [0.0, 0.2, 0.4, 0.9])
    assert lim.status == "all_meet" and lim.position == pytest.approx(0.4 * MM)
    assert "or looser" in lim.sentence()
    lim = largest_tolerance(levels, [1.2, 2.0, 3.0, 4.0])
    assert lim.status == "none_meet" and not lim.found and lim.position is None
    assert "cannot meet" in lim.sentence()
    lim = largest_tolerance(levels, [0.0, 0.6, math.inf, math.inf])
    assert lim.status == "interpolated" and lim.position == pytest.approx(0.1 * MM)
    with pytest.raises(InputError, match="ratio_p95"):
        largest_tolerance(levels, [0.0, 0.5])


def test_drawing_values_round_down() -> None:
    """The sentence never states a looser tolerance than computed (2 significant digits, down)."""
    lim = largest_tolerance(tolerance_levels([0.1 * MM, 0.2 * MM], [0.05 * DEG, 0.1 * DEG]),
                            [0.5, 1.5])  # fmt: skip
    assert lim.position == pytest.approx(0.15 * MM)
    lim2 = largest_tolerance(tolerance_levels([0.1 * MM, 0.2 * MM], [0.05 * DEG, 0.1 * DEG]),
                             [0.5, 1.24])  # fmt: skip
    assert lim2.position is not None and lim2.position / MM == pytest.approx(0.1 + 0.1 * 0.5 / 0.74)
    pos, rot = lim2.drawing_values()
    assert pos == 0.16 and pos <= lim2.position / MM  # 0.1676 -> 0.16
    assert rot <= math.degrees(lim2.rotation or 0.0)


def test_tolerance_levels_checks_name_the_argument() -> None:
    """One value is repeated for every level; negative, mismatched or decreasing lists are refused
    naming the list."""
    lv = tolerance_levels([0.0, 1e-4], 1e-3)
    assert [x.rotation for x in lv] == [1e-3, 1e-3] and lv[1].position == 1e-4
    with pytest.raises(InputError, match="position"):
        tolerance_levels([-1e-4], [0.0])
    with pytest.raises(InputError, match="rotation"):
        tolerance_levels([0.0, 1e-4, 2e-4], [0.0, 1e-3])
    with pytest.raises(InputError, match="plate_scale"):
        tolerance_levels([0.0, 1e-4], [0.0, 1e-3], [2e-6, 1e-6])
    with pytest.raises(InputError, match="rotation"):
        ToleranceLevel(1e-4, -1.0)


def test_slot_poses_with_errors() -> None:
    """Real slots: position error and spatial rotation vector recovered by ``pose_error``; a
    plate scale stretches distances from the datum by 1 + s; batches of levels at once."""
    rng = np.random.default_rng(4)
    T = transform_from_xyz_rpy(rng.uniform(-0.5, 0.5, (5, 3)), rng.uniform(-3, 3, (5, 3)))
    dp = rng.uniform(-1e-4, 1e-4, (5, 3))
    dphi = rng.uniform(-1e-3, 1e-3, (5, 3))
    real = slot_poses_with_errors(T, dp, dphi)
    e = pose_error(real, T)
    np.testing.assert_allclose(e[:, :3], dp, atol=1e-15)
    np.testing.assert_allclose(e[:, 3:], dphi, atol=1e-13)
    datum = np.array([0.1, -0.2, 0.3])
    scaled = slot_poses_with_errors(T, np.zeros((5, 3)), np.zeros((5, 3)), 1e-3, datum)
    np.testing.assert_allclose(scaled[:, :3, 3] - datum, 1.001 * (T[:, :3, 3] - datum), atol=1e-15)
    np.testing.assert_array_equal(scaled[:, :3, :3], T[:, :3, :3])
    both = slot_poses_with_errors(T, np.stack([dp, 2 * dp]), np.stack([dphi, 2 * dphi]),
                                  np.array([0.0, 1e-3]), datum)  # fmt: skip
    assert both.shape == (2, 5, 4, 4)
    np.testing.assert_allclose(both[0], slot_poses_with_errors(T, dp, dphi, 0.0, datum), atol=0)


def test_study_arguments_are_checked() -> None:
    """Bad arguments raise InputError naming them, before any Monte Carlo."""
    robot, design = aria(), aria_table2()
    for kw, key in ((dict(robots=0), "robots"), (dict(method="ols"), "method"),
                    (dict(distribution="beta"), "distribution"), (dict(jobs=0), "jobs"),
                    (dict(requirement_pos=0.0), "requirement_pos"), (dict(levels=[]), "levels"),
                    (dict(levels=[ToleranceLevel(2e-4, 0), ToleranceLevel(1e-4, 0)]), "levels")):  # fmt: skip
        with pytest.raises(InputError) as exc:
            tolerance_study(design, robot, **kw)  # type: ignore[arg-type]
        assert exc.value.key == key


def test_required_tolerance_for_the_study_and_its_figure() -> None:
    """``required_tolerance`` gives the limit and the study behind it; the sentence the study
    report prints; the figure's numbers are the summary's."""
    lim, st = required_tolerance(aria_table2(), aria(), robots=6, seed=1, check_robots=0,
                                 region_poses=30)  # fmt: skip
    assert lim is st.limit and lim.found
    text = lim.sentence("the Table 2 fixture")
    assert text.startswith("the Table 2 fixture must be made to +-") and "deg per slot" in text
    assert st.levels[0].position <= (lim.position or 0.0) <= st.levels[-1].position
    fig = tolerance_figure(st)
    ax = fig.axes[0]
    med = ax.lines[0].get_ydata()
    np.testing.assert_allclose(med, [s["position_median"] / MM for s in st.summary])
    assert all(
        t.get_fontsize() >= 9 for t in fig.findobj(match=lambda o: hasattr(o, "get_fontsize"))
    )
    text_csv = st.csv_text(["robot: ARIA"])
    rows = [ln for ln in text_csv.splitlines() if not ln.startswith("#")]
    assert len(rows) == 1 + len(st.levels) and text_csv.startswith("# robot: ARIA")


def test_encoder_noise_enters_both_methods_alike() -> None:
    """A perfect fixture with encoder noise (1e-4 rad): the calibration is no longer exact, and
    the linearised and full calibrations agree on the same noise draws."""
    st = tolerance_study(aria_table2(), aria(), levels=[ToleranceLevel(0.0, 0.0)], robots=3,
                         seed=8, joint_noise=1e-4, check_robots=3, region_poses=40)  # fmt: skip
    assert np.all(st.position_max > 1e-5)
    assert st.check["position_rel_diff"] < 0.02 and st.check["rotation_rel_diff"] < 0.02


def test_sentence_of_a_plate_scale_sweep() -> None:
    """Levels that vary only the plate scale are reported as a plate-scale tolerance."""
    levels = tolerance_levels(0.0, 0.0, [0.0, 1e-4, 1e-3])
    lim = largest_tolerance(levels, [0.0, 0.4, 1.3])
    assert lim.plate_scale == pytest.approx(1e-4 + 0.9e-3 * 0.6 / 0.9)
    assert lim.sentence("the plate") == (
        "the plate must be made to a plate scale within +-700 ppm (exact slots otherwise)"
    )
    lim = largest_tolerance(tolerance_levels([0.0, 2e-4], [0.0, 1e-3], [0.0, 1e-4]), [0.0, 0.5])
    assert (
        lim.sentence("F") == "F must be made to +-0.2 mm / +-0.057 deg per slot (plate scale "
        "+-100 ppm) or looser (every level studied meets the requirement)"
    )
