"""The study report as one self-contained HTML page, rendered from the study's document.

:func:`render_html` reads the JSON-shaped document of :func:`kincal.report.study_document`
(the numbers the page shows are exactly those of ``study.json``) and embeds every figure as
a base64 PNG, shown at its natural size (:data:`kincal.report.figures.DISPLAY_DPI` CSS pixels
per figure inch, so no figure text is below 9 pt). A table of contents at the top links to
every section and subsection (``id`` attributes). Where the identification methods' numbers
in a table agree to 1e-5 (:mod:`kincal.report.agreement`), the table shows them as one row
or column; ``study.json`` keeps every method.
"""

from __future__ import annotations

import base64
import html
import math
import re
import struct
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from kincal.report.agreement import Groups, group_label, method_groups
from kincal.report.figures import DISPLAY_DPI
from kincal.report.labels import COLUMN_LABELS, PAPER_EXPERIMENT, SCENARIO_LABELS
from kincal.report.markdown import COMPLIANCE_HEADER, compliance_rows
from kincal.report.numbers import PER_METRE_MM
from kincal.study import ACQUISITION_LABELS, ACQUISITIONS, VALIDATION_SETS

__all__ = ["render_html"]

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1200px;margin:2em auto;
padding:0 16px;color:#222;line-height:1.4;font-size:16px;box-sizing:border-box}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.8em}
table{border-collapse:collapse;margin:.6em 0;font-size:14px}.wide{max-width:100%;overflow-x:auto}
th,td{border:1px solid #ccc;padding:.2em .5em;text-align:right}th{background:#f3f3f3}
td.l,th.l{text-align:left}.ok,.pass{color:#176b2c;font-weight:600}.bad,.fail{color:#a4161a;font-weight:600}
figure{margin:.6em 0;max-width:100%}figure img{max-width:100%;height:auto;border:1px solid #ddd}
.pair{display:flex;flex-wrap:wrap;gap:8px;align-items:flex-start}.pair figure{margin:.3em 0}ul.files{columns:2}
figcaption{font-size:14px;color:#444;max-width:1100px}.verdict{background:#f6f8fa;
border-left:4px solid #888;padding:.6em 1em}.meta{color:#555;font-size:14px}details{margin:.5em 0}
nav.toc{background:#f6f8fa;padding:.4em 1em;font-size:15px}nav.toc ul{margin:.2em 0;padding-left:1.2em}
code{font-size:14px;background:#f3f3f3;padding:0 .2em}pre{font-size:14px;background:#f3f3f3;
padding:.4em .6em;overflow-x:auto}
"""


def _section_simulated(doc: Mapping[str, Any]) -> str:
    cfg = doc["config_si"]
    man = cfg["simulation"]["manufacturing"]
    r = doc["robot"]
    parts = [
        "<p>A virtual ARIA (nominal model: paper Table 1, joint limits of eq. 2) whose "
        f"{len(r['parameters'])} identified Hayati/mDH parameters are each perturbed uniformly "
        f"within &plusmn;{man['length'] * PER_METRE_MM:.3g} mm and &plusmn;{math.degrees(man['angle']):.3g} deg, "
        "the manufacturing tolerances of sec. 2.4, is calibrated from three data sets of "
        f"m = {cfg['m']} poses each (sec. 4.1.2):</p><ul>"
        f"<li><b>standard</b>: configurations over the whole workspace maximising the "
        f"inverse condition number of the stacked identification Jacobian (eq. 17-18), "
        f"O2 = {doc['designs']['standard']['stacked_o2']:.3g};</li>"
        f"<li><b>clustering</b>: a workspace-clustering fixture (sec. 4.2), one pose per cube "
        f"of side {cfg['cluster_size'] * PER_METRE_MM:.0f} mm of the working region, O2 = "
        f"{_num(doc['designs']['clustering']['stacked_o2'], '.3g')};</li>"
        f"<li><b>arbitrary</b>: the arbitrary-choice fixture of Table 2 (sec. 4.3), O2 = "
        f"{_num(doc['designs']['arbitrary']['stacked_o2'], '.3g')}.</li></ul>",
        "<p>Each data set is identified with "
        + ", ".join(m.upper() for m in cfg["methods"])
        + " (sec. 4.1.3); the identified and the nominal (NOM) models are validated against "
        f"the true robot at {cfg['n_region']} unseen poses in the working region around the "
        f"fixture and {cfg['n_workspace']} unseen configurations over the whole workspace.</p>",
    ]
    scen = list(doc["scenarios"])
    if "nongeometric" in scen:
        comp = r["compliance"]
        defl = doc["scenarios"]["nongeometric"]["compliance_deflection"]
        sim = cfg["simulation"]
        comp_txt = (
            "no joint compliance"
            if comp is None
            else (
                f"joint compliance under gravity (moving mass {comp['total_moving_mass_kg']:.3g} kg, "
                f"joint stiffness {', '.join(f'{k:.3g}' for k in comp['stiffness_Nm_per_rad'])} "
                f"N m/rad), which moves the tool by up to {defl['region']['position_max_mm']:.3g} mm "
                f"in the working region and {defl['workspace']['position_max_mm']:.3g} mm over the "
                "workspace"
            )
        )
        parts.append(
            "<p>Two scenarios on the same geometry: <b>pure geometric</b> (rigid, noise-free, "
            "as the paper's simulations) and <b>with non-geometric errors</b>: "
            f"{comp_txt}; encoder noise {math.degrees(sim['joint_noise_std']):.2g} deg; pose "
            f"measurement noise {sim['measurement']['position_std'] * PER_METRE_MM:.2g} mm and "
            f"{math.degrees(sim['measurement']['rotation_std']):.2g} deg per axis, the same for all "
            "three acquisition methods so that only the poses differ.</p>"
        )
    else:
        parts.append("<p>Only the pure geometric scenario was run (rigid, noise-free).</p>")
    if doc["montecarlo"] is not None:
        parts.append(
            f"<p>Monte Carlo: the {doc['montecarlo']['scenario']} study repeated over "
            f"{doc['montecarlo']['robots']} virtual robots.</p>"
        )
    if doc["experiment"] is not None:
        m = doc["experiment"]["measurement"]
        parts.append(
            "<p>Simulated experiment (sec. 5): the virtual ARIA is jogged until a motion-capture "
            f"system ({m['position_std_mm']:.2g} mm, {m['rotation_std_deg']:.2g} deg noise; "
            f"base registration error {m['registration_position_std_mm']:.2g} mm, "
            f"{m['registration_rotation_std_deg']:.2g} deg per axis) reads each Table 2 pose; "
            "the joint readings are the calibration data.</p>"
        )
    return "".join(parts)


def _e(s: object) -> str:
    return html.escape(str(s), quote=True)


def _env(doc: Mapping[str, Any]) -> str:
    """`` with python 3.11.2, numpy ... on x86_64``: the libraries the numbers were computed
    with, or nothing for a study.json from before they were recorded."""
    env = doc.get("environment")
    if not env:
        return ""
    libs = ", ".join(f"{k} {v}" for k, v in env.items() if k != "machine")
    return _e(f" with {libs}" + (f" on {env['machine']}" if "machine" in env else ""))


def _num(v: Any, fmt: str = ".4g") -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return format(v, fmt)
    return _e(v)


def _table(header: list[str], rows: list[list[str]], *, left: int = 1, raw: bool = False) -> str:
    h = "".join(
        f'<th class="l">{_e(x)}</th>' if i < left else f"<th>{_e(x)}</th>"
        for i, x in enumerate(header)
    )
    body = []
    for r in rows:
        cells = "".join(
            (f'<td class="l">{c}</td>' if i < left else f"<td>{c}</td>")
            if raw
            else (f'<td class="l">{_e(c)}</td>' if i < left else f"<td>{_e(c)}</td>")
            for i, c in enumerate(r)
        )
        body.append(f"<tr>{cells}</tr>")
    return (
        f'<div class="wide"><table><thead><tr>{h}</tr></thead>'
        f"<tbody>{''.join(body)}</tbody></table></div>"
    )


def _ok(flag: bool) -> str:
    return '<span class="ok">meets</span>' if flag else '<span class="bad">fails</span>'


def _h3(sid: str, title: str) -> str:
    return f'<h3 id="{_e(sid)}">{_e(title)}</h3>'


def _groups(methods: Sequence[str], numbers: Callable[[str], Sequence[Any]]) -> Groups:
    """The methods grouped where every number ``numbers(method)`` shows agrees to
    ``AGREE_TOL`` (1e-5)."""
    return method_groups({m: list(numbers(m)) for m in methods})


def _verdict_line(t: str) -> str:
    m = re.match(r"(PASS|FAIL): (.*)", t, re.S)
    if m is None:
        return f"<p>{_e(t)}</p>"
    cls = "pass" if m.group(1) == "PASS" else "fail"
    return f'<p><span class="{cls}">{m.group(1)}</span>: {_e(m.group(2))}</p>'


def _section_verdict(doc: Mapping[str, Any]) -> str:
    v = doc["verdict"]
    req = doc["requirement"]
    methods = doc["config_si"]["methods"]
    out = [
        f"<p>Requirement (sec. 2.4, eq. 3): position error at most {req['position_limit_mm']:.3g} "
        f"mm and orientation error at most {req['orientation_limit_deg']:.3g} deg (eq. 3 with "
        f"r_t = {req['tumor_radius_mm']:.3g} mm, l_max = {req['needle_length_mm']:.3g} mm, "
        f"d = ({', '.join(f'{x:.3g}' for x in req['position_error_xyz_mm'])}) mm), checked "
        f"on {req['checked_on']} everywhere (the simulated experiment included), as the "
        "paper's 4 x 4 arrays show.</p>",
        '<div class="verdict">' + "".join(_verdict_line(t) for t in v["text"]) + "</div>",
    ]
    rows = []
    for acq in ACQUISITIONS:

        def nums(m: str, acq: str = acq) -> list[Any]:
            return [
                v[vs][acq][m][k]
                for vs in VALIDATION_SETS
                for k in ("position_max_mm", "orientation_max_deg")
            ]

        for g in _groups(methods, nums):
            cells = [_e(acq), _e(group_label(g, ("mm", "deg")))]
            for vs in VALIDATION_SETS:
                c = v[vs][acq][g[0]]
                cells += [
                    _num(c["position_max_mm"]),
                    _num(c["orientation_max_deg"]),
                    _ok(c["meets"]),
                ]
            rows.append(cells)
    header = ["acquisition", "method"]
    for vs in VALIDATION_SETS:
        header += [f"{vs}: max position error [mm]", f"{vs}: max orientation error [deg]",
                   f"{vs}: requirement"]  # fmt: skip
    out.append(
        f"<p>Largest errors ({_e(SCENARIO_LABELS[v['scenario']])}), in the working region and "
        "over the whole workspace:</p>" + _table(header, rows, left=2, raw=True)
    )
    return "".join(out)


def _png_size(png: bytes) -> tuple[int, int]:
    """Width and height [px] from a PNG's IHDR chunk."""
    w, h = struct.unpack(">II", png[16:24])
    return int(w), int(h)


def _img(images: Mapping[str, bytes], name: str, caption: str, dpi: int) -> str:
    png = images[name]
    w, h = _png_size(png)
    scale = DISPLAY_DPI / dpi
    width, height = round(w * scale), round(h * scale)
    b64 = base64.b64encode(png).decode("ascii")
    return (
        f'<figure id="fig-{_e(name)}" style="flex:0 1 {width + 2}px">'
        f'<img alt="{_e(caption)}" width="{width}" '
        f'height="{height}" src="data:image/png;base64,{b64}">'
        f"<figcaption>{_e(caption)}</figcaption></figure>"
    )


def _collapsed_note(groups: Sequence[Sequence[str]], units: Sequence[str]) -> str:
    multi = [g for g in groups if len(g) > 1]
    if not multi:
        return ""
    return " " + "; ".join(f"{group_label(g, units)}: shown once." for g in multi)


def _section_figures(doc: Mapping[str, Any], images: Mapping[str, bytes], dpi: int) -> str:
    out = []
    figs = doc["figures"]
    order = list(doc["scenarios"])[::-1]  # main scenario first
    for scen in order:
        out.append(_h3(f"fig7-{scen}", f"Fig. 7 arrays: {SCENARIO_LABELS[scen]}"))
        arrays = []
        for acq in ACQUISITIONS:
            pair = []
            for kind in ("position", "orientation"):
                name = f"fig7_{scen}_{acq}_{kind}"
                f = figs[name]
                pair.append(
                    _img(
                        images,
                        name,
                        f"{kind.capitalize()} error [{f['unit']}] at the working-region "
                        f"validation poses: {ACQUISITION_LABELS[acq]}; rows X, Y, Z, "
                        f"norm; columns {', '.join(f['columns'])}; dashed: requirement "
                        f"{f['requirement']:.3g} {f['unit']}."
                        + _collapsed_note(f["method_groups"], [f["unit"]]),
                        dpi,
                    )
                )
            arrays.append(f'<div class="pair">{"".join(pair)}</div>')
        if scen == order[0] or not (scen == "geometric" and doc["verdict"]["geometric_recovered"]):
            out += arrays
        else:  # an exact recovery (the verdict says so): the arrays are folded
            out.append(
                f"<details><summary>The {len(arrays) * 2} arrays of the "
                f"{_e(SCENARIO_LABELS[scen])} scenario (every calibrated error at most "
                f"{_num(doc['verdict']['geometric_max_position_error_mm'], '.3g')} mm and "
                f"{_num(doc['verdict']['geometric_max_orientation_error_deg'], '.3g')} deg; "
                f"click to show)</summary>{''.join(arrays)}</details>"
            )
    out.append(_h3("fig-comparison-section", "Comparison"))
    notes = "".join(
        _collapsed_note(g, ["mm"]) for g in figs["comparison"]["method_groups"].values()
    )
    out.append(
        _img(
            images,
            "comparison",
            "Largest position error [mm] per acquisition method and algorithm, in the working "
            "region and over the whole workspace (log scale)." + notes,
            dpi,
        )
    )
    if "deflection" in figs:
        out.append(_h3("fig-deflection-section", "Joint compliance"))
        out.append(
            _img(
                images,
                "deflection",
                "Tool displacement [mm] caused by joint compliance under gravity at the "
                "validation poses.",
                dpi,
            )
        )
    if "tolerance" in figs:
        out.append(_h3("fig-tolerance-section", "Fixture tolerance"))
        out.append(
            _img(
                images,
                "tolerance",
                "Largest working-region errors of virtual robots calibrated on the Table 2 "
                "fixture's nominal slots against the slots' manufacturing tolerance (median "
                "and 95th percentile over robots): "
                + (doc["tolerance"]["sentence"] if doc.get("tolerance") else "")
                + ".",
                dpi,
            )
        )
    if "montecarlo" in figs:
        out.append(_h3("fig-montecarlo-section", "Monte Carlo"))
        out.append(
            _img(
                images,
                "montecarlo",
                "Largest position [mm] and orientation [deg] error in the working region over "
                "the virtual robots."
                + _collapsed_note(figs["montecarlo"]["method_groups"], ["mm", "deg"]),
                dpi,
            )
        )
    if "experiment" in figs:
        out.append(_h3("fig-experiment-section", "Simulated experiment"))
        out.append(
            _img(
                images,
                "experiment",
                "Position [mm] and orientation [deg] error norms measured by motion capture at "
                "unseen working-region poses, before (NOM) and after calibration; dotted: the "
                "true error of the first method against the true base frame."
                + _collapsed_note(figs["experiment"]["method_groups"], ["mm", "deg"]),
                dpi,
            )
        )
    return "".join(out)


def _error_table(doc: Mapping[str, Any], scen: str) -> str:
    methods = doc["config_si"]["methods"]
    rows = []

    def cells_of(m: Mapping[str, Any]) -> list[Any]:
        vals: list[Any] = []
        for vs in VALIDATION_SETS:
            st = m["validation"][vs]
            vals += [
                st["position_mm"]["norm_rms"],
                st["position_mm"]["norm_max"],
                st["orientation_deg"]["norm_rms"],
                st["orientation_deg"]["norm_max"],
            ]
        return [*vals, m["fit"]["position_rms_mm"]]

    for acq in ACQUISITIONS:
        a = doc["scenarios"][scen]["acquisitions"][acq]["methods"]
        shown: list[tuple[str, str]] = [("nom", COLUMN_LABELS["nom"])]
        shown += [
            (g[0], group_label(g, ("mm", "deg")))
            for g in method_groups({m: cells_of(a[m]) for m in methods})
        ]
        for col, label in shown:
            m = a[col]
            rows.append(
                [acq, label, *(_num(x) for x in cells_of(m)), "yes" if m["success"] else "no"]
            )
    header = ["acquisition", "model"]
    for vs in VALIDATION_SETS:
        header += [
            f"{vs}: pos. RMS [mm]",
            f"{vs}: pos. max [mm]",
            f"{vs}: orient. RMS [deg]",
            f"{vs}: orient. max [deg]",
        ]
    header += ["fit pos. RMS [mm]", "converged"]
    return _table(header, rows, left=2)


def _table3_html(doc: Mapping[str, Any], scen: str, acq: str) -> str:
    methods = doc["config_si"]["methods"]
    t3 = doc["scenarios"][scen]["acquisitions"][acq]["table3"]
    groups = _groups(methods, lambda m: [r[m] for r in t3] + [r[f"{m}_minus_true"] for r in t3])
    rows = []
    for r in t3:
        cells = [r["name"], r["unit"], _num(r["nominal"], ".6g"), _num(r["true"], ".6g")]
        for g in groups:
            cells += [_num(r[g[0]], ".6g"), _num(r[f"{g[0]}_minus_true"], ".3g")]
        rows.append(cells)
    header = ["parameter", "unit", "nominal", "true"]
    for g in groups:
        lab = group_label(g, ("mm", "deg"))
        header += [lab, f"{' = '.join(m.upper() for m in g)} - true"]
    return _table(header, rows, left=2)


def _montecarlo_tables(doc: Mapping[str, Any]) -> str:
    mc = doc["montecarlo"]
    methods = doc["config_si"]["methods"]
    rows = []

    def shown(s: Mapping[str, Any]) -> list[Any]:
        return [
            s["position_max_mm"]["median"],
            s["position_max_mm"]["p90"],
            s["position_max_mm"]["max"],
            s["orientation_max_deg"]["median"],
            s["orientation_max_deg"]["max"],
            s["meets_requirement_fraction"],
        ]

    for vs in VALIDATION_SETS:
        for acq in ACQUISITIONS:
            summ = mc["summary"][vs][acq]
            items: list[tuple[str, str]] = [("nom", COLUMN_LABELS["nom"])] if "nom" in summ else []
            items += [
                (g[0], group_label(g, ("mm", "deg")))
                for g in method_groups({m: shown(summ[m]) for m in methods})
            ]
            for col, label in items:
                vals = shown(summ[col])
                rows.append([vs, acq, label, *(_num(x) for x in vals[:5]), _num(vals[5], ".2f")])
    out = [
        _h3(
            "table-montecarlo",
            f"Monte Carlo summary over {mc['robots']} virtual robots "
            f"({SCENARIO_LABELS[mc['scenario']]})",
        ),
        _table(
            [
                "validation",
                "acquisition",
                "model",
                "max pos. error, median [mm]",
                "P90 [mm]",
                "max [mm]",
                "max orient. error, median [deg]",
                "max [deg]",
                "fraction meeting the requirement [-]",
            ],
            rows,
            left=3,
        ),
    ]
    beats = mc["fixture_beats_standard_fraction"]
    rows = []
    for acq in ("clustering", "arbitrary"):
        for g in method_groups({m: [beats[m][acq][vs] for vs in VALIDATION_SETS] for m in beats}):
            f = beats[g[0]][acq]
            rows.append([group_label(g, ()), acq, _num(f["region"], ".2f"),
                         _num(f["workspace"], ".2f")])  # fmt: skip
    out.append(
        "<p>Fraction of robots on which a fixture's largest position error is below "
        "the standard calibration's:</p>"
        + _table(["method", "fixture", "working region [-]", "whole workspace [-]"], rows, left=2)
    )
    return "".join(out)


def _experiment_tables(doc: Mapping[str, Any]) -> str:
    ex = doc["experiment"]
    methods = doc["config_si"]["methods"]

    def shown(m: Mapping[str, Any]) -> list[Any]:
        return [
            m[k][part][stat]
            for k in ("measured", "true")
            for part in ("position_mm", "orientation_deg")
            for stat in ("norm_mean", "norm_max")
        ]

    groups = _groups(methods, lambda m: shown(ex["methods"][m]))
    items = [("nom", COLUMN_LABELS["nom"])] + [
        (g[0], group_label(g, ("mm", "deg"))) for g in groups
    ]
    rows = []
    for col, label in items:
        m = ex["methods"][col]
        for k in ("measured", "true"):
            st = m[k]
            rows.append(
                [
                    label,
                    k,
                    _num(st["position_mm"]["norm_max"]),
                    _num(st["orientation_deg"]["norm_max"]),
                    _num(st["position_mm"]["norm_mean"]),
                    _num(st["orientation_deg"]["norm_mean"]),
                ]
            )
    out = [
        _h3("table-experiment", "Simulated experiment (sec. 5)"),
        _table(
            [
                "model",
                "errors",
                "pos. max [mm]",
                "orient. max [deg]",
                "pos. mean [mm]",
                "orient. mean [deg]",
            ],
            rows,
            left=2,
        ),
    ]
    red_groups = _groups(methods, lambda m: list(ex["reduction"][m].values()))
    rows = [
        [
            group_label(g, ()),
            _num(ex["reduction"][g[0]]["measured_position_mean_factor"], ".3g"),
            _num(ex["reduction"][g[0]]["measured_orientation_mean_factor"], ".3g"),
            _num(ex["reduction"][g[0]]["true_position_mean_factor"], ".3g"),
            _num(ex["reduction"][g[0]]["true_orientation_mean_factor"], ".3g"),
        ]
        for g in red_groups
    ]
    out.append(
        _table(
            [
                "method",
                "measured position [-]",
                "measured orientation [-]",
                "true position [-]",
                "true orientation [-]",
            ],
            rows,
        )
    )
    reg = ex["registration_error"]
    m0 = methods[0]
    after = ex["methods"][m0]["measured"]
    out.append(
        "<p>The verdict judges the experiment on its largest errors (first columns). For the "
        "comparison with the paper, which reports means (Fig. 11): after calibration with "
        f"{_e(m0.upper())} the mean measured error is "
        f"{_num(after['position_mm']['norm_mean'], '.3g')} mm and "
        f"{_num(after['orientation_deg']['norm_mean'], '.3g')} deg (paper: about "
        f"{PAPER_EXPERIMENT['position_after_mm']:g} mm and "
        f"{PAPER_EXPERIMENT['orientation_after_deg']:g} deg). Reduction factors are the NOM "
        "mean error over the calibrated one. 'measured' is what the motion-capture system "
        "reports (the paper's Fig. 11); 'true' compares with the true base frame, which the "
        "simulation knows: the session's registration error (translation "
        f"({', '.join(_num(x, '.3g') for x in reg['translation_mm'])}) mm, rotation "
        f"{_num(reg['rotation_deg'], '.3g')} deg) is absorbed into the calibrated model, so "
        "the true error differs from the measured one. The paper's factor of about "
        f"{PAPER_EXPERIMENT['reduction_factor']:g} implies a real arm much closer to its "
        "nominal model than the sec. 2.4 worst case simulated here; the errors after "
        "calibration are the comparable numbers.</p>"
    )
    return "".join(out)


def _section_tables(doc: Mapping[str, Any]) -> str:
    out = []
    order = list(doc["scenarios"])[::-1]
    for scen in order:
        out.append(_h3(f"table-errors-{scen}", f"Validation errors: {SCENARIO_LABELS[scen]}"))
        out.append(_error_table(doc, scen))
    for scen in order:
        body = "".join(
            f"<h4>{_e(ACQUISITION_LABELS[acq])}</h4>" + _table3_html(doc, scen, acq)
            for acq in ACQUISITIONS
        )
        title = f"Table 3: identified parameters, {SCENARIO_LABELS[scen]} (lengths mm, angles deg)"
        if scen == order[0]:
            out.append(_h3(f"table3-{scen}", title) + body)
        else:
            out.append(
                f'<details id="table3-{_e(scen)}"><summary>{_e(title)}</summary>{body}</details>'
            )
    if doc.get("compliance") is not None:
        out.append(_h3("table-compliance", "Geometric + compliance identified"))
        out.append(
            "<p>Non-geometric scenario, the same data sets identified with the joint "
            "compliances c<sub>i</sub> (dq<sub>i</sub> = c<sub>i</sub> tau<sub>i</sub>(q)); the "
            "noise floor is the same arm without compliance at the same poses with the same "
            "noise draws.</p>"
        )
        out.append(_table(COMPLIANCE_HEADER, compliance_rows(doc), left=2))
    if doc["montecarlo"] is not None:
        out.append(_montecarlo_tables(doc))
    if doc["experiment"] is not None:
        out.append(_experiment_tables(doc))
    return "".join(out)


def _section_settings(doc: Mapping[str, Any]) -> str:
    rows = [[s["name"], _num(s["value"], ".4g"), s["unit"]] for s in doc["settings"]]
    return _table(["setting", "value", "unit"], rows)


def _code(cmd: str) -> str:
    return f'<pre><code class="command">{_e(cmd)}</code></pre>'


def _section_files(doc: Mapping[str, Any]) -> str:
    files = ["study.json", doc["robot"]["true_model_file"], doc["robot"]["nominal_model_file"]]
    for s in doc["scenarios"].values():
        files += [a["dataset"]["file"] for a in s["acquisitions"].values()]
        files += list(s["validation_files"].values())
    if doc["experiment"] is not None:
        files += [
            doc["experiment"]["dataset"]["file"],
            doc["experiment"]["validation_dataset"]["file"],
        ]
    files += [f["file"] for f in doc["figures"].values()]
    items = "".join(f'<li><a href="{_e(f)}">{_e(f)}</a></li>' for f in files)
    steps = "".join(
        f"<li>{_e(c['what'])}:{_code(c['command'])}</li>" for c in doc["commands"]["followup"]
    )
    return (
        "<p>Calibration data sets are in the dataset CSV format; validation CSVs hold the true "
        "poses at the commanded joint values. From inside this folder:</p>"
        f'<ol>{steps}</ol><ul class="files">{items}</ul>'
    )


def _reproduce(doc: Mapping[str, Any]) -> str:
    cmd = doc["commands"]["study"]
    if cmd is None:
        return (
            "<p>This study was run through the Python API with settings the "
            "<code>kincal study</code> options do not reach (study.json, "
            "<code>config_si</code>, holds them all): <code>kincal.study.run_study</code> "
            "with that configuration reproduces it.</p>"
        )
    return f"<p>Reproduce this report (same study.json, byte for byte):</p>{_code(cmd)}"


def _toc(body: str) -> str:
    """A table of contents of every ``<h2 id>`` and ``<h3 id>`` in ``body``."""
    items: list[str] = []
    open_sub = False
    for level, sid, title in re.findall(r'<h([23]) id="([^"]+)">(.*?)</h\1>', body, re.S):
        if level == "2":
            if open_sub:
                items.append("</ul></li>")
                open_sub = False
            elif items:
                items.append("</li>")
            items.append(f'<li><a href="#{sid}">{title}</a>')
        else:
            if not open_sub:
                items.append("<ul>")
                open_sub = True
            items.append(f'<li><a href="#{sid}">{title}</a></li>')
    items.append("</ul></li>" if open_sub else "</li>")
    return f'<nav class="toc" id="contents"><b>Contents</b><ul>{"".join(items)}</ul></nav>'


def render_html(
    doc: Mapping[str, Any], images: Mapping[str, bytes], *, dpi: int = DISPLAY_DPI
) -> str:
    """The self-contained report: every figure embedded as a base64 PNG.

    ``dpi`` is the resolution the PNGs were rendered at; each is shown at
    :data:`~kincal.report.figures.DISPLAY_DPI` CSS pixels per figure inch.
    """
    sections = [
        ("simulated", "1. What was simulated", _section_simulated(doc)),
        ("verdict", "2. Verdict against the requirement", _section_verdict(doc)),
        ("figures", "3. Figures", _section_figures(doc, images, dpi)),
        ("tables", "4. Tables", _section_tables(doc)),
        ("settings", "5. Settings and seed", _section_settings(doc)),
        ("files", "6. Files and commands", _section_files(doc) + _reproduce(doc)),
    ]
    body = "".join(
        f'<section id="{sid}"><h2 id="{sid}-title">{_e(t)}</h2>{content}</section>'
        for sid, t, content in sections
    )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{_e(doc['title'])}</title><style>{_CSS}</style></head><body>"
        f"<h1>{_e(doc['title'])}</h1>"
        f'<p class="meta">seed {doc["seed"]} &middot; kincal {_e(doc["kincal_version"])} '
        "&middot; paper: Arent et al., Kinematic calibration of a lightweight manipulator for "
        "medical applications</p>"
        f"{_toc(body)}{body}"
        f'<footer><p class="meta">Generated by kincal {_e(doc["kincal_version"])}{_env(doc)}. '
        "Every number above is in study.json.</p></footer></body></html>\n"
    )
