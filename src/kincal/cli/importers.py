"""``kincal import motive`` and ``kincal import bag``: measurements to the dataset CSV.

``--out`` is checked before the import (a new path or a regular file in an existing folder);
a write that fails (full disk, permission, read-only) exits 2 naming it, with nothing written.
"""

from __future__ import annotations

import math
from pathlib import Path

import typer

from kincal.cli import import_urdf
from kincal.cli._common import (
    JOINTS_TOPIC,
    check_output_or_fail,
    console,
    fail,
    load_robot_or_fail,
    out_file_option,
    robot_csv_comment,
    robot_line,
    robot_option,
    robot_record,
)
from kincal.errors import InputError

__all__ = ["app"]

app = typer.Typer(
    rich_markup_mode=None,  # help texts carry units in brackets, e.g. [mm]
    help="Import measurements (motion capture, ROS bags) into the dataset CSV.",
    no_args_is_help=True,
)
app.command("urdf")(import_urdf.import_urdf)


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
    out: Path = out_file_option(..., "Dataset CSV to write."),
    robot: str = robot_option(),
    up_axis: str = typer.Option("y", "--up-axis", help="Motive's up axis: y (default) or z."),
    time_offset_s: float = typer.Option(0.0, "--time-offset-s", help="Added to joint times [s]."),
    tool_xyz_mm: tuple[float, float, float] = typer.Option(
        (0.0, 0.0, 0.0), "--tool-xyz-mm", help="Tool frame in the probe body frame: position [mm]."
    ),
    tool_rpy_deg: tuple[float, float, float] = typer.Option(
        (0.0, 0.0, 0.0), "--tool-rpy-deg", help="Tool frame in the probe body frame: RPY/zyx [deg]."
    ),
    markers: str | None = typer.Option(
        None,
        "--markers",
        help="Write the probe's measured markers (m1_x_m ..) instead of its "
        "pose: 'all' (name order) or comma-separated marker names, the first being the tool.",
    ),
    bodies: str | None = typer.Option(
        None,
        "--bodies",
        help="Comma-separated rigid bodies 2..K on the end effector beside the probe (body 1, "
        "the tool): write their poses too (b2_x_m .. columns); their offsets are identified.",
    ),
) -> None:
    """Static poses of the probe in the robot base frame, matched to joint values."""
    import numpy as np

    from kincal.dataset import write_csv
    from kincal.io.motive import import_motive
    from kincal.spatial import transform_from_xyz_rpy

    model = load_robot_or_fail(robot)
    rec = robot_record(robot, model)
    console.print(robot_line(rec), highlight=False)
    if up_axis not in ("y", "z"):
        fail(f"--up-axis: expected y or z, got {up_axis!r}")
    check_output_or_fail(out)
    for name, values in (("--tool-xyz-mm", tool_xyz_mm), ("--tool-rpy-deg", tool_rpy_deg)):
        if not all(math.isfinite(v) for v in values):
            fail(f"{name}: every value must be finite, got {' '.join(f'{v:g}' for v in values)}")
    if not math.isfinite(time_offset_s):
        fail(f"--time-offset-s: expected a finite value [s], got {time_offset_s:g}")
    T_probe_ee = transform_from_xyz_rpy(np.array(tool_xyz_mm) * 1e-3, np.deg2rad(tool_rpy_deg))
    try:
        res = import_motive(take, base=base, probe=probe, joints_path=joints, up_axis=up_axis,  # type: ignore[arg-type]
                            time_offset_s=time_offset_s, T_probe_ee=T_probe_ee,
                            markers=_marker_option(markers),
                            bodies=_body_option(bodies))  # fmt: skip
        if res.dataset.n_joints != model.n_joints:
            fail(
                f"{joints}: {res.dataset.n_joints} joint columns, the model {model.name!r} has {model.n_joints}"
            )
        write_csv(out, res.dataset, model, comment=robot_csv_comment(rec))
    except (InputError, ValueError) as exc:  # OutputError included: exit 2, path named
        fail(str(exc))
    console.print(f"wrote {len(res.dataset)} static poses to {out} (base spread "
                  f"{res.base_spread_m * 1e3:.3f} mm)"
                  + (f"; markers m1..m{len(res.marker_names)}: {', '.join(res.marker_names)}"
                     if res.marker_names else "")
                  + (f"; bodies b1..b{len(res.body_names) + 1}: {probe}, "
                     f"{', '.join(res.body_names)}" if res.body_names else ""))  # fmt: skip


def _body_option(value: str | None) -> tuple[str, ...]:
    """``--bodies``: comma-separated rigid-body names (bodies 2..K), or none."""
    if value is None:
        return ()
    names = tuple(v.strip() for v in value.split(",") if v.strip())
    if not names:
        fail("--bodies: expected comma-separated rigid-body names")
    return names


def _marker_option(value: str | None) -> bool | tuple[str, ...]:
    """``--markers``: None (the pose), ``all`` or comma-separated marker names."""
    if value is None:
        return False
    if value.strip().lower() == "all":
        return True
    names = tuple(v.strip() for v in value.split(",") if v.strip())
    if not names:
        fail("--markers: expected 'all' or comma-separated marker names")
    return names


@app.command("bag")
def bag(
    path: Path = typer.Argument(..., help="ROS 1 .bag, or ROS 2 bag directory / .db3 / .mcap."),
    pose: str = typer.Option(
        ..., "--pose", help="PoseStamped topic of the probe, e.g. /mocap_node/probe/pose."
    ),
    out: Path = out_file_option(..., "Dataset CSV to write."),
    joints: str = typer.Option(JOINTS_TOPIC, "--joints", help="JointState topic."),
    base_pose: str | None = typer.Option(
        None, "--base-pose", help="PoseStamped topic of the base body."
    ),
    joint_map: Path | None = typer.Option(
        None, "--joint-map", help="YAML: driver joint name -> model joint (1-based)."
    ),
    robot: str = robot_option(),
    clock_offset_s: float | None = typer.Option(
        None, "--clock-offset-s", help="Known offset of the pose clock [s] (default: estimated)."
    ),
    stamps: str = typer.Option(
        "header", "--stamps", help="header (message stamps) or receive (bag time)."
    ),
    tolerance_ms: float = typer.Option(
        20.0, "--tolerance-ms", help="Largest stamp mismatch of a pair [ms]."
    ),
    markers: str | None = typer.Option(
        None,
        "--markers",
        help="Comma-separated PoseStamped topics of measured points (m1 "
        "first, the tool point): write m1_x_m .. columns instead of the --pose pose.",
    ),
    bodies: str | None = typer.Option(
        None,
        "--bodies",
        help="Comma-separated PoseStamped topics of more rigid bodies on the end effector "
        "(bodies 2..K beside the --pose body, the tool): write b2_x_m .. columns too.",
    ),
) -> None:
    """Static poses from a bag of joint states and motion-capture poses, clocks synchronised."""
    model = load_robot_or_fail(robot)
    rec = robot_record(robot, model)
    console.print(robot_line(rec), highlight=False)
    if stamps not in ("header", "receive"):
        fail(f"--stamps: expected header or receive, got {stamps!r}")
    if not (math.isfinite(tolerance_ms) and tolerance_ms > 0):  # the library's check is in s
        fail(f"--tolerance-ms: expected a finite value > 0 [ms], got {tolerance_ms:g}")
    check_output_or_fail(out)
    try:
        from kincal.io.rosbag import import_bag

        res = import_bag(
            path, pose_topic=pose, joints_topic=joints, base_pose_topic=base_pose,
            joint_map=joint_map, robot=model, stamps=stamps,  # type: ignore[arg-type]
            clock_offset_s=clock_offset_s, tolerance_s=tolerance_ms * 1e-3,
            marker_topics=tuple(t.strip() for t in (markers or "").split(",") if t.strip()),
            body_topics=_body_option(bodies),
        )  # fmt: skip
        extra = res.csv_columns()
        from kincal._files import write_text
        from kincal.dataset import dataset_to_csv_text

        write_text(out, dataset_to_csv_text(res.dataset, model, extra=extra,
                                            comment=robot_csv_comment(rec)))  # fmt: skip
    except ImportError as exc:
        fail(f"reading bags needs the 'bag' extra (pip install 'kincal[bag]'): {exc}")
    except (InputError, ValueError) as exc:  # OutputError included: exit 2, path named
        fail(str(exc))
    console.print(res.summary(), highlight=False)
    console.print(f"wrote {len(res.dataset)} static poses to {out}")
