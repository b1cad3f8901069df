"""``kincal study`` (the paper's simulation study and simulated experiment) and
``kincal requirement`` (the accuracy requirement of eq. 3).

Plain command functions; :mod:`kincal.cli` registers them on the application.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from kincal.cli._common import (
    check_folder_or_fail,
    console,
    escape,
    fail,
    legacy_out_option,
    out_dir_option,
    out_dir_or_legacy,
    parse_methods,
    progress_bar,
)
from kincal.errors import InputError

if TYPE_CHECKING:
    pass

__all__ = ["requirement", "study"]


def study(
    ctx: typer.Context,
    out_dir: Path = out_dir_option(
        Path("kincal-study"),
        "Folder for the report: new, empty, or a previous study report (replaced as a whole).",
    ),
    legacy_out: Path | None = legacy_out_option(),
    seed: int = typer.Option(2024, "--seed", help="Seed of every random draw."),
    robots: int = typer.Option(16, "--robots", help="Monte Carlo virtual robots K (0: none)."),
    nongeometric: bool = typer.Option(
        True,
        "--nongeometric/--no-nongeometric",
        help="Add joint compliance, encoder and measurement noise (default) or study the "
        "pure geometric case only.",
    ),
    jobs: int = typer.Option(
        2,
        "--jobs",
        help="Processes of the Monte Carlo loop and the figures: this one and N - 1 workers.",
    ),
    validation: int = typer.Option(
        200, "--validation", help="Validation poses in the working region and in the workspace."
    ),
    experiment: bool = typer.Option(
        True, "--experiment/--no-experiment", help="Run the simulated experiment (sec. 5)."
    ),
    methods: str = typer.Option(
        "ols,opt1,opt2", "--methods", help="Comma list of ols, opt1, opt2 (any case)."
    ),
    stiffness_factor: float = typer.Option(
        1.0, "--stiffness-factor", help="Multiply every joint stiffness (non-geometric case)."
    ),
    dpi: int = typer.Option(80, "--dpi", help="Resolution of the PNG figures."),
) -> None:
    """Simulate the paper's calibration study on a virtual ARIA and write an HTML report.

    The study is the paper's, on its robot: ARIA, built in (no --robot).
    """
    from kincal.report import write_report
    from kincal.report.commands import cli_config
    from kincal.report.writer import REPORT_COMMAND
    from kincal.study import run_study

    out = out_dir_or_legacy(ctx, out_dir, legacy_out)
    mlist = parse_methods(methods)
    try:
        cfg = cli_config(seed, robots, nongeometric, jobs, validation, experiment, mlist,
                         stiffness_factor)  # fmt: skip
    except ValueError as exc:
        fail(str(exc))
    check_folder_or_fail(out, REPORT_COMMAND)  # before the work: a folder kincal may replace
    console.print("robot: ARIA (built-in)", highlight=False)
    t0 = time.perf_counter()
    with progress_bar() as bar:
        task = bar.add_task("study", total=1)

        def on_step(stage: str, done: int, total: int) -> None:
            bar.update(task, description=stage, completed=done, total=total)

        result = run_study(cfg, progress=on_step)
        t_study = time.perf_counter() - t0
        rtask = bar.add_task("report", total=1)

        def on_file(stage: str, done: int, total: int) -> None:
            bar.update(rtask, description=stage, completed=done, total=total)

        try:
            paths = write_report(result, out, progress=on_file, dpi=dpi, jobs=jobs)
        except InputError as exc:  # OutputError: the previous report is whole
            fail(f"--out-dir: {exc}")
    elapsed = time.perf_counter() - t0
    doc = json.loads(paths["json"].read_text(encoding="utf-8"))
    _summary(doc, elapsed, t_study, paths["report"])


def _summary(doc: dict[str, Any], elapsed: float, t_study: float, report: Path) -> None:
    """One screen: verdict table, comparison, Monte Carlo, experiment, report path."""
    from rich.table import Table

    v = doc["verdict"]
    methods = doc["config_si"]["methods"]
    t = Table(title=f"working region, {doc['scenarios'][v['scenario']]['label']}")
    t.add_column("acquisition")
    t.add_column("method")
    t.add_column(escape("max pos. [mm]"), justify="right")
    t.add_column(escape("max orient. [deg]"), justify="right")
    t.add_column(escape("workspace max pos. [mm]"), justify="right")
    t.add_column("requirement")
    acqs = doc["scenarios"][v["scenario"]]["acquisitions"]
    for acq, a in acqs.items():
        for m in methods:
            c = v["region"][acq][m]
            w = a["methods"][m]["validation"]["workspace"]["position_mm"]["norm_max"]
            t.add_row(
                acq,
                m.upper(),
                f"{c['position_max_mm']:.3g}",
                f"{c['orientation_max_deg']:.3g}",
                f"{w:.3g}",
                "[green]meets[/]" if c["meets"] else "[red]fails[/]",
            )
    console.print(t)
    console.print(
        f"requirement: {v['requirement_position_mm']:.3g} mm, "
        f"{v['requirement_orientation_deg']:.3g} deg (eq. 3)"
    )
    for line in v["text"]:
        console.print(f"- {line}", highlight=False)
    mc = doc["montecarlo"]
    if mc is not None:
        m0 = methods[0]
        parts = []
        for acq in acqs:
            s = mc["summary"]["region"][acq][m0]
            parts.append(
                f"{acq} {s['position_max_mm']['median']:.3g} mm "
                f"({s['meets_requirement_fraction']:.0%} meet)"
            )
        console.print(
            f"- Monte Carlo, {mc['robots']} robots, {m0.upper()} median of the region "
            f"maxima: " + "; ".join(parts),
            highlight=False,
        )
    ex = doc["experiment"]
    if ex is not None:
        m0 = methods[0]
        after = ex["methods"][m0]["measured"]
        red = ex["reduction"][m0]
        console.print(
            f"- experiment ({m0.upper()}, motion capture): "
            f"{after['position_mm']['norm_mean']:.3g} mm, "
            f"{after['orientation_deg']['norm_mean']:.3g} deg after; reduced "
            f"{red['measured_position_mean_factor']:.3g}x / "
            f"{red['measured_orientation_mean_factor']:.3g}x (paper: ~5x to 0.5 mm, 0.43 deg)",
            highlight=False,
        )
    console.print(f"study {t_study:.1f} s, total {elapsed:.1f} s; seed {doc['seed']}")
    console.print(f"report: [bold]{report}[/]", highlight=False)


def requirement(
    tumor_radius_mm: float = typer.Option(5.0, "--tumor-radius-mm", help="Tumour radius r_t [mm]."),
    needle_length_mm: float = typer.Option(
        200.0, "--needle-length-mm", help="Maximum needle insertion length l_max [mm]."
    ),
    position_error_mm: tuple[float, float, float] = typer.Option(
        (1.0, 1.0, 1.0), "--position-error-mm", help="Position error d_x d_y d_z [mm]."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """The orientation error a biopsy tolerates (paper eq 3, sec 2.4)."""
    from kincal.validation import allowed_orientation_error

    # the library's checks, with the millimetres as typed (it reports metres)
    for name, v in (
        ("--tumor-radius-mm", tumor_radius_mm),
        ("--needle-length-mm", needle_length_mm),
    ):
        if not (math.isfinite(v) and v > 0):
            fail(f"{name}: expected a finite value > 0 [mm], got {v:g}")
    if not all(math.isfinite(x) for x in position_error_mm):
        fail("--position-error-mm: every value must be finite")
    d_mm = math.sqrt(sum(x * x for x in position_error_mm))
    if d_mm >= tumor_radius_mm:
        fail(f"--position-error-mm: position error {d_mm:.6g} mm >= tumour radius "
             f"{tumor_radius_mm:g} mm: the requirement cannot be met whatever the orientation "
             "error")  # fmt: skip
    try:
        phi = float(
            allowed_orientation_error(
                tumor_radius_mm * 1e-3,
                needle_length_mm * 1e-3,
                [x * 1e-3 for x in position_error_mm],
            )
        )
    except InputError as exc:
        fail(
            str(exc)
            .replace("tumor_radius", "--tumor-radius-mm")
            .replace("needle_length", "--needle-length-mm")
            .replace("position_error_xyz", "--position-error-mm")
        )
    d = math.sqrt(sum(x * x for x in position_error_mm))
    if as_json:
        console.print_json(
            json.dumps(
                {
                    "tumor_radius_mm": tumor_radius_mm,
                    "needle_length_mm": needle_length_mm,
                    "position_error_mm": list(position_error_mm),
                    "position_error_norm_mm": d,
                    "allowed_orientation_error_deg": math.degrees(phi),
                    "allowed_orientation_error_rad": phi,
                }
            )
        )
        return
    console.print(
        f"eq. 3: r_t = {tumor_radius_mm:g} mm, l_max = {needle_length_mm:g} mm, "
        f"d = |({', '.join(f'{x:g}' for x in position_error_mm)})| = {d:.4g} mm"
    )
    console.print(
        f"allowed orientation error about Y and Z: [bold]{math.degrees(phi):.4g} deg[/] ({phi:.4g} rad)"
    )
