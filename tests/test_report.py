"""The study report: study.json numbers, figures' numbers, HTML structure, written files."""

import base64
import io
import json
import math
import re
from html.parser import HTMLParser
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from kincal import __version__
from kincal.dataset import read_csv
from kincal.identification import identify
from kincal.io.model_file import load_robot
from kincal.kinematics import forward_kinematics
from kincal.report import (
    COLUMN_LABELS,
    comparison_data,
    fig7_data,
    figure_comparison,
    figure_deflection,
    figure_experiment,
    figure_fig7,
    figure_montecarlo,
    study_json_text,
    write_report,
)
from kincal.robots import aria
from kincal.spatial import pose_error
from kincal.study import ACQUISITIONS, ExperimentConfig, StudyConfig, run_study

MM, DEG = 1e3, 180.0 / math.pi
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def default_report(tmp_path_factory):
    """The default study (non-geometric errors on) with 2 Monte Carlo robots, written out."""
    result = run_study(StudyConfig(robots=2, jobs=2))
    out = tmp_path_factory.mktemp("study")
    paths = write_report(result, out, dpi=40, jobs=2)
    doc = json.loads(paths["json"].read_text(encoding="utf-8"))
    return result, out, doc


class _Collect(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.sections: list[str] = []
        self.h2: list[str] = []
        self.imgs: list[str] = []
        self.links: list[str] = []
        self.th: list[str] = []
        self._in: str | None = None
        self._buf = ""

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "section":
            self.sections.append(a["id"])
        if tag == "img":
            self.imgs.append(a["src"])
        if tag in ("a", "link", "script"):
            self.links.append(a.get("href") or a.get("src") or "")
        if tag in ("h2", "th"):
            self._in, self._buf = tag, ""

    def handle_data(self, data):
        if self._in:
            self._buf += data

    def handle_endtag(self, tag):
        if tag == self._in:
            (self.h2 if tag == "h2" else self.th).append(self._buf.strip())
            self._in = None


def _parse(out: Path) -> tuple[str, _Collect]:
    text = (out / "report.html").read_text(encoding="utf-8")
    p = _Collect()
    p.feed(text)
    return text, p


def test_html_reads_top_down_and_every_image_decodes(default_report) -> None:
    """report.html: the sections in the order of the issue (simulated, verdict, figures,
    tables, settings, files), the version and seed, every figure embedded as a base64 PNG that
    decodes (PNG signature, matplotlib.image.imread), and nothing loaded from elsewhere."""
    _, out, doc = default_report
    text, p = _parse(out)
    assert text.startswith("<!DOCTYPE html>")
    assert p.sections == ["simulated", "verdict", "figures", "tables", "settings", "files"]
    assert p.h2[0].startswith("1. What was simulated") and p.h2[1].startswith("2. Verdict")
    assert f"kincal {__version__}" in text and f"seed {doc['seed']}" in text
    assert len(p.imgs) == len(doc["figures"]) > 10
    for src in p.imgs:
        assert src.startswith("data:image/png;base64,")
        raw = base64.b64decode(src.split(",", 1)[1], validate=True)
        assert raw[:8] == PNG_SIGNATURE
        img = matplotlib.image.imread(io.BytesIO(raw), format="png")
        assert img.ndim == 3 and img.shape[0] > 50 and img.shape[1] > 50
    # the same figures are written as files
    for f in doc["figures"].values():
        assert (out / f["file"]).read_bytes()[:8] == PNG_SIGNATURE
    assert not any(link.startswith(("http:", "https:", "//")) for link in p.links)
    assert "<script" not in text


def test_units_on_every_column_and_axis(default_report) -> None:
    """Every numeric table column names its unit ([mm], [deg], [-]) or is a label column;
    every figure axis label carries a unit in brackets."""
    result, out, _ = default_report
    _, p = _parse(out)
    labels = {"acquisition", "method", "model", "parameter", "unit", "validation", "fixture",
              "setting", "value", "errors", "requirement", "converged", "nominal", "true",
              "OLS", "OPT1", "OPT2", "OLS - true", "OPT1 - true", "OPT2 - true"}  # fmt: skip
    for th in p.th:
        assert th in labels or re.search(r"\[[^\]]+\]", th), th
    categorical = {"acquisition method", "acquisition method, identification algorithm"}
    figs = [figure_comparison(result), figure_montecarlo(result), figure_experiment(result),
            figure_deflection(result)]  # fmt: skip
    figs += [figure_fig7(result, "nongeometric", a, k) for a in ACQUISITIONS
             for k in ("position", "orientation")]  # fmt: skip
    for fig in figs:
        for ax in fig.axes:
            for label in (ax.get_xlabel(), ax.get_ylabel()):
                if label and label not in categorical:
                    assert re.search(r"\[[^\]]+\]", label), label
        assert any(ax.get_ylabel() for ax in fig.axes)


def test_fig7_numbers_match_the_written_files(default_report) -> None:
    """The numbers behind a Fig. 7 array (not its pixels): NOM and OLS columns recomputed from
    the written files alone (validation CSV with true poses, calibration CSV re-identified)
    equal study.json's figure data and fig7_data()."""
    result, out, doc = default_report
    nominal = aria()
    val = read_csv(out / "datasets/nongeometric_validation_region.csv", nominal)
    for acq in ACQUISITIONS:
        for kind, sl, scale in (("position", slice(0, 3), MM), ("orientation", slice(3, 6), DEG)):
            fig = doc["figures"][f"fig7_nongeometric_{acq}_{kind}"]
            data = np.array(fig["data"], dtype=float)
            assert fig["rows"] == ["X", "Y", "Z", "norm"]
            assert fig["columns"] == [COLUMN_LABELS[c] for c in ("nom", "ols", "opt1", "opt2")]
            np.testing.assert_allclose(
                data, fig7_data(result, "nongeometric", acq, kind), atol=1e-12
            )
            calib = read_csv(out / f"datasets/nongeometric_{acq}.csv", nominal)
            ols = identify(nominal, calib, "ols").robot
            for c, model in ((0, nominal), (1, ols)):
                e = pose_error(val.T, forward_kinematics(model, val.q))[:, sl] * scale
                np.testing.assert_allclose(data[:3, c], e.T, atol=1e-9)
                np.testing.assert_allclose(data[3, c], np.linalg.norm(e, axis=1), atol=1e-9)
    # the comparison figure is the max of the norm rows
    comp = comparison_data(result)
    for acq in ACQUISITIONS:
        d = np.array(doc["figures"][f"fig7_nongeometric_{acq}_position"]["data"])
        for c, col in enumerate(("nom", "ols", "opt1", "opt2")):
            assert comp["nongeometric"]["region"][acq][col] == pytest.approx(
                d[3, c].max(), rel=1e-12
            )
            assert doc["figures"]["comparison"]["data"]["nongeometric"]["region"][acq][col] == (
                pytest.approx(d[3, c].max(), rel=1e-12)
            )


def test_every_dataset_reloads_and_recalibrates_to_study_json(default_report) -> None:
    """Each calibration CSV re-loads with read_csv and identify() on it gives the identified
    parameters of study.json's Table 3 (every method, both scenarios, and the experiment)."""
    result, out, doc = default_report
    nominal = aria()
    for scen, s in doc["scenarios"].items():
        for acq, a in s["acquisitions"].items():
            ds = read_csv(out / a["dataset"]["file"], nominal)
            assert len(ds) == a["dataset"]["rows"]
            for m in ("ols", "opt1", "opt2"):
                res = identify(nominal, ds, m)
                got = {n: v for n, v in zip(res.names, res.x, strict=True)}
                for row in a["table3"]:
                    scale = MM if row["unit"] == "mm" else DEG
                    assert got[row["name"]] * scale == pytest.approx(row[m], rel=1e-9, abs=1e-9), (
                        scen, acq, m, row["name"])  # fmt: skip
    ex = doc["experiment"]
    ds = read_csv(out / ex["dataset"]["file"], nominal)
    val = read_csv(out / ex["validation_dataset"]["file"], nominal)
    res = identify(nominal, ds, "ols")
    e = pose_error(val.T, forward_kinematics(res.robot, val.q))
    st = ex["methods"]["ols"]["measured"]
    assert np.mean(np.linalg.norm(e[:, :3], axis=1)) * MM == pytest.approx(
        st["position_mm"]["norm_mean"], rel=1e-9
    )
    true = load_robot(out / "models/true.yaml")
    np.testing.assert_allclose(true.parameters, result.true.parameters, atol=1e-15)


def test_default_nongeometric_verdict_fixture_meets_and_comparison_is_stated(
    default_report,
) -> None:
    """Default non-geometric study: both fixture-based calibrations meet 1 mm / 0.66 deg
    (eq. 3) in the working region with every method; the report states, with numbers,
    whether the whole-workspace (standard) calibration does better or worse there."""
    _, out, doc = default_report
    v = doc["verdict"]
    assert v["scenario"] == "nongeometric" and v["fixture_methods_meet_requirement"] is True
    assert v["requirement_position_mm"] == pytest.approx(1.0)
    assert v["requirement_orientation_deg"] == pytest.approx(0.662, abs=1e-3)
    for acq in ("clustering", "arbitrary"):
        for m in ("ols", "opt1", "opt2"):
            c = v["region"][acq][m]
            assert c["position_max_mm"] < 1.0 and c["orientation_max_deg"] < 0.662 and c["meets"]
    region = v["standard_vs_fixture"]["region"]
    html = (out / "report.html").read_text(encoding="utf-8")
    for acq in ("clustering", "arbitrary"):
        verdict = region[acq]["standard_is"]
        assert verdict in ("better", "worse")
        assert (verdict == "worse") == (
            region["standard_position_max_mm"] > region[acq]["position_max_mm"]
        )
    sentence = next(t for t in v["text"] if t.startswith("Inside the working region"))
    assert f"{region['standard_position_max_mm']:.3g} mm" in sentence
    assert f"{region['arbitrary']['position_max_mm']:.3g} mm" in sentence
    assert ("is worse" in sentence) or ("is better" in sentence)
    import html as html_mod

    assert html_mod.escape(sentence) in html
    # nominal errors are large, calibration reduces them by orders of magnitude
    assert v["region"]["arbitrary"]["nom"]["position_max_mm"] > 10.0


def test_pure_geometric_figures_are_zero_and_nominal_is_not(default_report) -> None:
    """Fig. 7 arrays of the pure geometric scenario: every calibrated column below 1e-6 mm
    (1e-6 deg), the NOM column large (paper sec. 4.4: e_p = 0 when the model is complete)."""
    _, _, doc = default_report
    for acq in ACQUISITIONS:
        for kind in ("position", "orientation"):
            d = np.array(doc["figures"][f"fig7_geometric_{acq}_{kind}"]["data"])
            assert np.max(np.abs(d[:, 1:])) < 1e-6
            assert np.max(d[3, 0]) > 1e-2
    assert doc["verdict"]["geometric_max_position_error_mm"] < 1e-6


def test_summaries_match_the_per_pose_numbers(default_report) -> None:
    """Validation statistics, Monte Carlo summary and experiment reduction factors are what
    their per-pose / per-robot numbers (also in study.json) say."""
    _, _, doc = default_report
    d = np.array(doc["figures"]["fig7_nongeometric_arbitrary_position"]["data"])
    st = doc["scenarios"]["nongeometric"]["acquisitions"]["arbitrary"]["methods"]["ols"]
    st = st["validation"]["region"]["position_mm"]
    assert st["norm_max"] == pytest.approx(d[3, 1].max(), rel=1e-12)
    assert st["norm_rms"] == pytest.approx(np.sqrt(np.mean(d[3, 1] ** 2)), rel=1e-12)
    assert st["x_max_abs"] == pytest.approx(np.abs(d[0, 1]).max(), rel=1e-12)
    mc = doc["montecarlo"]
    per = doc["figures"]["montecarlo"]["data"]["region"]["standard"]["ols"]["position_max_mm"]
    assert len(per) == mc["robots"] == 2
    assert mc["summary"]["region"]["standard"]["ols"]["position_max_mm"]["median"] == (
        pytest.approx(np.median(per), rel=1e-12)
    )
    ex = doc["experiment"]
    f = doc["figures"]["experiment"]["data"]
    before = np.mean(f["nom"]["measured_position_mm"])
    after = np.mean(f["ols"]["measured_position_mm"])
    assert ex["reduction"]["ols"]["measured_position_mean_factor"] == pytest.approx(before / after)
    assert ex["paper"]["reduction_factor"] == 5.0


def test_study_json_is_deterministic_and_has_no_timing(default_report) -> None:
    """Two runs with the same settings give the same study.json text; the written file is
    that text; it holds no timing or date."""
    result, out, _ = default_report
    assert (out / "study.json").read_text(encoding="utf-8") == study_json_text(result)
    cfg = StudyConfig(seed=5, robots=1, n_region=20, n_workspace=20, mc_region=10,
                      mc_workspace=10, pose_starts=1, jobs=2, methods=("ols", "opt2"),
                      experiment=ExperimentConfig(n_validation=5))  # fmt: skip
    a, b = study_json_text(run_study(cfg)), study_json_text(run_study(cfg))
    assert a == b
    text = (out / "study.json").read_text(encoding="utf-8")
    assert "elapsed" not in text and not re.search(r"20\d\d-\d\d-\d\d", text)


def test_files_are_complete_and_no_temporaries_are_left(default_report) -> None:
    """Every file study.json names exists; atomic writes leave no temporary files."""
    _, out, doc = default_report
    names = [f["file"] for f in doc["figures"].values()]
    for s in doc["scenarios"].values():
        names += [a["dataset"]["file"] for a in s["acquisitions"].values()]
        names += list(s["validation_files"].values())
    names += [doc["robot"]["true_model_file"], "report.html"]
    for n in names:
        assert (out / n).is_file(), n
    leftovers = [p for p in out.rglob("*") if p.name.startswith(".") or p.suffix == ".tmp"]
    assert leftovers == []
