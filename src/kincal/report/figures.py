"""The study report's figures, on :class:`matplotlib.figure.Figure` (no pyplot state).

matplotlib is imported when a figure is drawn, not with this module. The numbers of each
figure come from :mod:`kincal.report.data`.
"""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np

from kincal.report.data import (
    comparison_data,
    deflection_data,
    experiment_data,
    fig7_data,
    montecarlo_data,
)
from kincal.report.labels import COLUMN_LABELS, ROW_LABELS, SCENARIO_LABELS, VALIDATION_LABELS
from kincal.report.numbers import PER_METRE_MM
from kincal.study import ACQUISITION_LABELS, ACQUISITIONS, VALIDATION_SETS, StudyResult

__all__ = [
    "figure",
    "figure_comparison",
    "figure_deflection",
    "figure_experiment",
    "figure_fig7",
    "figure_montecarlo",
    "png_bytes",
    "render_figures",
]


def _new_figure(w: float, h: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


def figure_fig7(result: StudyResult, scenario: str, acquisition: str, kind: str) -> Any:
    """One 4 x 4 array of Fig. 7: rows X, Y, Z, norm; columns NOM, OLS, OPT1, OPT2."""
    data = fig7_data(result, scenario, acquisition, kind)
    cfg = result.config
    unit = "mm" if kind == "position" else "deg"
    lim = (
        cfg.requirement.position_limit * PER_METRE_MM
        if kind == "position"
        else (math.degrees(cfg.requirement.orientation_limit))
    )
    sym = "e_p" if kind == "position" else "e_phi"
    from matplotlib.figure import Figure

    # a fixed layout: the constrained layout engine doubles the time of this 16-axes figure
    fig = Figure(figsize=(3.0 * data.shape[1], 8.0))
    fig.subplots_adjust(left=0.07, right=0.985, bottom=0.06, top=0.91, wspace=0.3, hspace=0.3)
    axs = fig.subplots(4, data.shape[1], squeeze=False)
    x = np.arange(1, data.shape[2] + 1)
    for r in range(4):
        for c, col in enumerate(cfg.columns):
            ax = axs[r, c]
            ax.plot(x, data[r, c], ".", ms=2.5, color="C0" if col == "nom" else "C2")
            for s in (1.0,) if r == 3 else (1.0, -1.0):
                ax.axhline(s * lim, color="C3", ls="--", lw=0.8)
            ax.grid(alpha=0.3)
            if r == 0:
                ax.set_title(COLUMN_LABELS[col])
            if c == 0:
                lab = f"{sym} {ROW_LABELS[r]} [{unit}]" if r < 3 else f"|{sym}| [{unit}]"
                ax.set_ylabel(lab)
            if r == 3:
                ax.set_xlabel("validation pose [-]")
    fig.suptitle(
        f"Fig. 7 ({kind}): {ACQUISITION_LABELS[acquisition]}; {SCENARIO_LABELS[scenario]}; "
        f"validation in the {VALIDATION_LABELS['region']}; dashed: requirement {lim:.3g} {unit}",
        fontsize=9,
    )
    return fig


def figure_comparison(result: StudyResult) -> Any:
    """Max position error per acquisition and column, region and workspace, per scenario."""
    data = comparison_data(result)
    cfg = result.config
    scen = list(data)
    fig = _new_figure(5.0 * len(scen), 3.8)
    axs = fig.subplots(1, len(scen), squeeze=False)[0]
    cols = [c for c in cfg.columns if c != "nom"]
    width = 0.8 / (2 * len(cols))
    for ax, s in zip(axs, scen, strict=True):
        for v, vs in enumerate(VALIDATION_SETS):
            for c, col in enumerate(cols):
                vals = [max(data[s][vs][a][col], 1e-12) for a in ACQUISITIONS]
                pos = np.arange(len(ACQUISITIONS)) + (v * len(cols) + c - len(cols) + 0.5) * width
                ax.bar(
                    pos,
                    vals,
                    width,
                    label=f"{COLUMN_LABELS[col]}, {vs}",
                    color=f"C{c}",
                    alpha=1.0 if vs == "region" else 0.45,
                )
        ax.axhline(
            cfg.requirement.position_limit * PER_METRE_MM,
            color="C3",
            ls="--",
            lw=0.8,
            label="requirement",
        )
        ax.set_yscale("log")
        ax.set_xticks(np.arange(len(ACQUISITIONS)), [a for a in ACQUISITIONS])
        ax.set_xlabel("acquisition method")
        ax.set_ylabel("max position error [mm]")
        ax.set_title(SCENARIO_LABELS[s], fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    axs[-1].legend(fontsize=6, ncol=2)
    fig.suptitle(
        "Largest position error over the validation poses (solid: working region, "
        "pale: whole workspace)",
        fontsize=9,
    )
    return fig


def figure_montecarlo(result: StudyResult) -> Any:
    """Box plots over K robots of the region maxima, per acquisition and method."""
    data = montecarlo_data(result)
    cfg = result.config
    cols = [c for c in cfg.columns if c != "nom"]
    fig = _new_figure(10.0, 3.8)
    axs = fig.subplots(1, 2, squeeze=False)[0]
    for ax, (key, unit, lim) in zip(
        axs,
        (
            ("position_max_mm", "mm", cfg.requirement.position_limit * PER_METRE_MM),
            ("orientation_max_deg", "deg", math.degrees(cfg.requirement.orientation_limit)),
        ),
        strict=True,
    ):
        series, labels = [], []
        for acq in ACQUISITIONS:
            for col in cols:
                series.append(data["region"][acq][col][key])
                labels.append(f"{acq}\n{COLUMN_LABELS[col]}")
        ax.boxplot(series)
        ax.set_xticks(np.arange(1, len(labels) + 1), labels, fontsize=6)
        ax.axhline(lim, color="C3", ls="--", lw=0.8)
        ax.set_ylabel(f"max {'position' if unit == 'mm' else 'orientation'} error [{unit}]")
        ax.set_xlabel("acquisition method, identification algorithm")
        ax.grid(alpha=0.3, axis="y")
    mc = result.montecarlo
    k = 0 if mc is None else mc.robots
    fig.suptitle(
        f"Monte Carlo over {k} virtual robots: largest error in the working region "
        "(dashed: requirement)",
        fontsize=9,
    )
    return fig


def figure_experiment(result: StudyResult) -> Any:
    """The simulated experiment (Fig. 11 analogue): error norms before and after, per pose."""
    data = experiment_data(result)
    cfg = result.config
    fig = _new_figure(10.0, 3.8)
    axs = fig.subplots(1, 2, squeeze=False)[0]
    for ax, (part, unit, lim) in zip(
        axs,
        (
            ("position", "mm", cfg.requirement.position_limit * PER_METRE_MM),
            ("orientation", "deg", math.degrees(cfg.requirement.orientation_limit)),
        ),
        strict=True,
    ):
        for i, (col, d) in enumerate(data.items()):
            y = d[f"measured_{part}_{unit}"]
            ax.plot(
                np.arange(1, len(y) + 1),
                y,
                "o-" if col == "nom" else ".-",
                ms=3,
                lw=0.8,
                color=f"C{i}",
                label=f"{COLUMN_LABELS[col]} (measured)",
            )
        first = cfg.methods[0]
        if first in data:
            y = data[first][f"true_{part}_{unit}"]
            ax.plot(
                np.arange(1, len(y) + 1),
                y,
                ":",
                lw=1.0,
                color="0.35",
                label=f"{COLUMN_LABELS[first]} (true, vs the true base)",
            )
        ax.axhline(lim, color="C3", ls="--", lw=0.8, label="requirement")
        ax.set_yscale("log")
        ax.set_xlabel("validation pose [-]")
        ax.set_ylabel(f"{part} error norm [{unit}]")
        ax.grid(alpha=0.3)
    axs[0].legend(fontsize=6)
    fig.suptitle(
        "Simulated experiment (sec. 5): motion-capture-guided calibration on the "
        "Table 2 poses; errors measured by motion capture, and the true ones (dotted)",
        fontsize=9,
    )
    return fig


def figure_deflection(result: StudyResult) -> Any:
    """Histogram of the tool displacement caused by joint compliance [mm]."""
    data = deflection_data(result)
    fig = _new_figure(5.5, 3.5)
    ax = fig.subplots()
    for i, vs in enumerate(VALIDATION_SETS):
        if vs in data:
            ax.hist(
                data[vs]["position_mm"],
                bins=30,
                alpha=0.6,
                color=f"C{i}",
                label=VALIDATION_LABELS[vs],
            )
    ax.set_xlabel("tool displacement from joint compliance [mm]")
    ax.set_ylabel("validation poses [-]")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    ax.set_title("Non-geometric error: gravity deflection of the joints", fontsize=9)
    return fig


def figure(result: StudyResult, name: str) -> Any:
    """The figure of a name of :func:`kincal.report.data.figure_names`."""
    if name.startswith("fig7_"):
        _, scen, acq, kind = name.split("_")
        return figure_fig7(result, scen, acq, kind)
    return {
        "comparison": figure_comparison,
        "montecarlo": figure_montecarlo,
        "experiment": figure_experiment,
        "deflection": figure_deflection,
    }[name](result)


def render_figures(result: StudyResult, names: list[str], dpi: int) -> list[bytes]:
    """PNG bytes of the named figures (run in a worker process when ``jobs > 1``)."""
    return [png_bytes(figure(result, name), dpi) for name in names]


def png_bytes(fig: Any, dpi: int = 80) -> bytes:
    """The figure as PNG bytes, without the software tag (same input, same bytes)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    return buf.getvalue()
