"""The calibration report as one self-contained HTML page (no script, no external resource).

:func:`render_calibration_html` turns a :class:`~kincal.report.calibration_document.CalibrationReport`
and its PNG figures (embedded as ``data:`` URIs) into the page: a table of contents with
anchors, then summary, data, parameters, errors, fit-quality gate, held-out validation and
provenance. Text is at least 13 px (about 10 pt); wide content wraps or scrolls inside its own
box, so the page itself never overflows horizontally.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Mapping, Sequence

import numpy as np

from kincal.report.calibration_document import CalibrationReport, PoseSet
from kincal.report.calibration_figures import array_rows

__all__ = ["SECTIONS", "render_calibration_html"]

#: (anchor, title) of every section, in page order
SECTIONS: tuple[tuple[str, str], ...] = (
    ("summary", "1. Summary"),
    ("data", "2. The data"),
    ("parameters", "3. Identified parameters"),
    ("errors", "4. Per-pose errors"),
    ("gate", "5. Fit-quality gate"),
    ("validation", "6. Held-out validation"),
    ("provenance", "7. Provenance"),
)

_CSS = """
html{font-size:16px}body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;
max-width:1200px;margin:1.5em auto;padding:0 16px;color:#222;line-height:1.45;box-sizing:border-box}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.8em}
.wide{max-width:100%;overflow-x:auto}table{border-collapse:collapse;margin:.6em 0;font-size:14px}
th,td{border:1px solid #ccc;padding:.2em .5em;text-align:right;vertical-align:top}
th{background:#f3f3f3}td.l,th.l{text-align:left}code,.hash{overflow-wrap:anywhere;word-break:break-all}
.pass{color:#176b2c;font-weight:700}.fail{color:#a4161a;font-weight:700}
.verdict{background:#f6f8fa;border-left:5px solid #555;padding:.5em 1em;margin:.6em 0}
.verdict.ok{border-color:#176b2c}.verdict.bad{border-color:#a4161a}
figure{margin:1em 0;max-width:100%}figure img{max-width:100%;height:auto;border:1px solid #ddd}
figcaption{font-size:14px;color:#444}.meta{color:#555;font-size:14px}nav ol{columns:2}
"""


def _e(s: object) -> str:
    return html.escape(str(s), quote=True)


def _n(v: float | None, fmt: str = ".4g") -> str:
    return "n/a" if v is None else format(v, fmt)


def _table(header: Sequence[str], rows: Sequence[Sequence[str]], *, left: int = 1) -> str:
    """A table of already escaped cells, inside a box that scrolls if it must."""
    h = "".join(f'<th class="l">{x}</th>' if i < left else f"<th>{x}</th>"
                for i, x in enumerate(header))  # fmt: skip
    body = "".join(
        "<tr>" + "".join(f'<td class="l">{c}</td>' if i < left else f"<td>{c}</td>"
                         for i, c in enumerate(r)) + "</tr>"
        for r in rows
    )  # fmt: skip
    return (
        f'<div class="wide"><table><thead><tr>{h}</tr></thead><tbody>{body}</tbody></table></div>'
    )


def _img(images: Mapping[str, bytes], name: str, caption: str) -> str:
    if name not in images:
        return f"<p>({_e(caption)}: not available.)</p>"
    b64 = base64.b64encode(images[name]).decode("ascii")
    return (f'<figure id="fig-{_e(name)}"><img alt="{_e(caption)}" src="data:image/png;base64,'
            f'{b64}"><figcaption>{_e(caption)}</figcaption></figure>')  # fmt: skip


def _word(ok: bool) -> str:
    return '<span class="pass">PASS</span>' if ok else '<span class="fail">FAIL</span>'


def _verdict_block(rep: CalibrationReport) -> str:
    v = rep.verdict
    if v is None:
        return ('<div class="verdict"><p>No held-out data given (<code>--validate</code>): no '
                "verdict on the requirement. The errors on the calibration data below are the fit, "
                "not a validation.</p></div>")  # fmt: skip
    out = []
    for metric in ("maximum", "95th percentile"):
        cls = "ok" if v.passed(metric) else "bad"
        out.append(f'<div class="verdict {cls}"><p>{_e(v.sentence(metric))}</p></div>')
    return "".join(out)


def _summary(rep: CalibrationReport) -> str:
    cal = rep.calibration
    b, a = cal.statistics("position", "before"), cal.statistics("position", "after")
    gate_ok = rep.quality_status == "ok"
    acc = ("" if rep.accepted_reason is None else
           f" It was <b>accepted despite failing the fit-quality gate</b>: "
           f"{_e(rep.accepted_reason)}.")  # fmt: skip
    where = f"{len(cal)} calibration poses"
    if rep.markers is not None:
        mk = rep.markers
        where = (f"{mk.n_rows} calibration rows ({mk.n_observations} visible marker points of "
                 f"{mk.n_markers} markers; only points were measured, so there are no rotation "
                 "errors)")  # fmt: skip
    what = "position error" if rep.markers is None else "point error"
    fit = (f"On the {where} the {what} is {_n(b.norm_rms, '.3g')} mm "
           f"RMS / {_n(b.norm_max, '.3g')} mm max with the nominal model and "
           f"{_n(a.norm_rms, '.3g')} mm RMS / {_n(a.norm_max, '.3g')} mm max after calibration")  # fmt: skip
    if cal.has_orientation:
        ob, oa = cal.statistics("orientation", "before"), cal.statistics("orientation", "after")
        fit += (f"; the orientation error {_n(ob.norm_max, '.3g')} deg max before and "
                f"{_n(oa.norm_max, '.3g')} deg max after")  # fmt: skip
    if rep.outlier_labels:
        fit += (f". {len(rep.outlier_labels)} row(s) named outliers and left out of the fit: "
                + "; ".join(_e(x) for x in rep.outlier_labels))  # fmt: skip
    return (
        f"<p>Robot <b>{_e(rep.robot_name)}</b>, identified with <b>{_e(rep.method.upper())}</b> "
        f"({len(rep.parameters)} parameters). Fit-quality gate: "
        f"{_word(gate_ok)} ({_e(rep.quality_status)}).{acc}</p><p>{fit}.</p>" + _verdict_block(rep)
    )


def _data(rep: CalibrationReport, images: Mapping[str, bytes]) -> str:
    cal = rep.calibration

    def count(ps: PoseSet) -> str:
        return str(len(ps)) if ps.row is None else f"{ps.n_rows} ({len(ps)} marker points)"

    rows = [[_e(cal.name), count(cal), "yes" if cal.has_orientation else "no",
             f'<code>{_e(cal.file)}</code>']]  # fmt: skip
    rows += [[_e(h.name), count(h), "yes" if h.has_orientation else "no",
              f"<code>{_e(h.file)}</code>"] for h in rep.heldout]  # fmt: skip
    return (
        _table(["data set", "poses", "orientation measured", "file"], rows)
        + _img(images, "workspace", "Where the poses lie: measured "
               + ("tool positions" if cal.row is None else "marker points") + " [mm] in the "
               "base frame, in three projections.")
        + _img(images, "joints", "Joint coverage: every pose's joint values against the joint "
               "limits of the nominal model.")
    )  # fmt: skip


def _parameters(rep: CalibrationReport, images: Mapping[str, bytes]) -> str:
    boot = rep.bootstrap_resamples
    header = ["parameter", "unit", "nominal", "identified", "change", "std. error (scaled)",
              "std. error (formal)"] + ([f"bootstrap s.e. ({boot} resamples)"] if boot else [])  # fmt: skip
    rows = []
    for p in rep.parameters:
        r = [_e(p.name), _e(p.unit), _n(p.nominal, ".6g"), _n(p.identified, ".6g"),
             _n(p.change, ".3g"), _n(p.standard_error, ".3g"), _n(p.standard_error_formal, ".3g")]  # fmt: skip
        if boot:
            r.append(_n(p.standard_error_bootstrap, ".3g"))
        rows.append(r)
    notes = []
    if rep.dropped:
        notes.append(f"Dropped as unidentifiable from these data and fixed at their nominal "
                     f"values: {_e(', '.join(rep.dropped))}.")  # fmt: skip
    elif rep.unidentifiable_start:
        notes.append(f"Unidentifiable at the start: {_e(', '.join(rep.unidentifiable_start))}.")
    else:
        notes.append("Every parameter of the identify list is identifiable from these data; "
                     "nothing was dropped.")  # fmt: skip
    if rep.combinations:
        notes.append("Only these combinations are identifiable: "
                     + "; ".join(f"<code>{_e(c)}</code>" for c in rep.combinations) + ".")  # fmt: skip
    if rep.condition_number is not None:
        notes.append(f"Condition number of the column-scaled Jacobian at the solution: "
                     f"{rep.condition_number:.3g}; its weakest direction: "
                     f"<code>{_e(rep.weakest_direction)}</code>.")  # fmt: skip
    if rep.high_correlations:
        notes.append("Pairs correlated beyond |rho| = 0.95: " + "; ".join(
            f"{_e(a)} / {_e(b)} ({c:+.3f})" for a, b, c in rep.high_correlations) + ".")  # fmt: skip
    else:
        notes.append("No pair of parameters is correlated beyond |rho| = 0.95.")
    notes += [_e(n) for n in rep.notes]
    methods = _table(
        ["method", "status", "gate", "fit RMS [mm]", "fit max [mm]", "chi2/dof [-]",
         "max |difference| from the chosen [mm]", "[deg]", ""],
        [[_e(m.method.upper()), _e(m.status), _e(m.quality or "-"), _n(m.fit_rms_mm),
          _n(m.fit_max_mm), _n(m.variance_factor, ".3g"), _n(m.max_difference_mm, ".2g"),
          _n(m.max_difference_deg, ".2g"), "chosen" if m.chosen else ""] for m in rep.methods],
    )  # fmt: skip
    why = (
        "converged, passes the fit-quality gate, lowest cost of eq. 19"
        if rep.quality_status == "ok"
        else f"converged, lowest cost of eq. 19; it FAILS the fit-quality gate "
        f"({_e(rep.quality_status)}) and was written only because it was accepted"
    )
    return (
        f"<p>{_e(rep.method.upper())}, the chosen method ({why}). The scaled standard error "
        "follows the residuals actually "
        "seen (it is the one written to model.yaml); the formal one assumes the declared "
        "measurement noise.</p>"
        + _table(header, rows, left=2)
        + _markers(rep)
        + "<h3 id=\"identifiability\">Identifiability</h3><ul>"
        + "".join(f"<li>{n}</li>" for n in notes) + "</ul>"
        + _img(images, "correlation", f"Correlation matrix of the {rep.method.upper()} "
               "parameters (red +1, blue -1).")
        + "<h3 id=\"methods\">Methods</h3>" + f"<p>{_e(_agreement(rep))}</p>" + methods
    )  # fmt: skip


def _markers(rep: CalibrationReport) -> str:
    """The marker offsets and the residuals per marker (marker calibrations only)."""
    mk = rep.markers
    if mk is None:
        return ""
    rows = [[str(m.marker), *(_n(v, ".4f") for v in m.offset_mm),
             ", ".join(_n(v, ".3g") for v in m.standard_error_mm), str(m.observations),
             _n(m.rms_before_mm, ".4g"), _n(m.rms_after_mm, ".4g"), _e(m.role)]
            for m in mk.markers]  # fmt: skip
    return (
        "<h3 id=\"markers\">Markers</h3>"
        f"<p>{mk.n_markers} markers of one rigid body per row, identified together with the "
        "robot: marker 1 is the tool point (the model's <code>tool_x, tool_y, tool_z</code>); "
        f"the offsets of markers 2..{mk.n_markers} (<code>marker2_x</code> ..) are "
        "<b>measurement fixtures, not part of the controller model</b>: no export writes them. "
        f"{_e(mk.note)}.</p>"
        + _table(["marker", "x [mm]", "y [mm]", "z [mm]", "std. error x, y, z [mm]",
                  "observations", "RMS before [mm]", "RMS after [mm]", "role"], rows)
    )  # fmt: skip


def _agreement(rep: CalibrationReport) -> str:
    """Whether the other converged methods found the chosen one's parameters (from the numbers)."""
    others = [
        m
        for m in rep.methods
        if not m.chosen and (m.max_difference_mm is not None or m.max_difference_deg is not None)
    ]
    failed = [m.method.upper() for m in rep.methods if not m.chosen and m not in others]
    tail = f" ({', '.join(failed)}: not converged, not compared)" if failed else ""
    if not others:
        return f"No other converged method to compare with{tail}."
    mm = max((m.max_difference_mm or 0.0) for m in others)
    deg = max((m.max_difference_deg or 0.0) for m in others)
    names = ", ".join(m.method.upper() for m in others)
    if mm <= 1e-6 and deg <= 1e-6:
        return (f"{names} found the same parameters as {rep.method.upper()}, to {mm:.1g} mm and "
                f"{deg:.1g} deg: the methods agree here{tail}.")  # fmt: skip
    return (f"{names} differ from {rep.method.upper()} by up to {mm:.3g} mm and {deg:.3g} deg "
            f"in the parameters{tail}.")  # fmt: skip


def _stats_table(sets: Sequence[PoseSet]) -> str:
    rows = []
    for s in sets:
        for part, unit in (("position", "mm"), ("orientation", "deg")):
            if part == "orientation" and not s.has_orientation:
                continue
            for which in ("before", "after"):
                st = s.statistics(part, which)
                rows.append([_e(s.name), f"{part} {which} [{unit}]", *(
                    _n(v) for v in (*st.rms, st.norm_mean, st.norm_rms, st.norm_p95, st.norm_max))])  # fmt: skip
    return _table(["data", "error", "x RMS", "y RMS", "z RMS", "norm mean", "norm RMS",
                   "norm P95", "norm max"], rows, left=2)  # fmt: skip


def _errors(rep: CalibrationReport, images: Mapping[str, bytes]) -> str:
    cal = rep.calibration
    rows = array_rows(cal)
    parts = [
        "<p>Errors of the nominal model (before) and of the calibrated model (after) at the "
        "calibration poses, as the paper's Fig. 7 and Fig. 11 arrays: columns x, y, z and the "
        "norm; rows position and orientation, before and after.</p>",
        _img(images, "errors_calibration", f"Per-pose errors on the calibration data ({len(cal)} "
             f"{cal.entries}); rows: {', '.join(r[0] for r in rows)}."),
        _stats_table([cal]),
        _img(images, "distribution", "Distribution of the per-pose error norms, before and after, "
             "on every data set (log scale)."),
        "<h3 id=\"outliers\">Outliers</h3>",
    ]  # fmt: skip
    if rep.outlier_labels and cal.row is not None:
        items = "".join(f"<li>{_e(lab)}</li>" for lab in rep.outlier_labels)
        parts.append(f"<p>{len(rep.outlier_labels)} rows were named outliers by the "
                     "calibration (--robust) and left out of the fit (their marker points are "
                     f"marked x in the figure):</p><ul>{items}</ul>")  # fmt: skip
    elif rep.outlier_labels:
        norms = {k: float(np.linalg.norm(cal.after[k, :3])) for k in cal.outliers}
        items = "".join(
            f"<li>{_e(lab)}: position error after calibration {norms[k] * 1e3:.3g} mm</li>"
            if k in norms
            else f"<li>{_e(lab)}</li>"
            for k, lab in zip(cal.outliers, rep.outlier_labels, strict=False)
        )
        parts.append(f"<p>{len(rep.outlier_labels)} rows were named outliers by the "
                     f"calibration and left out of the fit:</p><ul>{items}</ul>")  # fmt: skip
    else:
        parts.append("<p>No row was named an outlier.</p>")
    return "".join(parts)


def _gate(rep: CalibrationReport) -> str:
    if not rep.gate:
        return "<p>The chosen method was not assessed by the fit-quality gate.</p>"
    rows = [[_e(c.name), _n(c.value, ".4g"), _n(c.limit, ".4g"), _word(c.passed),
             "" if c.passed else _e(c.message)] for c in rep.gate]  # fmt: skip
    return (
        f"<p>The checks of <code>kincal.quality</code> on {_e(rep.method.upper())}: status "
        f"<b>{_e(rep.quality_status)}</b>. poor_fit: chi-square per degree of freedom; "
        "implausible_parameters: largest move from nominal in manufacturing tolerances; "
        "ill_conditioned: condition number of the column-scaled Jacobian.</p>"
        + _table(["check", "value", "limit", "result", "message"], rows)
    )


def _validation(rep: CalibrationReport, images: Mapping[str, bytes]) -> str:
    v = rep.verdict
    if not rep.heldout or v is None:
        return ("<p>No held-out data were given. Run <code>kincal report CAL_DIR --validate "
                "HELDOUT.csv</code> with poses the calibration did not see for a verdict.</p>")  # fmt: skip
    rows = [[_e(c.part), _e(c.metric), f"{c.value:.4g} {_e(c.unit)}", f"{c.limit:.4g} {_e(c.unit)}",
             _word(c.passed)] for c in v.checks]  # fmt: skip
    out = [
        f"<p>Requirement: position error at most {rep.requirement_mm:.3g} mm and orientation "
        f"error at most {rep.requirement_deg:.3g} deg (defaults: paper sec. 2.4 and eq. 3), "
        f"checked on the norms of the calibrated model's errors over all {v.n_poses} held-out "
        + ("poses together" if rep.markers is None else "entries together (each a marker point, "
           "or a pose's position: the calibration measured points only, so orientation "
           "does not apply)") + ".</p>",
        _verdict_block(rep),
        _table(["part", "statistic", "value", "limit", "result"], rows),
        _stats_table(list(rep.heldout)),
    ]  # fmt: skip
    for k, hs in enumerate(rep.heldout):
        out.append(_img(images, f"errors_heldout_{k + 1}",
                        f"Per-pose errors on the held-out data {hs.name} ({len(hs)} "
                        f"{hs.entries})."))  # fmt: skip
    return "".join(out)


def _provenance(rep: CalibrationReport) -> str:
    rows = [[_e(f.role), f"<code>{_e(f.path)}</code>",
             f'<span class="hash">{_e(f.sha256 or "-")}</span>', _e(f.checked)] for f in rep.files]  # fmt: skip
    cmds = [("calibration", rep.calibration_command), ("this report", rep.report_command)]
    items = "".join(f"<li>{_e(k)}: <code>{_e(c)}</code></li>" for k, c in cmds if c)
    return (
        _table(["role", "file", "sha256", "checked"], rows, left=4)
        + f"<p>kincal {_e(rep.calibration_version or 'unknown')} made the calibration; kincal "
        f"{_e(rep.report_version)} made this report.</p><ul>{items}</ul>"
        '<p class="meta">This page was made from the files above at the time it was written; '
        "if the calibration folder is calibrated again, make the report again.</p>"
    )


def render_calibration_html(rep: CalibrationReport, images: Mapping[str, bytes]) -> str:
    """The self-contained page (every figure a ``data:image/png;base64`` URI)."""
    content = {
        "summary": _summary(rep),
        "data": _data(rep, images),
        "parameters": _parameters(rep, images),
        "errors": _errors(rep, images),
        "gate": _gate(rep),
        "validation": _validation(rep, images),
        "provenance": _provenance(rep),
    }
    toc = "".join(f'<li><a href="#{sid}">{_e(t)}</a></li>' for sid, t in SECTIONS)
    body = "".join(f'<section id="{sid}"><h2>{_e(t)}</h2>{content[sid]}</section>'
                   for sid, t in SECTIONS)  # fmt: skip
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{_e(rep.title)}</title><style>{_CSS}</style></head><body>"
        f"<h1>{_e(rep.title)}</h1>"
        f'<p class="meta">kincal {_e(rep.report_version)} &middot; method '
        f"{_e(rep.method.upper())}</p>"
        f'<nav id="contents"><h2>Contents</h2><ol>{toc}</ol></nav>{body}</body></html>\n'
    )
