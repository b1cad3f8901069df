"""Fixture designs: Table 2 generator, clustering, reachability, CSV spec, figure, Monte Carlo."""

from __future__ import annotations

import dataclasses
import json
import math
import os

import numpy as np
import pytest

from kincal.errors import InputError
from kincal.fixture import (
    ARIA_TABLE2_RPY_DEG,
    ARIA_TABLE2_XYZ_M,
    FixtureDesign,
    aria_table2,
    aria_table2_circle,
    check_reachability,
    circle_design,
    cluster_design,
    cube_index,
    design_csv_text,
    evaluate_design,
    reach,
    read_design_csv,
    working_region,
    write_design_csv,
)
from kincal.kinematics import forward_kinematics
from kincal.robots import aria
from kincal.spatial import transform_from_xyz_rpy

REGION = np.array([[0.066, 0.116, 0.185], [0.566, 0.592, 0.335]])


# -- Table 2 ----------------------------------------------------------------------------
def test_circle_generator_reproduces_table2_to_the_mm() -> None:
    """Paper Table 2 (sec. 4.3): 10 slots on a 0.25 m circle, roll -150/-160 deg, equal to the
    printed positions rounded to mm and to the printed angles."""
    d = aria_table2_circle()
    assert d.m == 10
    xyz_mm = np.round(d.xyz_m * 1e3)
    assert np.array_equal(xyz_mm, np.round(ARIA_TABLE2_XYZ_M * 1e3))
    assert np.allclose(np.rad2deg(d.rpy_zyx), ARIA_TABLE2_RPY_DEG, atol=1e-9)
    assert np.abs(d.xyz_m - ARIA_TABLE2_XYZ_M).max() < 5e-4


def test_table2_centre_316_mm_is_the_rounded_centre() -> None:
    """With the centre x at exactly 316 mm slots 4, 5, 7, 8 round 1 mm off the printed table;
    the printed values need a centre x in [315.50, 315.75) mm (docs/design.md)."""
    d = circle_design([0.316, 0.354, 0.235], 0.25, 10, np.deg2rad([-150, 0, 0]),
                      np.deg2rad([-160, 0, 0]))  # fmt: skip
    diff = np.round(d.xyz_m * 1e3) - np.round(ARIA_TABLE2_XYZ_M * 1e3)
    assert np.array_equal(np.nonzero(np.any(diff != 0, axis=1))[0], [3, 4, 6, 7])
    assert np.all(np.abs(diff) <= 1)
    for cx in (0.31550, 0.3156, 0.31574):
        c = circle_design([cx, 0.354, 0.235], 0.25, 10, np.zeros(3))
        assert np.array_equal(np.round(c.xyz_m * 1e3), np.round(ARIA_TABLE2_XYZ_M * 1e3))


def test_design_validation_and_region() -> None:
    """Shapes and finiteness are checked by name; the default region is the slots' box +- 5 cm."""
    d = aria_table2()
    reg = working_region(d)
    assert np.allclose(reg, [[0.016, 0.066, 0.185], [0.616, 0.642, 0.285]])
    with pytest.raises(ValueError, match="poses"):
        FixtureDesign(poses=np.zeros((3, 4)), seed=np.zeros(6))
    with pytest.raises(ValueError, match="q_design"):
        FixtureDesign(poses=d.poses, seed=d.seed, q_design=np.zeros((3, 6)))
    with pytest.raises(ValueError, match="region"):
        FixtureDesign(poses=d.poses, seed=d.seed, region=[[0, 0, 0], [0, 1, 1]])
    with pytest.raises(ValueError, match="radius"):
        circle_design([0, 0, 0], -1.0, 4, np.zeros(3))
    with pytest.raises(ValueError, match="count"):
        circle_design([0, 0, 0], 1.0, 0, np.zeros(3))
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.name = "x"  # type: ignore[misc]


# -- reachability -----------------------------------------------------------------------
def test_table2_reachable_on_nominal_and_virtual_arias() -> None:
    """Every Table 2 slot is reached on nominal ARIA and 20 virtual ARIAs (5 mm / 5 deg), one
    branch, inside the joint limits."""
    rep = check_reachability(aria_table2(), aria(), robots=20, rng=1)
    assert rep.ok, rep.message()
    assert rep.unreachable.size == 0
    assert np.all(rep.limit_margin > 0)


def test_unreachable_slots_are_reported_by_index() -> None:
    """A slot 3 m away is reported as slot 3 (1-based) in the message and index 2."""
    d = aria_table2()
    poses = d.poses.copy()
    poses[2] = transform_from_xyz_rpy([3.0, 0.0, 0.2], [0.0, 0.0, 0.0])
    bad = FixtureDesign(poses=poses, seed=d.seed)
    rep = check_reachability(bad, aria(), robots=3, rng=2)
    assert not rep.ok
    assert rep.unreachable.tolist() == [2]
    assert "slot 3: not reachable on the nominal robot" in rep.message()


# -- clustering -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def clustered() -> FixtureDesign:
    return cluster_design(aria(), REGION, 0.1, 10, rng=0)


def test_clustering_puts_m_slots_in_m_distinct_cubes_all_reachable(
    clustered: FixtureDesign,
) -> None:
    """Sec. 4.2: 10 positions in 10 different cubes of side L inside the region, near-equal
    per-pose O2, and every slot reachable on the nominal and on 20 fresh virtual robots."""
    d = clustered
    cubes = cube_index(d.xyz_m, REGION, 0.1)
    assert np.all(cubes >= 0)
    assert np.unique(cubes).size == 10
    assert np.all((d.xyz_m >= REGION[0]) & (d.xyz_m <= REGION[1]))
    lo, hi = d.info["band"]
    vals = np.array(d.info["pose_values"])
    assert np.all((vals >= lo) & (vals <= hi)) and hi / lo < 1.25
    assert d.q_design is not None
    assert np.allclose(forward_kinematics(aria(), d.q_design), d.poses)
    rep = check_reachability(d, aria(), robots=20, rng=123)
    assert rep.unreachable.size == 0, rep.message()
    assert d.info["stacked_value"] > 0.15


def test_clustering_input_validation() -> None:
    """Too few cubes, a bad region or cube side are rejected by name."""
    with pytest.raises(ValueError, match="fewer than count"):
        cluster_design(aria(), REGION, 0.5, 10)
    with pytest.raises(ValueError, match="region"):
        cluster_design(aria(), REGION[::-1], 0.1, 10)
    with pytest.raises(ValueError, match="cube"):
        cube_index(np.zeros((1, 3)), REGION, 0.0)


# -- specification CSV and figure --------------------------------------------------------
def test_spec_csv_round_trip(tmp_path, clustered: FixtureDesign) -> None:  # type: ignore[no-untyped-def]
    """The CSV (mm, deg, like Table 2) reads back to the same poses and configurations."""
    text = design_csv_text(aria_table2())
    assert text.splitlines()[0] == "slot,x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg"
    assert text.splitlines()[1] == "1,566,354,235,-150,0,0"
    for d in (aria_table2(), clustered):
        path = tmp_path / f"{d.name}.csv"
        write_design_csv(path, d)
        back = read_design_csv(path, n_joints=6)
        assert np.abs(back.poses - d.poses).max() < 1e-9
        if d.q_design is not None:
            assert back.q_design is not None
            assert np.abs(back.q_design - d.q_design).max() < 1e-9
    assert sorted(os.listdir(tmp_path)) == sorted(
        f"{d.name}.csv" for d in (aria_table2(), clustered)
    )


def test_spec_csv_errors_name_line_and_column(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Bad cells are reported with file, line and column; a bad header names the column."""
    p = tmp_path / "bad.csv"
    p.write_text(
        "slot,x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg\n1,1,2,3,0,0,0\n2,abc,2,3,0,0,inf\n"
    )
    with pytest.raises(InputError) as exc:
        read_design_csv(p)
    assert "line 3, column 'x_mm': not a number" in str(exc.value)
    assert "line 3, column 'yaw_deg': not finite" in str(exc.value)
    p.write_text("slot,x_m,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg\n1,1,2,3,0,0,0\n")
    with pytest.raises(InputError, match="missing column 'x_mm'"):
        read_design_csv(p)
    # a European spreadsheet's export: the one problem named is the separator
    p.write_text("slot;x_mm;y_mm;z_mm;roll_deg;pitch_deg;yaw_deg\n1;1,5;2;3;0;0;0\n")
    with pytest.raises(InputError) as exc:
        read_design_csv(p)
    assert exc.value.problems == [
        "line 1: the header is one column, 'slot;x_mm;y_mm;z_mm;roll_deg;pitch_de...': the "
        "file is separated by ';'; kincal reads comma-separated values, with decimal points"
    ]


def test_figure_is_written_atomically(tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """A top-view PNG is written (no temporary file left) with one patch per slot + region."""
    monkeypatch.setenv("MPLBACKEND", "Agg")
    from kincal.fixture.figure import design_figure

    path = tmp_path / "table2.png"
    fig = design_figure(aria_table2(), path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert os.listdir(tmp_path) == ["table2.png"]
    assert len(fig.axes[0].patches) == 1 + 10


# -- Monte Carlo ------------------------------------------------------------------------
def test_monte_carlo_noise_free_recovers_the_geometry_at_the_fixture() -> None:
    """Table 2, K = 200 noise-free purely geometric virtual ARIAs: the calibrated error at the
    fixture poses is below 1e-6 mm for OLS and OPT2 (NOM is tens of mm)."""
    ev = evaluate_design(aria_table2(), aria(), robots=200, seed=7, methods=("ols", "opt2"),
                         noise_pos=0.0, noise_rot=0.0, noise_joint=0.0, region_poses=50,
                         workspace_poses=50)  # fmt: skip
    assert ev.reached.all()
    for meth in ("ols", "opt2"):
        pos, rot = ev.errors(meth, "fixture")
        assert np.nanmax(pos) < 1e-9, meth  # 1e-6 mm
        assert np.nanmax(rot) < 1e-9
        assert ev.success[:, ev.methods.index(meth)].all()
    assert ev.summary["nom"]["fixture"]["position_median"] > 0.01


def test_monte_carlo_with_default_noise_meets_the_requirement_in_the_region() -> None:
    """Table 2, K = 200 ARIAs, the default noise (kincal.units: 0.1 mm / 0.05 deg, encoder
    1e-5 rad, as ``kincal design evaluate``): the median
    error on held-out poses of the working region is below 1 mm and 0.66 deg (sec. 2.4) for
    each method; the whole workspace is worse (ratio printed)."""
    ev = evaluate_design(aria_table2(), aria(), robots=200, seed=8, methods=("ols", "opt1", "opt2"))
    for meth in ("ols", "opt1", "opt2"):
        st = ev.summary[meth]["region"]
        ws = ev.summary[meth]["workspace"]
        print(f"{meth}: region median {st['position_median'] * 1e3:.3f} mm "
              f"{math.degrees(st['rotation_median']):.4f} deg, P95 {st['position_p95'] * 1e3:.3f} mm; "
              f"workspace median {ws['position_median'] * 1e3:.3f} mm "
              f"({ws['position_median'] / st['position_median']:.1f}x), P95 "
              f"{ws['position_p95'] * 1e3:.3f} mm")  # fmt: skip
        assert st["position_median"] < 1e-3
        assert st["rotation_median"] < np.deg2rad(0.66)
        assert ws["position_median"] > st["position_median"]
    json.dumps(ev.to_dict())  # JSON-ready


def test_monte_carlo_identical_whatever_the_workers() -> None:
    """Robot k draws from SeedSequence(seed).spawn: 1 worker, 2 joblib workers and chunk sizes
    give bit-identical errors."""
    kw = dict(robots=6, seed=3, methods=("ols",), region_poses=20, workspace_poses=20)
    a = evaluate_design(aria_table2(), aria(), **kw)  # type: ignore[arg-type]
    b = evaluate_design(aria_table2(), aria(), jobs=2, chunk=2, **kw)  # type: ignore[arg-type]
    c = evaluate_design(aria_table2(), aria(), jobs=2, chunk=5, **kw)  # type: ignore[arg-type]
    assert np.array_equal(a.position_error, b.position_error, equal_nan=True)
    assert np.array_equal(a.rotation_error, c.rotation_error, equal_nan=True)


def test_monte_carlo_warm_start_reaches_the_same_minimum() -> None:
    """OPT1 and OPT2 started from the OLS solution (the default) land on the minimum the
    nominal start reaches: NOM and OLS are bit-identical, every status is the same, and the
    OPT1 / OPT2 errors differ by less than 1e-8 m / 1e-8 rad (the cold runs stop within
    their step tolerance of it, about 1e-9 in the parameters); the warm OPT1 / OPT2 models
    equal OLS's (they start at its converged solution)."""
    kw = dict(robots=12, seed=11, region_poses=30, workspace_poses=30)
    warm = evaluate_design(aria_table2(), aria(), **kw)  # type: ignore[arg-type]
    cold = evaluate_design(aria_table2(), aria(), warm_start=False, **kw)  # type: ignore[arg-type]
    assert warm.status == cold.status
    assert np.array_equal(warm.success, cold.success)
    for j in range(2):  # nom, ols
        assert np.array_equal(warm.position_error[:, j], cold.position_error[:, j], equal_nan=True)
    for a, b in ((warm.position_error, cold.position_error),
                 (warm.rotation_error, cold.rotation_error)):  # fmt: skip
        assert np.nanmax(np.abs(a - b)) < 1e-8
        assert np.nanmax(np.abs(a[:, 2:] - a[:, 1:2])) < 1e-12  # warm OPT1, OPT2 = OLS
    assert np.abs(warm.parameter_error - cold.parameter_error).max() < 1e-8
    assert set(warm.config["stage_cpu_s"]) >= {"identify OLS", "identify OPT1", "validation"}


def test_monte_carlo_on_a_local_dask_cluster() -> None:
    """Through joblib's Dask backend on a small in-process LocalCluster: same numbers."""
    distributed = pytest.importorskip("distributed")
    kw = dict(robots=4, seed=5, methods=("ols",), region_poses=10, workspace_poses=10)
    ref = evaluate_design(aria_table2(), aria(), **kw)  # type: ignore[arg-type]
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:  # fmt: skip
        ev = evaluate_design(aria_table2(), aria(), dask_scheduler=cluster.scheduler_address,
                             chunk=1, **kw)  # type: ignore[arg-type]  # fmt: skip
    assert np.array_equal(ref.position_error, ev.position_error, equal_nan=True)


def _sagging(robot, q):  # type: ignore[no-untyped-def]
    """A toy non-geometric error: joint 2 sags by 0.5 mrad cos(q2) (gravity-like)."""
    q_link = np.array(q, dtype=np.float64)
    q_link[:, 1] -= 5e-4 * np.cos(q_link[:, 1])
    return forward_kinematics(robot, q_link)


def test_monte_carlo_nongeometric_hook() -> None:
    """With a non-geometric model the slots are still reached exactly (the fixture imposes the
    pose) and calibration cannot be exact: a residual error remains at the fixture."""
    ev = evaluate_design(aria_table2(), aria(), robots=5, seed=2, methods=("ols",),
                         noise_pos=0.0, noise_rot=0.0, noise_joint=0.0, true_pose=_sagging,
                         region_poses=20, workspace_poses=20)  # fmt: skip
    assert ev.reached.all()
    assert ev.config["nongeometric"]
    pos, _ = ev.errors("ols", "fixture")
    assert 1e-9 < np.nanmedian(pos) < 1e-3


def test_monte_carlo_input_validation() -> None:
    """Bad counts, methods, noise and unreachable designs are rejected by name."""
    with pytest.raises(ValueError, match="robots"):
        evaluate_design(aria_table2(), aria(), robots=0)
    with pytest.raises(ValueError, match="methods"):
        evaluate_design(aria_table2(), aria(), robots=1, methods=("lsq",))
    with pytest.raises(ValueError, match="noise_pos"):
        evaluate_design(aria_table2(), aria(), robots=1, noise_pos=-1.0)
    d = aria_table2()
    poses = d.poses.copy()
    poses[4] = transform_from_xyz_rpy([3.0, 0.0, 0.2], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"slot\(s\) 5 not reachable"):
        evaluate_design(FixtureDesign(poses=poses, seed=d.seed), aria(), robots=1)


def test_reach_uses_design_configurations() -> None:
    """A design with per-slot configurations is solved slot by slot from them."""
    d = aria_table2()
    q = reach(aria(), d).q
    d2 = d.with_configurations(q)
    assert np.abs(reach(aria(), d2).q - q).max() < 1e-9
