"""The calibration report's figures, on :class:`matplotlib.figure.Figure` (no pyplot state).

Every figure is at most :data:`MAX_WIDTH_IN` wide and rendered at :data:`DPI`, so that the
page (1200 px wide at most) shows it at its natural size; every text is at least
:data:`MIN_FONT_PT` (the font sizes are set in :data:`RC`). Their numbers come from the records
of :mod:`kincal.report.calibration_document`. PNG bytes through
:func:`kincal.report.figures.png_bytes`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from kincal.report.calibration_document import CalibrationReport, PoseSet
from kincal.report.figures import png_bytes
from kincal.report.labels import ROW_LABELS

__all__ = [
    "DPI",
    "MAX_WIDTH_IN",
    "MIN_FONT_PT",
    "RC",
    "array_rows",
    "calibration_figures",
    "figure_correlation",
    "figure_distribution",
    "figure_error_array",
    "figure_joints",
    "figure_workspace",
    "render_pngs",
]

#: resolution of the embedded PNGs [dots per inch]
DPI = 100
#: widest figure [in]: 1100 px at :data:`DPI`, inside the page's 1168 px column
MAX_WIDTH_IN = 11.0
#: smallest text in a figure [pt] (9 pt at the displayed size: figures are shown unscaled)
MIN_FONT_PT = 9.0
#: matplotlib settings of every figure
RC: Mapping[str, Any] = {
    "font.size": 10.0,
    "axes.titlesize": 10.0,
    "axes.labelsize": 10.0,
    "xtick.labelsize": 9.0,
    "ytick.labelsize": 9.0,
    "legend.fontsize": 9.0,
    "figure.titlesize": 11.0,
}


def _figure(w: float, h: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(min(w, MAX_WIDTH_IN), h), layout="constrained")


def _rc() -> Any:
    import matplotlib

    settings: Any = dict(RC)
    return matplotlib.rc_context(settings)


def figure_workspace(report: CalibrationReport) -> Any:
    """Measured tool positions [mm] in three projections: calibration, held-out, outliers."""
    with _rc():
        fig = _figure(11.0, 3.9)
        axs = fig.subplots(1, 3)
        cal = report.calibration
        out = np.zeros(len(cal), bool)
        out[list(cal.outliers)] = True
        for ax, (i, j) in zip(axs, ((0, 1), (0, 2), (1, 2)), strict=True):
            p = cal.positions * 1e3
            ax.plot(p[~out, i], p[~out, j], ".", color="C0", ms=5, label="calibration poses")
            for k, hs in enumerate(report.heldout):
                h = hs.positions * 1e3
                ax.plot(
                    h[:, i], h[:, j], "+", color=f"C{k + 1}", ms=6, label=f"held-out: {hs.name}"
                )
            if out.any():
                ax.plot(p[out, i], p[out, j], "x", color="C3", ms=8, mew=2, label="outliers")
            ax.set_xlabel(f"{'xyz'[i]} [mm]")
            ax.set_ylabel(f"{'xyz'[j]} [mm]")
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(alpha=0.3)
        axs[0].legend(loc="best")
        fig.suptitle("Measured tool positions in the base frame (projections)")
    return fig


def figure_joints(report: CalibrationReport) -> Any:
    """Joint values of the calibration (and held-out) poses against the joint limits."""
    cal = report.calibration
    n = cal.q.shape[1]
    with _rc():
        fig = _figure(11.0, 0.55 * n + 1.4)
        ax = fig.subplots()
        for k in range(n):
            scale = 180.0 / math.pi if report.joint_is_revolute[k] else 1e3
            lo, hi = report.joint_limits[k] * scale
            y = n - 1 - k
            ax.plot([lo, hi], [y, y], "-", color="0.75", lw=9, solid_capstyle="butt",
                    label="joint range (limits)" if k == 0 else None)  # fmt: skip
            ax.plot(cal.q[:, k] * scale, np.full(len(cal), y + 0.12), "|", color="C0", ms=10,
                    label="calibration poses" if k == 0 else None)  # fmt: skip
            for j, hs in enumerate(report.heldout):
                ax.plot(hs.q[:, k] * scale, np.full(len(hs), y - 0.2), "|", color=f"C{j + 1}",
                        ms=7, label=f"held-out: {hs.name}" if k == 0 else None)  # fmt: skip
        names = [
            f"{nm} [{'deg' if rev else 'mm'}]"
            for nm, rev in zip(report.joint_names, report.joint_is_revolute, strict=True)
        ]
        ax.set_yticks(np.arange(n)[::-1], names)
        ax.set_ylim(-0.8, n - 0.2)
        ax.set_xlabel("joint value [deg, or mm for a prismatic joint]")
        ax.grid(alpha=0.3, axis="x")
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0))
        ax.set_title("Joint coverage: each tick a pose, the grey bar the joint's limits")
    return fig


def figure_correlation(report: CalibrationReport) -> Any:
    """Heat map of the parameter correlation matrix of the chosen method (None: not recorded)."""
    if report.correlation is None:
        return None
    c = report.correlation
    names = [p.name for p in report.parameters]
    size = min(MAX_WIDTH_IN, max(5.0, 0.33 * len(names) + 2.5))
    with _rc():
        fig = _figure(size + 1.2, size)
        ax = fig.subplots()
        im = ax.imshow(np.ma.masked_invalid(c), cmap="RdBu_r", vmin=-1.0, vmax=1.0)
        ax.set_xticks(np.arange(len(names)), names, rotation=90)
        ax.set_yticks(np.arange(len(names)), names)
        fig.colorbar(im, ax=ax, shrink=0.8, label="correlation [-]")
        ax.set_title(f"Parameter correlations ({report.method.upper()})")
    return fig


def array_rows(ps: PoseSet) -> list[tuple[str, np.ndarray, str]]:
    """The four rows of the 4 x 4 array: (title, values (N, 4) as x, y, z, norm, unit)."""
    rows = []
    for part, sl, unit in (("position", slice(0, 3), "mm"), ("orientation", slice(3, 6), "deg")):
        for which, e in (("before", ps.before), ("after", ps.after)):
            v = e[:, sl] * 1e3 if unit == "mm" else np.degrees(e[:, sl])
            rows.append((f"{part} {which}", np.column_stack([v, np.linalg.norm(v, axis=1)]), unit))
    return rows if ps.has_orientation else rows[:2]


def figure_error_array(ps: PoseSet, requirement_mm: float, requirement_deg: float) -> Any:
    """Fig. 7 / Fig. 11 form: columns x, y, z, norm; rows position and orientation, before/after."""
    rows = array_rows(ps)
    out = np.zeros(len(ps), bool)
    out[list(ps.outliers)] = True
    x = np.arange(1, len(ps) + 1)
    with _rc():
        from matplotlib.figure import Figure

        # a fixed layout: the constrained layout engine takes seconds on 16 axes
        h = 2.1 * len(rows) + 1.0
        fig = Figure(figsize=(MAX_WIDTH_IN, h))
        fig.subplots_adjust(left=0.085, right=0.99, bottom=0.55 / h, top=1.0 - 0.6 / h,
                            wspace=0.3, hspace=0.12)  # fmt: skip
        axs = fig.subplots(len(rows), 4, squeeze=False, sharex=True)
        for r, (title, v, unit) in enumerate(rows):
            lim = requirement_mm if unit == "mm" else requirement_deg
            for c in range(4):
                ax = axs[r, c]
                ax.plot(x[~out], v[~out, c], ".", ms=4, color="C0" if "before" in title else "C2")
                if out.any():
                    ax.plot(x[out], v[out, c], "x", ms=7, mew=2, color="C3")
                for s in (1.0,) if c == 3 else (1.0, -1.0):
                    ax.axhline(s * lim, color="C3", ls="--", lw=0.8)
                ax.grid(alpha=0.3)
                if r == 0:
                    ax.set_title(ROW_LABELS[c] if c < 3 else "norm")
                if c == 0:
                    ax.set_ylabel(f"{title} [{unit}]")
                if r == len(rows) - 1:
                    ax.set_xlabel("pose [-]" if ps.row is None else "marker observation [-]")
        fig.suptitle(
            f"Per-pose errors, {ps.name} ({len(ps)} {ps.entries}): nominal model (before) and calibrated "
            f"(after); dashed: requirement {requirement_mm:.3g} mm, {requirement_deg:.3g} deg"
            + ("; x: outliers" if out.any() else "")
        )
    return fig


def figure_distribution(report: CalibrationReport) -> Any:
    """Histograms of the per-pose error norms, before and after, per data set."""
    sets = [report.calibration, *report.heldout]
    parts = [("position", "mm", report.requirement_mm)]
    if all(s.has_orientation for s in sets):
        parts.append(("orientation", "deg", report.requirement_deg))
    with _rc():
        fig = _figure(11.0, 3.8)
        axs = fig.subplots(1, len(parts), squeeze=False)[0]
        for ax, (part, unit, lim) in zip(axs, parts, strict=True):
            sl = slice(0, 3) if part == "position" else slice(3, 6)
            scale = 1e3 if unit == "mm" else 180.0 / math.pi
            allv = np.concatenate(
                [
                    np.linalg.norm(e[:, sl], axis=1) * scale
                    for s in sets
                    for e in (s.before, s.after)
                ]
            )
            lo = max(float(allv[allv > 0].min()) if (allv > 0).any() else 1e-6, 1e-9)
            bins = np.geomspace(lo, max(float(allv.max()), lim) * 1.05, 40)
            for k, s in enumerate(sets):
                for which, e, style in (("before", s.before, ":"), ("after", s.after, "-")):
                    v = np.linalg.norm(e[:, sl], axis=1) * scale
                    ax.hist(v, bins=bins, histtype="step", ls=style, lw=1.5, color=f"C{k}",
                            label=f"{s.name}, {which}")  # fmt: skip
            ax.axvline(lim, color="C3", ls="--", lw=1.0, label="requirement")
            ax.set_xscale("log")
            ax.set_xlabel(f"{part} error norm [{unit}]")
            ax.set_ylabel("poses [-]")
            ax.grid(alpha=0.3)
        axs[-1].legend(loc="upper left")
        fig.suptitle(
            "Distribution of the per-pose error norms (dotted: nominal, solid: calibrated)"
        )
    return fig


def calibration_figures(report: CalibrationReport) -> dict[str, Any]:
    """Every figure of the report by name (a figure that cannot be drawn is left out)."""
    figs: dict[str, Any] = {
        "workspace": figure_workspace(report),
        "joints": figure_joints(report),
        "correlation": figure_correlation(report),
        "errors_calibration": figure_error_array(
            report.calibration, report.requirement_mm, report.requirement_deg
        ),
    }
    for k, hs in enumerate(report.heldout):
        figs[f"errors_heldout_{k + 1}"] = figure_error_array(
            hs, report.requirement_mm, report.requirement_deg
        )
    figs["distribution"] = figure_distribution(report)
    return {k: v for k, v in figs.items() if v is not None}


def render_pngs(figs: Mapping[str, Any]) -> dict[str, bytes]:
    """PNG bytes of each figure at :data:`DPI`."""
    with _rc():
        return {name: png_bytes(fig, DPI) for name, fig in figs.items()}
