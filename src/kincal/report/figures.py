"""The study report's figures, on :class:`matplotlib.figure.Figure` (no pyplot state).

matplotlib is imported when a figure is drawn, not with this module. The numbers of each
figure come from :mod:`kincal.report.data`.
"""

from __future__ import annotations

import io
import math
import textwrap
from collections.abc import Mapping
from typing import Any

import numpy as np

from kincal.fixture.tolerance import tolerance_figure
from kincal.report.agreement import tolerance_text
from kincal.report.data import (
    comparison_data,
    comparison_groups,
    deflection_data,
    experiment_data,
    experiment_groups,
    fig7_data,
    fig7_groups,
    montecarlo_data,
    montecarlo_groups,
)
from kincal.report.labels import COLUMN_LABELS, ROW_LABELS, SCENARIO_LABELS, VALIDATION_LABELS
from kincal.report.numbers import PER_METRE_MM
from kincal.study import ACQUISITION_LABELS, ACQUISITIONS, VALIDATION_SETS, StudyResult

__all__ = [
    "DISPLAY_DPI",
    "MAX_WIDTH_IN",
    "MIN_FONT_PT",
    "RC",
    "figure",
    "figure_comparison",
    "figure_deflection",
    "figure_experiment",
    "figure_fig7",
    "figure_montecarlo",
    "load_plotting",
    "png_bytes",
    "render_figures",
]

#: the page shows every figure at this many CSS pixels per figure inch, whatever the PNG's dpi,
#: so a text of s pt is s * 100 / 72 CSS px (9 pt: 12.5 px, more than the 12 px of 9 CSS pt)
DISPLAY_DPI = 100
#: widest figure [in]: 1100 px at :data:`DISPLAY_DPI`, inside the page's 1168 px column
MAX_WIDTH_IN = 11.0
#: smallest text in a figure [pt], at the displayed size
MIN_FONT_PT = 9.0
#: matplotlib settings of every figure (no text below :data:`MIN_FONT_PT`)
RC: Mapping[str, Any] = {
    "font.size": 10.0,
    "axes.titlesize": 10.0,
    "axes.labelsize": 10.0,
    "xtick.labelsize": 9.0,
    "ytick.labelsize": 9.0,
    "legend.fontsize": 9.0,
    "figure.titlesize": 10.0,
}


def _rc() -> Any:
    import matplotlib

    settings: Any = dict(RC)
    return matplotlib.rc_context(settings)


def _new_figure(w: float, h: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(min(w, MAX_WIDTH_IN), h), layout="constrained")


def _wrap(text: str, width_in: float, size_pt: float = 10.0) -> str:
    """``text`` broken into lines that fit ``width_in`` at ``size_pt`` (about 0.55 em a glyph)."""
    return textwrap.fill(text, max(20, int(width_in * 72.0 / (0.55 * size_pt))))


def _short(group: tuple[str, ...]) -> str:
    return " = ".join(COLUMN_LABELS[m] for m in group)


def figure_fig7(
    result: StudyResult, scenario: str, acquisition: str, kind: str, canvas: Any = None
) -> Any:
    """One Fig. 7 array: rows X, Y, Z, norm; columns NOM and the methods (OLS, OPT1, OPT2),
    those whose every number agrees to ``AGREE_TOL`` (1e-5) shown as one column.

    ``canvas``: a figure this function returned for an array with as many columns, drawn
    again with these numbers (its axes, lines and ticks reused, which saves a third of the
    drawing time; the PNG bytes are those of a new figure, tested); None: a new figure.
    """
    data = fig7_data(result, scenario, acquisition, kind)
    cfg = result.config
    unit = "mm" if kind == "position" else "deg"
    lim = (
        cfg.requirement.position_limit * PER_METRE_MM
        if kind == "position"
        else (math.degrees(cfg.requirement.orientation_limit))
    )
    sym = "e_p" if kind == "position" else "e_phi"
    cols = list(cfg.columns)
    shown: list[tuple[tuple[str, ...], str]] = (
        [(("nom",), COLUMN_LABELS["nom"])] if "nom" in cols else []
    )
    for g in fig7_groups(result, scenario, acquisition, kind):
        title = _short(g) if len(g) == 1 else f"{_short(g)}\n(agree to {tolerance_text([unit])})"
        shown.append((g, title))
    from matplotlib.figure import Figure

    with _rc():
        # a fixed layout: the constrained layout engine doubles the time of this 16-axes figure
        w, h = 1.0 + 2.2 * len(shown), 6.4
        new = canvas is None
        if new:
            fig = Figure(figsize=(w, h))
            fig.subplots_adjust(left=0.85 / w, right=1.0 - 0.1 / w, bottom=0.5 / h,
                                top=1.0 - 1.2 / h, wspace=0.45, hspace=0.35)  # fmt: skip
            axs = fig.subplots(4, len(shown), squeeze=False)
        else:
            fig = canvas
            axs = np.array(fig.axes, dtype=object).reshape(4, -1)
            if axs.shape[1] != len(shown):
                raise ValueError(f"canvas: has {axs.shape[1]} columns, this array {len(shown)}")
        x = np.arange(1, data.shape[2] + 1)
        for r in range(4):
            for c, (g, title) in enumerate(shown):
                ax = axs[r, c]
                k = cols.index(g[0])
                color = "C0" if g[0] == "nom" else "C2"
                bounds = (1.0,) if r == 3 else (1.0, -1.0)
                if new:
                    ax.plot(x, data[r, k], ".", ms=3, color=color)
                    for sgn in bounds:
                        ax.axhline(sgn * lim, color="C3", ls="--", lw=0.8)
                    ax.grid(alpha=0.3)
                    ax.locator_params(axis="y", nbins=4)
                    ax.locator_params(axis="x", nbins=4)
                else:
                    ax.lines[0].set_data(x, data[r, k])
                    ax.lines[0].set_color(color)
                    for line, sgn in zip(ax.lines[1:], bounds, strict=True):
                        line.set_ydata([sgn * lim, sgn * lim])
                    ax.relim()
                    ax.autoscale_view()
                if r == 0:
                    ax.set_title(title)
                if c == 0:
                    lab = f"{sym} {ROW_LABELS[r]} [{unit}]" if r < 3 else f"|{sym}| [{unit}]"
                    ax.set_ylabel(lab)
                if r == 3:
                    ax.set_xlabel("validation pose [-]")
        fig.suptitle(
            _wrap(
                f"Fig. 7, {kind} error [{unit}]: {ACQUISITION_LABELS[acquisition]}; "
                f"{SCENARIO_LABELS[scenario]}; dashed: requirement {lim:.3g} {unit}",
                w,
            ),
            fontsize=10,
        )
    return fig


def figure_comparison(result: StudyResult) -> Any:
    """Max position error per acquisition and method (methods that agree: one bar), region
    and workspace, one panel per scenario."""
    data = comparison_data(result)
    cfg = result.config
    scen = list(data)
    with _rc():
        fig = _new_figure(5.5 * len(scen), 4.6)
        axs = fig.subplots(1, len(scen), squeeze=False)[0]
        for ax, s in zip(axs, scen, strict=True):
            groups = comparison_groups(result, s)
            width = 0.8 / (2 * len(groups))
            for v, vs in enumerate(VALIDATION_SETS):
                for c, g in enumerate(groups):
                    vals = [max(data[s][vs][a][g[0]], 1e-12) for a in ACQUISITIONS]
                    pos = (
                        np.arange(len(ACQUISITIONS))
                        + (v * len(groups) + c - len(groups) + 0.5) * width
                    )
                    ax.bar(pos, vals, width, label=f"{_short(g)}, {vs}", color=f"C{c}",
                           alpha=1.0 if vs == "region" else 0.45)  # fmt: skip
            ax.axhline(cfg.requirement.position_limit * PER_METRE_MM, color="C3", ls="--",
                       lw=0.8, label="requirement")  # fmt: skip
            ax.set_yscale("log")
            ax.set_xticks(np.arange(len(ACQUISITIONS)), list(ACQUISITIONS))
            ax.set_xlabel("acquisition method")
            ax.set_ylabel("max position error [mm]")
            note = (
                f"; {_short(groups[0])} agree to {tolerance_text(['mm'])}"
                if len(groups[0]) > 1
                else ""
            )
            ax.set_title(_wrap(SCENARIO_LABELS[s] + note, 5.5))
            ax.grid(alpha=0.3, axis="y")
            ax.legend(loc="best")
        fig.suptitle(
            "Largest position error over the validation poses (solid: working region, "
            "pale: whole workspace)"
        )
    return fig


def figure_montecarlo(result: StudyResult) -> Any:
    """Box plots over K robots of the region maxima, per acquisition and method (methods that
    agree on every robot: one box)."""
    data = montecarlo_data(result)
    cfg = result.config
    groups = montecarlo_groups(result)
    with _rc():
        fig = _new_figure(11.0, 4.4)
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
                for g in groups:
                    series.append(data["region"][acq][g[0]][key])
                    labels.append(acq if len(groups) == 1 else f"{acq}\n{_short(g)}")
            ax.boxplot(series)
            ax.set_xticks(np.arange(1, len(labels) + 1), labels,
                          rotation=0 if len(labels) <= 4 else 45, ha="center" if len(labels) <= 4 else "right")  # fmt: skip
            ax.axhline(lim, color="C3", ls="--", lw=0.8)
            ax.set_ylabel(f"max {'position' if unit == 'mm' else 'orientation'} error [{unit}]")
            ax.set_xlabel(
                "acquisition method"
                if len(groups) == 1
                else "acquisition method, identification algorithm"
            )
            ax.grid(alpha=0.3, axis="y")
        mc = result.montecarlo
        k = 0 if mc is None else mc.robots
        note = (
            f"; {_short(groups[0])} agree to {tolerance_text(['mm', 'deg'])} on every robot"
            if groups and len(groups[0]) > 1
            else ""
        )
        fig.suptitle(
            _wrap(
                f"Monte Carlo over {k} virtual robots: largest error in the working region "
                f"(dashed: requirement){note}",
                11.0,
            )
        )
    return fig


def figure_experiment(result: StudyResult) -> Any:
    """The simulated experiment (Fig. 11 analogue): error norms before and after, per pose
    (methods that agree at every pose: one line)."""
    data = experiment_data(result)
    cfg = result.config
    groups = experiment_groups(result)
    with _rc():
        fig = _new_figure(11.0, 4.4)
        axs = fig.subplots(1, 2, squeeze=False)[0]
        for ax, (part, unit, lim) in zip(
            axs,
            (
                ("position", "mm", cfg.requirement.position_limit * PER_METRE_MM),
                ("orientation", "deg", math.degrees(cfg.requirement.orientation_limit)),
            ),
            strict=True,
        ):
            shown: list[tuple[str, ...]] = [("nom",)] if "nom" in data else []
            shown += list(groups)
            for i, g in enumerate(shown):
                y = data[g[0]][f"measured_{part}_{unit}"]
                ax.plot(np.arange(1, len(y) + 1), y, "o-" if g[0] == "nom" else ".-", ms=4,
                        lw=0.8, color=f"C{i}", label=f"{_short(g)} (measured)")  # fmt: skip
            if groups:
                g = groups[0]
                y = data[g[0]][f"true_{part}_{unit}"]
                ax.plot(np.arange(1, len(y) + 1), y, ":", lw=1.2, color="0.35",
                        label=f"{_short(g)} (true, vs the true base)")  # fmt: skip
            ax.axhline(lim, color="C3", ls="--", lw=0.8, label="requirement")
            ax.set_yscale("log")
            ax.set_xlabel("validation pose [-]")
            ax.set_ylabel(f"{part} error norm [{unit}]")
            ax.grid(alpha=0.3)
        axs[0].legend(loc="center right")
        note = (
            f"; {_short(groups[0])} agree to {tolerance_text(['mm', 'deg'])} at every pose"
            if groups and len(groups[0]) > 1
            else ""
        )
        fig.suptitle(
            _wrap(
                "Simulated experiment (sec. 5): errors measured by motion capture before (NOM) "
                f"and after calibration, and the true ones (dotted){note}",
                11.0,
            )
        )
    return fig


def figure_deflection(result: StudyResult) -> Any:
    """Histogram of the tool displacement caused by joint compliance [mm]."""
    data = deflection_data(result)
    with _rc():
        fig = _new_figure(6.0, 3.8)
        ax = fig.subplots()
        for i, vs in enumerate(VALIDATION_SETS):
            if vs in data:
                ax.hist(data[vs]["position_mm"], bins=30, alpha=0.6, color=f"C{i}",
                        label=VALIDATION_LABELS[vs])  # fmt: skip
        ax.set_xlabel("tool displacement from joint compliance [mm]")
        ax.set_ylabel("validation poses [-]")
        ax.legend()
        ax.grid(alpha=0.3)
        ax.set_title("Non-geometric error: gravity deflection of the joints")
    return fig


def figure_tolerance(result: StudyResult) -> Any:
    """The Table 2 fixture's calibrated accuracy against its slot tolerance."""
    if result.tolerance is None:
        raise ValueError("result: the study ran no tolerance study")
    return tolerance_figure(result.tolerance)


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
        "tolerance": figure_tolerance,
    }[name](result)


def load_plotting() -> None:
    """Import what rendering the figures needs (matplotlib's Figure and Agg canvas, about
    0.4 s): a worker's first task, before its figures arrive."""
    import matplotlib.backends.backend_agg
    import matplotlib.figure  # noqa: F401


def render_figures(result: StudyResult, names: list[str], dpi: int) -> list[bytes]:
    """PNG bytes of the named figures (run in a worker process when ``jobs > 1``); the Fig. 7
    arrays of as many columns are drawn on one figure in turn (``figure_fig7(canvas=)``)."""
    canvases: dict[int, Any] = {}
    out: list[bytes] = []
    with _rc():
        for name in names:
            if name.startswith("fig7_"):
                _, scen, acq, kind = name.split("_")
                n_cols = len(fig7_groups(result, scen, acq, kind)) + int(
                    "nom" in result.config.columns
                )
                fig = figure_fig7(result, scen, acq, kind, canvases.get(n_cols))
                canvases[n_cols] = fig
            else:
                fig = figure(result, name)
            out.append(png_bytes(fig, dpi))
    return out


def png_bytes(fig: Any, dpi: int = 80) -> bytes:
    """The figure as PNG bytes, without the software tag (same input, same bytes)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    return buf.getvalue()
