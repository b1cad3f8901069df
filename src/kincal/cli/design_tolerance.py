"""``kincal design tolerance``: how precisely the fixture's slots must be made.

Monte Carlo over virtual robots and manufacturing errors of the slots, calibrated on the design's
nominal slot poses (:mod:`kincal.fixture.tolerance`); with ``--sheet`` also the manufacturing
sheet (:mod:`kincal.fixture.sheet`) at the largest tolerance meeting the requirement. Lengths in
mm, angles in deg, the plate scale in ppm, every option says so. The result folder is written as
a unit (:func:`kincal._files.staged_folder`): ``tolerance.csv``, ``tolerance.json``,
``tolerance.png`` and, with ``--sheet``, ``sheet.svg`` and ``sheet.csv``. Bad input exits 2
naming the option and writes nothing; ``--sheet`` when no level meets the requirement writes the
rest and exits 6.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from kincal._files import staged_folder, write_bytes, write_text
from kincal.cli._common import (
    EXIT_REQUIREMENT,
    check_folder_or_fail,
    console,
    err_console,
    escape,
    fail,
    load_robot_or_fail,
    progress_bar,
    sigma_joint_option,
)
from kincal.errors import InputError
from kincal.units import DEG, MM

if TYPE_CHECKING:
    from rich.table import Table

    from kincal.fixture.tolerance import ToleranceStudy

__all__ = ["COMMAND", "tolerance"]

COMMAND = "design tolerance"
"""The command named in the completion marker of a ``design tolerance`` folder."""


def _numbers(text: str, option: str) -> list[float]:
    """A comma list of finite numbers >= 0, or exit 2 naming ``option``."""
    parts = [p.strip() for p in text.split(",")]
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        fail(f"{option}: expected a comma list of numbers, got {text!r}")
    bad = [v for v in vals if not (math.isfinite(v) and v >= 0)]
    if bad or not vals:
        fail(f"{option}: expected finite numbers >= 0, got {text!r}")
    return vals


def _model_sha256(spec: str) -> tuple[str, str]:
    """sha256 of the model file the robot was read from, and what that file is."""
    from kincal.robots import BUILTIN

    if spec.lower() in BUILTIN:
        name = f"{spec.lower()}.yaml"
        data = resources.files("kincal.robots").joinpath(name).read_bytes()
        return hashlib.sha256(data).hexdigest(), f"built-in {name}"
    return hashlib.sha256(Path(spec).read_bytes()).hexdigest(), str(spec)


def _table(st: ToleranceStudy) -> Table:
    from rich.table import Table

    t = Table(title=escape(f"{st.design}: {st.robots} virtual robots, largest error in the "
                           f"working region ({st.method}, {st.distribution} slot errors)"))  # fmt: skip
    for col in ("slot tolerance", "position [mm] median / P95", "rotation [deg] median / P95",
                "robots OK", "failed"):  # fmt: skip
        t.add_column(escape(col), justify="right")
    for lv, s in zip(st.levels, st.summary, strict=True):
        tol = f"+-{lv.position / MM:g} mm, +-{math.degrees(lv.rotation):g} deg"
        if lv.plate_scale:
            tol += f", +-{lv.plate_scale * 1e6:g} ppm"
        t.add_row(
            escape(tol),
            f"{s['position_median'] / MM:.3g} / {s['position_p95'] / MM:.3g}",
            f"{math.degrees(s['rotation_median']):.3g} / {math.degrees(s['rotation_p95']):.3g}",
            f"{100 * s['fraction_meeting']:.1f}%", str(s["failed"]),
        )  # fmt: skip
    t.caption = (f"OK: position <= {st.requirement_pos / MM:g} mm and rotation <= "
                 f"{math.degrees(st.requirement_rot):g} deg on every region pose")  # fmt: skip
    return t


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    return buf.getvalue()


def tolerance(
    design_csv: Path = typer.Argument(..., help="Fixture specification CSV (kincal design ...)."),
    robot_spec: str = typer.Option(..., "--robot", help="Built-in name (aria) or model YAML."),
    robots: int = typer.Option(200, "--robots", help="Number K of virtual robots."),
    slot_pos_mm: str = typer.Option(
        "0,0.05,0.1,0.2,0.5",
        "--slot-pos-mm",
        help="Slot position tolerances, +- per axis, one per level (comma list) [mm].",
    ),
    slot_rot_deg: str = typer.Option(
        "0,0.02,0.05,0.1,0.2",
        "--slot-rot-deg",
        help="Slot rotation tolerances, +- about each axis, one per level (or one) [deg].",
    ),
    plate_scale_ppm: str = typer.Option(
        "0", "--plate-scale-ppm", help="Systematic plate scale, +-, one per level (or one) [ppm]."
    ),
    requirement_mm: float = typer.Option(
        1.0, "--requirement-mm", help="Position requirement [mm]."
    ),
    requirement_deg: float = typer.Option(
        0.66, "--requirement-deg", help="Orientation requirement [deg]."
    ),
    distribution: str = typer.Option(
        "uniform",
        "--distribution",
        help="Slot errors: uniform within +-tol, or normal (sigma tol/3, truncated at +-tol).",
    ),
    method: str = typer.Option(
        "linear", "--method", help="linear (first order about the truth, fast) or exact."
    ),
    check_robots: int = typer.Option(
        10, "--check-robots", help="Robots also computed with the other method (the check)."
    ),
    sigma_joint_deg: float = sigma_joint_option(),
    region_poses: int = typer.Option(200, "--region-poses", help="Held-out poses in the region."),
    seed: int = typer.Option(0, "--seed", help="Seed; results do not depend on --jobs."),
    jobs: int = typer.Option(1, "--jobs", help="Worker processes (-1: every core)."),
    sheet: bool = typer.Option(
        False, "--sheet", help="Also the manufacturing sheet (SVG plan view, CSV slot table)."
    ),
    out_dir: Path = typer.Option(Path("tolerance"), "--out-dir", help="Folder for the results."),
) -> None:
    """Slot tolerance against calibrated accuracy: the largest tolerance meeting the requirement."""
    from kincal.fixture import read_design_csv
    from kincal.fixture.sheet import sheet_csv_text, sheet_svg_text
    from kincal.fixture.tolerance import (
        DISTRIBUTIONS,
        METHODS,
        tolerance_figure,
        tolerance_levels,
        tolerance_study,
    )

    robot = load_robot_or_fail(robot_spec)
    try:
        design = read_design_csv(design_csv, n_joints=robot.n_joints)
    except InputError as exc:
        fail(f"DESIGN_CSV: {exc}")
    pos = _numbers(slot_pos_mm, "--slot-pos-mm")
    rot = _numbers(slot_rot_deg, "--slot-rot-deg")
    ppm = _numbers(plate_scale_ppm, "--plate-scale-ppm")
    options = {"position": "--slot-pos-mm", "rotation": "--slot-rot-deg",
               "plate_scale": "--plate-scale-ppm"}  # fmt: skip
    try:
        levels = tolerance_levels([p * MM for p in pos], [r * DEG for r in rot],
                                  [s * 1e-6 for s in ppm])  # fmt: skip
    except InputError as exc:
        msg = str(exc)
        key = options.get(exc.key or "", exc.key or "")
        fail(f"{key}: {msg.split(': ', 1)[-1]}")
    for opt, v in (("--requirement-mm", requirement_mm), ("--requirement-deg", requirement_deg)):
        if not (math.isfinite(v) and v > 0):
            fail(f"{opt}: expected a finite number > 0, got {v}")
    if not (math.isfinite(sigma_joint_deg) and sigma_joint_deg >= 0):
        fail(f"--sigma-joint-deg: expected a finite number >= 0, got {sigma_joint_deg}")
    dist, meth = distribution.lower(), method.lower()
    if dist not in DISTRIBUTIONS:
        fail(f"--distribution: expected one of {', '.join(DISTRIBUTIONS)}, got {distribution!r}")
    if meth not in METHODS:
        fail(f"--method: expected one of {', '.join(METHODS)}, got {method!r}")
    for opt, n, low in (("--robots", robots, 1), ("--check-robots", check_robots, 0),
                        ("--region-poses", region_poses, 1)):  # fmt: skip
        if n < low:
            fail(f"{opt}: expected >= {low}, got {n}")
    if jobs == 0 or jobs < -1:
        fail(f"--jobs: expected a positive number or -1, got {jobs}")
    check_folder_or_fail(out_dir, COMMAND, "--out-dir")  # before the Monte Carlo
    sha, model_file = _model_sha256(robot_spec)
    try:
        with progress_bar() as prog:
            task = prog.add_task("virtual robots", total=robots)
            st = tolerance_study(
                design, robot, levels=levels, robots=robots, seed=seed, distribution=dist,  # type: ignore[arg-type]
                method=meth, check_robots=check_robots,  # type: ignore[arg-type]
                requirement_pos=requirement_mm * MM, requirement_rot=requirement_deg * DEG,
                joint_noise=sigma_joint_deg * DEG, region_poses=region_poses, jobs=jobs,
                progress=lambda done: prog.update(task, completed=done),
            )  # fmt: skip
    except InputError as exc:
        fail(f"{design_csv}: {exc}")
    console.print(_table(st))
    sentence = st.limit.sentence(f"the {st.design} fixture")
    console.print(f"[bold]{escape(sentence)}[/]", highlight=False)
    c = st.check
    if c.get("robots"):
        worst = max(c["position_rel_diff"], c["rotation_rel_diff"])
        style = "yellow" if not worst <= 0.1 else "green"
        console.print(f"[{style}]linear vs exact on {c['robots']} robots:[/] largest relative "
                      f"difference {c['position_rel_diff']:.3g} (position), "
                      f"{c['rotation_rel_diff']:.3g} (rotation)", highlight=False)  # fmt: skip
    header = [f"robot: {robot.name} (model file {model_file}, sha256 {sha})",
              f"design file: {design_csv}"]  # fmt: skip
    record = st.to_dict()
    record.update(design_file=str(design_csv), robot=robot.name, model_file=model_file,
                  model_sha256=sha)  # fmt: skip
    names = ["tolerance.csv", "tolerance.json", "tolerance.png"]
    write_sheet = sheet and st.limit.found
    if write_sheet:
        names += ["sheet.svg", "sheet.csv"]
    try:
        with staged_folder(out_dir, COMMAND) as tmp:  # replaced as a unit
            write_text(tmp / "tolerance.csv", st.csv_text(header))
            write_text(tmp / "tolerance.json", json.dumps(record, indent=2) + "\n")
            write_bytes(tmp / "tolerance.png", _png(tolerance_figure(st)))
            if write_sheet:
                p_mm, r_deg = st.limit.drawing_values()
                write_text(tmp / "sheet.svg", sheet_svg_text(design, p_mm * MM, r_deg * DEG))
                write_text(tmp / "sheet.csv", sheet_csv_text(design, p_mm * MM, r_deg * DEG))
    except InputError as exc:  # OutputError: the previous results are whole
        fail(f"--out-dir: {exc}")
    console.print("wrote " + ", ".join(str(out_dir / n) for n in names))
    if sheet and not write_sheet:
        err_console.print("[bold red]no sheet:[/] no tolerance level meets the requirement for "
                          "95 % of robots; try smaller --slot-pos-mm / --slot-rot-deg", highlight=False)  # fmt: skip
        raise typer.Exit(EXIT_REQUIREMENT)
