"""``kincal report``: the HTML report of a calibration made by ``kincal calibrate``."""

from __future__ import annotations

import shlex
import warnings
from pathlib import Path

import typer

from kincal._files import write_text
from kincal.cli._common import (
    EXIT_REQUIREMENT,
    check_output_or_fail,
    console,
    escape,
    fail,
    out_file_option,
    warn,
)
from kincal.errors import InputError

#: the requirement defaults (paper sec. 2.4, eq. 3), ``kincal.report.calibration_document``'s
#: DEFAULT_REQUIREMENT_MM / _DEG to 6 decimals (a test checks they agree; repeated so that
#: ``kincal --help`` does not import the report)
DEFAULT_REQUIREMENT_MM = 1.0
DEFAULT_REQUIREMENT_DEG = 0.661996

__all__ = ["report"]


def report(
    cal_dir: Path = typer.Argument(..., help="The --out-dir folder of kincal calibrate."),
    validate: list[Path] | None = typer.Option(
        None, "--validate", help="Held-out dataset CSV the calibration did not see (repeatable)."
    ),
    requirement_mm: float = typer.Option(
        DEFAULT_REQUIREMENT_MM,
        "--requirement-mm",
        help="Position requirement on the held-out errors [mm] (paper sec. 2.4).",
    ),
    requirement_deg: float = typer.Option(
        DEFAULT_REQUIREMENT_DEG,
        "--requirement-deg",
        help="Orientation requirement on the held-out errors [deg] (paper eq. 3).",
    ),
    out: Path | None = out_file_option(
        None, "The HTML file to write (default: CAL_DIR/report.html)."
    ),
    data: Path | None = typer.Option(
        None, "--data", help="The calibration CSV, if it moved (its sha256 must match the record)."
    ),
    robot: str | None = typer.Option(
        None, "--robot", help="The nominal model (built-in name or YAML), if it moved."
    ),
) -> None:
    """Write one self-contained HTML report of a calibration (figures embedded, no network).

    Shows the data (workspace, joint coverage), the identified parameters with both standard
    errors, correlations and identifiability notes, the per-pose errors before and after in the
    paper's Fig. 7 / Fig. 11 form, the fit-quality gate, held-out validation with a PASS/FAIL
    verdict on the maximum and on the 95th percentile, and provenance (files, sha256, versions,
    command lines). Exit 6 when held-out data fail the requirement on the maximum (the report
    is written first). A calibration on marker data (m1_x_m ..) is reported per marker point,
    with the marker offsets and their residuals; rotation errors do not apply and are left out.
    """
    from kincal.dataset import DatasetWarning
    from kincal.report.calibration_document import calibration_report
    from kincal.report.calibration_figures import calibration_figures, render_pngs
    from kincal.report.calibration_html import render_calibration_html

    target = out if out is not None else cal_dir / "report.html"
    check_output_or_fail(target)
    command = ["kincal", "report", str(cal_dir)]
    for v in validate or []:
        command += ["--validate", str(v)]
    command += ["--requirement-mm", f"{requirement_mm:g}", "--requirement-deg",
                f"{requirement_deg:g}", "--out", str(target)]  # fmt: skip
    command += ["--data", str(data)] if data is not None else []
    command += ["--robot", robot] if robot is not None else []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", DatasetWarning)
            rep = calibration_report(
                cal_dir, validate=list(validate or []), requirement_mm=requirement_mm,
                requirement_deg=requirement_deg, data=data, robot=robot,
                command=shlex.join(command),
            )  # fmt: skip
        for w in caught:  # the data files' warnings, as kincal calibrate prints them
            if issubclass(w.category, DatasetWarning):
                warn(str(w.message))
            else:
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        images = render_pngs(calibration_figures(rep))
        write_text(target, render_calibration_html(rep, images))
    except InputError as exc:
        fail(str(exc))
    console.print(f"wrote {escape(str(target))}", highlight=False, soft_wrap=True)
    if rep.verdict is None:
        console.print("no held-out data (--validate): no verdict on the requirement")
        return
    for metric in ("maximum", "95th percentile"):
        console.print(escape(rep.verdict.sentence(metric)), highlight=False, soft_wrap=True)
    if not rep.verdict.passed("maximum"):
        raise typer.Exit(EXIT_REQUIREMENT)
