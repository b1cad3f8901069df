"""``kincal design``: fixture designs (arbitrary choice, workspace clustering) and their evaluation.

Positions are millimetres and angles degrees here, and every option says so; the library
below works in metres and radians. Bad input exits with code 2 and writes nothing; so does an
output that cannot be written (the message names it). ``design arbitrary|cluster`` write the
CSV and the figure as a set; ``design evaluate`` writes its folder as a unit
(:func:`kincal._files.staged_folder`): a failed or interrupted run leaves the previous files whole.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from kincal._files import staged_folder, write_files, write_text
from kincal.cli import design_tolerance
from kincal.cli._common import (
    check_folder_or_fail,
    check_output_or_fail,
    check_sigmas,
    console,
    escape,
    fail,
    load_robot_or_fail,
    out_dir_option,
    out_file_option,
    parse_methods,
    progress_bar,
    robot_line,
    robot_option,
    robot_record,
    sigma_joint_option,
    sigma_pos_option,
    sigma_rot_option,
    warn,
)
from kincal.errors import InputError
from kincal.units import DEG, MANUFACTURING_ANGLE, MANUFACTURING_LENGTH, MM

if TYPE_CHECKING:
    import numpy as np
    from rich.table import Table

    from kincal.fixture import FixtureDesign
    from kincal.model import Robot

__all__ = ["app"]

EVALUATE_COMMAND = "design evaluate"
"""The command named in the completion marker of a ``design evaluate`` folder."""

app = typer.Typer(
    rich_markup_mode=None,  # help texts carry units in brackets, e.g. [mm]
    help="Design calibration fixtures and evaluate them by Monte Carlo (paper sec 4.2-4.4).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _check_output(path: Path, what: str) -> None:
    check_output_or_fail(path, what)


def _figure_bytes(fig: Any, path: Path, **savefig: Any) -> bytes:
    """The figure as the file ``path`` would hold (format from the suffix)."""
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix.lstrip(".") or "png", **savefig)
    return buf.getvalue()


def _print_design(design: FixtureDesign, robot: Robot, q: np.ndarray) -> None:
    from rich.table import Table

    from kincal.observability import observability
    from kincal.spatial import xyz_rpy_from_transform

    xyz, rpy = xyz_rpy_from_transform(design.poses)
    t = Table(title=escape(f"{design.name}: {design.m} slots (RPY/zyx)"))
    for col in ("l", "X [mm]", "Y [mm]", "Z [mm]", "roll [deg]", "pitch [deg]", "yaw [deg]"):
        t.add_column(escape(col), justify="right")
    for k in range(design.m):
        t.add_row(
            str(k + 1),
            *(f"{v * 1e3:.1f}" for v in xyz[k]),
            *(f"{math.degrees(a) + 0.0:.2f}" for a in rpy[k]),
        )
    console.print(t)
    o2 = observability(robot, q, "O2")
    o2s = observability(robot, q, "O2", scaling="range")
    console.print(f"O2 (stacked, {len(robot.identified_names)} parameters): {o2:.5g} unscaled, "
                  f"{o2s:.5g} scaled by 5 mm / 5 deg")  # fmt: skip


def _finish(design: FixtureDesign, robot: Robot, robot_rec: dict[str, Any], out: Path,
            figure: Path | None, check_robots: int, seed: int) -> None:  # fmt: skip
    """Reachability, printout and atomic writes; nothing is written when slots are unreachable."""
    from kincal.fixture import check_reachability, design_csv_text
    from kincal.fixture.figure import design_figure

    with progress_bar() as prog:
        task = prog.add_task("reachability: nominal + virtual robots", total=check_robots + 1)
        rep = check_reachability(design, robot, robots=check_robots, rng=seed,
                                 progress=lambda d, n: prog.update(task, completed=d, total=n))  # fmt: skip
    if not rep.nominal_reached.all():
        fail("design not reachable on the nominal robot:\n" + rep.message())
    design = design.with_configurations(rep.q_nominal)
    _print_design(design, robot, rep.q_nominal)
    style = "green" if rep.ok else "yellow"
    console.print(f"[{style}]reachability:[/] {escape(rep.message())}", highlight=False)
    text = design_csv_text(design, robot=(robot_rec["name"], robot_rec["sha256"]))
    files: list[tuple[Path, str | bytes]] = [(out, text)]
    if figure is not None:  # the settings of design_figure(design, path)
        png = _figure_bytes(design_figure(design), figure, dpi=120, bbox_inches="tight")
        files.append((figure, png))
    try:
        write_files(files)  # the CSV and its figure as a set
    except InputError as exc:  # OutputError: neither file was changed
        fail(str(exc))
    for path, _ in files:
        console.print(f"wrote {path}")


@app.command("arbitrary")
def arbitrary(
    center_mm: tuple[float, float, float] = typer.Option(
        (315.6, 354.0, 235.0), "--center-mm", help="Circle centre X Y Z [mm] (Table 2)."
    ),
    radius_mm: float = typer.Option(250.0, "--radius-mm", help="Circle radius [mm]."),
    count: int = typer.Option(10, "--count", help="Number of slots m."),
    rpy_deg: tuple[float, float, float] = typer.Option(
        (-150.0, 0.0, 0.0), "--rpy-deg", help="Roll pitch yaw (RPY/zyx) of odd slots [deg]."
    ),
    rpy_b_deg: tuple[float, float, float] | None = typer.Option(
        (-160.0, 0.0, 0.0), "--rpy-b-deg", help="RPY of even slots [deg] (default Table 2)."
    ),
    phase_deg: float = typer.Option(
        0.0, "--phase-deg", help="Angle of slot 1 on the circle [deg]."
    ),
    robot_spec: str = robot_option(),
    out: Path = out_file_option(Path("design.csv"), "Specification CSV to write."),
    figure: Path | None = typer.Option(None, "--figure", help="Top-view figure (png, pdf, svg)."),
    check_robots: int = typer.Option(20, "--check-robots", help="Virtual robots for reachability."),
    seed: int = typer.Option(0, "--seed", help="Seed of the virtual robots."),
    name: str = typer.Option("arbitrary", "--name", help="Design name."),
) -> None:
    """Arbitrary choice: COUNT slots evenly on a circle; the defaults give paper Table 2.

    The arbitrary choice of paper sec. 4.3.
    """
    import numpy as np

    from kincal.fixture import circle_design

    robot = load_robot_or_fail(robot_spec)
    rec = robot_record(robot_spec, robot)
    console.print(escape(robot_line(rec)), highlight=False)
    if not (math.isfinite(radius_mm) and radius_mm > 0):
        fail(f"--radius-mm: expected > 0, got {radius_mm}")
    if count < 1:
        fail(f"--count: expected >= 1, got {count}")
    if check_robots < 0:
        fail(f"--check-robots: expected >= 0, got {check_robots}")
    _check_output(out, "--out")
    if figure is not None:
        _check_output(figure, "--figure")
    try:
        design = circle_design(
            np.asarray(center_mm) * 1e-3, radius_mm * 1e-3, count, np.deg2rad(rpy_deg),
            None if rpy_b_deg is None else np.deg2rad(rpy_b_deg), phase=math.radians(phase_deg),
            name=name,
        )  # fmt: skip
    except ValueError as exc:
        fail(str(exc))
    _finish(design, robot, rec, out, figure, check_robots, seed)


@app.command("cluster")
def cluster(
    region_mm: tuple[float, float, float, float, float, float] = typer.Option(
        ..., "--region-mm", help="Cuboid XMIN YMIN ZMIN XMAX YMAX ZMAX [mm]."
    ),
    cube_mm: float = typer.Option(..., "--cube-mm", help="Cube side L [mm]."),
    count: int = typer.Option(10, "--count", help="Number of slots m."),
    index: str = typer.Option("O2", "--index", help="Observability index O1 .. O5."),
    scaling: str = typer.Option("none", "--scaling", help="Column scaling: none or range."),
    candidates: int = typer.Option(1500, "--candidates", help="Candidate configurations."),
    robot_spec: str = robot_option(),
    out: Path = out_file_option(Path("design.csv"), "Specification CSV to write."),
    figure: Path | None = typer.Option(None, "--figure", help="Top-view figure (png, pdf, svg)."),
    check_robots: int = typer.Option(20, "--check-robots", help="Virtual robots for reachability."),
    seed: int = typer.Option(0, "--seed", help="Seed of sampling and virtual robots."),
    name: str = typer.Option("cluster", "--name", help="Design name."),
) -> None:
    """Workspace clustering: COUNT slots in COUNT different cubes of a region.

    The workspace clustering of paper sec. 4.2.
    """
    import numpy as np

    from kincal.fixture import cluster_design

    robot = load_robot_or_fail(robot_spec)
    rec = robot_record(robot_spec, robot)
    console.print(escape(robot_line(rec)), highlight=False)
    corners_mm = np.asarray(region_mm, dtype=np.float64).reshape(2, 3)
    if not np.all(np.isfinite(corners_mm)) or np.any(corners_mm[0] >= corners_mm[1]):
        fail(f"--region-mm: expected XMIN YMIN ZMIN below XMAX YMAX ZMAX in each axis [mm], "
             f"got {' '.join(f'{v:g}' for v in region_mm)}")  # fmt: skip
    if not (math.isfinite(cube_mm) and cube_mm > 0):
        fail(f"--cube-mm: expected a side > 0 [mm], got {cube_mm:g}")
    region = corners_mm * 1e-3
    if scaling not in ("none", "range"):
        fail(f"--scaling: expected none or range, got {scaling!r}")
    if index not in ("O1", "O2", "O3", "O4", "O5"):
        fail(f"--index: expected O1 .. O5, got {index!r}")
    if candidates < count:
        fail(f"--candidates: expected >= --count ({count}), got {candidates}")
    if check_robots < 0:
        fail(f"--check-robots: expected >= 0, got {check_robots}")
    _check_output(out, "--out")
    if figure is not None:
        _check_output(figure, "--figure")
    try:
        with progress_bar() as prog:
            task = prog.add_task("clustering: candidate configurations", total=candidates)
            design = cluster_design(
                robot, region, cube_mm * 1e-3, count, index=index,
                scaling=None if scaling == "none" else "range", candidates=candidates,
                check_robots=check_robots, rng=seed, name=name,
                progress=lambda d, n: prog.update(task, completed=d, total=n),
            )  # fmt: skip
    except ValueError as exc:
        fail(str(exc).replace("region:", "--region-mm:").replace("cube:", "--cube-mm:"))
    lo, hi = design.info["band"]
    console.print(f"cubes {design.info['cubes']} of {cube_mm:g} mm; per-pose {index} band "
                  f"[{lo:.4g}, {hi:.4g}]; stacked {index} {design.info['stacked_value']:.5g}")  # fmt: skip
    _finish(design, robot, rec, out, figure, check_robots, seed)


def _comparison_table(ev: Any) -> Table:
    from rich.table import Table

    t = Table(title=escape(f"{ev.design}: {ev.robots} virtual robots, pooled over robots x poses"))
    t.add_column("model")
    t.add_column("set")
    t.add_column(escape("position [mm] median / P95 / max"), justify="right")
    t.add_column(escape("rotation [deg] median / P95 / max"), justify="right")
    t.add_column("poses OK", justify="right")
    t.add_column("robots OK", justify="right")
    for meth in ev.methods:
        for s in ev.sets:
            st = ev.summary[meth][s]
            if st.get("n", 0) == 0:
                continue
            t.add_row(
                meth.upper(), s,
                " / ".join(f"{st[f'position_{k}'] * 1e3:.3g}" for k in ("median", "p95", "max")),
                " / ".join(f"{math.degrees(st[f'rotation_{k}']):.3g}" for k in ("median", "p95", "max")),
                f"{100 * st['fraction_poses_meeting']:.1f}%",
                f"{100 * st['fraction_robots_meeting']:.1f}%",
            )  # fmt: skip
        t.add_section()
    t.caption = "OK: position <= 1 mm and rotation <= 0.66 deg (paper sec. 2.4)"
    return t


@app.command("evaluate")
def evaluate(
    design_csv: Path = typer.Argument(..., help="Fixture specification CSV (kincal design ...)."),
    robots: int = typer.Option(200, "--robots", help="Number K of virtual robots."),
    seed: int = typer.Option(0, "--seed", help="Seed; results do not depend on --jobs."),
    jobs: int = typer.Option(
        1, "--jobs", help="Processes: this one and N - 1 workers (-1: one per core)."
    ),
    dask_scheduler: str | None = typer.Option(
        None, "--dask-scheduler", help="Dask scheduler address (tcp://host:8786)."
    ),
    methods: str = typer.Option(
        "ols,opt1,opt2", "--methods", help="Comma list of ols, opt1, opt2 (any case)."
    ),
    sigma_pos_mm: float = sigma_pos_option("Position noise std [mm] of the fixture, simulated."),
    sigma_rot_deg: float = sigma_rot_option(
        "Orientation noise std [deg] of the fixture, simulated."
    ),
    sigma_joint_deg: float = sigma_joint_option("Encoder noise std [deg], simulated."),
    length_error_mm: float = typer.Option(
        round(MANUFACTURING_LENGTH / MM, 12), "--length-error-mm", help="Manufacturing error [mm]."
    ),
    angle_error_deg: float = typer.Option(
        round(MANUFACTURING_ANGLE / DEG, 12), "--angle-error-deg", help="Manufacturing error [deg]."
    ),
    region_poses: int = typer.Option(200, "--region-poses", help="Held-out poses in the region."),
    workspace_poses: int = typer.Option(
        1000, "--workspace-poses", help="Poses over the workspace."
    ),
    robot_spec: str = robot_option(),
    out_dir: Path = out_dir_option(Path("evaluation"), "Folder for the results."),
) -> None:
    """Monte Carlo evaluation: NOM, OLS, OPT1, OPT2 over K virtual robots.

    The evaluation of paper sec. 4.4. The measurement noise (--sigma-*) is simulated on the
    fixture's poses and the encoders, and declared to the identification.
    """
    from kincal.fixture import evaluate_design, read_design_csv
    from kincal.fixture.figure import design_figure, evaluation_figure

    robot = load_robot_or_fail(robot_spec)
    rec = robot_record(robot_spec, robot)
    console.print(escape(robot_line(rec)), highlight=False)
    try:
        design = read_design_csv(design_csv, n_joints=robot.n_joints)
    except InputError as exc:
        fail(str(exc))
    made_for = design.info.get("robot_sha256")
    if made_for is not None and made_for != rec["sha256"]:
        warn(f"{design_csv} was designed for the robot {design.info.get('robot')!r} (model "
             f"sha256 {str(made_for)[:12]}), not for this --robot {rec['name']!r} "
             f"({rec['sha256'][:12]})")  # fmt: skip
    meths = parse_methods(methods)
    if robots < 1:
        fail(f"--robots: expected >= 1, got {robots}")
    if jobs == 0 or jobs < -1:
        fail(f"--jobs: expected a positive number or -1, got {jobs}")
    check_sigmas(allow_zero=True, sigma_pos_mm=sigma_pos_mm, sigma_rot_deg=sigma_rot_deg,
                 sigma_joint_deg=sigma_joint_deg, length_error_mm=length_error_mm,
                 angle_error_deg=angle_error_deg)  # fmt: skip
    if region_poses < 1 or workspace_poses < 1:
        fail("--region-poses, --workspace-poses: expected >= 1")
    check_folder_or_fail(out_dir, EVALUATE_COMMAND, "--out-dir")  # before the Monte Carlo
    try:
        with progress_bar() as prog:
            task = prog.add_task("virtual robots", total=robots)
            ev = evaluate_design(
                design, robot, robots=robots, seed=seed, methods=meths,
                length_error=length_error_mm * 1e-3, angle_error=math.radians(angle_error_deg),
                noise_pos=sigma_pos_mm * MM, noise_rot=sigma_rot_deg * DEG,
                noise_joint=sigma_joint_deg * DEG, region_poses=region_poses,
                workspace_poses=workspace_poses, jobs=jobs, dask_scheduler=dask_scheduler,
                progress=lambda done: prog.update(task, completed=done),
            )  # fmt: skip
    except ValueError as exc:
        fail(f"{design_csv}: {exc}")
    console.print(_comparison_table(ev))
    for meth in meths:
        r = ev.summary[meth]["region"]
        w = ev.summary[meth]["workspace"]
        console.print(f"{meth.upper()}: whole workspace median position error "
                      f"{w['position_median'] / r['position_median']:.1f}x the working region's")  # fmt: skip
    record = ev.to_dict()
    record["design_file"] = str(design_csv)
    record["robot"] = rec
    try:
        with staged_folder(out_dir, EVALUATE_COMMAND) as tmp:  # replaced as a unit
            write_text(tmp / "evaluation.json", json.dumps(record, indent=2) + "\n")
            evaluation_figure(ev, tmp / "errors.png")
            design_figure(design, tmp / "design.png")
    except InputError as exc:  # OutputError: the previous results are whole
        fail(f"--out-dir: {exc}")
    console.print(f"wrote {out_dir / 'evaluation.json'}, {out_dir / 'errors.png'}, "
                  f"{out_dir / 'design.png'}")  # fmt: skip


app.command("tolerance")(design_tolerance.tolerance)  # in its own module
