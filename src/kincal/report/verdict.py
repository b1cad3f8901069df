"""The study's verdict against the requirement: typed records of numbers, and the sentences.

Every verdict uses one metric per requirement: the **largest** error norm over the validation
poses (position [mm] and orientation [deg]), as the paper's 4 x 4 arrays (Fig. 7, Fig. 11)
show; the simulated experiment is judged the same way (its mean is shown only beside the
paper's). The records hold numbers only; whether a number meets the requirement, and every
sentence of the verdict (:func:`verdict_text`), is computed from them each time, so a record
built with other numbers reads differently (PASS becomes FAIL). Nothing in the text holds
regardless of the numbers.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from kincal.report.agreement import group_label, group_of, method_groups, tolerance_text
from kincal.report.labels import SCENARIO_LABELS
from kincal.report.numbers import PER_METRE_MM, finite
from kincal.report.statistics import CalibrationSummary, pose_statistics
from kincal.study import (
    ACQUISITIONS,
    TOLERANCE_FIXTURE,
    VALIDATION_SETS,
    Requirement,
    StudyResult,
)

__all__ = [
    "EXACT_DEG",
    "EXACT_MM",
    "Comparison",
    "ComplianceVerdict",
    "ExperimentVerdict",
    "FixtureComparison",
    "GeometricCheck",
    "MonteCarloVerdict",
    "RegionCell",
    "Summaries",
    "ToleranceVerdict",
    "Verdict",
    "verdict",
    "verdict_text",
]

Number = float | None
#: ``summaries[scenario][acquisition][column]``
Summaries = Mapping[str, Mapping[str, Mapping[str, CalibrationSummary]]]
FIXTURES: tuple[str, ...] = ("clustering", "arbitrary")
#: an exact recovery of the pure geometric case: every calibrated error below these
EXACT_MM = 1e-6
EXACT_DEG = 1e-6
_WHERE = {"region": "working region", "workspace": "whole workspace"}
_ACQ_NAME = {
    "standard": "the standard calibration",
    "clustering": "the clustering fixture",
    "arbitrary": "the arbitrary fixture",
}


@dataclass(frozen=True)
class RegionCell:
    """One model's largest errors on one validation set (None: not finite or not converged)."""

    position_max_mm: Number
    orientation_max_deg: Number


@dataclass(frozen=True)
class FixtureComparison:
    """A fixture's largest errors beside the standard calibration's."""

    position_max_mm: Number
    orientation_max_deg: Number
    standard_over_fixture: Number
    standard_is: str

    def to_json(self) -> dict[str, object]:
        return {
            "position_max_mm": self.position_max_mm,
            "orientation_max_deg": self.orientation_max_deg,
            "standard_over_fixture": self.standard_over_fixture,
            "standard_is": self.standard_is,
        }


@dataclass(frozen=True)
class Comparison:
    """The standard calibration against each fixture on one validation set (max norms)."""

    method: str
    standard_position_max_mm: Number
    standard_orientation_max_deg: Number
    fixtures: Mapping[str, FixtureComparison]

    def to_json(self) -> dict[str, object]:
        out: dict[str, object] = {
            "method": self.method,
            "standard_position_max_mm": self.standard_position_max_mm,
            "standard_orientation_max_deg": self.standard_orientation_max_deg,
        }
        out.update({acq: fc.to_json() for acq, fc in self.fixtures.items()})
        return out


@dataclass(frozen=True)
class GeometricCheck:
    """The pure geometric scenario: largest calibrated errors over every data set, method and
    validation pose, and whether every identification converged."""

    position_max_mm: Number
    orientation_max_deg: Number
    all_converged: bool

    @property
    def recovered(self) -> bool:
        """Every method converged and every error is below :data:`EXACT_MM` / :data:`EXACT_DEG`."""
        p, o = self.position_max_mm, self.orientation_max_deg
        return (
            self.all_converged
            and p is not None
            and o is not None
            and (p < EXACT_MM and o < EXACT_DEG)
        )


@dataclass(frozen=True)
class MonteCarloVerdict:
    """Counts over the K virtual robots, for one identification method.

    Attributes
    ----------
    robots : int
    method : str
    fixture_beats_standard : mapping
        ``[validation_set][fixture]``: robots on which the fixture's largest position error is
        below the standard calibration's.
    meets : mapping
        ``[validation_set][acquisition]``: robots on which the requirement is met (largest
        position and orientation errors).
    """

    robots: int
    method: str
    label: str
    fixture_beats_standard: Mapping[str, Mapping[str, int]]
    meets: Mapping[str, Mapping[str, int]]

    def to_json(self) -> dict[str, object]:
        return {
            "robots": self.robots,
            "method": self.method,
            "label": self.label,
            "fixture_beats_standard_robots": {
                k: dict(v) for k, v in self.fixture_beats_standard.items()
            },
            "meets_requirement_robots": {k: dict(v) for k, v in self.meets.items()},
        }


@dataclass(frozen=True)
class ExperimentVerdict:
    """The simulated experiment after calibration with one method: the largest errors as the
    motion capture measures them and against the true base, and the means (paper Fig. 11)."""

    method: str
    label: str
    poses: int
    measured: RegionCell
    true: RegionCell
    measured_position_mean_mm: Number
    true_position_mean_mm: Number


@dataclass(frozen=True)
class ComplianceVerdict:
    """Geometry + joint compliance identified beside geometry only (non-geometric scenario).

    Attributes
    ----------
    method : str
        The method of the compliance cases (their first).
    geometric : mapping of str to RegionCell
        ``[acquisition]``: the geometric-only calibration with ``method``, working region.
    cases : mapping
        ``[case][acquisition]``: :class:`RegionCell` of each case of
        :data:`kincal.study.COMPLIANCE_CASES` that ran, working region.
    labels : mapping of str to str
        Each case's label.
    left_out : tuple of str
        Compliances not identified, each with its reason.
    poorly_determined : mapping of str to tuple of str
        ``[acquisition]``: compliances of the exact-masses case whose standard error exceeds
        half their true value (the simulation's ``1 / k``).
    """

    method: str
    geometric: Mapping[str, RegionCell]
    cases: Mapping[str, Mapping[str, RegionCell]]
    labels: Mapping[str, str]
    left_out: tuple[str, ...]
    poorly_determined: Mapping[str, tuple[str, ...]] = dataclasses.field(default_factory=dict)

    def to_json(self) -> dict[str, object]:
        return {
            "method": self.method,
            "geometric_only_region": {a: dataclasses.asdict(c) for a, c in self.geometric.items()},
            "cases_region": {
                k: {a: dataclasses.asdict(c) for a, c in v.items()} for k, v in self.cases.items()
            },
            "labels": dict(self.labels),
            "left_out": list(self.left_out),
            "poorly_determined": {a: list(v) for a, v in self.poorly_determined.items()},
        }


@dataclass(frozen=True)
class ToleranceVerdict:
    """The Table 2 fixture's required slot tolerance (kincal.fixture.tolerance).

    ``sentence`` is :meth:`kincal.fixture.tolerance.ToleranceLimit.sentence` of the study's
    :func:`~kincal.fixture.tolerance.required_tolerance`; ``found`` is False when no
    tolerance studied meets the requirement.
    """

    sentence: str
    found: bool
    robots: int
    method: str
    position_mm: Number
    rotation_deg: Number
    linear_vs_exact: Number

    def to_json(self) -> dict[str, object]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Verdict:
    """The verdict of the study against the requirement: the numbers behind every sentence.

    Attributes
    ----------
    scenario : str
        The main scenario.
    requirement : Requirement
        The limits (SI); :meth:`meets` checks a cell against them.
    methods : tuple of str
        The identification methods.
    region, workspace : mapping
        ``[acquisition][column]``: :class:`RegionCell` of the main scenario.
    standard_vs_fixture : mapping of str to Comparison
        ``"region"`` and ``"workspace"``, for the first method.
    geometric : GeometricCheck or None
    montecarlo : MonteCarloVerdict or None
    experiment : ExperimentVerdict or None
    compliance : ComplianceVerdict or None
    tolerance : ToleranceVerdict or None
    tolerance_note : str
        Why the fixture tolerance was not computed when the study asked for it ("" otherwise).
    """

    scenario: str
    requirement: Requirement
    methods: tuple[str, ...]
    region: Mapping[str, Mapping[str, RegionCell]]
    workspace: Mapping[str, Mapping[str, RegionCell]]
    standard_vs_fixture: Mapping[str, Comparison]
    geometric: GeometricCheck | None
    montecarlo: MonteCarloVerdict | None
    experiment: ExperimentVerdict | None
    compliance: ComplianceVerdict | None = None
    tolerance: ToleranceVerdict | None = None
    tolerance_note: str = ""

    @property
    def requirement_position_mm(self) -> float:
        return self.requirement.position_limit * PER_METRE_MM

    @property
    def requirement_orientation_deg(self) -> float:
        return math.degrees(self.requirement.orientation_limit)

    def meets(self, cell: RegionCell) -> bool:
        """Both largest errors within the limits (checked in SI, as :class:`Requirement` does)."""
        p, o = cell.position_max_mm, cell.orientation_max_deg
        if p is None or o is None:
            return False
        return self.requirement.met(p / PER_METRE_MM, o / np.degrees(1.0))

    def all_meet(self, where: str, acquisitions: Sequence[str]) -> bool:
        """Every method of the given acquisitions meets the requirement on ``where``."""
        cells = self.region if where == "region" else self.workspace
        return all(self.meets(cells[a][m]) for a in acquisitions for m in self.methods)

    @property
    def text(self) -> tuple[str, ...]:
        """The verdict in sentences (:func:`verdict_text`)."""
        return verdict_text(self)

    def to_json(self) -> dict[str, object]:
        """The ``verdict`` entry of ``study.json``."""

        def cells(table: Mapping[str, Mapping[str, RegionCell]]) -> dict[str, object]:
            return {
                acq: {
                    col: {**dataclasses.asdict(c), "meets": self.meets(c)}
                    for col, c in cols.items()
                }
                for acq, cols in table.items()
            }

        g = self.geometric
        ex = self.experiment
        return {
            "scenario": self.scenario,
            "requirement_position_mm": self.requirement_position_mm,
            "requirement_orientation_deg": self.requirement_orientation_deg,
            "metric": "largest error norm over the validation poses",
            "region": cells(self.region),
            "workspace": cells(self.workspace),
            "fixture_methods_meet_requirement": self.all_meet("region", FIXTURES),
            "standard_meets_requirement": self.all_meet("region", ("standard",)),
            "standard_vs_fixture": {k: c.to_json() for k, c in self.standard_vs_fixture.items()},
            "geometric_max_position_error_mm": None if g is None else g.position_max_mm,
            "geometric_max_orientation_error_deg": None if g is None else g.orientation_max_deg,
            "geometric_recovered": None if g is None else g.recovered,
            "montecarlo": None if self.montecarlo is None else self.montecarlo.to_json(),
            "experiment": None
            if ex is None
            else {
                "method": ex.method,
                "poses": ex.poses,
                "measured": {**dataclasses.asdict(ex.measured), "meets": self.meets(ex.measured)},
                "true": {**dataclasses.asdict(ex.true), "meets": self.meets(ex.true)},
                "measured_position_mean_mm": ex.measured_position_mean_mm,
                "true_position_mean_mm": ex.true_position_mean_mm,
            },
            "compliance": None if self.compliance is None else self.compliance.to_json(),
            "tolerance": None if self.tolerance is None else self.tolerance.to_json(),
            **({"tolerance_note": self.tolerance_note} if self.tolerance_note else {}),
            "text": list(self.text),
        }


# -- building the record -------------------------------------------------------------------------
def _nan(v: Number) -> float:
    return float("nan") if v is None else float(v)


def compare(
    acquisitions: Mapping[str, Mapping[str, CalibrationSummary]], method: str, vs: str
) -> Comparison:
    """The standard calibration against each fixture on validation set ``vs``."""

    def get(acq: str, part: str) -> float:
        st = acquisitions[acq][method].validation[vs]
        return _nan((st.position if part == "position" else st.orientation).norm_max)

    s = get("standard", "position")
    fixtures = {}
    for acq in FIXTURES:
        f = get(acq, "position")
        tiny = max(abs(s), abs(f)) < EXACT_MM
        fixtures[acq] = FixtureComparison(
            position_max_mm=finite(f),
            orientation_max_deg=finite(get(acq, "orientation")),
            standard_over_fixture=finite(s / f) if f > 0 else None,
            standard_is="equal (both ~0)" if tiny else ("worse" if s > f else "better"),
        )
    return Comparison(
        method=method,
        standard_position_max_mm=finite(s),
        standard_orientation_max_deg=finite(get("standard", "orientation")),
        fixtures=fixtures,
    )


def _cells(
    acqs: Mapping[str, Mapping[str, CalibrationSummary]], columns: Sequence[str], vs: str
) -> dict[str, dict[str, RegionCell]]:
    out: dict[str, dict[str, RegionCell]] = {}
    for acq in ACQUISITIONS:
        out[acq] = {}
        for col in columns:
            cal = acqs[acq][col]
            st = cal.validation[vs]
            ok = cal.success or col == "nom"
            out[acq][col] = RegionCell(
                position_max_mm=st.position.norm_max if ok else None,
                orientation_max_deg=st.orientation.norm_max if ok else None,
            )
    return out


def _geometric(result: StudyResult, summaries: Summaries) -> GeometricCheck | None:
    geo = summaries.get("geometric")
    if geo is None:
        return None
    cals = [geo[a][m] for a in ACQUISITIONS for m in result.config.methods]
    stats = [c.validation[vs] for c in cals for vs in VALIDATION_SETS]
    p = [_nan(st.position.norm_max) for st in stats]
    o = [_nan(st.orientation.norm_max) for st in stats]
    return GeometricCheck(
        position_max_mm=finite(max(p)) if not np.any(np.isnan(p)) else None,
        orientation_max_deg=finite(max(o)) if not np.any(np.isnan(o)) else None,
        all_converged=all(c.success for c in cals),
    )


def _montecarlo(result: StudyResult, method: str) -> MonteCarloVerdict | None:
    mc = result.montecarlo
    if mc is None or method not in mc.columns:
        return None
    c = mc.columns.index(method)
    s = ACQUISITIONS.index("standard")
    req = result.config.requirement
    beats = {
        vs: {
            a: int(
                np.sum(
                    mc.position_max[vs][:, ACQUISITIONS.index(a), c] < mc.position_max[vs][:, s, c]
                )
            )
            for a in FIXTURES
        }
        for vs in VALIDATION_SETS
    }
    meets = {
        vs: {
            a: int(
                np.sum(
                    (mc.position_max[vs][:, k, c] <= req.position_limit)
                    & (mc.orientation_max[vs][:, k, c] <= req.orientation_limit)
                    & mc.success[:, k, c]
                )
            )
            for k, a in enumerate(ACQUISITIONS)
        }
        for vs in VALIDATION_SETS
    }
    groups = method_groups(
        {
            m: np.concatenate(
                [mc.position_max[vs][:, :, k] * PER_METRE_MM for vs in VALIDATION_SETS]
                + [np.degrees(mc.orientation_max[vs][:, :, k]) for vs in VALIDATION_SETS]
            )
            for k, m in enumerate(mc.columns)
            if m != "nom"
        }
    )
    return MonteCarloVerdict(
        robots=mc.robots,
        method=method,
        label=group_label(group_of(groups, method), ("mm", "deg")),
        fixture_beats_standard=beats,
        meets=meets,
    )


def _experiment(result: StudyResult) -> ExperimentVerdict | None:
    ex = result.experiment
    if ex is None:
        return None
    methods = result.config.methods
    stats = {
        m: (pose_statistics(ex.calibrations[m].errors["measured"]),
            pose_statistics(ex.calibrations[m].errors["true"]))
        for m in methods
    }  # fmt: skip
    m0 = methods[0]
    groups = method_groups(
        {
            m: [
                v
                for st in stats[m]
                for v in (st.position.norm_max, st.orientation.norm_max, st.position.norm_mean)
            ]
            for m in methods
        }
    )
    measured, true = stats[m0]
    ok = ex.calibrations[m0].success

    def cell(st_max_p: Number, st_max_o: Number) -> RegionCell:
        return RegionCell(st_max_p if ok else None, st_max_o if ok else None)

    return ExperimentVerdict(
        method=m0,
        label=group_label(group_of(groups, m0), ("mm", "deg")),
        poses=measured.n,
        measured=cell(measured.position.norm_max, measured.orientation.norm_max),
        true=cell(true.position.norm_max, true.orientation.norm_max),
        measured_position_mean_mm=measured.position.norm_mean,
        true_position_mean_mm=true.position.norm_mean,
    )


def _region_cell(cal_success: bool, errors: NDArray[np.float64]) -> RegionCell:
    st = pose_statistics(errors)
    if not cal_success:
        return RegionCell(None, None)
    return RegionCell(st.position.norm_max, st.orientation.norm_max)


def _compliance(result: StudyResult) -> ComplianceVerdict | None:
    so = result.scenarios.get("nongeometric")
    if so is None or not so.compliance:
        return None
    method = result.config.compliance_methods[0]
    geo_method = method if method in result.config.methods else result.config.methods[0]
    geo = {
        a: _region_cell(cal.success, cal.errors["region"])
        for a in ACQUISITIONS
        for cal in (so.acquisitions[a].calibrations[geo_method],)
    }
    cases = {
        k: {
            a: _region_cell(co.acquisitions[a].calibrations[method].success,
                            co.acquisitions[a].calibrations[method].errors["region"])
            for a in ACQUISITIONS
        }
        for k, co in so.compliance.items()
    }  # fmt: skip
    left: dict[str, str] = {}
    for co in so.compliance.values():
        left.update(co.left_out)
    poor: dict[str, tuple[str, ...]] = {}
    comp = so.robot.compliance
    exact = so.compliance.get("exact_masses")
    if exact is not None and comp is not None:
        for a in ACQUISITIONS:
            cal = exact.acquisitions[a].calibrations[method]
            poor[a] = tuple(
                n
                for k, n in enumerate(cal.names)
                if exact.model.is_compliance[exact.model.index(n)]
                and not cal.standard_errors[k] <= 0.5 / comp.stiffness[int(n[1:]) - 1]
            )
    return ComplianceVerdict(
        method=method,
        geometric=geo,
        cases=cases,
        labels={k: co.label for k, co in so.compliance.items()},
        left_out=tuple(f"{n} ({why})" for n, why in sorted(left.items())),
        poorly_determined=poor,
    )


def _tolerance(result: StudyResult) -> ToleranceVerdict | None:
    st = result.tolerance
    if st is None:
        return None
    lim = st.limit
    pos, rot = lim.drawing_values() if lim.found else (None, None)
    rel = [st.check.get(k) for k in ("position_rel_diff", "rotation_rel_diff")]
    rel_f = [float(r) for r in rel if r is not None and math.isfinite(float(r))]
    return ToleranceVerdict(
        sentence=lim.sentence(TOLERANCE_FIXTURE),
        found=lim.found,
        robots=st.robots,
        method=st.method,
        position_mm=pos,
        rotation_deg=rot,
        linear_vs_exact=max(rel_f) if rel_f else None,
    )


def verdict(result: StudyResult, summaries: Summaries) -> Verdict:
    """The verdict of ``result`` from its calibration summaries."""
    cfg = result.config
    main = result.main_scenario
    acqs = summaries[main]
    ref = cfg.methods[0]
    return Verdict(
        scenario=main,
        requirement=cfg.requirement,
        methods=tuple(cfg.methods),
        region=_cells(acqs, cfg.columns, "region"),
        workspace=_cells(acqs, cfg.columns, "workspace"),
        standard_vs_fixture={vs: compare(acqs, ref, vs) for vs in VALIDATION_SETS},
        geometric=_geometric(result, summaries),
        montecarlo=_montecarlo(result, ref) if main == "nongeometric" else None,
        experiment=_experiment(result),
        compliance=_compliance(result),
        tolerance=_tolerance(result),
        tolerance_note=result.tolerance_note,
    )


# -- the sentences -------------------------------------------------------------------------------
def _pf(flag: bool) -> str:
    return "PASS" if flag else "FAIL"


def _g(v: Number, unit: str) -> str:
    return "n/a (not converged)" if v is None else f"{v:.3g} {unit}"


def _against(v: Number, limit: float, unit: str) -> str:
    """``"1.12 mm > 1 mm"`` or ``"0.854 mm <= 1 mm"``."""
    if v is None:
        return f"n/a (not converged; limit {limit:.3g} {unit})"
    return f"{v:.3g} {unit} {'<=' if v <= limit else '>'} {limit:.3g} {unit}"


def _cell_numbers(v: Verdict, cell: RegionCell) -> str:
    return (
        f"{_against(cell.position_max_mm, v.requirement_position_mm, 'mm')}, "
        f"{_against(cell.orientation_max_deg, v.requirement_orientation_deg, 'deg')}"
    )


def _worst(cells: Sequence[RegionCell]) -> RegionCell:
    def top(vals: list[Number]) -> Number:
        return None if any(x is None for x in vals) else max(x for x in vals if x is not None)

    return RegionCell(
        top([c.position_max_mm for c in cells]), top([c.orientation_max_deg for c in cells])
    )


def _methods_label(v: Verdict, table: Mapping[str, Mapping[str, RegionCell]]) -> str:
    """The label of the first method's group, from the numbers of ``table`` (every acquisition)."""
    groups = method_groups(
        {
            m: [x for a in ACQUISITIONS for x in (table[a][m].position_max_mm,
                                                   table[a][m].orientation_max_deg)]
            for m in v.methods
        }
    )  # fmt: skip
    return group_label(group_of(groups, v.methods[0]), ("mm", "deg"))


def _acquisition_clause(v: Verdict, where: str, acq: str) -> str:
    table = v.region if where == "region" else v.workspace
    cells = [table[acq][m] for m in v.methods]
    ok = [m for m in v.methods if v.meets(table[acq][m])]
    bad = [m for m in v.methods if m not in ok]
    name = _ACQ_NAME[acq]
    worst = _worst(cells)
    if not bad:
        return f"{name} meets it with every method (largest errors {_cell_numbers(v, worst)})"
    if not ok:
        return f"{name} fails it with every method (largest errors {_cell_numbers(v, worst)})"
    return (
        f"{name} meets it with {', '.join(m.upper() for m in ok)} but fails it with "
        f"{', '.join(m.upper() for m in bad)} (largest errors {_cell_numbers(v, worst)})"
    )


def _where_sentence(v: Verdict, where: str) -> str:
    table = v.region if where == "region" else v.workspace
    n_ok = sum(all(v.meets(table[a][m]) for m in v.methods) for a in ACQUISITIONS)
    head = (
        f"{_pf(n_ok == len(ACQUISITIONS))}: {_WHERE[where]}, {SCENARIO_LABELS[v.scenario]}: "
        f"{n_ok} of {len(ACQUISITIONS)} acquisitions meet the requirement with every method"
    )
    clauses = "; ".join(_acquisition_clause(v, where, a) for a in ACQUISITIONS)
    text = f"{head}: {clauses}."
    any_ok = any(v.meets(table[a][m]) for a in ACQUISITIONS for m in v.methods)
    if not any_ok:
        pos: list[tuple[float, str, str]] = [
            (float(x), a, m)
            for a in ACQUISITIONS
            for m in v.methods
            if (x := table[a][m].position_max_mm) is not None
        ]
        lim = v.requirement_position_mm
        if pos and all(p > lim for p, _, _ in pos):
            p, a, m = min(pos)
            text += (
                f" Nothing meets {lim:.3g} mm over the {_WHERE[where]}: the smallest largest "
                f"position error is {p:.3g} mm ({_ACQ_NAME[a]}, {m.upper()})."
            )
        else:
            text += f" No calibration meets the requirement over the {_WHERE[where]}."
    return text


def _comparison_sentence(v: Verdict, vs: str) -> str:
    comp = v.standard_vs_fixture[vs]
    parts = []
    for a in FIXTURES:
        fc = comp.fixtures[a]
        ratio = (
            ""
            if fc.standard_over_fixture is None
            else f", {fc.standard_over_fixture:.3g} times the fixture's error"
        )
        parts.append(
            f"{_g(fc.position_max_mm, 'mm')} with the {a} fixture "
            f"(the standard calibration is {fc.standard_is}{ratio})"
        )
    label = _methods_label(v, v.region if vs == "region" else v.workspace)
    where = "Inside the working region" if vs == "region" else "Over the whole workspace"
    return (
        f"{where}, largest position error with {label}: standard "
        f"{_g(comp.standard_position_max_mm, 'mm')} against " + "; ".join(parts) + "."
    )


def _share(k: int, n: int) -> str:
    """``"only 5 of 16 robots (31 %)"`` ("only" below half), ``"all 16 robots (100 %)"`` or
    ``"none of the 16 robots (0 %)"``."""
    if n and k == n:
        return f"all {n} robots (100 %)"
    if k == 0:
        return f"none of the {n} robots (0 %)"
    return f"{'only ' if 2 * k < n else ''}{k} of {n} robots ({100.0 * k / n:.0f} %)"


def _montecarlo_sentences(v: Verdict) -> list[str]:
    mc = v.montecarlo
    if mc is None or mc.robots == 0:
        return []
    out = []
    for vs in VALIDATION_SETS:
        beats = mc.fixture_beats_standard[vs]
        out.append(
            f"Monte Carlo, {_WHERE[vs]}, largest position error per robot with {mc.label}: "
            f"the clustering fixture beats the standard calibration on "
            f"{_share(beats['clustering'], mc.robots)}, the arbitrary fixture on "
            f"{_share(beats['arbitrary'], mc.robots)}."
        )
        meets = mc.meets[vs]
        everyone = all(meets[a] == mc.robots for a in ACQUISITIONS)
        out.append(
            f"{_pf(everyone)}: Monte Carlo, {_WHERE[vs]}, with {mc.label}: the requirement "
            "is met on "
            + ", ".join(f"{_share(meets[a], mc.robots)} with {_ACQ_NAME[a]}" for a in ACQUISITIONS)
            + "."
        )
    return out


def _experiment_sentence(v: Verdict) -> list[str]:
    ex = v.experiment
    if ex is None:
        return []
    m_ok, t_ok = v.meets(ex.measured), v.meets(ex.true)
    if m_ok and t_ok:
        what = "meets the requirement, as the motion capture measures it and against the true base"
    elif not m_ok and not t_ok:
        what = "fails the requirement, as the motion capture measures it and against the true base"
    elif m_ok:
        what = (
            "meets the requirement as the motion capture measures it but fails it against "
            "the true base"
        )
    else:
        what = (
            "fails the requirement as the motion capture measures it but meets it against "
            "the true base"
        )
    return [
        f"{_pf(m_ok and t_ok)}: the simulated experiment ({ex.poses} validation poses, "
        f"calibrated with {ex.label}) {what}. Largest errors measured: {_cell_numbers(v, ex.measured)}; against the true "
        f"base: {_cell_numbers(v, ex.true)}. (The mean position error, the number the paper "
        f"reports, is {_g(ex.measured_position_mean_mm, 'mm')} measured and "
        f"{_g(ex.true_position_mean_mm, 'mm')} true; the verdict uses the largest.)"
    ]


def _geometric_sentence(v: Verdict) -> list[str]:
    g = v.geometric
    if g is None:
        return []
    nums = (
        f"the largest calibrated error over all validation poses, in the working region and "
        f"over the whole workspace, is {_g(g.position_max_mm, 'mm')} and "
        f"{_g(g.orientation_max_deg, 'deg')}"
    )
    if g.recovered:
        return [
            f"PASS: pure geometric errors: every identification method recovers the model from "
            f"every data set; {nums} (below {tolerance_text(['mm'], EXACT_MM)} and "
            f"{tolerance_text(['deg'], EXACT_DEG)})."
        ]
    why = "" if g.all_converged else "not every identification converged; "
    return [
        f"FAIL: pure geometric errors: the identification does not recover the model exactly "
        f"from every data set; {why}{nums} (an exact recovery is below "
        f"{tolerance_text(['mm'], EXACT_MM)} and {tolerance_text(['deg'], EXACT_DEG)})."
    ]


def _lower(a: RegionCell, b: RegionCell) -> bool:
    """``a``'s largest position error below ``b``'s (both converged)."""
    return (
        a.position_max_mm is not None
        and b.position_max_mm is not None
        and a.position_max_mm < b.position_max_mm
    )


def _compliance_sentences(v: Verdict) -> list[str]:
    c = v.compliance
    if c is None:
        return []
    out = []
    m = c.method.upper()
    exact = c.cases.get("exact_masses")
    if exact is not None:
        better = [a for a in ACQUISITIONS if _lower(exact[a], c.geometric[a])]
        meet = [a for a in ACQUISITIONS if v.meets(exact[a])]
        ok = len(better) == len(ACQUISITIONS) and len(meet) == len(ACQUISITIONS)
        parts = "; ".join(
            f"{_ACQ_NAME[a]} {_g(c.geometric[a].position_max_mm, 'mm')} -> "
            f"{_cell_numbers(v, exact[a])}"
            for a in ACQUISITIONS
        )
        out.append(
            f"{_pf(ok)}: working region, geometric + compliance identified ({m}, the "
            f"simulation's masses) against geometric only, largest errors: {parts}; "
            f"{len(better)} of {len(ACQUISITIONS)} acquisitions lower, {len(meet)} of "
            f"{len(ACQUISITIONS)} within the requirement."
        )
    wrong = c.cases.get("wrong_masses")
    if wrong is not None and exact is not None:
        meet = [a for a in ACQUISITIONS if v.meets(wrong[a])]
        still = [a for a in ACQUISITIONS if _lower(wrong[a], c.geometric[a])]
        parts = "; ".join(
            f"{_ACQ_NAME[a]} {_g(wrong[a].position_max_mm, 'mm')} (exact masses "
            f"{_g(exact[a].position_max_mm, 'mm')})"
            for a in ACQUISITIONS
        )
        ok = len(meet) == len(ACQUISITIONS) and len(still) == len(ACQUISITIONS)
        out.append(
            f"{_pf(ok)}: {c.labels['wrong_masses']} ({m}), working region, largest position "
            f"errors: {parts}; {len(still)} of {len(ACQUISITIONS)} still below geometric "
            f"only, {len(meet)} of {len(ACQUISITIONS)} within the requirement."
        )
    floor = c.cases.get("rigid_floor")
    if floor is not None:
        parts = ", ".join(
            f"{_ACQ_NAME[a]} {_g(floor[a].position_max_mm, 'mm')}" for a in ACQUISITIONS
        )
        out.append(
            f"What remains is measurement and encoder noise on m poses: {c.labels['rigid_floor']} "
            f"({m}, the same poses and noise draws) reaches {parts} in the working region."
        )
    if c.left_out:
        out.append("Compliances left out of the identification: " + "; ".join(c.left_out) + ".")
    poor = {a: ns for a, ns in c.poorly_determined.items() if ns}
    if poor:
        out.append(
            "Poorly determined by the data (standard error above half the true compliance), "
            "their effect on the tool near the noise: "
            + "; ".join(f"{_ACQ_NAME[a]} {', '.join(ns)}" for a, ns in poor.items())
            + "."
        )
    return out


def _tolerance_sentence(v: Verdict) -> list[str]:
    t = v.tolerance
    if t is None:
        return [f"Fixture tolerance not computed: {v.tolerance_note}."] if v.tolerance_note else []
    check = (
        ""
        if t.linear_vs_exact is None
        else f", the linearisation within {100.0 * t.linear_vs_exact:.2g} % of full calibrations"
    )
    head = "Fixture tolerance" if t.found else "FAIL: fixture tolerance"
    return [
        f"{head}: {t.sentence}, for 95 % of {t.robots} virtual robots to meet "
        f"{v.requirement_position_mm:.3g} mm and {v.requirement_orientation_deg:.3g} deg in "
        f"its working region ({t.method} calibration on the nominal slot poses{check})."
    ]


def verdict_text(v: Verdict) -> tuple[str, ...]:
    """The verdict in sentences, each computed from the numbers of ``v``.

    Each sentence that judges starts with PASS or FAIL; the requirement is checked on the
    largest errors everywhere, the experiment included.
    """
    text = _geometric_sentence(v)
    text += [_where_sentence(v, vs) for vs in VALIDATION_SETS]
    text += [_comparison_sentence(v, vs) for vs in VALIDATION_SETS]
    text += _montecarlo_sentences(v)
    text += _experiment_sentence(v)
    text += _compliance_sentences(v)
    text += _tolerance_sentence(v)
    return tuple(text)
