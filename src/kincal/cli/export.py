"""``kincal export``: the calibrated model for the controller (URDF, YAML, JSON, table).

An output that cannot be written (missing or read-only folder, full disk, permission, a
destination that is not a regular file) exits 2 naming it, with nothing written.
"""

from __future__ import annotations

from pathlib import Path

import typer

from kincal._files import write_text
from kincal.cli._common import check_output_or_fail, console, fail, load_robot_or_fail
from kincal.errors import InputError
from kincal.io.export import EXPORT_FORMATS, export_robot, provenance_record

__all__ = ["export"]


def export(
    robot: str = typer.Option(..., "--robot", help="Model YAML (e.g. DIR/model.yaml) or aria."),
    fmt: str = typer.Option("yaml", "--format", help="urdf, yaml, json or table."),
    out: Path | None = typer.Option(None, "--out", help="Output file (default: print)."),
    into: Path | None = typer.Option(
        None,
        "--into",
        help="Rewrite the named joints' origins of this existing URDF (keeps a .bak).",
    ),
    joints: str | None = typer.Option(
        None, "--joints", help="With --into: comma-separated URDF joint names, base to tool."
    ),
) -> None:
    """Export a model with its provenance (kincal version, source, calibration sha256, date)."""
    model = load_robot_or_fail(robot)
    calib = model.metadata.get("calibration", {}) if isinstance(model.metadata, dict) else {}
    sha = calib.get("input_sha256") if isinstance(calib, dict) else None
    if into is not None:
        from kincal.io.urdf import update_urdf_file

        if not joints:
            fail("--into needs --joints NAME1,...,NAMEn")
        names = [j.strip() for j in joints.split(",") if j.strip()]
        if len(names) != model.n_joints:
            fail(f"--joints: the model has {model.n_joints} joints, got {len(names)} names")
        check_output_or_fail(into, "--into")
        if out is not None:
            check_output_or_fail(out)
        try:
            prov = provenance_record(model, source=robot, calibration_sha256=sha)
            backup = update_urdf_file(into, model, names, out=out, provenance=prov)
        except (InputError, ValueError) as exc:  # OutputError included: exit 2, path named
            fail(str(exc))
        where = out if out is not None else into
        console.print(f"updated joints {', '.join(names)} in {where}"
                      + (f" (original kept as {backup})" if backup else ""))  # fmt: skip
        return
    if fmt not in EXPORT_FORMATS:
        fail(f"--format: expected one of {', '.join(EXPORT_FORMATS)}, got {fmt!r}")
    text = export_robot(model, fmt, source=robot, calibration_sha256=sha)  # type: ignore[arg-type]
    if out is None:
        typer.echo(text, nl=False)
        return
    try:
        write_text(out, text)
    except InputError as exc:  # OutputError: names the path; nothing written
        fail(f"--out: {exc}")
    console.print(f"wrote {out}")
