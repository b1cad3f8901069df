"""The study report's verdict (kincal.report.verdict) and the method agreement it uses
(kincal.report.agreement): every sentence computed from the numbers of typed records."""

import dataclasses

import numpy as np
import pytest

from kincal.report.agreement import AGREE_TOL, group_label, method_groups, tolerance_text
from kincal.report.verdict import (
    Comparison,
    ComplianceVerdict,
    ExperimentVerdict,
    FixtureComparison,
    GeometricCheck,
    MonteCarloVerdict,
    RegionCell,
    ToleranceVerdict,
    Verdict,
)
from kincal.study import ACQUISITIONS, Requirement

METHODS = ("ols", "opt1", "opt2")


def _table(p_mm: dict[str, float], o_deg: float = 0.15) -> dict[str, dict[str, RegionCell]]:
    return {a: {m: RegionCell(p_mm[a], o_deg) for m in ("nom", *METHODS)} for a in ACQUISITIONS}


def _comparison(table: dict[str, dict[str, RegionCell]]) -> Comparison:
    s = table["standard"]["ols"].position_max_mm
    fixtures = {}
    for a in ("clustering", "arbitrary"):
        f = table[a]["ols"].position_max_mm
        fixtures[a] = FixtureComparison(f, 0.1, s / f, "worse" if s > f else "better")
    return Comparison("ols", s, 0.15, fixtures)


def _verdict(**changes) -> Verdict:
    """A verdict with the default study's numbers (docs/study.md, seed 2024), changed."""
    region = _table({"standard": 0.954, "clustering": 0.854, "arbitrary": 0.527})
    workspace = _table({"standard": 2.31, "clustering": 1.76, "arbitrary": 5.35})
    v = Verdict(
        scenario="nongeometric",
        requirement=Requirement(),
        methods=METHODS,
        region=region,
        workspace=workspace,
        standard_vs_fixture={"region": _comparison(region), "workspace": _comparison(workspace)},
        geometric=GeometricCheck(5.5e-8, 5.0e-9, True),
        montecarlo=MonteCarloVerdict(
            robots=16,
            method="ols",
            label="OLS = OPT1 = OPT2 (agree to 1e-5 mm and 1e-5 deg here)",
            fixture_beats_standard={
                "region": {"clustering": 5, "arbitrary": 16},
                "workspace": {"clustering": 15, "arbitrary": 0},
            },
            meets={
                "region": {"standard": 16, "clustering": 16, "arbitrary": 16},
                "workspace": {"standard": 0, "clustering": 0, "arbitrary": 0},
            },
        ),
        experiment=ExperimentVerdict(
            method="ols",
            label="OLS",
            poses=30,
            measured=RegionCell(1.12, 0.404),
            true=RegionCell(2.0, 0.235),
            measured_position_mean_mm=0.457,
            true_position_mean_mm=1.53,
        ),
    )
    return dataclasses.replace(v, **changes)


def _split(t: str) -> tuple[str, str]:
    """(PASS, FAIL or "", the sentence without the flag)."""
    return (t[:4], t[6:]) if t.startswith(("PASS: ", "FAIL: ")) else ("", t)


def _find(v: Verdict, start: str) -> str:
    return next(_split(t)[1] for t in v.text if _split(t)[1].startswith(start))


def _flag(v: Verdict, start: str) -> str:
    return next(_split(t)[0] for t in v.text if _split(t)[1].startswith(start))


def test_experiment_is_judged_on_its_maximum_and_flips() -> None:
    """The experiment's mean (0.457 mm) is within 1 mm but its largest measured error (1.12 mm)
    and true error (2.0 mm) are not: FAIL, with both numbers against the limit. Below 1 mm in
    both: PASS; measured below and true above: the sentence says which; back: FAIL again."""
    v = _verdict()
    assert _flag(v, "the simulated experiment") == "FAIL"
    s = _find(v, "the simulated experiment")
    assert "1.12 mm > 1 mm" in s and "2 mm > 1 mm" in s and "0.457 mm" in s
    ok = dataclasses.replace(
        v.experiment, measured=RegionCell(0.9, 0.404), true=RegionCell(0.95, 0.235)
    )
    good = _verdict(experiment=ok)
    assert _flag(good, "the simulated experiment") == "PASS"
    assert "0.9 mm <= 1 mm" in _find(good, "the simulated experiment")
    mixed = _verdict(experiment=dataclasses.replace(ok, true=RegionCell(2.0, 0.235)))
    assert _flag(mixed, "the simulated experiment") == "FAIL"
    assert "measures it but fails it against the true base" in _find(
        mixed, "the simulated experiment"
    )
    assert _verdict(experiment=v.experiment).text == v.text
    assert v.to_json()["experiment"]["measured"]["meets"] is False
    assert good.to_json()["experiment"]["measured"]["meets"] is True


def test_orientation_alone_fails_the_experiment() -> None:
    """A position within 1 mm with an orientation above 0.662 deg fails (both parts judged)."""
    ex = dataclasses.replace(
        _verdict().experiment, measured=RegionCell(0.5, 0.7), true=RegionCell(0.5, 0.2)
    )
    v = _verdict(experiment=ex)
    assert _flag(v, "the simulated experiment") == "FAIL"
    assert "0.7 deg > 0.662 deg" in _find(v, "the simulated experiment")


def test_nothing_meets_1mm_over_the_workspace_is_stated_and_retracted() -> None:
    """Every whole-workspace maximum above 1 mm: 'Nothing meets 1 mm over the whole workspace'
    with the best number; one calibration below 1 mm: that sentence is gone and the clause
    names the method that meets it; still FAIL until every acquisition meets it."""
    v = _verdict()
    s = _find(v, "whole workspace")
    assert _flag(v, "whole workspace") == "FAIL"
    assert "Nothing meets 1 mm over the whole workspace" in s and "1.76 mm" in s
    ws = {a: dict(c) for a, c in v.workspace.items()}
    ws["clustering"]["ols"] = RegionCell(0.9, 0.2)
    better = _verdict(workspace=ws)
    s2 = _find(better, "whole workspace")
    assert "Nothing meets" not in s2 and "0 of 3 acquisitions meet" in s2
    assert "the clustering fixture meets it with OLS but fails it with OPT1, OPT2" in s2
    allgood = _verdict(workspace=_table({"standard": 0.5, "clustering": 0.6, "arbitrary": 0.7}))
    assert _flag(allgood, "whole workspace") == "PASS"
    assert "3 of 3 acquisitions meet" in _find(allgood, "whole workspace")


def test_working_region_verdict_flips_with_the_numbers_and_the_requirement() -> None:
    """Working region: PASS at the default numbers; the standard calibration at 1.05 mm: FAIL
    naming it with '1.05 mm > 1 mm'; back at 0.954 mm: PASS. A tighter requirement
    (d = 0.4 mm per axis: a 0.4 mm limit) applied to the same numbers fails it."""
    v = _verdict()
    assert _flag(v, "working region") == "PASS"
    assert v.to_json()["standard_meets_requirement"] is True
    region = {a: dict(c) for a, c in v.region.items()}
    region["standard"] = {m: RegionCell(1.05, 0.15) for m in ("nom", *METHODS)}
    bad = _verdict(region=region)
    assert _flag(bad, "working region") == "FAIL"
    s = _find(bad, "working region")
    assert "the standard calibration fails it with every method (largest errors 1.05 mm > 1 mm" in s
    assert bad.to_json()["standard_meets_requirement"] is False
    assert bad.to_json()["fixture_methods_meet_requirement"] is True
    assert _verdict(region=v.region).text == v.text
    tight = _verdict(requirement=Requirement(position_error_xyz=(0.4e-3, 0.4e-3, 0.4e-3)))
    assert tight.requirement_position_mm == pytest.approx(0.4)
    assert _flag(tight, "working region") == "FAIL"
    assert "0.954 mm > 0.4 mm" in _find(tight, "working region")


def test_geometric_sentence_is_computed() -> None:
    """The pure geometric sentence (unconditional before) says 'recovers' only when every
    method converged and every error is below 1e-6 mm / 1e-6 deg."""
    assert _flag(_verdict(), "pure geometric") == "PASS"
    assert "recovers the model" in _find(_verdict(), "pure geometric")
    for g in (GeometricCheck(2e-6, 5e-9, True), GeometricCheck(5e-8, 3e-6, True),
              GeometricCheck(5e-8, 5e-9, False), GeometricCheck(None, 5e-9, True)):  # fmt: skip
        v = _verdict(geometric=g)
        assert _flag(v, "pure geometric") == "FAIL", g
        assert "does not recover the model" in _find(v, "pure geometric")
    assert "not every identification converged" in _find(
        _verdict(geometric=GeometricCheck(5e-8, 5e-9, False)), "pure geometric"
    )


def test_monte_carlo_counts_are_stated_as_they_are() -> None:
    """5 of 16: 'only 5 of 16 robots (31 %)'; 16 of 16: 'all 16 robots'; 0: 'none of the 16
    robots'; the requirement sentence is FAIL unless every robot meets it everywhere."""
    v = _verdict()
    s = _find(v, "Monte Carlo, working region, largest")
    assert "clustering fixture beats the standard calibration on only 5 of 16 robots (31 %)" in s
    assert "arbitrary fixture on all 16 robots (100 %)" in s
    assert "arbitrary fixture on none of the 16 robots (0 %)" in _find(
        v, "Monte Carlo, whole workspace, largest"
    )
    assert _flag(v, "Monte Carlo, working region, with") == "PASS"
    assert _flag(v, "Monte Carlo, whole workspace, with") == "FAIL"
    mc = dataclasses.replace(
        v.montecarlo,
        fixture_beats_standard={**v.montecarlo.fixture_beats_standard,
                                "region": {"clustering": 12, "arbitrary": 16}},
        meets={**v.montecarlo.meets, "region": {"standard": 15, "clustering": 16,
                                                "arbitrary": 16}},
    )  # fmt: skip
    v2 = _verdict(montecarlo=mc)
    assert "on 12 of 16 robots (75 %)" in _find(v2, "Monte Carlo, working region, largest")
    assert _flag(v2, "Monte Carlo, working region, with") == "FAIL"
    assert "15 of 16 robots (94 %) with the standard calibration" in _find(
        v2, "Monte Carlo, working region, with"
    )


def test_every_judging_sentence_starts_with_pass_or_fail() -> None:
    """Sentences that compare with the requirement start with PASS or FAIL; the others
    (comparisons, counts) carry numbers; no sentence is the same for other numbers."""
    v = _verdict()
    for t in v.text:
        if "requirement" in t:
            assert t.startswith(("PASS: ", "FAIL: ")), t
        assert any(ch.isdigit() for ch in t), t
    other = _verdict(
        region=_table({"standard": 0.3, "clustering": 0.2, "arbitrary": 0.1}),
        workspace=_table({"standard": 0.4, "clustering": 0.3, "arbitrary": 0.2}),
        geometric=GeometricCheck(2e-6, 5e-9, True),
        montecarlo=dataclasses.replace(
            v.montecarlo,
            fixture_beats_standard={"region": {"clustering": 1, "arbitrary": 2},
                                    "workspace": {"clustering": 3, "arbitrary": 4}},
            meets={vs: {a: 7 for a in ACQUISITIONS} for vs in ("region", "workspace")},
        ),
        experiment=dataclasses.replace(v.experiment, measured=RegionCell(0.3, 0.1),
                                       true=RegionCell(0.4, 0.1), measured_position_mean_mm=0.2,
                                       true_position_mean_mm=0.25),
    )  # fmt: skip
    other = dataclasses.replace(
        other,
        standard_vs_fixture={"region": _comparison(other.region),
                             "workspace": _comparison(other.workspace)},
    )  # fmt: skip
    assert len(other.text) == len(v.text)
    for a, b in zip(v.text, other.text, strict=True):
        assert a != b, a


def test_method_groups_agree_to_the_tolerance_and_nothing_else() -> None:
    """Numbers within AGREE_TOL (1e-5; it was 1e-6, see its comment) of each other form one
    group; 2 AGREE_TOL apart they do not; a NaN or None never agrees; the label names the group
    and the tolerance."""
    assert AGREE_TOL == 1e-5
    rng = np.random.default_rng(11)
    base = rng.normal(size=50)
    close = base + rng.uniform(-0.4 * AGREE_TOL, 0.4 * AGREE_TOL, size=50)
    far = base.copy()
    far[17] += 2 * AGREE_TOL
    assert method_groups({"ols": base, "opt1": close, "opt2": base}) == (("ols", "opt1", "opt2"),)
    assert method_groups({"ols": base, "opt1": far, "opt2": close}) == (("ols", "opt2"), ("opt1",))
    nan = base.copy()
    nan[0] = np.nan
    assert method_groups({"ols": nan, "opt1": nan}) == (("ols",), ("opt1",))
    assert method_groups({"ols": [None, 1.0], "opt1": [None, 1.0]}) == (("ols",), ("opt1",))
    assert method_groups({"ols": base, "opt1": base[:-1]}) == (("ols",), ("opt1",))
    assert group_label(("ols", "opt1", "opt2")) == "OLS = OPT1 = OPT2 (agree to 1e-5 mm here)"
    assert group_label(("opt2",)) == "OPT2"
    assert tolerance_text(["mm", "deg"]) == "1e-5 mm and 1e-5 deg"


def _compliance(exact: dict[str, float], wrong: dict[str, float]) -> ComplianceVerdict:
    """A compliance record: geometry only at the default study's region maxima."""
    geo = {"standard": 0.974, "clustering": 0.854, "arbitrary": 0.527}
    return ComplianceVerdict(
        method="ols",
        geometric={a: RegionCell(geo[a], 0.15) for a in ACQUISITIONS},
        cases={
            "exact_masses": {a: RegionCell(exact[a], 0.05) for a in ACQUISITIONS},
            "wrong_masses": {a: RegionCell(wrong[a], 0.05) for a in ACQUISITIONS},
            "rigid_floor": {a: RegionCell(0.15, 0.03) for a in ACQUISITIONS},
        },
        labels={
            "exact_masses": "geometric + compliance identified (the simulation's masses)",
            "wrong_masses": "geometric + compliance identified, masses wrong by 20 %",
            "rigid_floor": "noise floor: the same arm without compliance, geometric only",
        },
        left_out=("c1 (carries no gravity torque)",),
    )


def test_compliance_sentences_flip_with_the_numbers() -> None:
    """Compliance below geometry only and within 1 mm everywhere: PASS with 'X mm -> Y mm';
    one acquisition no lower than geometry only (0.6 mm against 0.527 mm): FAIL and '2 of 3
    acquisitions lower'; the wrong-masses case above 1 mm: FAIL naming the number; no record:
    no sentence. The noise floor and the left-out compliances are stated."""
    ok = {"standard": 0.2, "clustering": 0.15, "arbitrary": 0.21}
    v = _verdict(compliance=_compliance(ok, ok))
    head = "working region, geometric + compliance identified"
    assert _flag(v, head) == "PASS"
    s = _find(v, head)
    assert "the standard calibration 0.974 mm -> 0.2 mm <= 1 mm" in s
    assert "3 of 3 acquisitions lower" in s
    assert _flag(v, "geometric + compliance identified, masses wrong by 20 %") == "PASS"
    assert "0.15 mm" in _find(v, "What remains is measurement and encoder noise")
    assert "c1 (carries no gravity torque)" in _find(v, "Compliances left out")
    worse = _verdict(compliance=_compliance({**ok, "arbitrary": 0.6}, ok))
    assert _flag(worse, head) == "FAIL"
    assert "2 of 3 acquisitions lower" in _find(worse, head)
    bad_m = _verdict(compliance=_compliance(ok, {**ok, "clustering": 1.2}))
    assert _flag(bad_m, "geometric + compliance identified, masses wrong") == "FAIL"
    s = _find(bad_m, "geometric + compliance identified, masses wrong")
    assert "the clustering fixture 1.2 mm" in s and "2 of 3 within the requirement" in s
    assert not any("compliance" in t for t in _verdict().text)
    assert not any(t.startswith("Poorly determined") for t in v.text)
    poor = dataclasses.replace(v.compliance, poorly_determined={"arbitrary": ("c3", "c4")})
    assert "the arbitrary fixture c3, c4" in _find(_verdict(compliance=poor), "Poorly determined")
    assert v.to_json()["compliance"]["cases_region"]["exact_masses"]["standard"] == {
        "position_max_mm": 0.2,
        "orientation_max_deg": 0.05,
    }


def test_tolerance_sentence_is_stated_and_fails_when_nothing_meets() -> None:
    """The tolerance record's sentence appears as given, with its robot count; a study where
    no tolerance meets the requirement reads FAIL."""
    t = ToleranceVerdict(
        sentence="the Table 2 fixture must be made to +-0.13 mm / +-0.068 deg per slot",
        found=True, robots=100, method="linear", position_mm=0.13, rotation_deg=0.068,
        linear_vs_exact=0.014,
    )  # fmt: skip
    v = _verdict(tolerance=t)
    s = _find(v, "Fixture tolerance")
    assert t.sentence in s and "95 % of 100 virtual robots" in s and "1.4 %" in s
    assert _flag(v, "Fixture tolerance") == ""
    none = dataclasses.replace(t, found=False, sentence="the Table 2 fixture cannot meet it")
    assert _flag(_verdict(tolerance=none), "fixture tolerance") == "FAIL"


def test_tolerance_not_computed_says_why() -> None:
    """When the study asked for the fixture tolerance and could not compute it (the Table 2
    slots do not suit the robot), the report says so with the reason instead of leaving the
    sentence out; study.json carries the note; without a note nothing is said."""
    note = "the Table 2 fixture does not suit ARM: slot 3 is out of reach"
    v = _verdict(tolerance_note=note)
    assert _find(v, "Fixture tolerance not computed") == f"Fixture tolerance not computed: {note}."
    assert v.to_json()["tolerance_note"] == note
    assert "tolerance_note" not in _verdict().to_json()
    assert not any("Fixture tolerance" in t for t in _verdict().text)
