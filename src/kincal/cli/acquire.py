"""``kincal acquire``: the live ROS 1 acquisition node (paper sec. 5.1, Fig. 10)."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from kincal.cli._common import EXIT_OK, console, fail, load_robot_or_fail
from kincal.errors import KincalError
from kincal.io.ros_topics import JOINTS_TOPIC, PROBE_POSE_TOPIC
from kincal.ros.acquire import run_acquire
from kincal.ros.recorder import AcquireSettings

__all__ = ["acquire"]


def acquire(
    out: Path = typer.Option(
        ..., "--out", help="Dataset CSV, rewritten atomically after every row."
    ),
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
    robot: str = typer.Option("aria", "--robot", help="Built-in name or model YAML."),
    window_s: float = typer.Option(
        AcquireSettings.window_s, "--window-s", help="Averaging and stillness window [s]."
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
    model = load_robot_or_fail(robot)
    try:
        rows = run_acquire(
            out, fixture=fixture, joints_topic=joints, pose_topic=pose, base_pose_topic=base_pose,
            joint_map=joint_map, robot=model, settings=AcquireSettings(window_s=window_s),
            resume=resume, pose_source="target" if target_pose else "measured",
            ui=False if no_ui else None, argv=[sys.argv[0]],
        )  # fmt: skip
    except (KincalError, ValueError) as exc:
        fail(str(exc))
    console.print(f"{rows} row(s) in {out}")
    raise typer.Exit(EXIT_OK)
