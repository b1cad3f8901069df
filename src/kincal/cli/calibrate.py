"""``kincal calibrate`` and ``kincal validate``."""

from __future__ import annotations

import json
import math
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
    EXIT_UNIDENTIFIABLE,
    console,
    err_console,
    fail,
    load_robot_or_fail,
)
from kincal.dataset import Dataset, DatasetWarning, read_csv
from kincal.errors import IdentifiabilityError, InputError
from kincal.identification import METHODS, CalibrationResult, identify
from kincal.io.model_file import dumps_robot
from kincal.kinematics import forward_kinematics
from kincal.model import Robot, identify_mask_from_spec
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
    if robot.is_length[robot.index(name)]:
        return f"{value * 1e3:{fmt}} mm"
    return f"{value * _DEG:{fmt}} deg"


def _print_result(robot: Robot, res: CalibrationResult) -> None:
    t = Table(title=f"{res.method.upper()}: {res.message}", show_lines=False)
    for col in ("parameter", "nominal", "identified", "std. error", "change"):
        t.add_column(col, justify="right" if col != "parameter" else "left")
    for n, a, b, s in zip(res.names, res.x0, res.x, res.standard_errors, strict=True):
        t.add_row(n, _display(robot, n, a), _display(robot, n, b), _display(robot, n, s, ".3g"),
                  _display(robot, n, b - a))  # fmt: skip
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
) -> None:
    """Identify the model's parameters from measured poses; writes calibration.json and model.yaml."""
    model = load_robot_or_fail(robot)
    methods = list(METHODS) if method == "all" else [method]
    if any(m not in METHODS for m in methods):
        fail(f"--method: expected ols, opt1, opt2 or all, got {method!r}")
    if not (sigma_pos_mm > 0 and sigma_rot_deg > 0):
        fail("--sigma-pos-mm and --sigma-rot-deg must be > 0")
    if not (opt1_span_mm > 0 and opt1_span_deg > 0):
        fail("--opt1-span-mm and --opt1-span-deg must be > 0")
    if identify_names:
        try:
            model = model.with_identify(identify_mask_from_spec(identify_names, model))
        except ValueError as exc:
            fail(f"--identify: {exc}")
    ds = _read(data, model)
    results: list[CalibrationResult] = []
    for m in methods:
        try:
            res = identify(model, ds, m, sigma_pos=sigma_pos_mm * 1e-3, sigma_rot=sigma_rot_deg / _DEG,  # type: ignore[arg-type]
                           drop_unidentifiable=drop_unidentifiable, robust=robust,
                           span_length=opt1_span_mm * 1e-3, span_angle=opt1_span_deg / _DEG)  # fmt: skip
        except IdentifiabilityError as exc:
            fail(f"{exc}\nhint: pass --drop-unidentifiable to fix these at their nominal values, "
                 "or remove them from the model's identify list", EXIT_UNIDENTIFIABLE)  # fmt: skip
        except ValueError as exc:
            fail(str(exc))
        _print_result(model, res)
        results.append(res)
    failed = [r for r in results if not r.success]
    if failed:
        fail("; ".join(f"{r.method}: {r.message}" for r in failed)
             + " (no parameter file written)", EXIT_NOT_CONVERGED)  # fmt: skip
    best = min(results, key=lambda r: r.cost)
    record: dict[str, Any] = {
        "kincal_version": __version__,
        "input": {
            "file": str(data),
            "sha256": ds.sha256,
            "rows": len(ds),
            "has_orientation": ds.has_orientation,
        },
        "robot": model.name,
        "units": "SI: metres, radians",
        "best_method": best.method,
        "results": {r.method: r.to_dict() for r in results},
    }
    calibrated = best.robot
    calibrated = type(calibrated)(
        links=calibrated.links, joint_types=calibrated.joint_types, limits=calibrated.limits,
        base=calibrated.base, tool=calibrated.tool, identify=calibrated.identify_mask,
        name=calibrated.name, joint_names=calibrated.joint_names,
        metadata={**calibrated.metadata, "calibration": {
            "method": best.method, "input_sha256": ds.sha256, "input_file": str(data),
            "kincal_version": __version__, "dropped": list(best.dropped)}},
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
        f"best: {best.method.upper()}; wrote {out / 'calibration.json'} and {out / 'model.yaml'}"
    )


def validate(
    data: Path = typer.Argument(..., help="Dataset CSV the calibration did not see."),
    robot: str = typer.Option(
        ..., "--robot", help="Built-in name or model YAML (e.g. DIR/model.yaml)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print JSON instead of tables."),
    iso9283: bool = typer.Option(
        False, "--iso9283", help="ISO 9283-style AP/RP from repeated ids."
    ),
) -> None:
    """Per-pose errors of a model on a data set (held-out validation)."""
    model = load_robot_or_fail(robot)
    ds = _read(data, model)
    err = pose_error(ds.T, forward_kinematics(model, ds.q))
    stats = error_summary(err, ds.has_orientation)
    out: dict[str, Any] = {"input": {"file": str(data), "sha256": ds.sha256}, "robot": model.name,
                           "statistics": stats, "per_pose": []}  # fmt: skip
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
        return
    t = Table(title=f"validation of {model.name} on {data.name} ({len(ds)} poses)")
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
