"""``kincal import urdf``: a serial chain of a URDF as a kincal model file (exact Hayati/mDH)."""

from __future__ import annotations

from pathlib import Path

import typer

from kincal.cli._common import console, escape, fail, out_file_option
from kincal.errors import InputError

__all__ = ["import_urdf"]


def import_urdf(
    urdf: Path = typer.Argument(..., help="The robot's URDF (meshes are not needed)."),
    base: str = typer.Option(..., "--base", help="Link of the model's base frame."),
    tip: str = typer.Option(..., "--tip", help="Link at the end of the chain."),
    out: Path = out_file_option(..., "Model YAML to write."),
    tool: str | None = typer.Option(
        None, "--tool", help="Link fixed to --tip used as the tool frame (default: --tip)."
    ),
    name: str | None = typer.Option(None, "--name", help="Model name (default: the URDF's)."),
) -> None:
    """The chain --base .. --tip of a URDF as a model file whose FK equals the URDF's."""
    from kincal.io.model_file import save_robot
    from kincal.io.urdf import import_urdf as import_chain

    try:
        robot = import_chain(urdf, base=base, tip=tip, tool=tool, name=name, masses=True)
        save_robot(robot, out)
    except InputError as exc:  # OutputError (an unwritable --out) included
        fail(str(exc))
    console.print(
        escape(
            f"wrote {out}: {robot.name!r}, {robot.n_joints} joints "
            f"({', '.join(robot.joint_names or ())}), {len(robot.identified_names)} parameters "
            "identified by default"
            + (
                f"; link masses {robot.masses.sum():.4g} kg from <inertial>, compliances c1 .. "
                f"c{robot.n_joints} not identified (--compliance)"
                if robot.masses is not None
                else ""
            )
        ),
        highlight=False,
    )
