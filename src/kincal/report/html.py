"""The study report as one self-contained HTML page, rendered from the study's document.

:func:`render_html` reads the JSON-shaped document of :func:`kincal.report.study_document`
(the numbers the page shows are exactly those of ``study.json``) and embeds every figure as
a base64 PNG.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Mapping
from typing import Any

from kincal.report.labels import COLUMN_LABELS, PAPER_EXPERIMENT, SCENARIO_LABELS
from kincal.report.numbers import PER_METRE_MM
from kincal.study import ACQUISITION_LABELS, ACQUISITIONS, VALIDATION_SETS

__all__ = ["render_html"]

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1200px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.4}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.8em}
table{border-collapse:collapse;margin:.6em 0;font-size:.85em}
th,td{border:1px solid #ccc;padding:.2em .5em;text-align:right}th{background:#f3f3f3}
td.l,th.l{text-align:left}.ok{color:#176b2c;font-weight:600}.bad{color:#a4161a;font-weight:600}
figure{margin:1em 0}figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:.85em;color:#444}.verdict{background:#f6f8fa;border-left:4px solid #176b2c;
padding:.6em 1em}.meta{color:#555;font-size:.85em}details{margin:.5em 0}
"""


def _e(s: object) -> str:
    return html.escape(str(s), quote=True)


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
    return f"<table><thead><tr>{h}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _ok(flag: bool) -> str:
    return '<span class="ok">meets</span>' if flag else '<span class="bad">fails</span>'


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


def _section_verdict(doc: Mapping[str, Any]) -> str:
    v = doc["verdict"]
    req = doc["requirement"]
    cols = [COLUMN_LABELS[c] for c in doc["config_si"]["methods"]]
    out = [
        f"<p>Requirement (sec. 2.4, eq. 3): position error below {req['position_limit_mm']:.3g} "
        f"mm and orientation error below {req['orientation_limit_deg']:.3g} deg (eq. 3 with "
        f"r_t = {req['tumor_radius_mm']:.3g} mm, l_max = {req['needle_length_mm']:.3g} mm, "
        f"d = ({', '.join(f'{x:.3g}' for x in req['position_error_xyz_mm'])}) mm), checked "
        f"on {req['checked_on']}.</p>",
        '<div class="verdict">' + "".join(f"<p>{_e(t)}</p>" for t in v["text"]) + "</div>",
    ]
    rows = []
    for acq in ACQUISITIONS:
        for col, lab in zip(doc["config_si"]["methods"], cols, strict=True):
            c = v["region"][acq][col]
            rows.append(
                [
                    _e(acq),
                    _e(lab),
                    _num(c["position_max_mm"]),
                    _num(c["orientation_max_deg"]),
                    _ok(c["meets"]),
                ]
            )
    out.append(
        f"<p>Largest errors in the working region ({_e(SCENARIO_LABELS[v['scenario']])}):</p>"
        + _table(
            [
                "acquisition",
                "method",
                "max position error [mm]",
                "max orientation error [deg]",
                "requirement",
            ],
            rows,
            left=2,
            raw=True,
        )
    )
    ex = doc["experiment"]
    if ex is not None:
        m0 = doc["config_si"]["methods"][0]
        red = ex["reduction"][m0]
        after = ex["methods"][m0]["measured"]
        out.append(
            f"<p>Simulated experiment ({m0.upper()}): measured mean error "
            f"{after['position_mm']['norm_mean']:.3g} mm and "
            f"{after['orientation_deg']['norm_mean']:.3g} deg after calibration, reduced "
            f"{red['measured_position_mean_factor']:.3g} times in position and "
            f"{red['measured_orientation_mean_factor']:.3g} times in orientation (paper: about "
            f"{PAPER_EXPERIMENT['reduction_factor']:g} times, to about "
            f"{PAPER_EXPERIMENT['position_after_mm']:g} mm and "
            f"{PAPER_EXPERIMENT['orientation_after_deg']:g} deg). The factor depends on how far "
            "the arm is from its nominal model; see the experiment table.</p>"
        )
    return "".join(out)


def _img(images: Mapping[str, bytes], name: str, caption: str) -> str:
    b64 = base64.b64encode(images[name]).decode("ascii")
    return (
        f'<figure id="fig-{_e(name)}"><img alt="{_e(caption)}" '
        f'src="data:image/png;base64,{b64}"><figcaption>{_e(caption)}</figcaption></figure>'
    )


def _section_figures(doc: Mapping[str, Any], images: Mapping[str, bytes]) -> str:
    out = []
    figs = doc["figures"]
    order = list(doc["scenarios"])[::-1]  # main scenario first
    for scen in order:
        out.append(f"<h3>Fig. 7 arrays: {_e(SCENARIO_LABELS[scen])}</h3>")
        for acq in ACQUISITIONS:
            for kind in ("position", "orientation"):
                name = f"fig7_{scen}_{acq}_{kind}"
                f = figs[name]
                out.append(
                    _img(
                        images,
                        name,
                        f"{kind.capitalize()} error [{f['unit']}] at the working-region "
                        f"validation poses: {ACQUISITION_LABELS[acq]}; rows X, Y, Z, "
                        f"norm; columns {', '.join(f['columns'])}; dashed: requirement "
                        f"{f['requirement']:.3g} {f['unit']}.",
                    )
                )
    out.append("<h3>Comparison</h3>")
    out.append(
        _img(
            images,
            "comparison",
            "Largest position error [mm] per acquisition method "
            "and algorithm, in the working region and over the whole workspace (log "
            "scale).",
        )
    )
    if "deflection" in figs:
        out.append(
            _img(
                images,
                "deflection",
                "Tool displacement [mm] caused by joint compliance "
                "under gravity at the validation poses.",
            )
        )
    if "montecarlo" in figs:
        out.append("<h3>Monte Carlo</h3>")
        out.append(
            _img(
                images,
                "montecarlo",
                "Largest position [mm] and orientation [deg] error "
                "in the working region over the virtual robots.",
            )
        )
    if "experiment" in figs:
        out.append("<h3>Simulated experiment</h3>")
        out.append(
            _img(
                images,
                "experiment",
                "Position [mm] and orientation [deg] error norms "
                "measured by motion capture at unseen working-region poses, before "
                "(NOM) and after calibration; dotted: the true error of the first method "
                "against the true base frame.",
            )
        )
    return "".join(out)


def _error_table(doc: Mapping[str, Any], scen: str) -> str:
    methods = ["nom", *doc["config_si"]["methods"]]
    rows = []
    for acq in ACQUISITIONS:
        a = doc["scenarios"][scen]["acquisitions"][acq]
        for col in methods:
            m = a["methods"][col]
            cells = [acq, COLUMN_LABELS[col]]
            for vs in VALIDATION_SETS:
                st = m["validation"][vs]
                cells += [
                    _num(st["position_mm"]["norm_rms"]),
                    _num(st["position_mm"]["norm_max"]),
                    _num(st["orientation_deg"]["norm_rms"]),
                    _num(st["orientation_deg"]["norm_max"]),
                ]
            cells += [_num(m["fit"]["position_rms_mm"]), "yes" if m["success"] else "no"]
            rows.append(cells)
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
    rows = []
    for r in doc["scenarios"][scen]["acquisitions"][acq]["table3"]:
        cells = [r["name"], r["unit"], _num(r["nominal"], ".6g"), _num(r["true"], ".6g")]
        for m in methods:
            cells += [_num(r[m], ".6g"), _num(r[f"{m}_minus_true"], ".3g")]
        rows.append(cells)
    header = ["parameter", "unit", "nominal", "true"]
    for m in methods:
        header += [m.upper(), f"{m.upper()} - true"]
    return _table(header, rows, left=2)


def _section_tables(doc: Mapping[str, Any]) -> str:
    out = []
    order = list(doc["scenarios"])[::-1]
    for scen in order:
        out.append(f"<h3>Validation errors: {_e(SCENARIO_LABELS[scen])}</h3>")
        out.append(_error_table(doc, scen))
    for scen in order:
        body = "".join(
            f"<h4>{_e(ACQUISITION_LABELS[acq])}</h4>" + _table3_html(doc, scen, acq)
            for acq in ACQUISITIONS
        )
        title = f"Table 3: identified parameters, {SCENARIO_LABELS[scen]} (lengths mm, angles deg)"
        if scen == order[0]:
            out.append(f"<h3>{_e(title)}</h3>{body}")
        else:
            out.append(f"<details><summary>{_e(title)}</summary>{body}</details>")
    mc = doc["montecarlo"]
    if mc is not None:
        out.append(
            f"<h3>Monte Carlo summary over {mc['robots']} virtual robots "
            f"({_e(SCENARIO_LABELS[mc['scenario']])})</h3>"
        )
        rows = []
        for vs in VALIDATION_SETS:
            for acq in ACQUISITIONS:
                for col, s in mc["summary"][vs][acq].items():
                    rows.append(
                        [
                            vs,
                            acq,
                            COLUMN_LABELS[col],
                            _num(s["position_max_mm"]["median"]),
                            _num(s["position_max_mm"]["p90"]),
                            _num(s["position_max_mm"]["max"]),
                            _num(s["orientation_max_deg"]["median"]),
                            _num(s["orientation_max_deg"]["max"]),
                            _num(s["meets_requirement_fraction"], ".2f"),
                        ]
                    )
        out.append(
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
            )
        )
        rows = [
            [COLUMN_LABELS[col], acq, _num(f["region"], ".2f"), _num(f["workspace"], ".2f")]
            for col, d in mc["fixture_beats_standard_fraction"].items()
            for acq, f in d.items()
        ]
        out.append(
            "<p>Fraction of robots on which a fixture's largest position error is below "
            "the standard calibration's:</p>"
            + _table(
                ["method", "fixture", "working region [-]", "whole workspace [-]"], rows, left=2
            )
        )
    ex = doc["experiment"]
    if ex is not None:
        out.append("<h3>Simulated experiment (sec. 5)</h3>")
        rows = []
        for col, m in ex["methods"].items():
            for k in ("measured", "true"):
                st = m[k]
                rows.append(
                    [
                        COLUMN_LABELS[col],
                        k,
                        _num(st["position_mm"]["norm_mean"]),
                        _num(st["position_mm"]["norm_max"]),
                        _num(st["orientation_deg"]["norm_mean"]),
                        _num(st["orientation_deg"]["norm_max"]),
                    ]
                )
        out.append(
            _table(
                [
                    "model",
                    "errors",
                    "pos. mean [mm]",
                    "pos. max [mm]",
                    "orient. mean [deg]",
                    "orient. max [deg]",
                ],
                rows,
                left=2,
            )
        )
        rows = [
            [
                m.upper(),
                _num(r["measured_position_mean_factor"], ".3g"),
                _num(r["measured_orientation_mean_factor"], ".3g"),
                _num(r["true_position_mean_factor"], ".3g"),
                _num(r["true_orientation_mean_factor"], ".3g"),
            ]
            for m, r in ex["reduction"].items()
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
        out.append(
            "<p>Reduction factors are the NOM mean error over the calibrated one. 'measured' is "
            "what the motion-capture system reports (the paper's Fig. 11); 'true' compares with "
            "the true base frame, which the simulation knows: the session's registration error "
            f"(translation ({', '.join(_num(x, '.3g') for x in reg['translation_mm'])}) mm, "
            f"rotation {_num(reg['rotation_deg'], '.3g')} deg) is absorbed into the calibrated "
            "model, so the true error is larger than the measured one. The paper's factor of "
            f"about {PAPER_EXPERIMENT['reduction_factor']:g} implies a real arm much closer to "
            "its nominal model than the sec. 2.4 worst case simulated here; the errors after "
            "calibration are the comparable numbers.</p>"
        )
    return "".join(out)


def _section_settings(doc: Mapping[str, Any]) -> str:
    rows = [[s["name"], _num(s["value"], ".4g"), s["unit"]] for s in doc["settings"]]
    return _table(["setting", "value", "unit"], rows)


def _section_files(doc: Mapping[str, Any]) -> str:
    files = ["study.json", doc["robot"]["true_model_file"]]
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
    return (
        "<p>Calibration data sets are in the dataset CSV format; re-run an identification with "
        "<code>kincal calibrate --robot aria --data datasets/nongeometric_arbitrary.csv</code>. "
        "Validation CSVs hold the true poses at the commanded joint values.</p>"
        f"<ul>{items}</ul>"
    )


def render_html(doc: Mapping[str, Any], images: Mapping[str, bytes]) -> str:
    """The self-contained report: every figure embedded as a base64 PNG."""
    sections = [
        ("simulated", "1. What was simulated", _section_simulated(doc)),
        ("verdict", "2. Verdict against the requirement", _section_verdict(doc)),
        ("figures", "3. Figures", _section_figures(doc, images)),
        ("tables", "4. Tables", _section_tables(doc)),
        ("settings", "5. Settings and seed", _section_settings(doc)),
        ("files", "6. Files", _section_files(doc)),
    ]
    body = "".join(
        f'<section id="{sid}"><h2>{_e(t)}</h2>{content}</section>' for sid, t, content in sections
    )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{_e(doc['title'])}</title><style>{_CSS}</style></head><body>"
        f"<h1>{_e(doc['title'])}</h1>"
        f'<p class="meta">seed {doc["seed"]} &middot; kincal {_e(doc["kincal_version"])} '
        "&middot; paper: Arent et al., Kinematic calibration of a lightweight manipulator for "
        "medical applications</p>"
        f'{body}<footer><p class="meta">Generated by kincal {_e(doc["kincal_version"])} '
        f"(<code>kincal study --seed {doc['seed']}</code>). Every number above is in "
        "study.json.</p></footer></body></html>\n"
    )
