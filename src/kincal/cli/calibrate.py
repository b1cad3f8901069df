"""``kincal calibrate`` and ``kincal validate``."""

from __future__ import annotations

import dataclasses
import json
import math
import shlex
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from kincal._files import write_files
from kincal.cli._common import (
    EXIT_NOT_CONVERGED,
    EXIT_POOR_FIT,
    EXIT_REQUIREMENT,
    EXIT_UNIDENTIFIABLE,
    console,
    err_console,
    escape,
    fail,
    legacy_out_option,
    load_robot_or_fail,
    out_dir_option,
    out_dir_or_legacy,
    parse_method,
    robot_line,
    robot_option,
    robot_record,
    sigma_pos_option,
    sigma_rot_option,
    warn,
)
from kincal.errors import IdentifiabilityError, InputError

if TYPE_CHECKING:
    import numpy as np

    from kincal.dataset import Dataset
    from kincal.identification import CalibrationResult
    from kincal.markers import MarkerCalibration, MarkerOutliers
    from kincal.model import Robot
    from kincal.quality import FitQuality

_DEG = 180.0 / math.pi


def _read(data: Path, robot: Robot) -> Dataset:
    from kincal.dataset import DatasetWarning, read_csv

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DatasetWarning)
        try:
            ds = read_csv(data, robot)
        except InputError as exc:
            fail(str(exc))
    for w in caught:
        err_console.print(f"[yellow]warning:[/] {escape(str(w.message))}", highlight=False)
    return ds


def _calibration_rows(model: Robot, ds: Dataset) -> list[tuple[int, int]] | None:
    """The rows of ``ds`` that are rows of the model's calibration data (the file its metadata
    names, when it is still there with the recorded sha256), or None when that cannot be read."""
    from kincal.dataset import DatasetWarning, read_csv, shared_rows

    cal = model.metadata.get("calibration")
    if not isinstance(cal, dict):
        return None
    path = cal.get("input_file")
    if not isinstance(path, str) or not Path(path).is_file():
        return None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DatasetWarning)
            used = read_csv(path, model)
    except InputError:
        return None
    if used.sha256 != cal.get("input_sha256"):
        return None  # another file by now
    return shared_rows(used, ds)


def _parameter_record(robot: Robot) -> dict[str, float]:
    """Every parameter of the calibrated model by name (SI), in ``metadata.calibration``: what
    ``kincal.io.provenance.edits_since_calibration`` compares a model file with later."""
    return {n: float(v) for n, v in zip(robot.parameter_names, robot.parameters, strict=True)}


def _frame_symptom(
    results: list[CalibrationResult], quality: dict[str, FitQuality]
) -> CalibrationResult | None:
    """The first converged result that failed a gate check a wrong frame can cause
    (``kincal.quality.FRAME_SYMPTOMS``), for :func:`kincal.quality.frame_hint`; or None."""
    from kincal.quality import FRAME_SYMPTOMS

    for r in results:
        q = quality.get(r.method)
        if q is not None and any(c.name in FRAME_SYMPTOMS and not c.passed for c in q.checks):
            return r
    return None


def _display(robot: Robot, name: str, value: float, fmt: str = ".4f") -> str:
    if robot.is_compliance[robot.index(name)]:
        return f"{value:.4g} {'rad/(N m)' if robot.revolute[int(name[1:]) - 1] else 'm/N'}"
    if robot.is_length[robot.index(name)]:
        return f"{value * 1e3:{fmt}} mm"
    return f"{value * _DEG:{fmt}} deg"


def _print_result(robot: Robot, res: CalibrationResult) -> None:
    from rich.table import Table

    from kincal.validation import error_summary

    t = Table(title=f"{res.method.upper()}: {res.message}", show_lines=False)
    for col in ("parameter", "nominal", "identified", "std. error", "formal s.e.", "change"):
        t.add_column(col, justify="right" if col != "parameter" else "left")
    for n, a, b, s, f in zip(res.names, res.x0, res.x, res.standard_errors,
                             res.standard_errors_formal, strict=True):  # fmt: skip
        t.add_row(n, _display(robot, n, a), _display(robot, n, b), _display(robot, n, s, ".3g"),
                  _display(robot, n, f, ".3g"), _display(robot, n, b - a))  # fmt: skip
    console.print(t)
    before = error_summary(res.errors_before, res.has_orientation)
    after = error_summary(res.errors, res.has_orientation)
    e = Table(title="per-pose error on the calibration data")
    e.add_column("", no_wrap=True)
    for col in ("mean", "RMS", "P95", "max"):
        e.add_column(col, justify="right")
    for label, stats in (("before", before), ("after", after)):
        p = stats["position_m"]
        e.add_row(
            escape(f"position {label} [mm]"),
            *(f"{p[k] * 1e3:.4f}" for k in ("mean", "rms", "p95", "max")),
        )
        if "orientation_rad" in stats:
            o = stats["orientation_rad"]
            e.add_row(escape(f"orientation {label} [deg]"),
                      *(f"{o[k] * _DEG:.4f}" for k in ("mean", "rms", "p95", "max")))  # fmt: skip
    console.print(e)


def calibrate(
    ctx: typer.Context,
    data: Path = typer.Argument(..., help="Dataset CSV (see README, 'Dataset CSV')."),
    robot: str = robot_option(),
    method: str = typer.Option("all", "--method", help="ols, opt1, opt2 or all (any case)."),
    sigma_pos_mm: float = sigma_pos_option(),
    sigma_rot_deg: float = sigma_rot_option(),
    out_dir: Path = out_dir_option(
        Path("calibration"), "Folder for calibration.json and model.yaml."
    ),
    legacy_out: Path | None = legacy_out_option(),
    drop_unidentifiable: bool = typer.Option(
        False,
        "--drop-unidentifiable",
        help="Fix unidentifiable parameters at nominal instead of failing.",
    ),
    robust: bool = typer.Option(
        False, "--robust", help="Robust refit; reports down-weighted rows."
    ),
    opt1_span_mm: float = typer.Option(
        10.0, "--opt1-span-mm", help="OPT1 interval: nominal +- this for lengths [mm]."
    ),
    opt1_span_deg: float = typer.Option(
        10.0, "--opt1-span-deg", help="OPT1 interval: nominal +- this for angles [deg]."
    ),
    identify_names: str | None = typer.Option(
        None,
        "--identify",
        help="What to identify (overrides the model): default, default+base+tool, "
        "+name, -name (e.g. default+base+tool-theta1) or comma-separated names.",
    ),
    accept: str | None = typer.Option(
        None,
        "--accept",
        help="Write model.yaml even when the fit-quality gate fails; the reason is recorded.",
    ),
    n_bootstrap: int = typer.Option(
        0, "--bootstrap", help="Pose-bootstrap resamples for the chosen method (0: none)."
    ),
    verbose: bool = typer.Option(
        False, "--verbose", "-v", help="Print each method's parameters and per-pose errors."
    ),
    compliance: bool = typer.Option(
        False,
        "--compliance",
        help="Also identify the compliance c_i of every joint gravity "
        "loads (needs a model with masses).",
    ),
) -> None:
    """Identify the model's parameters from measured poses; writes calibration.json and model.yaml.

    The data are checked against the nominal model first (units, quaternion order, joint signs,
    measurement frame: exit 2 with the diagnosis), and every converged fit goes through the
    fit-quality gate (kincal.quality: poor_fit, implausible_parameters, ill_conditioned). The
    chosen method is the converged one that passes the gate with the lowest cost (eq. 19);
    without one nothing is written and the exit code is 3 (nothing converged) or 5 (the gate
    failed; --accept REASON writes the model and records the reason). The run ends with one
    table of the methods (fit RMS and maximum, status); --verbose adds each method's
    parameters and per-pose errors.

    A CSV with marker columns (m1_x_m ..) is identified with kincal.markers: the robot and the
    offsets of markers 2..K together (docs/conventions.md, "Several markers per row"), through
    the same data checks, gate, choice and record; its outlier test names rows (--robust leaves
    them out) and --bootstrap resamples rows; likewise a CSV with body columns (b2_x_m ..),
    the 6-D offsets of bodies 2..K ("Several bodies per row"), without --robust and --bootstrap.
    """
    from kincal._version import __version__, environment
    from kincal.identification import bootstrap, identify
    from kincal.model import identify_mask_from_spec
    from kincal.quality import assess_fit, coverage_notes, diagnose_data, frame_hint

    out = out_dir_or_legacy(ctx, out_dir, legacy_out)
    model = load_robot_or_fail(robot)
    methods = parse_method(method, allow_all=True)
    if not (sigma_pos_mm > 0 and sigma_rot_deg > 0):
        fail("--sigma-pos-mm and --sigma-rot-deg must be > 0")
    if not (opt1_span_mm > 0 and opt1_span_deg > 0):
        fail("--opt1-span-mm and --opt1-span-deg must be > 0")
    if n_bootstrap < 0 or n_bootstrap == 1:
        fail(f"--bootstrap: expected 0 or at least 2 resamples, got {n_bootstrap}")
    if accept is not None and not accept.strip():
        fail("--accept: give the reason the result is accepted")
    if identify_names:
        try:
            model = model.with_identify(identify_mask_from_spec(identify_names, model))
        except ValueError as exc:
            fail(f"--identify: {exc}")
    if compliance:
        import numpy as np

        from kincal.compliance import loaded_joints

        if not model.has_masses:
            fail(f"--compliance: the model {model.name!r} has no link masses (see README)")
        loaded = np.concatenate([np.zeros(model.n_parameters - model.n_joints, bool),
                                 loaded_joints(model)])  # fmt: skip
        model = model.with_identify(model.identify_mask | loaded)
    # --compliance: the mask as a plain list, so that kincal report rebuilds this model
    nominal = robot_record(
        robot, model, ",".join(model.identified_names) if compliance else identify_names
    )
    console.print(escape(robot_line(nominal)), highlight=False)
    ds = _read(data, model)
    # the same data checks for poses and markers (kincal.quality.diagnose_data)
    diagnoses = diagnose_data(model, ds)
    if diagnoses:
        fail(f"{data}: the data do not fit the model {model.name!r} as given:\n"
             + "\n".join(f"- {d.message}" for d in diagnoses))  # fmt: skip
    notes = coverage_notes(model, ds)
    for note in notes:
        err_console.print(f"[yellow]note:[/] {escape(note)}", highlight=False)
    command = ["kincal", "calibrate", str(data), "--robot", robot, "--method", method,
               "--sigma-pos-mm", f"{sigma_pos_mm:g}", "--sigma-rot-deg", f"{sigma_rot_deg:g}",
               "--opt1-span-mm", f"{opt1_span_mm:g}", "--opt1-span-deg", f"{opt1_span_deg:g}",
               "--out-dir", str(out), "--bootstrap", str(n_bootstrap)]  # fmt: skip
    command += ["--drop-unidentifiable"] * drop_unidentifiable + ["--robust"] * robust
    command += ["--identify", identify_names] if identify_names else []
    command += ["--compliance"] * compliance
    command += ["--accept", accept] if accept is not None else []
    if ds.markers is not None or ds.bodies is not None:  # several points / poses: kincal.markers
        if ds.bodies is not None and (robust or n_bootstrap):
            fail("--robust and --bootstrap are not available for several bodies per row "
                 "(b2_x_m ..)")  # fmt: skip
        _calibrate_markers(
            data, model, ds, methods, out, nominal, notes, shlex.join(command), accept,
            verbose=verbose, robust=robust, n_bootstrap=n_bootstrap, sigma_pos=sigma_pos_mm * 1e-3,
            drop_unidentifiable=drop_unidentifiable, span_length=opt1_span_mm * 1e-3,
            span_angle=opt1_span_deg / _DEG, sigma_rot=sigma_rot_deg / _DEG,
        )  # fmt: skip
        return
    options: dict[str, Any] = {
        "sigma_pos": sigma_pos_mm * 1e-3, "sigma_rot": sigma_rot_deg / _DEG,
    }  # fmt: skip
    results: list[CalibrationResult] = []
    quality: dict[str, FitQuality] = {}
    for m in methods:
        try:
            res = identify(model, ds, m, drop_unidentifiable=drop_unidentifiable, robust=robust,
                           span_length=opt1_span_mm * 1e-3, span_angle=opt1_span_deg / _DEG,
                           **options)  # fmt: skip
        except IdentifiabilityError as exc:
            fail(_count_line(model, ds) + f"{exc}\nhint: pass --drop-unidentifiable to fix these "
                 "at their nominal values, or remove them from the model's identify list",
                 EXIT_UNIDENTIFIABLE)  # fmt: skip
        except ValueError as exc:
            fail(str(exc))
        if verbose:
            _print_result(model, res)
        for w in res.warnings:
            err_console.print(f"[yellow]warning:[/] {res.method.upper()}: {escape(w)}",
                              highlight=False, soft_wrap=True)  # fmt: skip
        results.append(res)
        if res.success:
            quality[m] = assess_fit(res)
    hints: list[str] = []
    flagged = _frame_symptom(results, quality)
    if flagged is not None:
        hint = frame_hint(model, ds, flagged, **options)
        if hint:
            hints.append(hint)
    best, accepted = _choose(results, quality, accept, hints)
    boot = None
    if n_bootstrap:
        boot = bootstrap(model, ds, best.method, resamples=n_bootstrap, rng=0,
                         drop_unidentifiable=drop_unidentifiable, **options)  # fmt: skip
    record: dict[str, Any] = {
        "kincal_version": __version__,
        "environment": environment(),
        "command": shlex.join(command),
        "nominal_model": nominal,
        "input": {
            "file": str(data),
            "sha256": ds.sha256,
            "rows": len(ds),
            "has_orientation": ds.has_orientation,
            "path_absolute": str(data.absolute()),
        },
        "robot": model.name,
        "units": "SI: metres, radians",
        "best_method": best.method,
        "choice": CHOICE,
        "standard_errors": STANDARD_ERRORS,
        "results": {
            r.method: {**r.to_dict(), "correlation": _matrix(r.correlation)} for r in results
        },
        "quality": {m: q.to_dict() for m, q in quality.items()},
        "hints": hints,
        "notes": list(notes),
        "bootstrap": None if boot is None else boot.to_dict(),
        "accepted": accepted,
    }
    best_quality = quality[best.method]
    calibrated = best.robot
    calibrated = dataclasses.replace(
        calibrated,
        metadata={**calibrated.metadata, "calibration": {
            "method": best.method, "input_sha256": ds.sha256, "input_file": str(data),
            "nominal_model": {"name": nominal["name"], "sha256": nominal["sha256"]},
            "kincal_version": __version__, "dropped": list(best.dropped),
            "quality": best_quality.status, "accepted_reason": record["accepted"] and accept,
            "standard_errors": {n: float(v) for n, v in
                                zip(best.names, best.standard_errors, strict=True)},
            "parameters": _parameter_record(calibrated),
        }},
    )  # fmt: skip
    _write(out, calibrated, record, best.method)


#: what calibration.json's ``choice`` says (one rule for poses and markers: :func:`_choose`)
CHOICE = ("the converged method that passes the fit-quality gate with the lowest cost (eq. 19); "
          "with --accept, the converged one with the lowest cost")  # fmt: skip
#: what calibration.json's ``standard_errors`` says
STANDARD_ERRORS = ("standard_error is scaled by the a-posteriori variance factor (the one "
                   "written to model.yaml); standard_error_formal uses the declared sigmas")  # fmt: skip


def _choose(
    results: list[CalibrationResult], quality: dict[str, FitQuality], accept: str | None,
    hints: list[str],
) -> tuple[CalibrationResult, dict[str, Any] | None]:  # fmt: skip
    """The gate and the best method, for poses and markers alike: the converged method that
    passes the fit-quality gate with the lowest cost; with ``--accept``, the converged one with
    the lowest cost. Prints the summary table; exits 3 (nothing converged) or 5 (the gate failed
    without --accept) when there is none. Returns the best result and the ``accepted`` record
    (None when it passes the gate)."""
    good = [r for r in results if r.method in quality and quality[r.method].ok]
    converged = [r for r in results if r.success]
    pool = good or (converged if accept is not None else [])
    best = min(pool, key=lambda r: r.cost) if pool else None
    _print_summary(results, quality, best)
    if best is None:
        if not converged:
            fail("; ".join(f"{r.method}: {r.message}" for r in results)
                 + " (no parameter file written)", EXIT_NOT_CONVERGED)  # fmt: skip
        fail("the fit-quality gate failed for every converged method: "
             + "; ".join(f"{m}: {q.message()}" for m, q in quality.items())
             + "".join(f"\nhint: {h}" for h in hints)
             + "\nnothing written; --accept REASON writes the model anyway and records the "
             "reason in calibration.json and model.yaml", EXIT_POOR_FIT)  # fmt: skip
    bq = quality[best.method]
    if bq.ok:
        return best, None
    err_console.print(f"[yellow]warning:[/] accepted despite {bq.status}: {escape(str(accept))}",
                      highlight=False)  # fmt: skip
    return best, {"status": bq.status, "reason": accept}


def _write(out: Path, calibrated: Robot, record: dict[str, Any], method: str) -> None:
    """model.yaml and calibration.json into ``out`` (one unit), and the lines that say so."""
    from kincal.io.model_file import dumps_robot

    try:
        out.mkdir(parents=True, exist_ok=True)
        # model.yaml first, the record that says which model it is last
        write_files([
            (out / "model.yaml", dumps_robot(calibrated)),
            (out / "calibration.json", json.dumps(record, indent=2, allow_nan=False) + "\n"),
        ])  # fmt: skip
    except OSError as exc:
        fail(f"cannot write into {out}: {exc}")
    console.print(escape(f"wrote {out / 'calibration.json'} and {out / 'model.yaml'} "
                         f"({method.upper()})"), highlight=False, soft_wrap=True)  # fmt: skip
    console.print(escape(f"report: kincal report {shlex.quote(str(out))} [--validate HELDOUT.csv]"),
                  highlight=False, soft_wrap=True)  # fmt: skip


def _calibrate_markers(
    data: Path, model: Robot, ds: Dataset, methods: list[str], out: Path,
    nominal: dict[str, Any], notes: tuple[str, ...], command: str, accept: str | None, *,
    verbose: bool, robust: bool, n_bootstrap: int, sigma_pos: float, drop_unidentifiable: bool,
    span_length: float, span_angle: float, sigma_rot: float,
) -> None:  # fmt: skip
    """``kincal calibrate`` on a marker dataset: robot and marker offsets identified together
    (kincal.markers), through the same gate, choice and record as the pose path; with bodies
    (``b2_x_m ..``) the robot and the 6-D body offsets (no outlier test, robust fit or
    bootstrap yet: they are written for points)."""
    import numpy as np

    from kincal._version import __version__, environment
    from kincal.markers import (
        bootstrap_markers,
        identify_markers,
        marker_outliers,
        robust_identify_markers,
    )
    from kincal.quality import assess_fit, frame_hint

    options: dict[str, Any] = {"sigma_pos": sigma_pos, "span_length": span_length,
                               "span_angle": span_angle,
                               "drop_unidentifiable": drop_unidentifiable}  # fmt: skip
    bodies = ds.bodies is not None
    if bodies:
        options["sigma_rot"] = sigma_rot
    fits: dict[str, MarkerCalibration] = {}
    tests: dict[str, MarkerOutliers] = {}
    quality: dict[str, FitQuality] = {}
    for m in methods:
        try:
            if robust:
                fit, tests[m] = robust_identify_markers(model, ds, m, **options)
            else:
                fit = identify_markers(model, ds, m, **options)
        except IdentifiabilityError as exc:
            fail(f"{exc}\nhint: pass --drop-unidentifiable to fix the robot's parameters at "
                 "their nominal values, or remove them from the model's identify list",
                 EXIT_UNIDENTIFIABLE)  # fmt: skip
        except ValueError as exc:
            fail(str(exc))
        if verbose:
            _print_result(model, fit.result)
            _print_markers(fit)
        for w in fit.result.warnings:
            err_console.print(f"[yellow]warning:[/] {m.upper()}: {escape(w)}", highlight=False,
                              soft_wrap=True)  # fmt: skip
        fits[m] = fit
        if fit.success:
            quality[m] = assess_fit(fit.result)
    results = [f.result for f in fits.values()]
    hints: list[str] = []
    flagged = _frame_symptom(results, quality)
    if flagged is not None:
        hint = frame_hint(model, ds, flagged, sigma_pos=sigma_pos)
        if hint:
            hints.append(hint)
    suspected: list[str] = []
    converged = [f for f in fits.values() if f.success]
    if not robust and converged and not bodies:
        # the outlier test runs without --robust too (on the lowest-cost converged fit): its
        # rows are named, in a warning and as a hint when the gate fails; the fit keeps them
        first_fit = min(converged, key=lambda f: f.result.cost)
        test = marker_outliers(model, ds, first_fit.result.method, fit=first_fit, **options)
        suspected = list(test.labels)
        if suspected:
            text = ("rows whose deleted residual is beyond the chi-square limit (kept in the "
                    "fit; --robust leaves them out): " + "; ".join(suspected))  # fmt: skip
            err_console.print(f"[yellow]warning:[/] {escape(text)}", highlight=False,
                              soft_wrap=True)  # fmt: skip
            hints.append(text)
    best_result, accepted = _choose(results, quality, accept, hints)
    best = fits[best_result.method]
    if not verbose:
        _print_markers(best)
    boot = None
    if n_bootstrap:
        kept = np.setdiff1d(np.arange(len(ds)), np.asarray(best_result.outliers, dtype=np.intp))
        boot = bootstrap_markers(model, ds, best_result.method, resamples=n_bootstrap, rng=0,
                                 rows=kept, **options)  # fmt: skip
    note = ("marker 1 is the tool (tool_x, tool_y, tool_z of this model); markers 2.."
            f"{best.n_markers} are measurement fixtures identified with the robot, not part of "
            "the controller model")  # fmt: skip
    if best.kind == "poses":
        note = ("body 1 is the tool frame (tool_x .. tool_rz of this model); bodies 2.."
                f"{best.n_markers} are measurement fixtures identified with the robot, not part "
                "of the controller model")  # fmt: skip
    record: dict[str, Any] = {
        "kincal_version": __version__, "environment": environment(), "command": command,
        "nominal_model": nominal,
        "input": {"file": str(data), "sha256": ds.sha256, "rows": len(ds),
                  "has_orientation": ds.has_orientation, "n_markers": ds.n_markers,
                  **({"n_bodies": ds.n_bodies} if bodies else {}),
                  "path_absolute": str(data.absolute())},
        "robot": model.name, "units": "SI: metres, radians",
        "best_method": best_result.method, "choice": CHOICE, "standard_errors": STANDARD_ERRORS,
        "markers_note": note,
        "results": {m: {**f.to_dict(), "correlation": _matrix(f.correlation)}
                    for m, f in fits.items()},
        "quality": {m: q.to_dict() for m, q in quality.items()},
        "hints": hints, "notes": list(notes),
        "outlier_test": {
            m: {"rows": [int(k) for k in t.rows], "labels": list(t.labels), "capped": t.capped,
                "note": "rows left out of the fit (--robust): deleted residual beyond "
                "chi2.isf(0.01 / N, dof) times the robust noise scale"}
            for m, t in tests.items()
        },
        "suspected_outliers": suspected,
        "bootstrap": None if boot is None else boot.to_dict(), "accepted": accepted,
    }  # fmt: skip
    bq = quality[best_result.method]
    c = best.robot
    calibrated = dataclasses.replace(
        c,
        metadata={**c.metadata, "calibration": {
            "method": best_result.method, "input_sha256": ds.sha256, "input_file": str(data),
            "nominal_model": {"name": nominal["name"], "sha256": nominal["sha256"]},
            "kincal_version": __version__, "dropped": list(best_result.dropped),
            "quality": bq.status, "accepted_reason": accepted and accept,
            "standard_errors": {n: float(v) for n, v in
                                zip(best.names, best.standard_errors, strict=True)},
            "parameters": _parameter_record(c),
            **_offsets_metadata(best, note),
        }},
    )  # fmt: skip
    console.print(escape(f"note: {note}"), highlight=False)
    _write(out, calibrated, record, best_result.method)


def _offsets_metadata(fit: MarkerCalibration, note: str) -> dict[str, Any]:
    """``metadata.calibration.markers`` (offsets_m, K x 3) or ``.bodies`` (offsets, K x 6)."""
    rows = [[float(v) for v in o] for o in fit.offsets]
    if fit.kind == "poses":
        return {"bodies": {"note": note, "offsets": rows, "offset_form": "x_m, y_m, z_m, "
                           "rx_rad, ry_rad, rz_rad: T_tool_body = Trans(x, y, z) exp([rx, ry, "
                           "rz]^), the rotation a rotation vector"}}  # fmt: skip
    return {"markers": {"note": note, "offsets_m": rows}}


def _print_markers(fit: MarkerCalibration) -> None:
    """The marker or body offsets of a :class:`kincal.markers.MarkerCalibration` (a table)."""
    from rich.table import Table

    if fit.kind == "poses":
        console.print(_body_table(fit))
        return
    m = fit.result.method
    t = Table(title=f"{m.upper()}: marker offsets in the tool frame (marker 1 is the tool)")
    for col in ("marker", "x [mm]", "y [mm]", "z [mm]", "std. error [mm]", "cells"):
        t.add_column(escape(col), justify="right")
    for row in fit.marker_table():
        t.add_row(str(row["marker"]), *(f"{v * 1e3:.4f}" for v in row["offset_m"]),
                  ", ".join(f"{v * 1e3:.3g}" for v in row["standard_error_m"]),
                  str(row["observations"]))  # fmt: skip
    console.print(t)


def _body_table(fit: MarkerCalibration) -> Any:
    """The body offsets of a fit as a table (translation [mm], rotation vector [deg])."""
    from rich.table import Table

    t = Table(title=f"{fit.result.method.upper()}: body offsets from the tool frame (body 1 is "
              "the tool; rotation as a rotation vector)")  # fmt: skip
    cols = ("body", "x [mm]", "y [mm]", "z [mm]", "rx [deg]", "ry [deg]", "rz [deg]",
            "s.e. max [mm]", "s.e. max [deg]", "poses")  # fmt: skip
    for col in cols:
        t.add_column(escape(col), justify="right")
    for row in fit.body_table():
        se = row["standard_error"]
        t.add_row(str(row["body"]), *(f"{v * 1e3:.3f}" for v in row["offset_m"]),
                  *(f"{v * _DEG:.3f}" for v in row["offset_rotation_vector_rad"]),
                  f"{max(se[:3]) * 1e3:.3g}", f"{max(se[3:]) * _DEG:.3g}",
                  str(row["observations"]))  # fmt: skip
    return t


def _matrix(a: np.ndarray) -> list[list[float | None]]:
    """A matrix for JSON (NaN and inf as null)."""
    import numpy as np

    return [[float(v) if math.isfinite(v) else None for v in row] for row in np.asarray(a)]


def _count_line(model: Robot, ds: Dataset) -> str:
    """``3 poses give 18 equations for 24 parameters ...`` (a line) when there are too few poses."""
    rows = 6 if ds.has_orientation else 3
    n_par = len(model.identified_names)
    m_rows = rows * len(ds)
    if m_rows > n_par:
        return ""
    return (f"{len(ds)} poses give {m_rows} equations for {n_par} parameters (at least "
            f"{n_par // rows + 1} poses are needed)\ndetail: ")  # fmt: skip


def _print_summary(
    results: list[CalibrationResult], quality: dict[str, FitQuality], best: CalibrationResult | None
) -> None:
    """One table (method x fit RMS / max, status, gate) and one sentence on the choice."""
    import numpy as np
    from rich import box
    from rich.table import Table

    orient = any(r.has_orientation for r in results)
    cols = ["method", "status", "gate", "pos. RMS [mm]", "pos. max [mm]"]
    cols += ["rot. RMS [deg]", "rot. max [deg]"] if orient else []
    t = Table(title="fit on the calibration data (per-method detail: --verbose)", box=box.SIMPLE)
    for col in [*cols, ""]:
        left = col in ("method", "status", "gate")
        t.add_column(escape(col), justify="left" if left else "right", no_wrap=left)
    for r in results:
        p = np.linalg.norm(r.errors[:, :3], axis=1) * 1e3
        q = quality.get(r.method)
        row = [r.method.upper(), r.status, "-" if q is None else q.status,
               f"{np.sqrt(np.mean(p**2)):.3g}", f"{p.max():.3g}"]  # fmt: skip
        if orient:
            o = np.degrees(np.linalg.norm(r.errors[:, 3:], axis=1)) if r.has_orientation else None
            row += ["-", "-"] if o is None else [f"{np.sqrt(np.mean(o**2)):.3g}", f"{o.max():.3g}"]
        t.add_row(*row, "best" if r is best else "")
    console.print(t)
    meaning = ("the converged method that passes the fit-quality gate (kincal.quality) with the "
               "lowest cost (eq. 19)")  # fmt: skip
    if best is None:
        console.print(f"best: none; best means {meaning}", highlight=False)
    elif best.method in quality and quality[best.method].ok:
        console.print(f"best: {best.method.upper()}, {meaning}", highlight=False)
    else:
        console.print(f"best: {best.method.upper()}, the converged method with the lowest cost, "
                      "accepted with --accept although it fails the fit-quality gate",
                      highlight=False)  # fmt: skip


def validate(
    data: Path = typer.Argument(..., help="Dataset CSV the calibration did not see."),
    robot: str = typer.Option(
        ..., "--robot", help="Built-in name or model YAML (e.g. DIR/model.yaml)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print JSON instead of tables."),
    iso9283: bool = typer.Option(
        False,
        "--iso9283",
        help="ISO 9283-style AP/RP from repeated ids (marker/body data: marker 1 / body 1).",
    ),
    requirement_mm: float | None = typer.Option(
        None, "--requirement-mm", help="Position requirement on the maximum error [mm]."
    ),
    requirement_deg: float | None = typer.Option(
        None, "--requirement-deg", help="Orientation requirement on the maximum error [deg]."
    ),
) -> None:
    """Per-pose errors of a model on a data set (held-out validation).

    With --requirement-mm / --requirement-deg: a pass/fail verdict on the maximum error over
    the poses (the 95th percentile is stated beside it); exit 6 when it fails. On the data the
    model was calibrated on (its metadata records their sha256) it warns that the errors are
    the fit's residuals, not held-out ones.
    """
    import numpy as np
    from rich.table import Table

    from kincal.io.provenance import edit_summary, edits_since_calibration
    from kincal.kinematics import forward_kinematics
    from kincal.spatial import pose_error
    from kincal.validation import error_summary

    model = load_robot_or_fail(robot)
    for name, v in (("--requirement-mm", requirement_mm), ("--requirement-deg", requirement_deg)):
        if v is not None and not (math.isfinite(v) and v > 0):
            fail(f"{name}: expected a number > 0, got {v}")
    ds = _read(data, model)
    calibration = model.metadata.get("calibration")
    in_sample = isinstance(calibration, dict) and calibration.get("input_sha256") == ds.sha256
    edits = edits_since_calibration(model)
    if edits:
        warn(f"{robot}: edited after its calibration ({edit_summary(edits)}): these errors are "
             "those of the edited model")  # fmt: skip
    if in_sample:
        warn(
            f"{data} is the data this model was calibrated on (metadata.calibration.input_sha256 "
            "of the model): these errors are the fit's residuals, not held-out errors; validate "
            "on poses the calibration did not see"
        )
    shared = None if in_sample else _calibration_rows(model, ds)
    if shared:
        warn(f"{len(shared)} of the {len(ds)} rows of {data} are rows of the data this model was "
             f"calibrated on ({ds.row_label(shared[0][0])}, ...): their errors are the fit's "
             "residuals, not held-out errors")  # fmt: skip
    if ds.markers is not None:
        err = _marker_errors(model, ds)
    elif ds.bodies is not None:
        err = _body_errors(model, ds)
    else:
        err = pose_error(ds.T, forward_kinematics(model, ds.q))
    stats = error_summary(err, ds.has_orientation)
    rec = robot_record(robot, model)
    # calibration_data: the model's own calibration input (in-sample residuals, not held out);
    # calibration_rows: how many rows are rows of it (None: its file could not be read)
    out: dict[str, Any] = {"input": {"file": str(data), "sha256": ds.sha256,
                                     "calibration_data": in_sample,
                                     "calibration_rows": len(ds) if in_sample else
                                     (None if shared is None else len(shared))},
                           "robot": model.name,
                           "robot_sha256": rec["sha256"], "statistics": stats, "per_pose": []}  # fmt: skip
    verdict = _requirement_verdict(stats, requirement_mm, requirement_deg)
    if verdict is not None:
        out["requirement"] = verdict
    for k in range(len(ds)):
        row = {"line": ds.lines[k] if ds.lines else None, "id": ds.ids[k] if ds.ids else None,
               "position_error_m": float(np.linalg.norm(err[k, :3]))}  # fmt: skip
        if ds.has_orientation:
            row["orientation_error_rad"] = float(np.linalg.norm(err[k, 3:]))
        out["per_pose"].append(row)
    if iso9283:
        out["iso9283_style"] = _iso9283(model, ds)
    if as_json:
        typer.echo(json.dumps(out, indent=2))
        _exit_on_verdict(verdict)
        return
    console.print(escape(robot_line(rec)), highlight=False)
    t = Table(title=escape(f"validation of {model.name} on {data.name} ({len(ds)} poses)"))
    t.add_column("", no_wrap=True)
    for col in ("mean", "RMS", "P95", "max"):
        t.add_column(col, justify="right")
    p = stats["position_m"]
    t.add_row(
        escape("position [mm]"), *(f"{p[k] * 1e3:.4f}" for k in ("mean", "rms", "p95", "max"))
    )
    if "orientation_rad" in stats:
        o = stats["orientation_rad"]
        t.add_row(
            escape("orientation [deg]"),
            *(f"{o[k] * _DEG:.4f}" for k in ("mean", "rms", "p95", "max")),
        )
    console.print(t)
    if "iso9283_style" in out:
        it = Table(title="ISO 9283-style accuracy (AP) and repeatability (RP); not a certification")
        cols = ("id", "n", "AP_P [mm]", "RP_l [mm]", "AP_a [deg]", "AP_b [deg]", "AP_c [deg]")
        for col in cols:
            it.add_column(escape(col), justify="right")
        for r in out["iso9283_style"]["per_pose"]:
            it.add_row(
                str(r["pose_id"]), str(r["n"]),
                *("-" if r[k] is None else f"{r[k]:.4f}"
                  for k in ("AP_P_mm", "RP_l_mm", "AP_a_deg", "AP_b_deg", "AP_c_deg")),
            )  # fmt: skip
        console.print(it)
        console.print(escape(f"ISO 9283-style statistics on {out['iso9283_style']['measured']}"),
                      highlight=False)  # fmt: skip
    if verdict is not None:
        for line in verdict["lines"]:
            console.print(escape(line), highlight=False)
    _exit_on_verdict(verdict)


def _iso9283(model: Robot, ds: Dataset) -> dict[str, Any]:
    """ISO 9283-style AP/RP of ``validate --iso9283`` on what is measured.

    The standard measures one point (and the orientation) of the tool. On pose data that is the
    measured pose; on marker data marker 1, the tool point (offset 0 by definition), and on body
    data body 1, the tool frame, each on the rows where it is measured: the other markers and
    bodies sit at offsets the calibration estimated, so they would mix its error into the
    accuracy. Without orientation (position columns only, or markers) the angles are None. An
    id with fewer than two measured visits is refused (exit 2) with its lines.
    """
    import numpy as np

    from kincal.io.export import display_pose_accuracy
    from kincal.kinematics import forward_kinematics
    from kincal.validation import pose_accuracy_repeatability

    if ds.ids is None or len(set(ds.ids)) == len(ds):
        fail("--iso9283 needs repeated visits of the same commanded pose (rows sharing an id)")
    if ds.markers is not None:
        used = np.all(np.isfinite(ds.markers[:, 0]), axis=1)
        what, lost = "marker 1 (the tool point)", "occluded"
    elif ds.bodies is not None:
        used = np.all(np.isfinite(ds.bodies[:, 0]), axis=(1, 2))
        what, lost = "body 1 (the tool frame)", "missing"
    else:
        used = np.ones(len(ds), dtype=bool)
        what = "the measured pose" if ds.has_orientation else "the measured position"
        lost = ""
    ids = np.array(ds.ids)
    uniq, inverse = np.unique(ids, return_inverse=True)
    for k in range(uniq.size):
        rows = np.flatnonzero(inverse == k)
        if used[rows].sum() < 2:
            at = [ds.lines[r] for r in rows] if ds.lines else rows.tolist()
            where = f"{'lines' if ds.lines else 'rows'} {', '.join(map(str, at))}"
            why = f"; {lost} in the others" if lost and used[rows].sum() < rows.size else ""
            fail(f"--iso9283 on {what}: id {str(uniq[k])!r} has {int(used[rows].sum())} visit(s) "
                 f"where it is measured ({where}{why}), RP needs at least 2; drop the id or "
                 "repeat the visits")  # fmt: skip
    # the commanded pose of an id: the model at the mean joint values of all its visits
    q_cmd = np.stack([ds.q[inverse == k].mean(axis=0) for k in range(uniq.size)])
    try:
        apr = pose_accuracy_repeatability(forward_kinematics(model, q_cmd), ds.T[used],
                                          ids[used])  # fmt: skip
    except (InputError, ValueError) as exc:
        fail(str(exc))
    per_pose = display_pose_accuracy(apr)
    if not ds.has_orientation:  # the rotation of T is a placeholder (identity)
        for r in per_pose:
            r.update(dict.fromkeys(("AP_a_deg", "AP_b_deg", "AP_c_deg",
                                    "RP_a_deg", "RP_b_deg", "RP_c_deg")))  # fmt: skip
    measured = what + (f", on the {int(used.sum())} of {len(ds)} rows where it is measured"
                       if ds.markers is not None or ds.bodies is not None else "")  # fmt: skip
    return {
        "note": "ISO 9283-style pose accuracy and repeatability (the standard's formulas; "
        "not a certification)",
        "measured": measured,
        "rows_used": int(used.sum()),
        "left_out": [ds.row_label(int(r)) for r in np.flatnonzero(~used)],
        "per_pose": per_pose,
    }


def _marker_errors(model: Robot, ds: Dataset) -> np.ndarray:
    """Per-pose errors of a marker dataset: the RMS over the row's visible markers of the point
    errors, with the offsets the calibration recorded (``metadata.calibration.markers``)."""
    import numpy as np

    from kincal.kinematics import forward_kinematics

    cal = model.metadata.get("calibration")
    rec = cal.get("markers") if isinstance(cal, Mapping) else None
    offsets = None if not isinstance(rec, Mapping) else rec.get("offsets_m")
    if offsets is None or np.shape(offsets) != (ds.n_markers, 3):
        fail(f"the data have {ds.n_markers} markers per row; the model needs the marker offsets "
             "of the calibration that made it (metadata.calibration.markers.offsets_m of a "
             "model.yaml written by kincal calibrate on marker data)")  # fmt: skip
    assert ds.markers is not None
    T = forward_kinematics(model, ds.q)
    pts = T[:, None, :3, 3] + np.einsum("nij,kj->nki", T[:, :3, :3], np.asarray(offsets, float))
    d2 = np.nansum((ds.markers - pts) ** 2, axis=2)
    seen = np.all(np.isfinite(ds.markers), axis=2)
    err = np.zeros((len(ds), 6))
    err[:, 0] = np.sqrt(np.sum(np.where(seen, d2, 0.0), axis=1) / seen.sum(axis=1))
    return err


def _body_errors(model: Robot, ds: Dataset) -> np.ndarray:
    """Per-pose errors of a dataset of several bodies: per row the RMS over its measured bodies
    of the position errors (column 0) and of the orientation errors (column 3), with the body
    offsets the calibration recorded (``metadata.calibration.bodies``)."""
    import numpy as np

    from kincal.kinematics import forward_kinematics
    from kincal.markers import offset_transforms
    from kincal.spatial import pose_error

    cal = model.metadata.get("calibration")
    rec = cal.get("bodies") if isinstance(cal, Mapping) else None
    offsets = None if not isinstance(rec, Mapping) else rec.get("offsets")
    if offsets is None or np.shape(offsets) != (ds.n_bodies, 6):
        fail(f"the data have {ds.n_bodies} bodies per row; the model needs the body offsets "
             "of the calibration that made it (metadata.calibration.bodies.offsets of a "
             "model.yaml written by kincal calibrate on data with b2_x_m .. columns)")  # fmt: skip
    assert ds.bodies is not None
    T = forward_kinematics(model, ds.q)[:, None] @ offset_transforms(np.asarray(offsets, float))
    seen = np.all(np.isfinite(ds.bodies), axis=(2, 3))
    e = pose_error(np.where(seen[:, :, None, None], ds.bodies, T), T)  # 0 where missing
    err = np.zeros((len(ds), 6))
    n = seen.sum(axis=1)
    err[:, 0] = np.sqrt(np.sum(np.sum(e[:, :, :3] ** 2, axis=2), axis=1) / n)
    err[:, 3] = np.sqrt(np.sum(np.sum(e[:, :, 3:] ** 2, axis=2), axis=1) / n)
    return err


def _requirement_verdict(
    stats: dict[str, Any], requirement_mm: float | None, requirement_deg: float | None
) -> dict[str, Any] | None:
    """Pass/fail on the maximum error (the 95th percentile stated), or None without limits."""
    if requirement_mm is None and requirement_deg is None:
        return None
    lines: list[str] = []
    passed = True
    parts = (("position", "position_m", requirement_mm, 1e3, "mm"),
             ("orientation", "orientation_rad", requirement_deg, _DEG, "deg"))  # fmt: skip
    for label, key, limit, scale, unit in parts:
        if limit is None:
            continue
        if key not in stats:
            fail(f"--requirement-{unit}: the data have no {label}s")
        mx, p95 = stats[key]["max"] * scale, stats[key]["p95"] * scale
        ok = mx <= limit
        passed = passed and ok
        lines.append(f"requirement {label}: max {mx:.4g} {unit} {'<=' if ok else '>'} "
                     f"{limit:g} {unit}: {'PASS' if ok else 'FAIL'} (P95 {p95:.4g} {unit})")  # fmt: skip
    return {"passed": passed, "metric": "maximum over the poses", "lines": lines,
            "position_mm": requirement_mm, "orientation_deg": requirement_deg}  # fmt: skip


def _exit_on_verdict(verdict: dict[str, Any] | None) -> None:
    if verdict is not None and not verdict["passed"]:
        raise typer.Exit(EXIT_REQUIREMENT)
