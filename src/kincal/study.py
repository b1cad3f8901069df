"""The paper's simulation study (sec. 4) and its simulated experiment (sec. 5), end to end.

One virtual ARIA (:mod:`kincal.simulation`) is calibrated from three data sets, one per
acquisition method of sec. 4.1.2:

``standard``
    m = 10 configurations over the whole workspace maximising the observability index of
    eq. 17-18 under the joint limits (:func:`kincal.poses.optimize_poses`), measured by an
    external system;
``clustering``
    the workspace-clustering fixture of sec. 4.2 (:func:`kincal.fixture.cluster_design`): m
    poses of near-equal per-pose observability in distinct cubes of side L of the working
    region, chosen to maximise the stacked index;
``arbitrary``
    the arbitrary-choice fixture of sec. 4.3, paper Table 2.

Each data set is identified with OLS, OPT1 and OPT2 (:func:`kincal.identification.identify`)
and the models (and the nominal one, NOM) are validated on unseen poses inside the working
region around the fixture and over the whole workspace: the 4 x 4 arrays of Fig. 7. The study
runs twice on the same geometry, once purely geometric and once with the non-geometric
errors (joint compliance, encoder and measurement noise), repeats the latter over ``K``
virtual robots (Monte Carlo), and simulates the experiment of sec. 5: a motion-capture-guided
calibration on the Table 2 poses with its before/after error reduction.

Beyond the paper (issue 13): in the non-geometric scenario the same data sets are also
identified with the joint compliances (:func:`compliance_model`, :mod:`kincal.compliance`),
once with the simulation's masses and once with masses wrong by ``mass_error`` per body
(:func:`mass_factors`), beside a noise floor (the same arm without compliance, measured at the
same poses with the same noise draws) (:class:`ComplianceOutcome`); and the Table 2 fixture's
required slot tolerance is computed (:func:`kincal.fixture.tolerance.required_tolerance`).

Everything here is SI (m, rad); :mod:`kincal.report` turns a :class:`StudyResult` into
mm/deg tables, figures, ``study.json`` and the HTML report. The result is a deterministic
function of :class:`StudyConfig` (its ``seed`` included).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kincal._parallel import parallel_map, start_workers
from kincal.compliance import coms_on_segments, loaded_joints
from kincal.dataset import Dataset
from kincal.errors import InputError, KincalError
from kincal.fixture import FixtureDesign, aria_table2, cluster_design, reach
from kincal.fixture.tolerance import ToleranceStudy, required_tolerance
from kincal.identification import identify
from kincal.kinematics import forward_kinematics, inverse_kinematics
from kincal.model import Robot
from kincal.observability import observability
from kincal.poses import optimize_poses, random_configurations
from kincal.robots import aria
from kincal.simulation import (
    Compliance,
    MeasurementSystem,
    SimulationConfig,
    VirtualRobot,
    perturb_parameters,
)
from kincal.spatial import (
    matrix_from_rpy_zyx,
    pose_error,
    rpy_zyx_from_matrix,
    transform_from_rotation_translation,
    transform_from_xyz_rpy,
)
from kincal.units import DEG
from kincal.validation import Requirement

__all__ = [
    "ACQUISITIONS",
    "ACQUISITION_LABELS",
    "COLUMNS",
    "COMPLIANCE_CASES",
    "COMPLIANCE_LABELS",
    "TOLERANCE_FIXTURE",
    "VALIDATION_SETS",
    "AcquisitionOutcome",
    "Calibration",
    "ComplianceOutcome",
    "Designs",
    "ExperimentConfig",
    "ExperimentOutcome",
    "MonteCarloOutcome",
    "Requirement",
    "ScenarioOutcome",
    "StudyConfig",
    "StudyResult",
    "WorkingRegion",
    "canonical_dataset",
    "compliance_model",
    "make_designs",
    "mass_factors",
    "run_study",
    "validation_configurations",
]

Array = NDArray[np.float64]
#: progress callback: ``(stage description, steps done, steps in total)``
ProgressFn = Callable[[str, int, int], None]

#: the acquisition methods of sec. 4.1.2, in report order
ACQUISITIONS: tuple[str, ...] = ("standard", "clustering", "arbitrary")
ACQUISITION_LABELS: Mapping[str, str] = {
    "standard": "standard: eq. 18 poses over the whole workspace",
    "clustering": "workspace-clustering fixture (sec. 4.2)",
    "arbitrary": "arbitrary-choice fixture, Table 2 (sec. 4.3)",
}
#: the columns of Fig. 7: nominal model, then the three identification algorithms
COLUMNS: tuple[str, ...] = ("nom", "ols", "opt1", "opt2")
#: where the models are validated
VALIDATION_SETS: tuple[str, ...] = ("region", "workspace")

#: commanded configurations stay this far inside the joint limits [rad]
LIMIT_MARGIN = 1e-3
#: the "geometric + compliance identified" cases of the non-geometric scenario, in report order
COMPLIANCE_CASES: tuple[str, ...] = ("exact_masses", "wrong_masses", "rigid_floor")
COMPLIANCE_LABELS: Mapping[str, str] = {
    "exact_masses": "geometric + compliance identified (the simulation's masses)",
    "wrong_masses": "geometric + compliance identified, masses wrong by {pct:g} %",
    "rigid_floor": "noise floor: the same arm without compliance, geometric only",
}
#: robots of the tolerance study's linearisation check (full calibrations)
TOLERANCE_CHECK_ROBOTS = 2
#: the fixture the tolerance study is run for, as its sentence names it
TOLERANCE_FIXTURE = "the Table 2 fixture"


# ----------------------------------------------------------------------------------------
# configuration


@dataclass(frozen=True)
class WorkingRegion:
    """The working region around the fixture: a box of positions and a box of RPY angles.

    The default box holds the Table 2 circle (centre (0.316, 0.354) m, radius 0.25 m, height
    0.235 m) with 5 cm above and below; the orientations are the fixture's, tool pointing
    down (roll -155 deg) +- 10 deg about each RPY axis.

    Attributes
    ----------
    center : tuple of 3 float
        Box centre in the base frame [m].
    half_extent : tuple of 3 float
        Box half-sizes [m].
    rpy_center : tuple of 3 float
        Centre of the RPY/zyx box [rad].
    rpy_half_range : tuple of 3 float
        Half-ranges of roll, pitch, yaw [rad].
    """

    center: tuple[float, float, float] = (0.316, 0.354, 0.235)
    half_extent: tuple[float, float, float] = (0.25, 0.25, 0.05)
    rpy_center: tuple[float, float, float] = (-155.0 * DEG, 0.0, 0.0)
    rpy_half_range: tuple[float, float, float] = (10.0 * DEG, 10.0 * DEG, 10.0 * DEG)

    def __post_init__(self) -> None:
        for name in ("center", "half_extent", "rpy_center", "rpy_half_range"):
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != 3 or not all(np.isfinite(v)):
                raise ValueError(f"{name}: expected 3 finite numbers, got {getattr(self, name)!r}")
            if name in ("half_extent", "rpy_half_range") and min(v) < 0:
                raise ValueError(f"{name}: expected values >= 0, got {v}")
            object.__setattr__(self, name, v)

    def sample(self, count: int, rng: np.random.Generator | int | None = None) -> Array:
        """``count`` poses (count, 4, 4) uniform in the position and RPY boxes [m]."""
        gen = np.random.default_rng(rng)
        c, h = np.asarray(self.center), np.asarray(self.half_extent)
        a, r = np.asarray(self.rpy_center), np.asarray(self.rpy_half_range)
        xyz = c + gen.uniform(-1.0, 1.0, (count, 3)) * h
        rpy = a + gen.uniform(-1.0, 1.0, (count, 3)) * r
        return transform_from_xyz_rpy(xyz, rpy)

    @property
    def box(self) -> Array:
        """Lower and upper corner (2, 3) of the position box [m]."""
        c, h = np.asarray(self.center), np.asarray(self.half_extent)
        return np.stack([c - h, c + h])

    def contains(self, T: Array, *, margin: float = 1e-9) -> NDArray[np.bool_]:
        """True (N,) where a pose's position is inside the box."""
        p = np.asarray(T)[..., :3, 3]
        d = np.abs(p - np.asarray(self.center))
        inside: NDArray[np.bool_] = np.all(d <= np.asarray(self.half_extent) + margin, axis=-1)
        return inside

    def to_dict(self) -> dict[str, Any]:
        """Plain data (SI)."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class ExperimentConfig:
    """The simulated experiment of sec. 5.

    The virtual ARIA (the study's, with its non-geometric errors) is jogged until a
    motion-capture system reads each Table 2 pose (sec. 5.1), the joint readings are stored,
    the model is identified, and the errors before and after calibration are measured by the
    same system at ``n_validation`` unseen poses of the working region.

    Attributes
    ----------
    measurement : MeasurementSystem
        Default :meth:`MeasurementSystem.motion_capture` (0.2 mm, 0.1 deg, registration error).
    n_validation : int
    enabled : bool
    """

    measurement: MeasurementSystem = field(default_factory=MeasurementSystem.motion_capture)
    n_validation: int = 30
    enabled: bool = True

    def __post_init__(self) -> None:
        if self.n_validation < 1:
            raise ValueError(f"n_validation: expected >= 1, got {self.n_validation}")


@dataclass(frozen=True)
class StudyConfig:
    """Settings of :func:`run_study`; the defaults finish in well under a minute on 2 cores.

    Attributes
    ----------
    seed : int
        Every random draw of the study derives from it.
    robots : int
        Virtual robots of the Monte Carlo summary (0: none).
    nongeometric : bool
        Run the non-geometric scenario, Monte Carlo and experiment with :attr:`simulation`'s
        compliance and noise; False gives the pure geometric study only.
    simulation : SimulationConfig
        Manufacturing errors, compliance, encoder noise and the acquisition measurement
        system (the same for all three acquisition methods, so that only the poses differ).
    m : int
        Poses per data set (sec. 4: m = 10).
    n_region, n_workspace : int
        Validation poses in the working region and over the whole workspace.
    mc_region, mc_workspace : int
        The same for each Monte Carlo robot.
    region : WorkingRegion
    requirement : Requirement
    experiment : ExperimentConfig
    methods : tuple of str
        Identification algorithms (subset of ``("ols", "opt1", "opt2")``).
    jobs : int
        Processes of the Monte Carlo loop: this one and ``jobs - 1`` workers (1: this one).
    pose_starts : int
        Random starts of the eq. 18 optimiser.
    cluster_size : float
        Side L of the workspace-clustering cubes [m].
    compliance : bool
        In the non-geometric scenario, also identify the geometry with the joint compliances
        ``c_i`` (:mod:`kincal.compliance`) from the same data sets: with the simulation's
        masses, with masses wrong by :attr:`mass_error`, and the noise floor (the same arm
        and noise without compliance).
    compliance_methods : tuple of str
        Identification algorithms of those cases (default OLS only: the three agree on the
        geometric case to 1e-6 mm).
    mass_error : float
        Relative error of every mass (links and payload) of the wrong-masses case, the sign
        drawn per body from the study seed (:func:`mass_factors`) [-].
    tolerance_robots : int
        Virtual robots of the Table 2 fixture's tolerance study
        (:func:`kincal.fixture.tolerance.required_tolerance`, linearised; 0: none).
    """

    seed: int = 2024
    robots: int = 16
    nongeometric: bool = True
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    m: int = 10
    n_region: int = 200
    n_workspace: int = 200
    mc_region: int = 100
    mc_workspace: int = 100
    region: WorkingRegion = field(default_factory=WorkingRegion)
    requirement: Requirement = field(default_factory=Requirement)
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)
    methods: tuple[str, ...] = ("ols", "opt1", "opt2")
    jobs: int = 2
    pose_starts: int = 4
    cluster_size: float = 0.1
    compliance: bool = True
    compliance_methods: tuple[str, ...] = ("ols",)
    mass_error: float = 0.2
    tolerance_robots: int = 100

    def __post_init__(self) -> None:
        for name in ("robots", "n_region", "n_workspace", "mc_region", "mc_workspace",
                     "tolerance_robots"):  # fmt: skip
            v = getattr(self, name)
            low = 0 if name in ("robots", "tolerance_robots") else 1
            if not isinstance(v, (int, np.integer)) or v < low:
                raise ValueError(f"{name}: expected an integer >= {low}, got {v!r}")
        bad_c = [mth for mth in self.compliance_methods if mth not in ("ols", "opt1", "opt2")]
        if bad_c or not self.compliance_methods:
            raise ValueError(
                "compliance_methods: expected a non-empty subset of ols, opt1, opt2, "
                f"got {self.compliance_methods!r}"
            )
        object.__setattr__(self, "compliance_methods", tuple(self.compliance_methods))
        if not (np.isfinite(self.mass_error) and 0.0 <= self.mass_error < 1.0):
            raise ValueError(f"mass_error: expected 0 <= mass_error < 1, got {self.mass_error!r}")
        if self.m < 4:
            raise ValueError(f"m: expected >= 4 poses (24 parameters, 6 rows each), got {self.m}")
        bad = [mth for mth in self.methods if mth not in ("ols", "opt1", "opt2")]
        if bad or not self.methods:
            raise ValueError(
                f"methods: expected a non-empty subset of ols, opt1, opt2, got {self.methods!r}"
            )
        object.__setattr__(self, "methods", tuple(self.methods))
        if self.jobs < 1:
            raise ValueError(f"jobs: expected >= 1, got {self.jobs}")
        if not self.cluster_size > 0:
            raise ValueError(f"cluster_size: expected > 0 [m], got {self.cluster_size}")

    @property
    def columns(self) -> tuple[str, ...]:
        """Fig. 7 columns: ``nom`` then the configured methods."""
        return ("nom", *self.methods)

    @property
    def scenarios(self) -> tuple[str, ...]:
        """``("geometric", "nongeometric")`` or ``("geometric",)``."""
        return ("geometric", "nongeometric") if self.nongeometric else ("geometric",)

    def scenario_simulation(self, scenario: str) -> SimulationConfig:
        """The simulation settings of a scenario (the geometric one is rigid and exact)."""
        if scenario == "geometric":
            return SimulationConfig.geometric(self.simulation.manufacturing)
        return self.simulation

    def to_dict(self) -> dict[str, Any]:
        """Plain data (SI units)."""
        d = dataclasses.asdict(self)
        d["requirement"] = self.requirement.to_dict()
        d["methods"] = list(self.methods)
        d["compliance_methods"] = list(self.compliance_methods)
        return d

    @property
    def compliance_cases(self) -> tuple[str, ...]:
        """The compliance cases run (:data:`COMPLIANCE_CASES`; none without compliance)."""
        if not (self.nongeometric and self.compliance and self.simulation.compliance):
            return ()
        return COMPLIANCE_CASES


# ----------------------------------------------------------------------------------------
# designs and validation poses


@dataclass(frozen=True)
class Designs:
    """The three acquisition designs, all computed on the nominal model.

    Attributes
    ----------
    standard_q : ndarray, shape (m, n)
        Eq. 18 configurations [rad].
    standard_index : float
        Their observability index O2 (eq. 17, stacked Jacobian).
    clustering : FixtureDesign
    arbitrary : FixtureDesign
    """

    standard_q: Array
    standard_index: float
    clustering: FixtureDesign
    arbitrary: FixtureDesign
    info: dict[str, Any] = field(default_factory=dict)

    def fixture(self, acquisition: str) -> FixtureDesign:
        """The fixture of ``"clustering"`` or ``"arbitrary"``."""
        if acquisition == "clustering":
            return self.clustering
        if acquisition == "arbitrary":
            return self.arbitrary
        raise ValueError(f"acquisition: {acquisition!r} has no fixture")


def _stacked_o2(robot: Robot, q: Array) -> float:
    """Eq. 17 on the stacked Jacobian of the pose set (unscaled, as the paper)."""
    return observability(robot, q, "O2")


def _standard_poses(robot: Robot, m: int, starts: int, rng: np.random.Generator) -> Array:
    """Eq. 18 on the nominal model: L-BFGS-B inside the joint limits from random starts."""
    return np.asarray(optimize_poses(robot, m, starts=starts, rng=rng).q)


def _table2_seeds(robot: Robot) -> tuple[Array, Array]:
    des = aria_table2()
    res = reach(robot, des)
    return des.xyz_m[res.success], res.q[res.success]


def _region_ik(robot: Robot, T: Array, rng: np.random.Generator) -> tuple[Array, NDArray[np.bool_]]:
    """Joint values of region poses on the fixture branch: IK seeded by the nearest slot."""
    slot_xyz, slot_q = _table2_seeds(robot)
    d = np.linalg.norm(T[:, None, :2, 3] - slot_xyz[None, :, :2], axis=2)
    seeds = slot_q[np.argmin(d, axis=1)]
    ik = inverse_kinematics(robot, T, seeds, restarts=0, rng=rng)
    return ik.q, ik.success


def _past_pose_starts(
    robot: Robot, config: StudyConfig, rng: np.random.Generator
) -> np.random.Generator:
    """A copy of ``rng`` as eq. 18's design leaves it: :func:`kincal.poses.optimize_poses`
    draws ``pose_starts`` uniform starts of ``m`` configurations from it, and nothing else.

    The clustering design draws from there, so the two designs can be made at the same time
    (:func:`run_study`) with the numbers of one generator used by both in turn
    (:func:`make_designs`).
    """
    gen: np.random.Generator = copy.deepcopy(rng)
    for _ in range(int(config.pose_starts)):
        random_configurations(robot, config.m, gen)
    return gen


def _standard_design(robot: Robot, config: StudyConfig, rng: np.random.Generator) -> Array:
    """The standard calibration's m configurations (eq. 18), inside the soft limits."""
    q_std = _standard_poses(robot, config.m, config.pose_starts, rng)
    # a controller keeps commanded joints inside its soft limits, 1 mrad from the hard ones
    lo, hi = robot.limits[:, 0] + LIMIT_MARGIN, robot.limits[:, 1] - LIMIT_MARGIN
    return np.clip(q_std, lo, hi)


def _clustering_design(
    robot: Robot, config: StudyConfig, rng: np.random.Generator
) -> FixtureDesign:
    """The workspace clustering fixture (sec. 4.2) in the working region."""
    return cluster_design(
        robot,
        config.region.box,
        config.cluster_size,
        config.m,
        check_robots=10,
        name="workspace-clustering",
        rng=rng,
    )


def _designs(robot: Robot, q_std: Array, clustering: FixtureDesign) -> Designs:
    """The three acquisition designs from the standard poses and the clustering fixture."""
    q_cl = clustering.q_design if clustering.q_design is not None else reach(robot, clustering).q
    arbitrary = aria_table2()
    return Designs(
        standard_q=q_std,
        standard_index=_stacked_o2(robot, q_std),
        clustering=clustering,
        arbitrary=arbitrary,
        info={
            "clustering_stacked_o2": _stacked_o2(robot, q_cl),
            "arbitrary_stacked_o2": _stacked_o2(robot, reach(robot, arbitrary).q),
        },
    )


def make_designs(robot: Robot, config: StudyConfig, rng: np.random.Generator) -> Designs:
    """The three acquisition designs on the nominal model (eq. 18 poses, then the clustering
    fixture drawing from ``rng`` where eq. 18's random starts left it)."""
    rng_clustering = _past_pose_starts(robot, config, rng)
    q_std = _standard_design(robot, config, rng)
    return _designs(robot, q_std, _clustering_design(robot, config, rng_clustering))


def validation_configurations(
    robot: Robot, config: StudyConfig, rng: np.random.Generator, *, n_region: int, n_workspace: int
) -> dict[str, Array]:
    """Unseen validation configurations (encoder angles) [rad].

    ``region``: poses drawn in the working region and reached on the fixture branch of the
    nominal model; ``workspace``: uniform inside the joint limits (revolute ranges beyond
    one turn cut to [-pi, pi]).
    """
    out: list[Array] = []
    have = 0
    for _ in range(20):
        T = config.region.sample(2 * n_region, rng)
        q, ok = _region_ik(robot, T, rng)
        out.append(q[ok])
        have += int(ok.sum())
        if have >= n_region:
            break
    q_region = np.concatenate(out)[:n_region]
    lo, hi = robot.limits[:, 0].copy(), robot.limits[:, 1].copy()
    lo = np.where(robot.revolute, np.maximum(lo, -np.pi), lo)
    hi = np.where(robot.revolute, np.minimum(hi, np.pi), hi)
    q_ws = rng.uniform(lo, hi, (n_workspace, robot.n_joints))
    return {"region": q_region, "workspace": q_ws}


# ----------------------------------------------------------------------------------------
# acquisition, identification, validation


def canonical_dataset(dataset: Dataset) -> Dataset:
    """The dataset exactly as :func:`~kincal.dataset.read_csv` returns it from its CSV.

    :func:`~kincal.dataset.write_csv` keeps every float exactly (``repr``) but stores a
    rotation as RPY/zyx angles, so the matrix read back is ``matrix_from_rpy_zyx`` of those
    angles, which can differ from the original in the last bits. The study identifies this
    form, so ``kincal calibrate`` on the written CSV reproduces its numbers exactly.
    """
    rpy = rpy_zyx_from_matrix(dataset.T[:, :3, :3])
    T = transform_from_rotation_translation(matrix_from_rpy_zyx(rpy), dataset.T[:, :3, 3])
    return dataclasses.replace(dataset, T=T)


@dataclass(frozen=True, eq=False)
class Calibration:
    """One column of Fig. 7: a model (nominal or identified) and its validation errors.

    Attributes
    ----------
    method : str
        ``"nom"``, ``"ols"``, ``"opt1"`` or ``"opt2"``.
    success : bool
    message : str
    robot : Robot
        The model (nominal for NOM).
    names : tuple of str
        Identified parameter names.
    x : ndarray
        Their values [m, rad] (nominal values for NOM).
    standard_errors : ndarray
        [m, rad] (NaN for NOM).
    fit_errors : ndarray, shape (m, 6)
        Pose errors on the calibration data ``(dp [m], dphi [rad])``.
    errors : dict of str to ndarray (N, 6)
        Validation errors ``true - model`` per validation set [m, rad] (eq. 10).
    """

    method: str
    success: bool
    message: str
    robot: Robot
    names: tuple[str, ...]
    x: Array
    standard_errors: Array
    fit_errors: Array
    errors: dict[str, Array]


@dataclass(frozen=True, eq=False)
class AcquisitionOutcome:
    """One acquisition method on one virtual robot.

    Attributes
    ----------
    acquisition : str
    dataset : Dataset
        The data set as measured, as written to CSV; the models were identified from
        :func:`canonical_dataset` of it, which is what the CSV reads back as.
    requested : int
        Poses requested (m).
    calibrations : dict of str to Calibration
        Keyed by column (``nom``, ``ols``, ...).
    """

    acquisition: str
    dataset: Dataset
    requested: int
    calibrations: dict[str, Calibration]


def _slot_seeds(design: FixtureDesign) -> Array:
    """One seed per slot when the design has its configurations, else the slot-1 seed."""
    qd = getattr(design, "q_design", None)
    return np.asarray(design.seed if qd is None else qd, dtype=np.float64)


def _acquire(
    vr: VirtualRobot, designs: Designs, acquisition: str, rng: np.random.Generator
) -> tuple[Dataset, int]:
    if acquisition == "standard":
        q = designs.standard_q
        ids = tuple(f"std{k + 1}" for k in range(q.shape[0]))
        return vr.measure(q, rng, ids=ids), int(q.shape[0])
    des = designs.fixture(acquisition)
    ids = tuple(f"slot{k + 1}" for k in range(des.m))
    ds, _ = vr.place(des.poses, _slot_seeds(des), rng, ids=ids)
    return ds, des.m


def _calibrate(
    nominal: Robot,
    vr: VirtualRobot,
    dataset: Dataset,
    methods: tuple[str, ...],
    q_val: Mapping[str, Array],
    *,
    with_nominal: bool = True,
    truth: Mapping[str, Array] | None = None,
) -> dict[str, Calibration]:
    """NOM (unless ``with_nominal`` is False) and each method identified from ``nominal``.

    ``truth``: ``vr.true_pose`` of each validation set, when the caller has it already (the
    same robot calibrated from several data sets)."""
    if truth is None:
        truth = _truth(vr, q_val)
    out: dict[str, Calibration] = {}
    mask = nominal.identify_mask
    names = nominal.identified_names
    for col in ("nom", *methods) if with_nominal else methods:
        if col == "nom":
            model = nominal
            success, message = True, "nominal model (Table 1)"
            x = nominal.parameters[mask]
            se = np.full(x.shape, np.nan)
            got_names = names
        else:
            try:
                res = identify(nominal, dataset, col)
            except (KincalError, ValueError, np.linalg.LinAlgError) as exc:
                out[col] = Calibration(
                    method=col,
                    success=False,
                    message=f"{type(exc).__name__}: {exc}",
                    robot=nominal,
                    names=names,
                    x=np.full(len(names), np.nan),
                    standard_errors=np.full(len(names), np.nan),
                    fit_errors=np.full((len(dataset), 6), np.nan),
                    errors={k: np.full((q.shape[0], 6), np.nan) for k, q in q_val.items()},
                )
                continue
            model, success, message = res.robot, bool(res.success), str(res.message)
            x, se, got_names = np.asarray(res.x), np.asarray(res.standard_errors), res.names
        fit = pose_error(dataset.T, forward_kinematics(model, dataset.q))
        errs = {k: pose_error(truth[k], forward_kinematics(model, q)) for k, q in q_val.items()}
        out[col] = Calibration(
            method=col,
            success=success,
            message=message,
            robot=model,
            names=tuple(got_names),
            x=x,
            standard_errors=se,
            fit_errors=fit,
            errors=errs,
        )
    return out


def _truth(vr: VirtualRobot, q_val: Mapping[str, Array]) -> dict[str, Array]:
    """The true tool poses of each validation set."""
    return {k: vr.true_pose(q) for k, q in q_val.items()}


def _run_acquisitions(
    nominal: Robot,
    vr: VirtualRobot,
    designs: Designs,
    methods: tuple[str, ...],
    q_val: Mapping[str, Array],
    seed: np.random.SeedSequence,
    step: Callable[[str], None] | None = None,
) -> dict[str, AcquisitionOutcome]:
    out: dict[str, AcquisitionOutcome] = {}
    truth = _truth(vr, q_val)
    for acq, ss in zip(ACQUISITIONS, seed.spawn(len(ACQUISITIONS)), strict=True):
        if step is not None:
            step(acq)
        ds, requested = _acquire(vr, designs, acq, np.random.default_rng(ss))
        out[acq] = AcquisitionOutcome(
            acquisition=acq,
            dataset=ds,
            requested=requested,
            calibrations=_calibrate(
                nominal, vr, canonical_dataset(ds), methods, q_val, truth=truth
            ),
        )
    return out


# ----------------------------------------------------------------------------------------
# geometry + compliance identified (issue 13)


def mass_factors(n_joints: int, error: float, rng: np.random.Generator | int | None) -> Array:
    """Factors (n + 1,) on the masses of links 1..n and the payload: each ``1 + error`` or
    ``1 - error``, the sign drawn per body.

    ``c_i tau_i`` is linear in the masses, so one common factor is absorbed exactly by the
    compliances (``c / s``); a draw giving every body the same sign is therefore made a wrong
    mass *distribution* by flipping the payload's sign.
    """
    gen = np.random.default_rng(rng)
    signs = gen.choice(np.array([-1.0, 1.0]), size=n_joints + 1)
    if np.all(signs == signs[0]):
        signs[-1] = -signs[-1]
    out: Array = 1.0 + error * signs
    return out


def compliance_model(nominal: Robot, compliance: Compliance, factors: Array | None = None) -> Robot:
    """The start model of a "geometric + compliance" calibration.

    ``nominal`` carrying the simulation's masses (times ``factors``: links 1..n, then the
    payload), its centres of mass placed on the *nominal* link segments as
    :class:`~kincal.simulation.Compliance` places them on the true ones
    (:func:`kincal.compliance.coms_on_segments`), its payload and gravity (``-z`` of the
    base); the compliances start at 0 (the true stiffness is unknown to the calibration) and
    are identified where the joint carries a gravity torque somewhere in its limits
    (:func:`kincal.compliance.loaded_joints`); the others are left out.
    """
    n = nominal.n_joints
    f = np.ones(n + 1) if factors is None else np.asarray(factors, dtype=np.float64)
    if f.shape != (n + 1,):
        raise ValueError(f"factors: expected shape ({n + 1},), got {f.shape}")
    robot = dataclasses.replace(
        nominal,
        masses=np.asarray(compliance.masses) * f[:n],
        coms=coms_on_segments(nominal, compliance.com_fraction, compliance.com_offset),
        payload_mass=compliance.payload_mass * f[n],
        payload_com=np.asarray(compliance.payload_com, dtype=np.float64),
        gravity=np.array([0.0, 0.0, -compliance.gravity]),
        compliance=np.zeros(n),
    )
    loaded = np.concatenate([np.zeros(robot.n_parameters - n, dtype=bool), loaded_joints(robot)])
    return robot.with_identify(robot.identify_mask | loaded)


@dataclass(frozen=True, eq=False)
class ComplianceOutcome:
    """One "geometric + compliance identified" case on the non-geometric scenario's robot.

    Attributes
    ----------
    case : str
        One of :data:`COMPLIANCE_CASES`.
    label : str
    model : Robot
        The start model (with masses for the compliance cases; the nominal one for the
        noise floor).
    mass_factors : ndarray, shape (n + 1,)
        Factors on the simulation's masses (links, then payload); ones when exact.
    left_out : dict of str to str
        Compliances not identified, with the reason.
    acquisitions : dict of str to AcquisitionOutcome
        The compliance cases reuse the scenario's data sets; the noise floor measures the
        rigid twin with the scenario's noise draws. ``calibrations`` holds no NOM column.
    """

    case: str
    label: str
    model: Robot
    mass_factors: Array
    left_out: dict[str, str]
    acquisitions: dict[str, AcquisitionOutcome]


def _replayed_children(seed: np.random.SeedSequence, count: int) -> list[np.random.SeedSequence]:
    """The first ``count`` children ``seed.spawn`` gave (the same draws again)."""
    return [
        np.random.SeedSequence(
            seed.entropy, spawn_key=(*seed.spawn_key, i), pool_size=seed.pool_size
        )
        for i in range(count)
    ]


def _compliance_cases(
    nominal: Robot,
    vr: VirtualRobot,
    cfg: StudyConfig,
    designs: Designs,
    acqs: Mapping[str, AcquisitionOutcome],
    q_val: Mapping[str, Array],
    seed: np.random.SeedSequence,
    factors: Array,
) -> dict[str, ComplianceOutcome]:
    comp = vr.compliance
    if comp is None:
        return {}
    methods = cfg.compliance_methods
    out: dict[str, ComplianceOutcome] = {}
    truth = _truth(vr, q_val)
    for case in cfg.compliance_cases:
        label = COMPLIANCE_LABELS[case].format(pct=100.0 * cfg.mass_error)
        if case == "rigid_floor":
            rigid = dataclasses.replace(vr, compliance=None)
            res: dict[str, AcquisitionOutcome] = {}
            children = _replayed_children(seed, len(ACQUISITIONS))
            rigid_truth = _truth(rigid, q_val)
            for acq, ss in zip(ACQUISITIONS, children, strict=True):
                ds, requested = _acquire(rigid, designs, acq, np.random.default_rng(ss))
                cals = _calibrate(nominal, rigid, canonical_dataset(ds), methods, q_val,
                                  with_nominal=False, truth=rigid_truth)  # fmt: skip
                res[acq] = AcquisitionOutcome(acq, ds, requested, cals)
            out[case] = ComplianceOutcome(
                case, label, nominal, np.ones(nominal.n_joints + 1), {}, res
            )
            continue
        f = factors if case == "wrong_masses" else np.ones(nominal.n_joints + 1)
        model = compliance_model(nominal, comp, f)
        left_out = {
            name: "carries no gravity torque anywhere in its limits (vertical axis, or the "
            "centres of mass beyond it on its axis)"
            for name, on in zip(model.parameter_names, model.identify_mask, strict=True)
            if model.is_compliance[model.index(name)] and not on
        }
        res = {}
        for acq in ACQUISITIONS:
            ao = acqs[acq]
            cals = _calibrate(model, vr, canonical_dataset(ao.dataset), methods, q_val,
                              with_nominal=False, truth=truth)  # fmt: skip
            for cal in cals.values():
                for name in model.identified_names:
                    if model.is_compliance[model.index(name)] and name not in cal.names:
                        left_out[name] = f"not identifiable from the {acq} data set"
            res[acq] = AcquisitionOutcome(acq, ao.dataset, ao.requested, cals)
        out[case] = ComplianceOutcome(case, label, model, f, left_out, res)
    return out


def _virtual(nominal: Robot, true: Robot, sim: SimulationConfig) -> VirtualRobot:
    return VirtualRobot(
        nominal=nominal,
        true=true,
        compliance=sim.compliance,
        joint_noise_std=sim.joint_noise_std,
        measurement=sim.measurement,
    )


@dataclass(frozen=True, eq=False)
class ScenarioOutcome:
    """The study on one virtual robot under one scenario.

    Attributes
    ----------
    scenario : str
        ``"geometric"`` or ``"nongeometric"``.
    robot : VirtualRobot
    simulation : SimulationConfig
    acquisitions : dict of str to AcquisitionOutcome
    q_validation : dict of str to ndarray (N, n)
    deflection : dict of str to ndarray (N, 6)
        Tool displacement caused by compliance at the validation poses [m, rad].
    compliance : dict of str to ComplianceOutcome
        The "geometric + compliance identified" cases (non-geometric scenario only).
    """

    scenario: str
    robot: VirtualRobot
    simulation: SimulationConfig
    acquisitions: dict[str, AcquisitionOutcome]
    q_validation: dict[str, Array]
    deflection: dict[str, Array]
    compliance: dict[str, ComplianceOutcome] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class ExperimentOutcome:
    """The simulated experiment (sec. 5).

    Attributes
    ----------
    dataset : Dataset
        Calibration data: encoder readings at the mocap-guided Table 2 poses (identified in
        :func:`canonical_dataset` form, as for the study's data sets).
    registration : ndarray, shape (4, 4)
        The session's registration error.
    validation : Dataset
        Mocap measurements at unseen region poses.
    calibrations : dict of str to Calibration
        ``errors`` holds ``"measured"`` (as the mocap sees them: measured minus model at the
        encoder readings) and ``"true"`` (true minus model) [m, rad].
    """

    dataset: Dataset
    registration: Array
    validation: Dataset
    calibrations: dict[str, Calibration]
    measurement: MeasurementSystem


@dataclass(frozen=True)
class MonteCarloOutcome:
    """Maxima of the validation errors over K virtual robots.

    Attributes
    ----------
    position_max, orientation_max : dict of str to ndarray, shape (K, 3, C)
        Per validation set: max position [m] / orientation [rad] error norm over the
        validation poses, per robot, acquisition (:data:`ACQUISITIONS` order) and column.
    position_rms : dict of str to ndarray, shape (K, 3, C)
        RMS of the position error norm [m].
    success : ndarray of bool, shape (K, 3, C)
    reached : ndarray of int, shape (K, 3)
        Poses in each data set.
    """

    position_max: dict[str, Array]
    orientation_max: dict[str, Array]
    position_rms: dict[str, Array]
    success: NDArray[np.bool_]
    reached: NDArray[np.int64]
    columns: tuple[str, ...]

    @property
    def robots(self) -> int:
        """K."""
        return int(self.success.shape[0])


@dataclass(frozen=True, eq=False)
class StudyResult:
    """Everything :func:`run_study` computed (SI units).

    Attributes
    ----------
    config : StudyConfig
    nominal : Robot
    true : Robot
        The main virtual robot's geometric truth.
    designs : Designs
    scenarios : dict of str to ScenarioOutcome
    experiment : ExperimentOutcome or None
    montecarlo : MonteCarloOutcome or None
    tolerance : ToleranceStudy or None
        The Table 2 fixture's slot tolerance (:func:`~kincal.fixture.tolerance.required_tolerance`).
    tolerance_note : str
        Why the tolerance was not computed when it was asked for ("" otherwise).
    """

    config: StudyConfig
    nominal: Robot
    true: Robot
    designs: Designs
    scenarios: dict[str, ScenarioOutcome]
    experiment: ExperimentOutcome | None
    montecarlo: MonteCarloOutcome | None
    tolerance: ToleranceStudy | None = None
    tolerance_note: str = ""

    @property
    def main_scenario(self) -> str:
        """``"nongeometric"`` when it ran, else ``"geometric"``."""
        return "nongeometric" if "nongeometric" in self.scenarios else "geometric"


# ----------------------------------------------------------------------------------------
# Monte Carlo


def _mc_robot(
    nominal: Robot,
    sim: SimulationConfig,
    designs: Designs,
    q_val: dict[str, Array],
    methods: tuple[str, ...],
    seed: np.random.SeedSequence,
) -> dict[str, Any]:
    """One Monte Carlo robot: summary maxima per validation set, acquisition and column."""
    s_geo, s_acq = seed.spawn(2)
    true = perturb_parameters(nominal, sim.manufacturing, np.random.default_rng(s_geo))
    vr = _virtual(nominal, true, sim)
    acqs = _run_acquisitions(nominal, vr, designs, methods, q_val, s_acq)
    cols = ("nom", *methods)
    shape = (len(ACQUISITIONS), len(cols))
    pmax = {k: np.zeros(shape) for k in q_val}
    omax = {k: np.zeros(shape) for k in q_val}
    prms = {k: np.zeros(shape) for k in q_val}
    success = np.zeros(shape, dtype=bool)
    reached = np.zeros(len(ACQUISITIONS), dtype=np.int64)
    for a, acq in enumerate(ACQUISITIONS):
        reached[a] = len(acqs[acq].dataset)
        for c, col in enumerate(cols):
            cal = acqs[acq].calibrations[col]
            success[a, c] = cal.success
            for k in q_val:
                e = cal.errors[k]
                pn, on = np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1)
                pmax[k][a, c] = float(np.max(pn))
                omax[k][a, c] = float(np.max(on))
                prms[k][a, c] = float(np.sqrt(np.mean(pn**2)))
    return {"pmax": pmax, "omax": omax, "prms": prms, "success": success, "reached": reached}


def _collect_montecarlo(
    results: list[dict[str, Any]], columns: tuple[str, ...]
) -> MonteCarloOutcome:
    keys = tuple(results[0]["pmax"])

    def stack(field_: str) -> dict[str, Array]:
        return {k: np.stack([r[field_][k] for r in results]) for k in keys}

    return MonteCarloOutcome(
        position_max=stack("pmax"),
        orientation_max=stack("omax"),
        position_rms=stack("prms"),
        success=np.stack([r["success"] for r in results]),
        reached=np.stack([r["reached"] for r in results]),
        columns=columns,
    )


# ----------------------------------------------------------------------------------------
# experiment


def _experiment(
    nominal: Robot,
    true: Robot,
    config: StudyConfig,
    designs: Designs,
    q_region: Array,
    seed: np.random.SeedSequence,
) -> ExperimentOutcome:
    sim = config.scenario_simulation(config.scenarios[-1])
    system = config.experiment.measurement
    vr = _virtual(nominal, true, sim).with_measurement(system)
    s_reg, s_cal, s_val = (np.random.default_rng(s) for s in seed.spawn(3))
    T_reg = system.draw_registration(s_reg)
    des = designs.arbitrary
    ds, _ = vr.place(
        des.poses,
        _slot_seeds(des),
        s_cal,
        registration=T_reg,
        ids=tuple(f"slot{k + 1}" for k in range(des.m)),
    )
    qv = q_region[: config.experiment.n_validation]
    val = vr.measure(
        qv, s_val, registration=T_reg, ids=tuple(f"val{k + 1}" for k in range(qv.shape[0]))
    )
    val_read = canonical_dataset(val)
    T_true = vr.true_pose(qv)
    cals = _calibrate(nominal, vr, canonical_dataset(ds), config.methods, {})
    out: dict[str, Calibration] = {}
    for col, cal in cals.items():
        if not np.all(np.isfinite(cal.x)):
            errs = {
                "measured": np.full((qv.shape[0], 6), np.nan),
                "true": np.full((qv.shape[0], 6), np.nan),
            }
        else:
            errs = {
                "measured": pose_error(val_read.T, forward_kinematics(cal.robot, val_read.q)),
                "true": pose_error(T_true, forward_kinematics(cal.robot, qv)),
            }
        out[col] = dataclasses.replace(cal, errors=errs)
    return ExperimentOutcome(
        dataset=ds, registration=T_reg, validation=val, calibrations=out, measurement=system
    )


# ----------------------------------------------------------------------------------------
# the study


def _warm_worker() -> None:
    """A worker's first task (:func:`kincal._parallel.start_workers`): nothing to do, its
    unpickling imports this module, numpy, scipy, numba and the kernels."""


def _call(fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)``: lets one parallel map run the study's different tasks."""
    return fn(*args)


def _design_task(
    nominal: Robot, cfg: StudyConfig, s_design: np.random.SeedSequence, part: str
) -> Array | FixtureDesign:
    """One of the two designs of :func:`make_designs`, from the designs' seed, as a task."""
    rng = np.random.default_rng(s_design)
    if part == "standard":
        return _standard_design(nominal, cfg, rng)
    return _clustering_design(nominal, cfg, _past_pose_starts(nominal, cfg, rng))


def _validation_task(
    nominal: Robot, cfg: StudyConfig, s_val: np.random.SeedSequence
) -> dict[str, Array]:
    return validation_configurations(
        nominal,
        cfg,
        np.random.default_rng(s_val),
        n_region=cfg.n_region,
        n_workspace=cfg.n_workspace,
    )


def _scenario(
    nominal: Robot,
    true: Robot,
    cfg: StudyConfig,
    scenario: str,
    designs: Designs,
    q_val: dict[str, Array],
    seed: np.random.SeedSequence,
    factors: Array | None = None,
) -> ScenarioOutcome:
    sim = cfg.scenario_simulation(scenario)
    vr = _virtual(nominal, true, sim)
    acqs = _run_acquisitions(nominal, vr, designs, cfg.methods, q_val, seed)
    comp: dict[str, ComplianceOutcome] = {}
    if scenario == "nongeometric" and factors is not None:
        comp = _compliance_cases(nominal, vr, cfg, designs, acqs, q_val, seed, factors)
    return ScenarioOutcome(
        scenario=scenario,
        robot=vr,
        simulation=sim,
        acquisitions=acqs,
        q_validation=q_val,
        deflection={k: vr.deflection_displacement(q) for k, q in q_val.items()},
        compliance=comp,
    )


def _tolerance(nominal: Robot, cfg: StudyConfig) -> ToleranceStudy | str:
    """The Table 2 fixture's required slot tolerance on the study's virtual robots' errors, or
    why it was not computed (the Table 2 slots do not suit the nominal robot: unreachable,
    unidentifiable)."""
    sim = cfg.simulation
    try:
        _, st = required_tolerance(
            aria_table2(),
            nominal,
            robots=cfg.tolerance_robots,
            seed=cfg.seed,
            check_robots=TOLERANCE_CHECK_ROBOTS,
            requirement_pos=cfg.requirement.position_limit,
            requirement_rot=cfg.requirement.orientation_limit,
            length_error=sim.manufacturing.length,
            angle_error=sim.manufacturing.angle,
            joint_noise=sim.joint_noise_std if cfg.nongeometric else 0.0,
        )
    except InputError as exc:
        return f"the Table 2 fixture does not suit {nominal.name}: {exc}"
    return st


def run_study(
    config: StudyConfig | None = None,
    *,
    robot: Robot | None = None,
    progress: ProgressFn | None = None,
) -> StudyResult:
    """Run the simulation study of sec. 4 and the simulated experiment of sec. 5.

    With ``config.jobs > 1`` the work runs in that many processes (this one and workers with
    one BLAS thread each); the results are the same whatever ``jobs`` and the scheduling.

    Parameters
    ----------
    config : StudyConfig, optional
        Default settings (seed 2024, non-geometric errors on, 16 Monte Carlo robots).
    robot : Robot, optional
        The nominal model (default: ARIA, Table 1). The fixture designs are ARIA's.
    progress : callable, optional
        Called as ``progress(stage, done, total)`` after each step.

    Returns
    -------
    StudyResult
    """
    cfg = StudyConfig() if config is None else config
    # the workers import kincal while this process starts on the first (longest) design
    start_workers(cfg.jobs, _warm_worker)
    nominal = aria() if robot is None else robot
    ss = np.random.SeedSequence(cfg.seed)
    s_design, s_robot, s_val, s_acq, s_exp, s_mc, s_mass = ss.spawn(7)
    with_tol = cfg.tolerance_robots > 0
    n_steps = 1 + len(cfg.scenarios) + int(cfg.experiment.enabled) + cfg.robots + int(with_tol)

    def report(stage: str, done: int) -> None:
        if progress is not None:
            progress(stage, done, n_steps)

    report("designing poses (eq. 18, workspace clustering)", 0)
    # the designs, the validation poses and the tolerance study need nothing of each other:
    # one parallel map, the longest task (the clustering) first
    first: list[tuple[Any, ...]] = [
        (_design_task, nominal, cfg, s_design, "clustering"),
        (_design_task, nominal, cfg, s_design, "standard"),
        (_validation_task, nominal, cfg, s_val),
    ]
    if with_tol:
        first.append((_tolerance, nominal, cfg))
    clustering, q_std, q_val, *tol_out = parallel_map(_call, first, jobs=cfg.jobs, chunk=1)
    designs = _designs(nominal, q_std, clustering)
    first_steps = 1 + int(with_tol)
    report("designs and validation poses ready", first_steps)
    true = perturb_parameters(nominal, cfg.simulation.manufacturing, np.random.default_rng(s_robot))
    # one parallel map over different tasks: _call(fn, *args), one task per worker call
    factors = (
        mass_factors(nominal.n_joints, cfg.mass_error, np.random.default_rng(s_mass))
        if cfg.compliance_cases
        else None
    )
    tasks: list[tuple[Any, ...]] = [
        (_scenario, nominal, true, cfg, scen, designs, q_val, s, factors)
        for scen, s in zip(cfg.scenarios, s_acq.spawn(len(cfg.scenarios)), strict=True)
    ]
    if cfg.experiment.enabled:
        tasks.append((_experiment, nominal, true, cfg, designs, q_val["region"], s_exp))
    q_mc = {
        "region": q_val["region"][: cfg.mc_region],
        "workspace": q_val["workspace"][: cfg.mc_workspace],
    }
    sim_mc = cfg.scenario_simulation(cfg.scenarios[-1])
    tasks += [
        (_mc_robot, nominal, sim_mc, designs, q_mc, cfg.methods, s) for s in s_mc.spawn(cfg.robots)
    ]
    results = parallel_map(
        _call,
        tasks,
        jobs=cfg.jobs,
        chunk=1,
        on_done=lambda k: report(f"calibrating: {k}/{len(tasks)} tasks done", first_steps + k),
    )
    n_scen = len(cfg.scenarios)
    scenarios = {so.scenario: so for so in results[:n_scen]}
    tol = tol_out[0] if with_tol else None
    tolerance = None if isinstance(tol, str) else tol
    experiment = results[n_scen] if cfg.experiment.enabled else None
    mc_results = results[n_scen + int(cfg.experiment.enabled) :]
    montecarlo = _collect_montecarlo(mc_results, cfg.columns) if mc_results else None
    return StudyResult(
        config=cfg,
        nominal=nominal,
        true=true,
        designs=designs,
        scenarios=scenarios,
        experiment=experiment,
        montecarlo=montecarlo,
        tolerance=tolerance,
        tolerance_note=tol if isinstance(tol, str) else "",
    )
