"""``kincal calibrate`` and ``kincal validate``."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import shlex
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import typer
from rich.markup import escape
from rich.table import Table

from kincal import __version__
from kincal._files import write_files
from kincal.cli._common import (
    EXIT_NOT_CONVERGED,
    EXIT_POOR_FIT,
    EXIT_REQUIREMENT,
    EXIT_UNIDENTIFIABLE,
    console,
    err_console,
    fail,
    load_robot_or_fail,
)
from kincal.compliance import loaded_joints
from kincal.dataset import Dataset, DatasetWarning, read_csv
from kincal.errors import IdentifiabilityError, InputError
from kincal.identification import METHODS, CalibrationResult, bootstrap, identify
from kincal.io.model_file import dumps_robot
from kincal.kinematics import forward_kinematics
from kincal.model import Robot, identify_mask_from_spec
from kincal.quality import FitQuality, assess_fit, coverage_notes, diagnose_data, frame_hint
from kincal.robots import BUILTIN
from kincal.spatial import pose_error
from kincal.validation import error_summary

_DEG = 180.0 / math.pi


def _read(data: Path, robot: Robot) -> Dataset:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DatasetWarning)
        try:
            ds = read_csv(data, robot)
        except InputError as exc:
            fail(str(exc))
    for w in caught:
        err_console.print(f"[yellow]warning:[/] {escape(str(w.message))}", highlight=False)
    return ds


def _display(robot: Robot, name: str, value: float, fmt: str = ".4f") -> str:
    if robot.is_compliance[robot.index(name)]:
        return f"{value:.4g} {'rad/(N m)' if robot.revolute[int(name[1:]) - 1] else 'm/N'}"
    if robot.is_length[robot.index(name)]:
        return f"{value * 1e3:{fmt}} mm"
    return f"{value * _DEG:{fmt}} deg"


def _print_result(robot: Robot, res: CalibrationResult) -> None:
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
    for w in res.warnings:
        console.print(f"[yellow]warning:[/] {escape(w)}", highlight=False)


def calibrate(
    data: Path = typer.Argument(..., help="Dataset CSV (see README, 'Dataset CSV')."),
    robot: str = typer.Option("aria", "--robot", help="Built-in name (aria) or model YAML."),
    method: str = typer.Option("all", "--method", help="ols, opt1, opt2 or all."),
    sigma_pos_mm: float = typer.Option(0.1, "--sigma-pos-mm", help="Position noise std [mm]."),
    sigma_rot_deg: float = typer.Option(
        0.05, "--sigma-rot-deg", help="Orientation noise std [deg]."
    ),
    out: Path = typer.Option(Path("calibration"), "--out", help="Output directory."),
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
    failed; --accept REASON writes the model and records the reason).
    """
    model = load_robot_or_fail(robot)
    methods = list(METHODS) if method.lower() == "all" else [method.lower()]
    if any(m not in METHODS for m in methods):
        fail(f"--method: expected ols, opt1, opt2 or all, got {method!r}")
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
        if not model.has_masses:
            fail(f"--compliance: the model {model.name!r} has no link masses (see README)")
        loaded = np.concatenate([np.zeros(model.n_parameters - model.n_joints, bool),
                                 loaded_joints(model)])  # fmt: skip
        model = model.with_identify(model.identify_mask | loaded)
    ds = _read(data, model)
    diagnoses = diagnose_data(model, ds)
    if diagnoses:
        fail(f"{data}: the data do not fit the model {model.name!r} as given:\n"
             + "\n".join(f"- {d.message}" for d in diagnoses))  # fmt: skip
    notes = coverage_notes(model, ds)
    for note in notes:
        err_console.print(f"[yellow]note:[/] {escape(note)}", highlight=False)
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
            fail(f"{exc}\nhint: pass --drop-unidentifiable to fix these at their nominal values, "
                 "or remove them from the model's identify list", EXIT_UNIDENTIFIABLE)  # fmt: skip
        except ValueError as exc:
            fail(str(exc))
        _print_result(model, res)
        results.append(res)
        if res.success:
            quality[m] = assess_fit(res)
    hints: list[str] = []
    if any(q.status == "poor_fit" for q in quality.values()):
        first = next(r for r in results if r.method in quality)
        hint = frame_hint(model, ds, first, **options)
        if hint:
            hints.append(hint)
    good = [r for r in results if r.method in quality and quality[r.method].ok]
    converged = [r for r in results if r.success]
    pool = good or (converged if accept is not None else [])
    best = min(pool, key=lambda r: r.cost) if pool else None
    _print_summary(results, quality, best)
    boot = None
    if best is not None and n_bootstrap:
        boot = bootstrap(model, ds, best.method, resamples=n_bootstrap, rng=0,
                         drop_unidentifiable=drop_unidentifiable, **options)  # fmt: skip
    command = ["kincal", "calibrate", str(data), "--robot", robot, "--method", method,
               "--sigma-pos-mm", f"{sigma_pos_mm:g}", "--sigma-rot-deg", f"{sigma_rot_deg:g}",
               "--opt1-span-mm", f"{opt1_span_mm:g}", "--opt1-span-deg", f"{opt1_span_deg:g}",
               "--out", str(out), "--bootstrap", str(n_bootstrap)]  # fmt: skip
    command += ["--drop-unidentifiable"] * drop_unidentifiable + ["--robust"] * robust
    command += ["--identify", identify_names] if identify_names else []
    command += ["--compliance"] * compliance
    command += ["--accept", accept] if accept is not None else []
    record: dict[str, Any] = {
        "kincal_version": __version__,
        "command": shlex.join(command),
        # --compliance: the mask as a plain list, so that kincal report rebuilds this model
        "nominal_model": _nominal_record(
            robot, model, ",".join(model.identified_names) if compliance else identify_names
        ),
        "input": {
            "file": str(data),
            "sha256": ds.sha256,
            "rows": len(ds),
            "has_orientation": ds.has_orientation,
            "path_absolute": str(data.absolute()),
        },
        "robot": model.name,
        "units": "SI: metres, radians",
        "best_method": None if best is None else best.method,
        "choice": "the converged method that passes the fit-quality gate with the lowest cost "
        "(eq. 19); with --accept, the converged one with the lowest cost",
        "standard_errors": "standard_error is scaled by the a-posteriori variance factor (the "
        "one written to model.yaml); standard_error_formal uses the declared sigmas",
        "results": {
            r.method: {**r.to_dict(), "correlation": _matrix(r.correlation)} for r in results
        },
        "quality": {m: q.to_dict() for m, q in quality.items()},
        "hints": hints,
        "notes": list(notes),
        "bootstrap": None if boot is None else boot.to_dict(),
        "accepted": None,
    }
    if best is None:
        if not converged:
            fail("; ".join(f"{r.method}: {r.message}" for r in results)
                 + " (no parameter file written)", EXIT_NOT_CONVERGED)  # fmt: skip
        fail("the fit-quality gate failed for every converged method: "
             + "; ".join(f"{m}: {q.message()}" for m, q in quality.items())
             + "".join(f"\nhint: {h}" for h in hints)
             + "\nnothing written; --accept REASON writes the model anyway and records the "
             "reason in calibration.json and model.yaml", EXIT_POOR_FIT)  # fmt: skip
    best_quality = quality[best.method]
    if not best_quality.ok:
        record["accepted"] = {"status": best_quality.status, "reason": accept}
        err_console.print(f"[yellow]warning:[/] accepted despite {best_quality.status}: "
                          f"{escape(str(accept))}", highlight=False)  # fmt: skip
    calibrated = best.robot
    calibrated = dataclasses.replace(
        calibrated,
        metadata={**calibrated.metadata, "calibration": {
            "method": best.method, "input_sha256": ds.sha256, "input_file": str(data),
            "kincal_version": __version__, "dropped": list(best.dropped),
            "quality": best_quality.status, "accepted_reason": record["accepted"] and accept,
            "standard_errors": {n: float(v) for n, v in
                                zip(best.names, best.standard_errors, strict=True)},
        }},
    )  # fmt: skip
    try:
        out.mkdir(parents=True, exist_ok=True)
        # model.yaml first, the record that says which model it is last
        write_files([
            (out / "model.yaml", dumps_robot(calibrated)),
            (out / "calibration.json", json.dumps(record, indent=2, allow_nan=False) + "\n"),
        ])  # fmt: skip
    except OSError as exc:
        fail(f"cannot write into {out}: {exc}")
    console.print(
        f"best: {best.method.upper()} (converged, quality {best_quality.status}, lowest cost); wrote "
        f"{out / 'calibration.json'} and {out / 'model.yaml'}"
    )
    console.print(escape(f"report: kincal report {shlex.quote(str(out))} [--validate HELDOUT.csv]"),
                  highlight=False, soft_wrap=True)  # fmt: skip


def _matrix(a: np.ndarray) -> list[list[float | None]]:
    """A matrix for JSON (NaN and inf as null)."""
    return [[float(v) if math.isfinite(v) else None for v in row] for row in np.asarray(a)]


def _nominal_record(spec: str, model: Robot, identify_names: str | None) -> dict[str, Any]:
    """What ``kincal report`` needs to find the nominal model again, and to check it is the same.

    ``sha256`` is of the model as used (``dumps_robot`` after ``--identify``); ``file_sha256``
    of the model file as read (None for a built-in model).
    """
    path = None if spec.lower() in BUILTIN else Path(spec)
    return {
        "spec": spec,
        "builtin": path is None,
        "file": None if path is None else str(path.absolute()),
        "file_sha256": None if path is None else hashlib.sha256(path.read_bytes()).hexdigest(),
        "identify": identify_names,
        "name": model.name,
        "sha256": hashlib.sha256(dumps_robot(model).encode("utf-8")).hexdigest(),
    }


def _print_summary(
    results: list[CalibrationResult], quality: dict[str, FitQuality], best: CalibrationResult | None
) -> None:
    t = Table(title="methods (best: converged, passes the fit-quality gate, lowest cost)")
    for col in ("method", "status", "quality", "fit RMS [mm]", "fit max [mm]", "chi2/dof", ""):
        t.add_column(
            escape(col), justify="left" if col in ("method", "status", "quality") else "right"
        )
    for r in results:
        p = np.linalg.norm(r.errors[:, :3], axis=1)
        q = quality.get(r.method)
        t.add_row(r.method.upper(), r.status, "-" if q is None else q.status,
                  f"{np.sqrt(np.mean(p**2)) * 1e3:.4g}", f"{p.max() * 1e3:.4g}",
                  f"{r.variance_factor:.3g}", "best" if r is best else "")  # fmt: skip
    console.print(t)


def validate(
    data: Path = typer.Argument(..., help="Dataset CSV the calibration did not see."),
    robot: str = typer.Option(
        ..., "--robot", help="Built-in name or model YAML (e.g. DIR/model.yaml)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print JSON instead of tables."),
    iso9283: bool = typer.Option(
        False, "--iso9283", help="ISO 9283-style AP/RP from repeated ids."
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
    the poses (the 95th percentile is stated beside it); exit 6 when it fails.
    """
    model = load_robot_or_fail(robot)
    for name, v in (("--requirement-mm", requirement_mm), ("--requirement-deg", requirement_deg)):
        if v is not None and not (math.isfinite(v) and v > 0):
            fail(f"{name}: expected a number > 0, got {v}")
    ds = _read(data, model)
    err = pose_error(ds.T, forward_kinematics(model, ds.q))
    stats = error_summary(err, ds.has_orientation)
    out: dict[str, Any] = {"input": {"file": str(data), "sha256": ds.sha256}, "robot": model.name,
                           "statistics": stats, "per_pose": []}  # fmt: skip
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
        from kincal.io.export import display_pose_accuracy
        from kincal.validation import pose_accuracy_repeatability

        if ds.ids is None or len(set(ds.ids)) == len(ds):
            fail("--iso9283 needs repeated visits of the same commanded pose (rows sharing an id)")
        # the commanded pose of an id: the model at the mean joint values of its visits
        ids = np.array(ds.ids)
        uniq, inverse = np.unique(ids, return_inverse=True)
        q_cmd = np.stack([ds.q[inverse == k].mean(axis=0) for k in range(uniq.size)])
        try:
            apr = pose_accuracy_repeatability(forward_kinematics(model, q_cmd), ds.T, ids)
        except (InputError, ValueError) as exc:
            fail(str(exc))
        out["iso9283_style"] = {
            "note": "ISO 9283-style pose accuracy and repeatability (the standard's formulas; "
            "not a certification)",
            "per_pose": display_pose_accuracy(apr),
        }
    if as_json:
        typer.echo(json.dumps(out, indent=2))
        _exit_on_verdict(verdict)
        return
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
                *(f"{r[k]:.4f}" for k in ("AP_P_mm", "RP_l_mm", "AP_a_deg", "AP_b_deg", "AP_c_deg")),
            )  # fmt: skip
        console.print(it)
    if verdict is not None:
        for line in verdict["lines"]:
            console.print(escape(line), highlight=False)
    _exit_on_verdict(verdict)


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
