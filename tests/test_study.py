"""The simulation study of paper sec. 4 and the simulated experiment of sec. 5 (kincal.study)."""

import copy
import dataclasses
import json

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from kincal.cli.study import requirement, study
from kincal.dataset import read_csv, write_csv
from kincal.fixture import ARIA_TABLE2_XYZ_M, cube_index
from kincal.kinematics import forward_kinematics
from kincal.robots import aria
from kincal.study import (
    ACQUISITIONS,
    LIMIT_MARGIN,
    ExperimentConfig,
    Requirement,
    StudyConfig,
    WorkingRegion,
    _past_pose_starts,
    _standard_design,
    canonical_dataset,
    make_designs,
    run_study,
)

#: a small, fast study: few validation poses, one optimiser start
SMALL = dict(n_region=40, n_workspace=40, mc_region=20, mc_workspace=20, pose_starts=1, jobs=1)


@pytest.fixture(scope="module")
def geometric():
    return run_study(
        StudyConfig(
            nongeometric=False, robots=0, experiment=ExperimentConfig(enabled=False), **SMALL
        )
    )


@pytest.fixture(scope="module")
def small():
    return run_study(
        StudyConfig(seed=7, robots=2, experiment=ExperimentConfig(n_validation=10), **SMALL)
    )


def test_requirement_eq3_gives_the_papers_066_deg() -> None:
    """Paper eq. 3 (sec. 2.4): r_t = 5 mm, l_max = 0.2 m, d = (1, 1, 1) mm -> 0.66 deg."""
    req = Requirement()
    assert req.position_limit == pytest.approx(1e-3)
    assert np.rad2deg(req.orientation_limit) == pytest.approx(0.66, abs=0.005)
    assert req.met(0.9e-3, np.deg2rad(0.6)) and not req.met(1.1e-3, 0.0)


def test_pure_geometric_case_every_method_recovers_the_true_robot(geometric) -> None:
    """Without non-geometric errors every acquisition and every identification method gives a
    calibrated error below 1e-6 mm / 1e-6 deg at every validation pose (region and workspace),
    and the identified parameters equal the true ones (paper sec. 4.4, item 2)."""
    so = geometric.scenarios["geometric"]
    assert set(geometric.scenarios) == {"geometric"}
    mask = geometric.nominal.identify_mask
    for acq in ACQUISITIONS:
        for m in ("ols", "opt1", "opt2"):
            cal = so.acquisitions[acq].calibrations[m]
            assert cal.success, (acq, m, cal.message)
            for vs in ("region", "workspace"):
                e = cal.errors[vs]
                assert np.max(np.linalg.norm(e[:, :3], axis=1)) * 1e3 < 1e-6
                assert np.rad2deg(np.max(np.linalg.norm(e[:, 3:], axis=1))) < 1e-6
            np.testing.assert_allclose(cal.x, geometric.true.parameters[mask], atol=1e-9)
        nom = so.acquisitions[acq].calibrations["nom"].errors["region"]
        assert np.max(np.linalg.norm(nom[:, :3], axis=1)) > 10e-3  # 5 mm / 5 deg errors show


def test_designs_follow_sec_41_2(geometric) -> None:
    """Standard: m = 10 configurations inside the joint limits (1 mrad margin); clustering:
    10 slots in 10 different cubes of the working region; arbitrary choice: Table 2."""
    d = geometric.designs
    lo, hi = aria().limits[:, 0], aria().limits[:, 1]
    assert d.standard_q.shape == (10, 6)
    assert np.all(d.standard_q >= lo + LIMIT_MARGIN - 1e-12)
    assert np.all(d.standard_q <= hi - LIMIT_MARGIN + 1e-12)
    assert d.standard_index > 0
    region = geometric.config.region
    cubes = cube_index(d.clustering.xyz_m, region.box, geometric.config.cluster_size)
    assert np.all(cubes >= 0) and len(set(cubes.tolist())) == 10
    np.testing.assert_allclose(d.arbitrary.xyz_m, ARIA_TABLE2_XYZ_M)


def test_designs_made_at_the_same_time_are_those_made_in_turn(geometric) -> None:
    """run_study makes the two designs in separate tasks, the clustering drawing from a copy of
    the designs' generator advanced past eq. 18's random starts; made in turn from one
    generator (make_designs, the order of the study before) they are the same bit for bit,
    and the copy's state is the one the eq. 18 design leaves (this fails if
    kincal.poses.optimize_poses draws anything else from its generator)."""
    cfg = geometric.config
    ss = np.random.SeedSequence(cfg.seed).spawn(7)[0]
    rng = np.random.default_rng(ss)
    skipped = _past_pose_starts(aria(), cfg, copy.deepcopy(rng))
    _standard_design(aria(), cfg, rng)
    assert rng.bit_generator.state == skipped.bit_generator.state
    turn = make_designs(aria(), cfg, np.random.default_rng(ss))
    d = geometric.designs
    np.testing.assert_array_equal(turn.standard_q, d.standard_q)
    np.testing.assert_array_equal(turn.clustering.poses, d.clustering.poses)
    assert turn.standard_index == d.standard_index and turn.info == d.info


def test_validation_poses_in_the_region_and_over_the_workspace(geometric) -> None:
    """Region validation poses put the nominal tool inside the working region, unseen by
    the fixtures; workspace ones lie inside the joint limits."""
    q = geometric.scenarios["geometric"].q_validation
    T = forward_kinematics(geometric.nominal, q["region"])
    assert geometric.config.region.contains(T).all()
    assert q["region"].shape[0] == geometric.config.n_region
    assert aria().within_limits(q["workspace"]).all()
    slots = geometric.designs.arbitrary.xyz_m
    dist = np.linalg.norm(T[:, None, :3, 3] - slots[None], axis=2)
    assert dist.min() > 1e-6


def test_nongeometric_small_study_and_experiment(small) -> None:
    """With compliance and noise the calibrated errors are small but not zero; the simulated
    experiment absorbs the mocap registration error (measured after < true after) and reduces
    the error many times; the Monte Carlo arrays have one row per robot."""
    so = small.scenarios["nongeometric"]
    for acq in ACQUISITIONS:
        e = so.acquisitions[acq].calibrations["ols"].errors["region"]
        p = np.linalg.norm(e[:, :3], axis=1)
        assert 1e-6 < p.max() < 5e-3
    ex = small.experiment
    assert ex is not None and len(ex.dataset) == 10
    after = ex.calibrations["ols"].errors
    before = ex.calibrations["nom"].errors
    m_after = np.mean(np.linalg.norm(after["measured"][:, :3], axis=1))
    t_after = np.mean(np.linalg.norm(after["true"][:, :3], axis=1))
    m_before = np.mean(np.linalg.norm(before["measured"][:, :3], axis=1))
    assert m_after < t_after
    assert m_before / m_after > 5
    mc = small.montecarlo
    assert mc is not None and mc.robots == 2
    assert mc.position_max["region"].shape == (2, 3, 4)
    assert np.all(mc.position_max["region"][:, :, 0] > mc.position_max["region"][:, :, 1])


def test_results_do_not_depend_on_the_number_of_workers() -> None:
    """Every task has its own seed: two worker processes give the numbers of one (to
    rounding: the workers use one BLAS thread); another seed gives another robot. Bitwise
    reproducibility for a given setting is checked on study.json (test_report)."""
    cfg = StudyConfig(seed=3, robots=2, methods=("ols",), experiment=ExperimentConfig(enabled=False),
                      **{**SMALL, "n_region": 20, "n_workspace": 20})  # fmt: skip
    one, two = run_study(cfg), run_study(dataclasses.replace(cfg, jobs=2))
    for scen in one.scenarios:
        for acq in ACQUISITIONS:
            a, b = one.scenarios[scen].acquisitions[acq], two.scenarios[scen].acquisitions[acq]
            np.testing.assert_array_equal(a.dataset.q, b.dataset.q)
            np.testing.assert_allclose(a.calibrations["ols"].x, b.calibrations["ols"].x, atol=1e-12)
    for vs in ("region", "workspace"):
        np.testing.assert_allclose(
            one.montecarlo.position_max[vs], two.montecarlo.position_max[vs], rtol=1e-9, atol=1e-15
        )
    other = run_study(dataclasses.replace(cfg, seed=8, robots=0, nongeometric=False))
    assert not np.array_equal(other.true.parameters, one.true.parameters)


def test_canonical_dataset_is_what_the_csv_reads_back(small, tmp_path) -> None:
    """The study identifies canonical_dataset(ds): exactly what read_csv returns from the CSV
    write_csv writes of ds (so `kincal calibrate` on it reproduces the study bitwise)."""
    for acq in ACQUISITIONS:
        ds = small.scenarios["nongeometric"].acquisitions[acq].dataset
        write_csv(tmp_path / f"{acq}.csv", ds, aria())
        back = read_csv(tmp_path / f"{acq}.csv", aria())
        canon = canonical_dataset(ds)
        np.testing.assert_array_equal(back.q, canon.q)
        np.testing.assert_array_equal(back.T, canon.T)
        np.testing.assert_allclose(back.T, ds.T, atol=1e-15)


def test_config_validation_names_the_argument() -> None:
    with pytest.raises(ValueError, match="robots"):
        StudyConfig(robots=-1)
    with pytest.raises(ValueError, match="methods"):
        StudyConfig(methods=("lsq",))
    with pytest.raises(ValueError, match="m:"):
        StudyConfig(m=3)
    with pytest.raises(ValueError, match="jobs"):
        StudyConfig(jobs=0)
    with pytest.raises(ValueError, match="half_extent"):
        WorkingRegion(half_extent=(-1.0, 0.1, 0.1))
    with pytest.raises(ValueError, match="n_validation"):
        ExperimentConfig(n_validation=0)


def _app() -> typer.Typer:
    app = typer.Typer()
    app.command("study")(study)
    app.command("requirement")(requirement)
    return app


def test_cli_requirement_prints_eq3() -> None:
    """kincal requirement --tumor-radius-mm 5 --needle-length-mm 200 --position-error-mm 1 1 1
    prints the paper's 0.66 deg; an impossible requirement exits 2 naming the option, with the
    values in millimetres as typed."""
    runner = CliRunner()
    res = runner.invoke(
        _app(),
        [
            "requirement",
            "--tumor-radius-mm",
            "5",
            "--needle-length-mm",
            "200",
            "--position-error-mm",
            "1",
            "1",
            "1",
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    assert doc["allowed_orientation_error_deg"] == pytest.approx(0.662, abs=1e-3)
    res = runner.invoke(_app(), ["requirement", "--position-error-mm", "4", "4", "4"])
    assert res.exit_code == 2
    # in the millimetres typed, not the library's metres
    assert "--position-error-mm: position error 6.9282 mm >= tumour radius 5 mm" in " ".join(
        res.output.split()
    )
    res = runner.invoke(_app(), ["requirement", "--tumor-radius-mm", "-1"])
    assert res.exit_code == 2
    assert "--tumor-radius-mm: expected a finite value > 0 [mm], got -1" in res.output


def test_cli_study_writes_the_report_and_prints_the_summary(small, tmp_path, monkeypatch) -> None:
    """kincal study runs the study with the options given, writes report.html and study.json
    and prints the one-screen summary with the report path; a bad option exits 2."""
    import kincal.study

    seen = {}

    def fake_run_study(cfg, *, progress=None, robot=None):
        seen["cfg"] = cfg
        if progress is not None:
            progress("stage", 1, 1)
        return small

    # the command imports the study when it runs (lazy start-up): patch it at its home
    monkeypatch.setattr(kincal.study, "run_study", fake_run_study)
    runner = CliRunner()
    out = tmp_path / "s"
    res = runner.invoke(_app(), ["study", "--out", str(out), "--seed", "11", "--robots", "3",
                                 "--validation", "30", "--jobs", "1", "--no-experiment",
                                 "--stiffness-factor", "2", "--dpi", "30"])  # fmt: skip
    assert res.exit_code == 0, res.output
    cfg = seen["cfg"]
    assert (cfg.seed, cfg.robots, cfg.n_region, cfg.jobs) == (11, 3, 30, 1)
    assert not cfg.experiment.enabled and cfg.nongeometric
    assert cfg.simulation.compliance.stiffness[1] == pytest.approx(2 * 1.2e4)
    assert (out / "report.html").is_file() and (out / "study.json").is_file()
    assert "report.html" in res.output and "Monte Carlo" in res.output
    doc = json.loads((out / "study.json").read_text())
    assert doc["seed"] == small.config.seed
    res = runner.invoke(_app(), ["study", "--out", str(out), "--methods", "foo"])
    assert res.exit_code == 2
    res = runner.invoke(_app(), ["study", "--no-nongeometric", "--robots", "-1"])
    assert res.exit_code == 2
