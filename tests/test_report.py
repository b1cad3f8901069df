"""The study report: study.json numbers, figures' numbers, HTML structure, written files."""

import base64
import dataclasses
import html as html_mod
import io
import json
import math
import re
import shlex
import shutil
from html.parser import HTMLParser
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from typer.testing import CliRunner

from kincal import __version__
from kincal.cli import app as cli_app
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
    render_html,
    study_document,
    study_json_text,
    write_report,
)
from kincal.report.commands import study_command
from kincal.report.data import fig7_groups, figure_names
from kincal.report.figures import DISPLAY_DPI, MAX_WIDTH_IN, MIN_FONT_PT, png_bytes, render_figures
from kincal.report.figures import figure as report_figure
from kincal.report.markdown import with_results
from kincal.robots import aria
from kincal.spatial import pose_error
from kincal.study import ACQUISITIONS, ExperimentConfig, StudyConfig, run_study

MM, DEG = 1e3, 180.0 / math.pi
STUDY_DOC = Path(__file__).resolve().parent.parent / "docs" / "study.md"
runner = CliRunner()
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def default_report(tmp_path_factory):
    """The default study of `kincal study` (non-geometric errors on, 16 Monte Carlo robots,
    the numbers docs/study.md states), written out (figures at 40 dpi: fast, same numbers)."""
    result = run_study(StudyConfig())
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
              "OLS", "OPT1", "OPT2", "OLS - true", "OPT1 - true", "OPT2 - true",
              "region: requirement", "workspace: requirement"}  # fmt: skip
    # methods shown as one where they agree (kincal.report.agreement): a label column
    group = re.compile(r"(OLS|OPT1|OPT2)( = (OLS|OPT1|OPT2))*( \(agree to [^)]*\)| - true)?")
    for th in p.th:
        assert th in labels or group.fullmatch(th) or re.search(r"\[[^\]]+\]", th), th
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
    assert len(per) == mc["robots"] == 16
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


# -- methods shown once, readable figures, contents, commands, docs ------------------------------
def _shifted(result, scen: str, acq: str, col: str, shift_m: float):
    """A copy of ``result`` whose ``col`` model of (scen, acq) errs ``shift_m`` more on x."""
    so = result.scenarios[scen]
    ao = so.acquisitions[acq]
    cal = ao.calibrations[col]
    errors = {k: v + np.array([shift_m, 0, 0, 0, 0, 0]) for k, v in cal.errors.items()}
    ao2 = dataclasses.replace(
        ao, calibrations={**ao.calibrations, col: dataclasses.replace(cal, errors=errors)}
    )
    so2 = dataclasses.replace(so, acquisitions={**so.acquisitions, acq: ao2})
    return dataclasses.replace(result, scenarios={**result.scenarios, scen: so2})


def test_identical_methods_collapse_and_differing_ones_do_not(default_report) -> None:
    """At the defaults OLS, OPT1 and OPT2 agree to 1e-5 mm in every Fig. 7 array: the figure
    has two columns (NOM and 'OLS = OPT1 = OPT2'), the tables one row per acquisition, and
    study.json still holds every method. With OPT2 moved by 1e-5 m (0.01 mm) on one data set
    that array shows OPT2 apart (three columns) and the tables give it its own row."""
    result, out, doc = default_report
    name = "fig7_nongeometric_arbitrary_position"
    assert doc["figures"][name]["method_groups"] == [["ols", "opt1", "opt2"]]
    assert np.array(doc["figures"][name]["data"]).shape[1] == 4  # every method kept
    assert set(doc["scenarios"]["nongeometric"]["acquisitions"]["arbitrary"]["methods"]) == {
        "nom", "ols", "opt1", "opt2"}  # fmt: skip
    fig = figure_fig7(result, "nongeometric", "arbitrary", "position")
    titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert titles == ["NOM", "OLS = OPT1 = OPT2\n(agree to 1e-5 mm)"]
    html_text = (out / "report.html").read_text(encoding="utf-8")
    assert "OLS = OPT1 = OPT2 (agree to 1e-5 mm and 1e-5 deg here)" in html_text
    shifted = _shifted(result, "nongeometric", "arbitrary", "opt2", 1e-5)
    assert fig7_groups(shifted, "nongeometric", "arbitrary", "position") == (
        ("ols", "opt1"), ("opt2",))  # fmt: skip
    assert fig7_groups(shifted, "nongeometric", "standard", "position") == (
        ("ols", "opt1", "opt2"),)  # fmt: skip
    fig = figure_fig7(shifted, "nongeometric", "arbitrary", "position")
    titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert titles == ["NOM", "OLS = OPT1\n(agree to 1e-5 mm)", "OPT2"]
    sdoc = study_document(shifted)
    images = {n: (out / f["file"]).read_bytes() for n, f in doc["figures"].items()}
    text = render_html(sdoc, images, dpi=40)
    assert '<td class="l">arbitrary</td><td class="l">OPT2</td>' in text
    assert '<td class="l">standard</td><td class="l">OPT2</td>' not in text


def test_figures_are_readable_at_their_displayed_size(default_report) -> None:
    """Every figure is at most 11 in wide and every text in it at least 9 pt; report.html shows
    each PNG at DISPLAY_DPI (100) CSS px per figure inch (its width/height attributes: the PNG's
    pixels times 100 / dpi), so 9 pt is 12.5 CSS px whatever --dpi."""
    result, out, doc = default_report
    from matplotlib.text import Text

    for name in doc["figures"]:
        fig = report_figure(result, name)
        fig.draw_without_rendering()
        assert fig.get_figwidth() <= MAX_WIDTH_IN + 1e-9, name
        sizes = [t.get_fontsize() for t in fig.findobj(Text) if t.get_text().strip()]
        assert sizes and min(sizes) >= MIN_FONT_PT, (name, min(sizes))
    text = (out / "report.html").read_text(encoding="utf-8")
    imgs = re.findall(r'<img alt="[^"]*" width="(\d+)" height="(\d+)" src="data:image/png;base64,'
                      r'([^"]+)"', text)  # fmt: skip
    assert len(imgs) == len(doc["figures"])
    for w, h, b64 in imgs:
        img = matplotlib.image.imread(io.BytesIO(base64.b64decode(b64)), format="png")
        assert int(w) == round(img.shape[1] * DISPLAY_DPI / 40)
        assert int(h) == round(img.shape[0] * DISPLAY_DPI / 40)
        assert int(w) <= MAX_WIDTH_IN * DISPLAY_DPI <= 1168  # the page column: 1200 - 2 x 16 px


def test_table_of_contents_links_every_section(default_report) -> None:
    """A table of contents at the top links every h2 and h3 by its id; every in-page link
    points at an existing id."""
    _, out, _ = default_report
    text = (out / "report.html").read_text(encoding="utf-8")
    nav = text.index('<nav class="toc" id="contents">')
    assert nav < text.index("<section")
    ids = set(re.findall(r'id="([^"]+)"', text))
    headings = re.findall(r'<h[23] id="([^"]+)">', text)
    links = re.findall(r'href="#([^"]+)"', text)
    assert len(headings) >= 15 and set(headings) <= set(links)
    assert set(links) <= ids


def _commands(text: str) -> list[str]:
    return [html_mod.unescape(c) for c in re.findall(r'<code class="command">(.*?)</code>', text)]


def _fake_study(result, seen: list, source: Path | None = None):
    """Stand-ins for run_study and write_report of kincal.cli.study: record the configuration
    the command built, return the module's study, copy its written report (no re-render)."""

    def run(cfg, *, progress=None, robot=None):
        seen.append(cfg)
        return result

    def write(res, out, *, progress=None, dpi=100, jobs=1):
        if source is not None:
            shutil.copytree(source, out, dirs_exist_ok=True)
        out = Path(out)
        return {"report": out / "report.html", "json": out / "study.json"}

    return run, write


def test_the_reports_commands_run(default_report, tmp_path, monkeypatch) -> None:
    """Every command report.html prints runs from inside the report folder and exits 0:
    calibrate on the Table 2 data set (its parameters are Table 3's), validate, report; and the
    reproduce command builds exactly this study's configuration (the study engine replaced by
    the module's result: a study's study.json is a function of its configuration, tested
    above)."""
    import kincal.report
    import kincal.study

    result, out, doc = default_report
    folder = tmp_path / "kincal-study"
    shutil.copytree(out, folder)
    cmds = _commands((folder / "report.html").read_text(encoding="utf-8"))
    assert [c.split()[:2] for c in cmds] == [["kincal", "calibrate"], ["kincal", "validate"],
                                             ["kincal", "report"], ["kincal", "study"]]  # fmt: skip
    monkeypatch.chdir(folder)
    for cmd in cmds[:3]:
        res = runner.invoke(cli_app, shlex.split(cmd)[1:])
        assert res.exit_code == 0, (cmd, res.output)
    model = load_robot(folder / "calibration/model.yaml")
    table3 = doc["scenarios"]["nongeometric"]["acquisitions"]["arbitrary"]["table3"]
    # model.yaml holds calibrate's best method (the converged one passing the gate with the
    # lowest cost): compare with that method's Table 3 column
    best = json.loads((folder / "calibration/calibration.json").read_text())["best_method"]
    for row in table3:
        scale = MM if row["unit"] == "mm" else DEG
        assert model.parameter(row["name"]) * scale == pytest.approx(row[best], abs=1e-6)
    assert (folder / "calibration/report.html").is_file()
    seen: list = []
    run, write = _fake_study(result, seen)
    monkeypatch.setattr(kincal.study, "run_study", run)  # imported by the command when run
    monkeypatch.setattr(kincal.report, "write_report", write)
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(cli_app, shlex.split(cmds[3])[1:])
    assert res.exit_code == 0, res.output
    assert seen[0].to_dict() == result.config.to_dict()


@pytest.mark.parametrize(
    "cfg",
    [
        StudyConfig(seed=7, robots=3, methods=("ols", "opt2"), jobs=1, n_region=50,
                    n_workspace=50, mc_region=50, mc_workspace=50,
                    experiment=ExperimentConfig(enabled=False)),
        StudyConfig(nongeometric=False, robots=0, n_region=150, n_workspace=150, mc_region=100,
                    mc_workspace=100),
        StudyConfig(robots=1, simulation=dataclasses.replace(
            StudyConfig().simulation,
            compliance=StudyConfig().simulation.compliance.scaled(2.5))),
    ],
)  # fmt: skip
def test_study_command_reproduces_the_configuration(cfg, tmp_path, monkeypatch) -> None:
    """The printed `kincal study` command of a configuration the options reach builds exactly
    that configuration when run; one the options cannot reach (fewer optimiser starts) gets no
    command, and the report says so."""
    import kincal.report
    import kincal.study

    cmd = study_command(cfg, aria())
    assert cmd is not None and cmd.startswith("kincal study")
    seen: list = []

    class Stop(Exception):
        pass

    def run(c, *, progress=None, robot=None):
        seen.append(c)
        raise Stop  # the configuration is what is checked: no study

    monkeypatch.setattr(kincal.study, "run_study", run)  # imported by the command when run
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(cli_app, shlex.split(cmd)[1:])
    assert isinstance(res.exception, Stop), res.output
    assert seen and seen[0].to_dict() == cfg.to_dict(), cmd
    assert study_command(dataclasses.replace(cfg, pose_starts=1), aria()) is None
    assert study_command(cfg, aria().with_parameters({"d1": 0.3})) is None


def _doc_commands(md: str) -> list[str]:
    lines = []
    for block in re.findall(r"```bash\n(.*?)```", md, re.S):
        for line in block.splitlines():
            words = shlex.split(line, comments=True)
            if words:
                lines.append(words)
    return lines


def test_study_doc_numbers_are_generated_from_study_json(default_report) -> None:
    """docs/study.md's results section is what scripts/study_doc.py generates from the default
    study's study.json now (regenerate with `python scripts/study_doc.py`), and its verdict
    sentences are the report's. The doc names the library versions it was generated with, so a
    failure in another environment than constraints.txt's says so."""
    _, out, doc = default_report
    text = STUDY_DOC.read_text(encoding="utf-8")
    env = doc["environment"]
    libs = ", ".join(f"{k} {env[k]}" for k in ("numpy", "scipy", "numba", "llvmlite"))
    assert libs in text, (
        f"docs/study.md was generated with other libraries than these ({libs}): install "
        "constraints.txt's versions (scripts/_venv.sh does) or regenerate it on purpose"
    )
    assert with_results(text, doc) == text, "docs/study.md is stale: run scripts/study_doc.py"
    assert f"numpy {env['numpy']}" in (out / "report.html").read_text(encoding="utf-8")
    for sentence in doc["verdict"]["text"]:
        assert f"* {sentence}" in text


def test_the_docs_commands_run(default_report, tmp_path, monkeypatch) -> None:
    """Every command docs/study.md prints in a bash block runs, in order, in a fresh folder
    (cd included) and exits 0; `kincal study` with the study engine replaced by the module's
    study (its configuration checked: the bare command is the default study)."""
    import kincal.report
    import kincal.study

    result, out, _ = default_report
    seen: list = []
    run, write = _fake_study(result, seen, source=out)
    monkeypatch.setattr(kincal.study, "run_study", run)  # imported by the command when run
    monkeypatch.setattr(kincal.report, "write_report", write)
    monkeypatch.chdir(tmp_path)
    cmds = _doc_commands(STUDY_DOC.read_text(encoding="utf-8"))
    assert sum(w[:2] == ["kincal", "calibrate"] for w in cmds) == 1
    for words in cmds:
        if words[0] == "cd":
            monkeypatch.chdir(Path.cwd() / words[1])
            continue
        assert words[0] == "kincal", words
        res = runner.invoke(cli_app, words[1:])
        assert res.exit_code == 0, (words, res.output)
    assert seen[0].to_dict() == StudyConfig().to_dict()
    assert (seen[1].seed, seen[1].robots, seen[1].methods) == (7, 4, ("ols", "opt2"))


CHROMIUM = Path("/usr/bin/chromium")
PROBE = """<script>
(function(){var d=document.documentElement,imgs=Array.prototype.slice.call(document.images),
min=1e9,els=document.body.getElementsByTagName('*');
for(var i=0;i<els.length;i++){var e=els[i];var own=false;
for(var j=0;j<e.childNodes.length;j++){var n=e.childNodes[j];
if(n.nodeType===3&&n.textContent.trim()){own=true;break;}}
if(own&&e.getClientRects().length){var s=parseFloat(getComputedStyle(e).fontSize);
if(s<min)min=s;}}
var shown=imgs.filter(function(x){return x.getClientRects().length>0;});
var probe=document.createElement('pre');probe.id='probe';
probe.textContent=JSON.stringify({scrollWidth:d.scrollWidth,innerWidth:window.innerWidth,
height:d.scrollHeight,images:imgs.length,
decoded:imgs.filter(function(x){return x.complete&&x.naturalWidth>0;}).length,
shown:shown.length,
shrunk:shown.filter(function(x){return x.width<parseInt(x.getAttribute('width'));}).length,
minFontPx:min});document.body.appendChild(probe);})();
</script>"""


@pytest.mark.skipif(not CHROMIUM.exists(), reason="Debian's chromium is not installed "
                    "(/usr/bin/chromium; apt-get install chromium)")  # fmt: skip
def test_study_report_in_headless_chromium(default_report, tmp_path) -> None:
    """In headless chromium at 1280 px: every image decodes, the page is no wider than the
    window, no shown figure is shrunk below its natural size (so its 9 pt text stays >= 12.5 CSS
    px) and no text of the page is below 12 px (9 pt)."""
    import subprocess

    _, out, _ = default_report
    probed = tmp_path / "probed.html"
    text = (out / "report.html").read_text(encoding="utf-8")
    probed.write_text(text.replace("</body>", PROBE + "</body>"), encoding="utf-8")
    cmd = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}", "--dump-dom",
           "--window-size=1280,4000", probed.as_uri()]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=180, check=False)
    m = re.search(r'<pre id="probe">(.*?)</pre>', res.stdout, re.S)
    assert m, res.stderr[-2000:]
    got = json.loads(m.group(1).replace("&quot;", '"'))
    assert got["innerWidth"] == 1280
    assert got["scrollWidth"] <= got["innerWidth"], got
    assert got["images"] == got["decoded"] == len(default_report[2]["figures"]), got
    assert got["shown"] >= 10 and got["shrunk"] == 0, got
    assert got["minFontPx"] >= 12.0, got


def test_figures_drawn_on_a_reused_canvas_are_the_new_figures_bytes(default_report) -> None:
    """render_figures draws the Fig. 7 arrays of as many columns on one figure in turn (its
    axes, lines and ticks reused): every PNG is byte for byte the one a new figure gives."""
    result, _, _ = default_report
    names = figure_names(result)
    assert sum(n.startswith("fig7_") for n in names) > 2
    fresh = [png_bytes(report_figure(result, n), 40) for n in names]
    assert render_figures(result, names, 40) == fresh
