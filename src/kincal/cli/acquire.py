"""``kincal acquire``: the live ROS 1 acquisition node (paper sec. 5.1, Fig. 10)."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from kincal.cli._common import (
    EXIT_OK,
    JOINTS_TOPIC,
    PROBE_POSE_TOPIC,
    console,
    fail,
    load_robot_or_fail,
    out_file_option,
    robot_csv_comment,
    robot_line,
    robot_option,
    robot_record,
)
from kincal.errors import KincalError

#: the default of ``--window-s``, as ``kincal.ros.recorder.AcquireSettings.window_s`` (a test
#: checks they agree; repeated so that ``kincal --help`` does not import the ROS node)
WINDOW_S = 0.5

__all__ = ["acquire"]


def acquire(
    out: Path = out_file_option(..., "Dataset CSV, rewritten atomically after every row."),
    fixture: str = typer.Option(
        "aria-table2", "--fixture", help="aria-table2 or a fixture design CSV."
    ),
    joints: str = typer.Option(JOINTS_TOPIC, "--joints", help="JointState topic."),
    pose: str = typer.Option(PROBE_POSE_TOPIC, "--pose", help="PoseStamped topic of the probe."),
    base_pose: str | None = typer.Option(
        None, "--base-pose", help="PoseStamped topic of the base body."
    ),
    joint_map: Path | None = typer.Option(
        None, "--joint-map", help="YAML: driver joint name -> model joint."
    ),
    robot: str = robot_option(),
    window_s: float = typer.Option(
        WINDOW_S, "--window-s", help="Averaging and stillness window [s]."
    ),
    resume: bool = typer.Option(False, "--resume", help="Append to an existing dataset CSV."),
    target_pose: bool = typer.Option(
        False,
        "--target-pose",
        help="Store the fixture's target pose (calibration tool) instead of the measured one.",
    ),
    no_ui: bool = typer.Option(False, "--no-ui", help="No terminal display (services only)."),
) -> None:
    """Record fixture poses on a key press or a ROS service call (std_srvs/Trigger)."""
    from kincal.ros.acquire import run_acquire
    from kincal.ros.recorder import AcquireSettings

    model = load_robot_or_fail(robot)
    rec = robot_record(robot, model)
    console.print(robot_line(rec), highlight=False)
    try:
        rows = run_acquire(
            out, fixture=fixture, joints_topic=joints, pose_topic=pose, base_pose_topic=base_pose,
            joint_map=joint_map, robot=model, settings=AcquireSettings(window_s=window_s),
            resume=resume, pose_source="target" if target_pose else "measured",
            ui=False if no_ui else None, argv=[sys.argv[0]], comment=robot_csv_comment(rec),
        )  # fmt: skip
    except (KincalError, ValueError) as exc:
        fail(str(exc))
    console.print(f"{rows} row(s) in {out}")
    raise typer.Exit(EXIT_OK)
