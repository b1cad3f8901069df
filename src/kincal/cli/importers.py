"""``kincal import motive`` and ``kincal import bag``: measurements to the dataset CSV."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer

from kincal.cli._common import console, fail, load_robot_or_fail
from kincal.dataset import write_csv
from kincal.errors import InputError
from kincal.spatial import transform_from_xyz_rpy

__all__ = ["app"]

app = typer.Typer(help="Import measurements (motion capture, ROS bags) into the dataset CSV.",
                  no_args_is_help=True)  # fmt: skip


@app.command("motive")
def motive(
    take: Path = typer.Argument(..., help="OptiTrack Motive CSV export (format 1.2x)."),
    base: str = typer.Option(..., "--base", help="Rigid body of the markers on the robot base."),
    probe: str = typer.Option(..., "--probe", help="Rigid body of the end-effector probe."),
    joints: Path = typer.Option(
        ...,
        "--joints",
        help="Joint values: [id,] [t_s,] q1_rad..qn_rad (one row per pose or timed).",
    ),
    out: Path = typer.Option(..., "--out", help="Dataset CSV to write."),
    robot: str = typer.Option("aria", "--robot", help="Built-in name or model YAML."),
    up_axis: str = typer.Option("y", "--up-axis", help="Motive's up axis: y (default) or z."),
    time_offset_s: float = typer.Option(0.0, "--time-offset-s", help="Added to joint times [s]."),
    tool_xyz_mm: tuple[float, float, float] = typer.Option(
        (0.0, 0.0, 0.0), "--tool-xyz-mm", help="Tool frame in the probe body frame: position [mm]."
    ),
    tool_rpy_deg: tuple[float, float, float] = typer.Option(
        (0.0, 0.0, 0.0), "--tool-rpy-deg", help="Tool frame in the probe body frame: RPY/zyx [deg]."
    ),
) -> None:
    """Static poses of the probe in the robot base frame, matched to joint values."""
    from kincal.io.motive import import_motive

    model = load_robot_or_fail(robot)
    if up_axis not in ("y", "z"):
        fail(f"--up-axis: expected y or z, got {up_axis!r}")
    T_probe_ee = transform_from_xyz_rpy(np.array(tool_xyz_mm) * 1e-3, np.deg2rad(tool_rpy_deg))
    try:
        res = import_motive(take, base=base, probe=probe, joints_path=joints, up_axis=up_axis,  # type: ignore[arg-type]
                            time_offset_s=time_offset_s, T_probe_ee=T_probe_ee)  # fmt: skip
        if res.dataset.n_joints != model.n_joints:
            fail(
                f"{joints}: {res.dataset.n_joints} joint columns, the model {model.name!r} has {model.n_joints}"
            )
        write_csv(out, res.dataset, model)
    except (InputError, ValueError) as exc:
        fail(str(exc))
    console.print(f"wrote {len(res.dataset)} static poses to {out} (base spread "
                  f"{res.base_spread_m * 1e3:.3f} mm)")  # fmt: skip
