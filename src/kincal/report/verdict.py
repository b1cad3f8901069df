"""The study's verdict against the requirement, as a typed record with the numbers behind it."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from kincal.report.numbers import PER_METRE_MM, finite
from kincal.report.statistics import CalibrationSummary
from kincal.study import ACQUISITIONS, VALIDATION_SETS, StudyResult

__all__ = ["Comparison", "FixtureComparison", "RegionCell", "Summaries", "Verdict", "verdict"]

Number = float | None
#: ``summaries[scenario][acquisition][column]``
Summaries = Mapping[str, Mapping[str, Mapping[str, CalibrationSummary]]]
FIXTURES: tuple[str, ...] = ("clustering", "arbitrary")


@dataclass(frozen=True)
class RegionCell:
    """One model of one acquisition in the working region: largest errors, requirement met."""

    position_max_mm: Number
    orientation_max_deg: Number
    meets: bool

    def to_json(self) -> dict[str, object]:
        return {
            "position_max_mm": self.position_max_mm,
            "orientation_max_deg": self.orientation_max_deg,
            "meets": self.meets,
        }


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
class Verdict:
    """The verdict of the main scenario against the requirement, and its text.

    Attributes
    ----------
    scenario : str
        The main scenario.
    requirement_position_mm, requirement_orientation_deg : float
        The limits.
    region : mapping
        ``region[acquisition][column]``: :class:`RegionCell`.
    fixture_methods_meet_requirement, standard_meets_requirement : bool
        Every identification method of the fixtures (of the standard acquisition) meets it.
    standard_vs_fixture : mapping of str to Comparison
        ``"region"`` and ``"workspace"``, for the first method.
    geometric_max_position_error_mm, geometric_max_orientation_error_deg : float or None
        Largest calibrated errors of the pure geometric scenario.
    text : tuple of str
        The verdict in sentences.
    """

    scenario: str
    requirement_position_mm: float
    requirement_orientation_deg: float
    region: Mapping[str, Mapping[str, RegionCell]]
    fixture_methods_meet_requirement: bool
    standard_meets_requirement: bool
    standard_vs_fixture: Mapping[str, Comparison]
    geometric_max_position_error_mm: Number
    geometric_max_orientation_error_deg: Number
    text: tuple[str, ...]

    def to_json(self) -> dict[str, object]:
        """The ``verdict`` entry of ``study.json``."""
        return {
            "scenario": self.scenario,
            "requirement_position_mm": self.requirement_position_mm,
            "requirement_orientation_deg": self.requirement_orientation_deg,
            "region": {
                acq: {col: cell.to_json() for col, cell in cols.items()}
                for acq, cols in self.region.items()
            },
            "fixture_methods_meet_requirement": self.fixture_methods_meet_requirement,
            "standard_meets_requirement": self.standard_meets_requirement,
            "standard_vs_fixture": {k: c.to_json() for k, c in self.standard_vs_fixture.items()},
            "geometric_max_position_error_mm": self.geometric_max_position_error_mm,
            "geometric_max_orientation_error_deg": self.geometric_max_orientation_error_deg,
            "text": list(self.text),
        }


def _or_inf(v: Number) -> float:
    """``v``, or inf for None (and, as always, for 0.0)."""
    return v or float("inf")


def compare(
    acquisitions: Mapping[str, Mapping[str, CalibrationSummary]], method: str, vs: str
) -> Comparison:
    """The standard calibration against each fixture on validation set ``vs``."""

    def get(acq: str, part: str) -> float:
        st = acquisitions[acq][method].validation[vs]
        v = (st.position if part == "position" else st.orientation).norm_max
        return float("nan") if v is None else float(v)

    s = get("standard", "position")
    fixtures = {}
    for acq in FIXTURES:
        f = get(acq, "position")
        tiny = max(abs(s), abs(f)) < 1e-6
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


def verdict(result: StudyResult, summaries: Summaries) -> Verdict:
    """The verdict of ``result`` from its calibration summaries."""
    cfg = result.config
    main = result.main_scenario
    req = cfg.requirement
    lim_p, lim_o = req.position_limit * PER_METRE_MM, math.degrees(req.orientation_limit)
    acqs = summaries[main]
    table: dict[str, dict[str, RegionCell]] = {}
    for acq in ACQUISITIONS:
        table[acq] = {}
        for col in cfg.columns:
            cal = acqs[acq][col]
            st = cal.validation["region"]
            table[acq][col] = RegionCell(
                position_max_mm=st.position.norm_max,
                orientation_max_deg=st.orientation.norm_max,
                meets=cal.meets_requirement["region"],
            )
    fixture_meet = all(table[a][m].meets for a in FIXTURES for m in cfg.methods)
    standard_meet = all(table["standard"][m].meets for m in cfg.methods)
    ref = cfg.methods[0]
    region, workspace = compare(acqs, ref, "region"), compare(acqs, ref, "workspace")
    geo = summaries["geometric"]
    geo_stats = [
        geo[a][m].validation[vs]
        for a in ACQUISITIONS
        for m in cfg.methods
        for vs in VALIDATION_SETS
    ]
    geo_p = max(_or_inf(st.position.norm_max) for st in geo_stats)
    geo_o = max(_or_inf(st.orientation.norm_max) for st in geo_stats)
    text = [
        f"Pure geometric errors: every identification method recovers the model from every "
        f"data set; the largest calibrated error over all validation poses, in the working "
        f"region and over the whole workspace, is {geo_p:.3g} mm and {geo_o:.3g} deg."
    ]
    if main == "nongeometric":
        worst_p = max(_or_inf(table[a][m].position_max_mm) for a in FIXTURES for m in cfg.methods)
        worst_o = max(
            _or_inf(table[a][m].orientation_max_deg) for a in FIXTURES for m in cfg.methods
        )
        text.append(
            f"With non-geometric errors the fixture-based calibrations "
            f"{'meet' if fixture_meet else 'do not all meet'} the requirement ({lim_p:.3g} mm, "
            f"{lim_o:.3g} deg) in the working region: their largest errors there are "
            f"{worst_p:.3g} mm and {worst_o:.3g} deg. The whole-workspace (standard) "
            f"calibration {'meets' if standard_meet else 'does not meet'} it there "
            f"({region.standard_position_max_mm:.3g} mm, "
            f"{region.standard_orientation_max_deg:.3g} deg)."
        )
        for comp, where in (
            (region, "Inside the working region"),
            (workspace, "Over the whole workspace"),
        ):
            parts = [
                f"{comp.fixtures[a].position_max_mm:.3g} mm with the {a} fixture "
                f"(the standard calibration is {comp.fixtures[a].standard_is}, "
                f"{comp.fixtures[a].standard_over_fixture:.3g} times the fixture's error)"
                for a in FIXTURES
            ]
            text.append(
                f"{where} ({ref.upper()}, largest position error): standard "
                f"{comp.standard_position_max_mm:.3g} mm against " + "; ".join(parts) + "."
            )
        mc = result.montecarlo
        if mc is not None and mc.columns.count(ref):
            c = mc.columns.index(ref)
            s = ACQUISITIONS.index("standard")
            frac = {
                a: float(
                    np.mean(
                        mc.position_max["region"][:, ACQUISITIONS.index(a), c]
                        < mc.position_max["region"][:, s, c]
                    )
                )
                for a in FIXTURES
            }
            text.append(
                f"Over {mc.robots} virtual robots the fixture's largest error in the working "
                f"region is below the standard calibration's on {frac['arbitrary']:.0%} of the "
                f"robots (arbitrary choice) and {frac['clustering']:.0%} (clustering)."
            )
    return Verdict(
        scenario=main,
        requirement_position_mm=lim_p,
        requirement_orientation_deg=lim_o,
        region=table,
        fixture_methods_meet_requirement=bool(fixture_meet),
        standard_meets_requirement=bool(standard_meet),
        standard_vs_fixture={"region": region, "workspace": workspace},
        geometric_max_position_error_mm=finite(geo_p),
        geometric_max_orientation_error_deg=finite(geo_o),
        text=tuple(text),
    )
