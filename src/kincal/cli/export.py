"""``kincal export``: the calibrated model for the controller (URDF, YAML, JSON, table).

Every export checks its own output before writing it (``docs/export.md``, "Every export checks
itself"): read back, its forward kinematics must equal the model's to 1e-9 m / rad, else the
command exits 2 with nothing written. An output that cannot be written (missing or read-only
folder, full disk, permission, a destination that is not a regular file) exits 2 naming it,
with nothing written.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from kincal._files import write_text
from kincal.cli._common import (
    check_output_or_fail,
    console,
    err_console,
    fail,
    load_robot_or_fail,
    out_file_option,
    robot_option,
    warn,
)
from kincal.errors import InputError

if TYPE_CHECKING:
    from kincal.model import Robot

__all__ = ["export"]


def _refuse_edited(spec: str, model: Robot) -> None:
    """Exit 2 when the model was edited after ``kincal calibrate`` wrote it: the export would
    carry the provenance of a calibration that did not produce its parameters."""
    from kincal.io.provenance import edit_summary, edits_since_calibration

    edits = edits_since_calibration(model)
    if edits:
        fail(f"{spec}: edited after its calibration ({edit_summary(edits)}): its export would carry the "
             "provenance of a calibration that did not produce these parameters; export the "
             "model kincal calibrate wrote, or delete its metadata.calibration to export it as a "
             "model of your own")  # fmt: skip


def _warn_accepted(spec: str, model: Robot) -> None:
    """A calibration that failed the fit-quality gate and was written with ``--accept``: the
    export goes on (the reason is recorded), and says so before the model reaches a
    controller."""
    cal = model.metadata.get("calibration")
    if isinstance(cal, dict) and cal.get("accepted_reason"):
        warn(f"{spec}: its calibration failed the fit-quality gate ({cal.get('quality')}) and was "
             f"written with --accept ({cal['accepted_reason']!r}); review it before it drives "
             "an arm")  # fmt: skip


def _into(model_spec: str, into: Path, joints: str | None, out: Path | None) -> None:
    from kincal.io.export import ExportCheckError, provenance_record
    from kincal.io.urdf.patch import imported_chain, plan_urdf_update, update_urdf_file

    model = load_robot_or_fail(model_spec)
    _refuse_edited(model_spec, model)
    _warn_accepted(model_spec, model)
    chain = imported_chain(model)
    names: list[str] | None = None
    if joints:
        names = [j.strip() for j in joints.split(",") if j.strip()]
        if len(names) != model.n_joints:
            fail(f"--joints: the model has {model.n_joints} joints, got {len(names)} names")
    elif chain is None:
        fail("--into needs --joints NAME1,...,NAMEn: the model has no metadata.urdf (it was not "
             "made by kincal import urdf), so its URDF joints are not known")  # fmt: skip
    check_output_or_fail(into, "--into")
    if out is not None:
        check_output_or_fail(out)
    try:
        prov = provenance_record(model, source=model_spec)
        text = into.read_bytes().decode("utf-8")
        plan = plan_urdf_update(text, model, names, file=str(into))
        backup = update_urdf_file(into, model, names, out=out, provenance=prov)
    except ExportCheckError as exc:
        fail(f"--into {into}: {exc}")
    except UnicodeDecodeError as exc:
        fail(f"--into: {into}: not UTF-8 text: {exc.reason}")
    except (InputError, ValueError) as exc:  # OutputError included: exit 2, path named
        fail(str(exc))
    except OSError as exc:
        fail(f"--into: cannot read {into}: {exc.strerror}")
    where = out if out is not None else into
    console.print(f"updated joints {', '.join(plan.rewritten)} in {where}"
                  + (f" (original kept as {backup})" if backup else ""))  # fmt: skip
    _compliance_beside(model, where, model_spec)
    if plan.writes_base and plan.writes_tool:
        console.print(f"{plan.base_link} -> {plan.tool_link} is the model's base -> tool; "
                      "read back: FK equal to 1e-9")  # fmt: skip
    else:
        console.print(
            f"no metadata.urdf: frame 0 taken as link {plan.base_link} (T_parent_0 = I); the "
            "model's base and tool are not written; read back: FK of the joints equal to 1e-9"
        )


def export(
    robot: str = robot_option("Model YAML (e.g. DIR/model.yaml) or aria."),
    fmt: str = typer.Option("yaml", "--format", help="urdf, yaml, json or table."),
    out: Path | None = out_file_option(None, "Output file (default: print)."),
    into: Path | None = typer.Option(
        None,
        "--into",
        help="Rewrite the model's joint origins (and base and tool, for a model from "
        "kincal import urdf) in this existing URDF (keeps a .bak).",
    ),
    joints: str | None = typer.Option(
        None,
        "--joints",
        help="With --into: comma-separated URDF joint names, base to tool (default: the "
        "imported model's metadata.urdf joints).",
    ),
) -> None:
    """Export a model with its provenance (kincal version, source, calibration sha256, date).

    Every output is read back and checked against the model before it is written.
    """
    from kincal.io.export import EXPORT_FORMATS, ExportCheckError, export_robot

    if into is not None:
        _into(robot, into, joints, out)
        return
    model = load_robot_or_fail(robot)
    _refuse_edited(robot, model)
    _warn_accepted(robot, model)
    if fmt not in EXPORT_FORMATS:
        fail(f"--format: expected one of {', '.join(EXPORT_FORMATS)}, got {fmt!r}")
    try:
        text = export_robot(model, fmt, source=robot)  # type: ignore[arg-type]
    except ExportCheckError as exc:
        fail(str(exc))
    if out is None:
        typer.echo(text, nl=False)
        if fmt == "urdf" and model.has_masses:
            err_console.print("note: URDF cannot carry joint compliance; with --out the "
                              "compliance table is written beside it (or use --format yaml)")  # fmt: skip
        return
    try:
        write_text(out, text)
    except InputError as exc:  # OutputError: names the path; nothing written
        fail(f"--out: {exc}")
    console.print(f"wrote {out}")
    if fmt == "urdf":
        _compliance_beside(model, out, robot)


def _compliance_beside(model: Robot, urdf: Path, source: str) -> None:
    """A robot with masses: the compliance table beside the URDF, and say why."""
    if not model.has_masses:
        return
    from kincal.io.export import compliance_table, compliance_table_path, provenance_record

    table = compliance_table_path(urdf)
    try:
        write_text(
            table, compliance_table(model, provenance=provenance_record(model, source=source))
        )
    except InputError as exc:
        fail(f"compliance table: {exc}")
    console.print(f"URDF cannot carry joint compliance: wrote the compliance table {table} "
                  "(c, masses, payload, gravity; the URDF is the rigid geometry)")  # fmt: skip
