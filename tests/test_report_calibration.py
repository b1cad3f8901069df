"""``kincal report CAL_DIR``: the HTML report of a real calibration, on a calibrated virtual ARIA.

A virtual ARIA (1 mm / 0.5 deg off nominal) is measured with noise (0.1 mm, 0.05 deg) at 40
calibration poses, one of them with a gross 5 mm error (CSV line 7), and at 30 held-out poses;
``kincal calibrate`` and ``kincal report`` run through the command line. Checked: the file is
self-contained, holds every section, names the outlier by CSV line, states a verdict computed
from the numbers that flips from PASS to FAIL when the requirement is tightened, refuses data
other than the calibration's, and renders in a headless chromium without overflowing.
"""

from __future__ import annotations

import base64
import csv
import hashlib
import io
import json
import re
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import perturbed_aria, random_joints
from kincal.cli import app
from kincal.dataset import Dataset, dataset_to_csv_text, read_csv
from kincal.io.model_file import dumps_robot, load_robot
from kincal.kinematics import forward_kinematics
from kincal.model import Robot
from kincal.report.calibration_document import (
    DEFAULT_REQUIREMENT_DEG,
    RequirementCheck,
    RequirementVerdict,
    calibration_report,
)
from kincal.report.calibration_figures import (
    DPI,
    MAX_WIDTH_IN,
    MIN_FONT_PT,
    array_rows,
    calibration_figures,
)
from kincal.report.calibration_html import SECTIONS
from kincal.robots import aria
from kincal.spatial import pose_error, transform_from_xyz_rpy

runner = CliRunner()
CHROMIUM = Path("/usr/bin/chromium")
OUTLIER_LINE = 7
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def run(*args: str | Path) -> Any:
    return runner.invoke(app, [str(a) for a in args])


def measured(robot: Robot, q: np.ndarray, rng: np.random.Generator) -> Dataset:
    """Poses of ``robot`` at ``q`` with 0.1 mm / 0.05 deg measurement noise per axis."""
    T = Dataset.simulate(robot, q).T.copy()
    for k in range(T.shape[0]):
        T[k] = T[k] @ transform_from_xyz_rpy(
            rng.normal(0.0, 1e-4, 3), rng.normal(0.0, np.deg2rad(0.05), 3)
        )
    return Dataset(q=q, T=T)


def with_gross_error(text: str, line: int, dx_m: float) -> str:
    rows = list(csv.reader(io.StringIO(text)))
    col = rows[0].index("x_m")
    rows[line - 1][col] = repr(float(rows[line - 1][col]) + dx_m)
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A calibration folder (OLS) of a virtual ARIA, its data and a held-out CSV."""
    rng = np.random.default_rng(20261216)
    root = tmp_path_factory.mktemp("report_cal")
    true = perturbed_aria(rng, length=1e-3, angle=np.deg2rad(0.5))
    q_cal, q_val = random_joints(true, rng, 40), random_joints(true, rng, 30)
    data = root / "cal.csv"
    text = dataset_to_csv_text(measured(true, q_cal, rng), true)
    data.write_text(with_gross_error(text, OUTLIER_LINE, 5e-3), "utf-8")
    heldout = root / "heldout.csv"
    heldout.write_text(dataset_to_csv_text(measured(true, q_val, rng), true), "utf-8")
    out = root / "cal"
    res = run("calibrate", data, "--robot", "aria", "--method", "ols", "--out", out)
    assert res.exit_code == 0, res.output
    return {"root": root, "data": data, "heldout": heldout, "out": out, "stdout": Path(res.output)}


@pytest.fixture(scope="module")
def report_html(calibrated: dict[str, Path]) -> Path:
    """The report with held-out data at the default requirement."""
    res = run("report", calibrated["out"], "--validate", calibrated["heldout"])
    assert res.exit_code == 0, res.output
    path = calibrated["out"] / "report.html"
    assert path.is_file()
    return path


def images_of(text: str) -> list[str]:
    return re.findall(r"<img\b[^>]*\bsrc=\"([^\"]*)\"", text)


def heldout_maxima(calibrated: dict[str, Path]) -> tuple[float, float]:
    """Largest held-out errors of model.yaml [mm], [deg], computed here independently."""
    model = load_robot(calibrated["out"] / "model.yaml")
    ds = read_csv(calibrated["heldout"], model)
    e = pose_error(ds.T, forward_kinematics(model, ds.q))
    return (
        float(np.linalg.norm(e[:, :3], axis=1).max() * 1e3),
        float(np.degrees(np.linalg.norm(e[:, 3:], axis=1).max())),
    )


# -- calibrate's record --------------------------------------------------------------------------
def test_calibrate_records_what_the_report_needs(calibrated: dict[str, Path]) -> None:
    """calibrate records the nominal model (spec, sha256 of the model as used), its command line
    and the correlations, and tells the user how to get the report."""
    rec = json.loads((calibrated["out"] / "calibration.json").read_text("utf-8"))
    nom = rec["nominal_model"]
    assert nom["spec"] == "aria" and nom["builtin"] is True and nom["file"] is None
    assert len(nom["sha256"]) == 64
    assert nom["sha256"] == hashlib.sha256(dumps_robot(aria()).encode()).hexdigest()
    assert rec["command"].startswith("kincal calibrate ") and "--method ols" in rec["command"]
    corr = np.array(rec["results"]["ols"]["correlation"], dtype=float)
    assert corr.shape == (24, 24)
    np.testing.assert_allclose(np.diag(corr), 1.0, atol=1e-12)
    np.testing.assert_allclose(corr, corr.T, atol=1e-12)
    assert "kincal report" in str(calibrated["stdout"])


# -- the document --------------------------------------------------------------------------------
def test_document_numbers(calibrated: dict[str, Path]) -> None:
    """The report's per-pose errors are the nominal and calibrated models' errors on the data,
    the 4 x 4 array's norm column is the norm of its x, y, z columns, and the outlier is the
    row of CSV line 7."""
    rep = calibration_report(calibrated["out"], validate=[calibrated["heldout"]])
    ds = read_csv(calibrated["data"], aria())
    model = load_robot(calibrated["out"] / "model.yaml")
    np.testing.assert_allclose(
        rep.calibration.before, pose_error(ds.T, forward_kinematics(aria(), ds.q))
    )
    np.testing.assert_allclose(
        rep.calibration.after, pose_error(ds.T, forward_kinematics(model, ds.q))
    )
    rows = array_rows(rep.calibration)
    assert [r[0] for r in rows] == [
        "position before", "position after", "orientation before", "orientation after"
    ]  # fmt: skip
    for _, v, _unit in rows:
        np.testing.assert_allclose(v[:, 3], np.linalg.norm(v[:, :3], axis=1))
    assert rows[1][1][:, 3].max() == pytest.approx(
        np.linalg.norm(rep.calibration.after[:, :3], axis=1).max() * 1e3
    )
    assert rep.outlier_labels == (f"line {OUTLIER_LINE}, id '{OUTLIER_LINE - 2}'",)
    assert rep.calibration.labels[rep.calibration.outliers[0]].startswith(f"line {OUTLIER_LINE}")
    assert rep.verdict is not None and rep.verdict.n_poses == 30
    mx_mm, mx_deg = heldout_maxima(calibrated)
    by = {(c.part, c.metric): c.value for c in rep.verdict.checks}
    assert by["position", "maximum"] == pytest.approx(mx_mm, rel=1e-12)
    assert by["orientation", "maximum"] == pytest.approx(mx_deg, rel=1e-12)
    assert {g.name for g in rep.gate} == {"poor_fit", "implausible_parameters", "ill_conditioned"}
    assert all(g.passed for g in rep.gate)
    assert len(rep.parameters) == 24
    assert all(p.standard_error is not None and p.standard_error > 0 for p in rep.parameters)


def test_verdict_sentence_from_the_numbers() -> None:
    """The verdict sentence says PASS or FAIL from the numbers, per metric, and shows them."""
    ok = RequirementVerdict(10, (RequirementCheck("position", "maximum", 0.8, 1.0, "mm"),
                                 RequirementCheck("position", "95th percentile", 0.5, 1.0, "mm")))  # fmt: skip
    assert ok.passed("maximum") and ok.sentence("maximum").startswith("PASS on the maximum")
    assert "0.8 mm <= 1 mm" in ok.sentence("maximum")
    bad = RequirementVerdict(10, (RequirementCheck("position", "maximum", 1.2, 1.0, "mm"),
                                  RequirementCheck("position", "95th percentile", 0.5, 1.0, "mm")))  # fmt: skip
    assert not bad.passed("maximum") and bad.passed("95th percentile")
    assert bad.sentence("maximum").startswith("FAIL on the maximum")
    assert "1.2 mm > 1 mm (over the limit)" in bad.sentence("maximum")
    assert bad.sentence("95th percentile").startswith("PASS")


def test_figures_readable(calibrated: dict[str, Path]) -> None:
    """Every figure fits the page column unscaled and every text in it is at least 9 pt."""
    rep = calibration_report(calibrated["out"], validate=[calibrated["heldout"]])
    figs = calibration_figures(rep)
    assert set(figs) >= {"workspace", "joints", "correlation", "errors_calibration",
                         "errors_heldout_1", "distribution"}  # fmt: skip
    from matplotlib.text import Text

    for name, fig in figs.items():
        fig.draw_without_rendering()  # tick labels exist after a draw
        assert fig.get_figwidth() <= MAX_WIDTH_IN + 1e-9, name
        sizes = [t.get_fontsize() for t in fig.findobj(Text) if t.get_text().strip()]
        assert sizes and min(sizes) >= MIN_FONT_PT, (name, min(sizes))
    assert MAX_WIDTH_IN * DPI <= 1168  # the page column: 1200 px minus 2 x 16 px padding


# -- the HTML file -------------------------------------------------------------------------------
def test_self_contained(report_html: Path) -> None:
    """No network reference; every <img> is a data URI that decodes as a PNG; no script, no
    external style sheet."""
    text = report_html.read_text("utf-8")
    assert "http:" not in text and "https:" not in text
    assert "<script" not in text and "<link" not in text and "@import" not in text
    srcs = images_of(text)
    assert len(srcs) >= 6
    from PIL import Image

    for src in srcs:
        assert src.startswith("data:image/png;base64,")
        png = base64.b64decode(src.split(",", 1)[1], validate=True)
        assert png.startswith(PNG_SIGNATURE)
        with Image.open(io.BytesIO(png)) as im:
            im.verify()


def test_sections_and_contents(report_html: Path, calibrated: dict[str, Path]) -> None:
    """Every section is there with its anchor, listed in the table of contents; the outlier is
    named by CSV line; provenance names the input files with their sha256, both command lines
    and the kincal version."""
    text = report_html.read_text("utf-8")
    for sid, title in SECTIONS:
        assert f'<section id="{sid}">' in text
        assert f'<a href="#{sid}">{title}</a>' in text
    ids = set(re.findall(r'\bid="([^"]+)"', text))
    assert all(h in ids for h in re.findall(r'href="#([^"]+)"', text))
    assert f"line {OUTLIER_LINE}, id &#x27;{OUTLIER_LINE - 2}&#x27;" in text
    rec = json.loads((calibrated["out"] / "calibration.json").read_text("utf-8"))
    assert rec["input"]["sha256"] in text
    held = read_csv(calibrated["heldout"], aria())
    assert str(held.sha256) in text
    assert "kincal calibrate " in text and "kincal report " in text
    for word in ("std. error (scaled)", "std. error (formal)", "Identifiability", "poor_fit",
                 "implausible_parameters", "ill_conditioned", "position before", "orientation after"):  # fmt: skip
        assert word in text


def test_verdict_flips_when_the_requirement_is_tightened(calibrated: dict[str, Path]) -> None:
    """At the default requirement the held-out verdict is PASS; below the measured maximum it is
    FAIL on the maximum (exit 6, report written), with the measured numbers in the sentence."""
    mx_mm, _ = heldout_maxima(calibrated)
    out = calibrated["root"] / "tight.html"
    loose = run("report", calibrated["out"], "--validate", calibrated["heldout"], "--out", out)
    assert loose.exit_code == 0, loose.output
    assert "PASS on the maximum" in out.read_text("utf-8")
    tight_mm = round(mx_mm * 0.9, 4)
    res = run("report", calibrated["out"], "--validate", calibrated["heldout"], "--out", out,
              "--requirement-mm", str(tight_mm))  # fmt: skip
    assert res.exit_code == 6, res.output
    text = out.read_text("utf-8")
    assert "FAIL on the maximum" in text and "PASS on the maximum" not in text
    assert f"position {mx_mm:.3g} mm &gt; {tight_mm:.3g} mm (over the limit)" in text
    assert "FAIL on the maximum" in res.output
    assert f"{DEFAULT_REQUIREMENT_DEG:.3g} deg" in text


def test_no_heldout_no_verdict(calibrated: dict[str, Path]) -> None:
    """Without --validate the report says there is no verdict instead of judging the fit."""
    out = calibrated["root"] / "noval.html"
    res = run("report", calibrated["out"], "--out", out)
    assert res.exit_code == 0, res.output
    text = out.read_text("utf-8")
    assert "no verdict on the requirement" in text
    assert "PASS on" not in text and "FAIL on" not in text


def test_other_data_refused(calibrated: dict[str, Path]) -> None:
    """A calibration CSV that is not the one calibrated (sha256), or the calibration data given as
    held-out (the file itself, or its rows in another file), is refused with exit 2 and nothing
    is written."""
    other = calibrated["root"] / "edited.csv"
    text = calibrated["data"].read_text("utf-8")
    other.write_text(with_gross_error(text, 3, 1e-4), "utf-8")
    out = calibrated["root"] / "refused.html"
    res = run("report", calibrated["out"], "--data", other, "--out", out)
    assert res.exit_code == 2 and "sha256" in res.output and not out.exists()
    res = run("report", calibrated["out"], "--validate", calibrated["data"], "--out", out)
    assert res.exit_code == 2 and "not held-out" in res.output and not out.exists()
    # the same rows in another file (a comment line added, two held-out rows after them): the
    # file's sha256 differs, its rows are calibration rows all the same
    lines = text.splitlines()
    held = calibrated["heldout"].read_text("utf-8").splitlines()
    mixed = calibrated["root"] / "mixed.csv"
    mixed.write_text("\n".join(["# copied", *lines, *held[1:3]]) + "\n", "utf-8")
    res = run("report", calibrated["out"], "--validate", mixed, "--out", out)
    n = len(lines) - 1
    assert res.exit_code == 2 and not out.exists(), res.output
    assert (f"{n} of its {n + 2} rows are rows of the calibration data (line 3 = calibration "
            "line 2, line 4 = calibration line 3") in " ".join(res.output.split())  # fmt: skip


def test_moved_model_file(calibrated: dict[str, Path], tmp_path: Path) -> None:
    """A calibration from a model file: the report finds it by its recorded path; moved, the
    report asks for --robot; another model under --robot is refused (sha256)."""
    model = tmp_path / "nominal.yaml"
    model.write_text(dumps_robot(aria()), "utf-8")
    out = tmp_path / "cal"
    res = run("calibrate", calibrated["data"], "--robot", model, "--method", "ols", "--out", out)
    assert res.exit_code == 0, res.output
    assert run("report", out, "--out", tmp_path / "a.html").exit_code == 0
    moved = tmp_path / "moved.yaml"
    model.rename(moved)
    res = run("report", out, "--out", tmp_path / "b.html")
    assert res.exit_code == 2 and "--robot" in res.output
    assert run("report", out, "--robot", moved, "--out", tmp_path / "b.html").exit_code == 0
    wrong = aria().with_parameters({"d1": aria().parameter("d1") + 1e-3})
    moved.write_text(dumps_robot(wrong), "utf-8")
    res = run("report", out, "--robot", moved, "--out", tmp_path / "c.html")
    assert res.exit_code == 2 and "not the one the calibration used" in res.output


# -- a real browser ------------------------------------------------------------------------------
def chromium(*args: str, tmp: Path) -> subprocess.CompletedProcess[str]:
    cmd = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--no-first-run", f"--user-data-dir={tmp / 'profile'}", *args]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)


PROBE = """<script>
(function(){var d=document.documentElement,imgs=Array.prototype.slice.call(document.images),
min=1e9,els=document.body.getElementsByTagName('*');
for(var i=0;i<els.length;i++){var e=els[i];var own=false;
for(var j=0;j<e.childNodes.length;j++){var n=e.childNodes[j];
if(n.nodeType===3&&n.textContent.trim()){own=true;break;}}
if(own){var s=parseFloat(getComputedStyle(e).fontSize);if(s<min)min=s;}}
var probe=document.createElement('pre');probe.id='probe';
probe.textContent=JSON.stringify({scrollWidth:d.scrollWidth,innerWidth:window.innerWidth,
images:imgs.length,decoded:imgs.filter(function(x){return x.complete&&x.naturalWidth>0;}).length,
scaled:imgs.filter(function(x){return x.naturalWidth>0&&x.width<x.naturalWidth;}).length,
minFontPx:min});document.body.appendChild(probe);})();
</script>"""


@pytest.mark.skipif(not CHROMIUM.exists(), reason="Debian's chromium is not installed "
                    "(/usr/bin/chromium; apt-get install chromium)")  # fmt: skip
def test_headless_chromium(report_html: Path, tmp_path: Path) -> None:
    """In headless chromium at 1280 px: the screenshot is not blank; every image decodes; the page
    is no wider than the window; images are shown unscaled and no text is below 12 px (9 pt)."""
    shot = tmp_path / "report.png"
    res = chromium(f"--screenshot={shot}", "--window-size=1280,4000", report_html.as_uri(),
                   tmp=tmp_path)  # fmt: skip
    assert shot.is_file(), res.stderr[-2000:]
    from PIL import Image

    with Image.open(shot) as im:
        gray = np.asarray(im.convert("L"), dtype=float)
    assert gray.shape == (4000, 1280)
    assert (gray < 200).mean() > 0.01 and gray.std() > 10.0  # text and figures, not a blank page
    probed = tmp_path / "probed.html"
    probed.write_text(report_html.read_text("utf-8").replace("</body>", PROBE + "</body>"), "utf-8")
    res = chromium("--dump-dom", "--window-size=1280,4000", probed.as_uri(), tmp=tmp_path)
    m = re.search(r'<pre id="probe">(.*?)</pre>', res.stdout, re.S)
    assert m, res.stderr[-2000:]
    got = json.loads(m.group(1).replace("&quot;", '"'))
    assert got["innerWidth"] == 1280
    assert got["scrollWidth"] <= got["innerWidth"], got
    assert got["images"] >= 6 and got["decoded"] == got["images"], got
    assert got["scaled"] == 0, got
    assert got["minFontPx"] >= 12.0, got


def test_position_only_with_dropped_parameters(tmp_path: Path) -> None:
    """Position-only data (mm): the parameters position data cannot see are dropped and named in
    the identifiability notes; the error arrays have the two position rows only and the verdict
    judges the position alone."""
    rng = np.random.default_rng(7)
    true = perturbed_aria(rng, length=1e-3, angle=np.deg2rad(0.5))
    files = []
    for name, n in (("cal.csv", 40), ("val.csv", 20)):
        q = random_joints(true, rng, n)
        full = measured(true, q, rng)
        ds = Dataset(q=full.q, T=full.T, has_orientation=False)
        path = tmp_path / name
        path.write_text(dataset_to_csv_text(ds, true, mm=True), "utf-8")
        files.append(path)
    out = tmp_path / "cal"
    res = run("calibrate", files[0], "--robot", "aria", "--method", "ols", "--out", out,
              "--drop-unidentifiable")  # fmt: skip
    assert res.exit_code == 0, res.output
    rep = calibration_report(out, validate=[files[1]])
    assert rep.dropped, "position-only data should leave some of the 24 parameters unidentifiable"
    assert [r[0] for r in array_rows(rep.calibration)] == ["position before", "position after"]
    assert rep.verdict is not None and {c.part for c in rep.verdict.checks} == {"position"}
    res = run("report", out, "--validate", files[1])
    assert res.exit_code == 0, res.output
    text = (out / "report.html").read_text("utf-8")
    assert "Dropped as unidentifiable" in text and all(d in text for d in rep.dropped)
    assert "orientation before" not in text
