"""The study's document: every number and verdict of the report, JSON-ready (``study.json``).

The numbers are computed as typed records (:mod:`kincal.report.statistics`,
:mod:`kincal.report.verdict`); the JSON shape (mm and deg, the unit in every key) is made
here, at the edge. The document holds no timing and no date: two runs with the same settings
give identical files.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kincal import __version__
from kincal._version import environment
from kincal.kinematics import forward_kinematics
from kincal.report.commands import followup_commands, robot_option, study_command
from kincal.report.data import (
    comparison_data,
    comparison_groups,
    deflection_data,
    experiment_data,
    experiment_groups,
    fig7_data,
    fig7_groups,
    figure_names,
    montecarlo_data,
    montecarlo_groups,
)
from kincal.report.labels import (
    COLUMN_LABELS,
    PAPER_EXPERIMENT,
    ROW_LABELS,
    SCENARIO_LABELS,
    dataset_file,
    validation_file,
)
from kincal.report.numbers import (
    PER_METRE_MM,
    display,
    finite,
    finite_list,
    parameter_unit,
    plain,
)
from kincal.report.statistics import CalibrationSummary, calibration_summary, pose_statistics
from kincal.report.verdict import verdict
from kincal.spatial import log_so3, rpy_zyx_from_matrix
from kincal.study import (
    ACQUISITION_LABELS,
    ACQUISITIONS,
    TOLERANCE_FIXTURE,
    VALIDATION_SETS,
    StudyResult,
)

__all__ = [
    "NOMINAL_MODEL_FILE",
    "calibration_summaries",
    "json_text",
    "study_document",
    "study_json_text",
]

#: the nominal model in the report folder (the ``--robot`` of the printed commands when the
#: study's robot is not the built-in ARIA)
NOMINAL_MODEL_FILE = "models/nominal.yaml"

Array = NDArray[np.float64]


def calibration_summaries(
    result: StudyResult,
) -> dict[str, dict[str, dict[str, CalibrationSummary]]]:
    """``[scenario][acquisition][column]``: each model's fit, validation and requirement."""
    cfg = result.config
    return {
        scen: {
            acq: {
                col: calibration_summary(
                    cfg.requirement, so.acquisitions[acq].calibrations[col], VALIDATION_SETS
                )
                for col in cfg.columns
            }
            for acq in ACQUISITIONS
        }
        for scen, so in result.scenarios.items()
    }


def _table3(result: StudyResult, scenario: str, acquisition: str) -> list[dict[str, Any]]:
    """Identified parameters beside the true and nominal ones (paper Table 3), mm/deg."""
    nominal, true = result.nominal, result.true
    cals = result.scenarios[scenario].acquisitions[acquisition].calibrations
    rows = []
    for name in nominal.identified_names:
        row: dict[str, Any] = {
            "name": name,
            "unit": parameter_unit(nominal, name),
            "nominal": display(nominal, name, nominal.parameter(name)),
            "true": display(nominal, name, true.parameter(name)),
        }
        for m in result.config.methods:
            cal = cals[m]
            k = cal.names.index(name) if name in cal.names else None
            row[m] = None if k is None else display(nominal, name, cal.x[k])
            row[f"{m}_standard_error"] = (
                None if k is None else display(nominal, name, cal.standard_errors[k])
            )
            row[f"{m}_minus_true"] = (
                None if k is None else display(nominal, name, cal.x[k] - true.parameter(name))
            )
        rows.append(row)
    return rows


def _settings(result: StudyResult) -> list[dict[str, Any]]:
    """The settings as (name, value, unit) rows in display units."""
    cfg = result.config
    sim = cfg.simulation
    rows: list[tuple[str, Any, str]] = [
        ("seed", cfg.seed, ""),
        ("robot (nominal)", result.nominal.name, "paper Table 1"),
        (
            "manufacturing error, lengths (uniform +-)",
            sim.manufacturing.length * PER_METRE_MM,
            "mm",
        ),
        ("manufacturing error, angles (uniform +-)", math.degrees(sim.manufacturing.angle), "deg"),
        ("poses per data set m", cfg.m, ""),
        ("identification methods", ", ".join(m.upper() for m in cfg.methods), ""),
        ("validation poses, working region", cfg.n_region, ""),
        ("validation poses, whole workspace", cfg.n_workspace, ""),
        (
            "working region centre",
            ", ".join(f"{v * PER_METRE_MM:.0f}" for v in cfg.region.center),
            "mm",
        ),
        (
            "working region half-size",
            ", ".join(f"{v * PER_METRE_MM:.0f}" for v in cfg.region.half_extent),
            "mm",
        ),
        (
            "working region RPY centre",
            ", ".join(f"{math.degrees(v):.0f}" for v in cfg.region.rpy_center),
            "deg",
        ),
        (
            "working region RPY half-range",
            ", ".join(f"{math.degrees(v):.0f}" for v in cfg.region.rpy_half_range),
            "deg",
        ),
        ("eq. 18 optimiser starts", cfg.pose_starts, ""),
        ("workspace-clustering cube side L", cfg.cluster_size * PER_METRE_MM, "mm"),
        ("non-geometric errors", "on" if cfg.nongeometric else "off", ""),
    ]
    if cfg.nongeometric:
        comp = sim.compliance
        if comp is not None:
            rows += [
                ("link masses", ", ".join(f"{m:g}" for m in comp.masses), "kg"),
                (
                    "centre-of-mass fraction along each link",
                    ", ".join(f"{f:g}" for f in comp.com_fraction),
                    "",
                ),
                ("joint stiffness", ", ".join(f"{k:.3g}" for k in comp.stiffness), "N m/rad"),
                ("payload mass", comp.payload_mass, "kg"),
                ("gravity (along -z of the base)", comp.gravity, "m/s^2"),
            ]
        else:
            rows.append(("joint compliance", "off", ""))
        ms = sim.measurement
        rows += [
            ("encoder noise (std)", math.degrees(sim.joint_noise_std), "deg"),
            ("acquisition measurement", ms.name, ""),
            ("acquisition position noise (std per axis)", ms.position_std * PER_METRE_MM, "mm"),
            ("acquisition rotation noise (std per axis)", math.degrees(ms.rotation_std), "deg"),
        ]
    if cfg.experiment.enabled:
        em = cfg.experiment.measurement
        rows += [
            ("experiment measurement", em.name, ""),
            ("experiment position noise (std per axis)", em.position_std * PER_METRE_MM, "mm"),
            ("experiment rotation noise (std per axis)", math.degrees(em.rotation_std), "deg"),
            (
                "experiment registration error, translation (std per axis)",
                em.registration_position_std * PER_METRE_MM,
                "mm",
            ),
            (
                "experiment registration error, rotation (std per axis)",
                math.degrees(em.registration_rotation_std),
                "deg",
            ),
            ("experiment validation poses", cfg.experiment.n_validation, ""),
        ]
    rows += [
        ("Monte Carlo robots K", cfg.robots, ""),
        (
            "Monte Carlo validation poses (region, workspace)",
            f"{cfg.mc_region}, {cfg.mc_workspace}",
            "",
        ),
        ("Monte Carlo processes (this one and jobs - 1 workers)", cfg.jobs, ""),
    ]
    if cfg.compliance_cases:
        rows += [
            ("compliance cases, methods", ", ".join(m.upper() for m in cfg.compliance_methods), ""),
            ("compliance cases, mass error (sign per body, seeded)", 100.0 * cfg.mass_error, "%"),
        ]
    if cfg.tolerance_robots:
        rows.append(("Table 2 tolerance study, virtual robots", cfg.tolerance_robots, ""))
    return [
        {"name": n, "value": (finite(v) if isinstance(v, float) else v), "unit": u}
        for n, v, u in rows
    ]


def _montecarlo_doc(result: StudyResult) -> dict[str, Any] | None:
    mc = result.montecarlo
    if mc is None:
        return None
    cfg = result.config
    summary: dict[str, Any] = {}
    for vs in VALIDATION_SETS:
        summary[vs] = {}
        for a, acq in enumerate(ACQUISITIONS):
            summary[vs][acq] = {}
            for c, col in enumerate(mc.columns):
                p = mc.position_max[vs][:, a, c] * PER_METRE_MM
                o = np.degrees(mc.orientation_max[vs][:, a, c])
                meets = (p <= cfg.requirement.position_limit * PER_METRE_MM) & (
                    o <= math.degrees(cfg.requirement.orientation_limit)
                )
                summary[vs][acq][col] = {
                    "position_max_mm": {
                        "median": finite(np.median(p)),
                        "p90": finite(np.percentile(p, 90)),
                        "max": finite(np.max(p)),
                    },
                    "orientation_max_deg": {
                        "median": finite(np.median(o)),
                        "p90": finite(np.percentile(o, 90)),
                        "max": finite(np.max(o)),
                    },
                    "position_rms_mm_median": finite(
                        np.median(mc.position_rms[vs][:, a, c] * PER_METRE_MM)
                    ),
                    "meets_requirement_fraction": finite(np.mean(meets)),
                    "success_fraction": finite(np.mean(mc.success[:, a, c])),
                }
    beats: dict[str, Any] = {}
    s = ACQUISITIONS.index("standard")
    for c, col in enumerate(mc.columns):
        if col == "nom":
            continue
        beats[col] = {}
        for acq in ("clustering", "arbitrary"):
            a = ACQUISITIONS.index(acq)
            beats[col][acq] = {
                vs: finite(np.mean(mc.position_max[vs][:, a, c] < mc.position_max[vs][:, s, c]))
                for vs in VALIDATION_SETS
            }
    return {
        "robots": mc.robots,
        "scenario": cfg.scenarios[-1],
        "validation_poses": {"region": cfg.mc_region, "workspace": cfg.mc_workspace},
        "poses_reached_min": {
            acq: int(np.min(mc.reached[:, a])) for a, acq in enumerate(ACQUISITIONS)
        },
        "summary": summary,
        "fixture_beats_standard_fraction": beats,
    }


def _experiment_doc(result: StudyResult) -> dict[str, Any] | None:
    ex = result.experiment
    if ex is None:
        return None
    ms = ex.measurement
    methods: dict[str, Any] = {}
    for col, cal in ex.calibrations.items():
        methods[col] = {
            "success": bool(cal.success),
            "message": cal.message,
            "measured": pose_statistics(cal.errors["measured"]).to_json(),
            "true": pose_statistics(cal.errors["true"]).to_json(),
        }
    nom = methods["nom"]
    reduction: dict[str, Any] = {}
    for col in result.config.methods:
        red: dict[str, float | None] = {}
        for k in ("measured", "true"):
            for part, key in (("position_mm", "position"), ("orientation_deg", "orientation")):
                for stat in ("norm_mean", "norm_max"):
                    b, a = nom[k][part][stat], methods[col][k][part][stat]
                    red[f"{k}_{key}_{stat.split('_')[1]}_factor"] = (
                        finite(b / a) if (a and b is not None) else None
                    )
        reduction[col] = red
    reg = ex.registration
    return {
        "measurement": {
            "name": ms.name,
            "position_std_mm": ms.position_std * PER_METRE_MM,
            "rotation_std_deg": math.degrees(ms.rotation_std),
            "registration_position_std_mm": ms.registration_position_std * PER_METRE_MM,
            "registration_rotation_std_deg": math.degrees(ms.registration_rotation_std),
        },
        "registration_error": {
            "translation_mm": finite_list(reg[:3, 3] * PER_METRE_MM),
            "rotation_deg": finite(np.degrees(np.linalg.norm(log_so3(reg[:3, :3])))),
        },
        "dataset": {"file": "datasets/experiment_calibration.csv", "rows": len(ex.dataset)},
        "validation_dataset": {
            "file": "datasets/experiment_validation.csv",
            "rows": len(ex.validation),
        },
        "methods": methods,
        "reduction": reduction,
        "paper": dict(PAPER_EXPERIMENT),
    }


def _compliance_doc(result: StudyResult) -> dict[str, Any] | None:
    """The "geometric + compliance identified" cases: errors, identified compliances."""
    so = result.scenarios.get("nongeometric")
    if so is None or not so.compliance:
        return None
    cfg = result.config
    comp = so.robot.compliance
    true_c = {} if comp is None else {f"c{i + 1}": 1.0 / k for i, k in enumerate(comp.stiffness)}
    cases: dict[str, Any] = {}
    for case, co in so.compliance.items():
        acqs: dict[str, Any] = {}
        for acq, ao in co.acquisitions.items():
            methods: dict[str, Any] = {}
            for m, cal in ao.calibrations.items():
                c_rows = [
                    {"name": n, "unit": "rad/(N m)", "identified": finite(cal.x[k]),
                     "standard_error": finite(cal.standard_errors[k]),
                     "true": finite(true_c.get(n, float("nan")))}
                    for k, n in enumerate(cal.names)
                    if n.startswith("c") and n[1:].isdigit()
                ]  # fmt: skip
                methods[m] = {
                    **calibration_summary(cfg.requirement, cal, VALIDATION_SETS).to_json(),
                    "compliances": c_rows,
                }
            acqs[acq] = {"rows": len(ao.dataset), "methods": methods}
        cases[case] = {
            "label": co.label,
            "mass_factors_links_then_payload": finite_list(co.mass_factors),
            "identified": [n for n in co.model.identified_names if n.startswith("c")]
            if co.model.has_masses
            else [],
            "left_out": dict(co.left_out),
            "acquisitions": acqs,
        }
    return {
        "scenario": "nongeometric",
        "methods": list(cfg.compliance_methods),
        "model": "dq_i = c_i tau_i(q), tau at the commanded joints (kincal.compliance); the "
        "virtual robot solves the fixed point q_link = q + tau(q_link) / k",
        "mass_error": cfg.mass_error,
        "cases": cases,
    }


def _tolerance_doc(result: StudyResult) -> dict[str, Any] | None:
    st = result.tolerance
    if st is None:
        return None
    d = st.to_dict()
    d["config"] = {k: v for k, v in d["config"].items() if k != "elapsed_s"}  # no timing
    d["sentence"] = st.limit.sentence(TOLERANCE_FIXTURE)
    return d


def study_document(result: StudyResult) -> dict[str, Any]:
    """Every number of the report, JSON-ready, in mm and deg (units in the keys).

    The document has no timing and no date: it is a function of the study settings.
    """
    cfg = result.config
    nominal = result.nominal
    summaries = calibration_summaries(result)
    scen_docs: dict[str, Any] = {}
    for scen, so in result.scenarios.items():
        acqs: dict[str, Any] = {}
        for acq in ACQUISITIONS:
            ao = so.acquisitions[acq]
            acqs[acq] = {
                "label": ACQUISITION_LABELS[acq],
                "dataset": {
                    "file": dataset_file(scen, acq),
                    "rows": len(ao.dataset),
                    "requested": ao.requested,
                },
                "methods": {col: summaries[scen][acq][col].to_json() for col in cfg.columns},
                "table3": _table3(result, scen, acq),
            }
        defl = {
            vs: {
                "position_max_mm": finite(
                    np.max(np.linalg.norm(so.deflection[vs][:, :3], axis=1)) * PER_METRE_MM
                ),
                "position_rms_mm": finite(
                    np.sqrt(np.mean(np.sum(so.deflection[vs][:, :3] ** 2, axis=1))) * PER_METRE_MM
                ),
                "orientation_max_deg": finite(
                    np.degrees(np.max(np.linalg.norm(so.deflection[vs][:, 3:], axis=1)))
                ),
            }
            for vs in VALIDATION_SETS
        }
        scen_docs[scen] = {
            "label": SCENARIO_LABELS[scen],
            "compliance_deflection": defl,
            "validation_files": {vs: validation_file(scen, vs) for vs in VALIDATION_SETS},
            "acquisitions": acqs,
        }
    designs = result.designs

    def design_doc(poses: Array) -> dict[str, Any]:
        return {
            "xyz_mm": (poses[:, :3, 3] * PER_METRE_MM).tolist(),
            "rpy_zyx_deg": np.degrees(rpy_zyx_from_matrix(poses[:, :3, :3])).tolist(),
        }

    figures: dict[str, Any] = {}
    for name in figure_names(result):
        figures[name] = {"file": f"figures/{name}.png"}
        if name.startswith("fig7_"):
            _, scen, acq, kind = name.split("_")
            figures[name].update(
                {
                    "scenario": scen,
                    "acquisition": acq,
                    "validation": "region",
                    "rows": list(ROW_LABELS),
                    "columns": [COLUMN_LABELS[c] for c in cfg.columns],
                    "unit": "mm" if kind == "position" else "deg",
                    "requirement": (
                        cfg.requirement.position_limit * PER_METRE_MM
                        if kind == "position"
                        else math.degrees(cfg.requirement.orientation_limit)
                    ),
                    "data": fig7_data(result, scen, acq, kind).tolist(),
                    "method_groups": fig7_groups(result, scen, acq, kind),
                }
            )
        elif name == "comparison":
            figures[name].update(
                {
                    "unit": "mm",
                    "quantity": "max position error norm",
                    "data": comparison_data(result),
                    "method_groups": {s: comparison_groups(result, s) for s in result.scenarios},
                }
            )
        elif name == "montecarlo":
            figures[name].update(
                {"data": montecarlo_data(result), "method_groups": montecarlo_groups(result)}
            )
        elif name == "experiment":
            figures[name].update(
                {"data": experiment_data(result), "method_groups": experiment_groups(result)}
            )
        elif name == "deflection":
            figures[name].update({"data": deflection_data(result)})
        elif name == "tolerance" and result.tolerance is not None:
            figures[name].update({"data": result.tolerance.summary})
    comp = cfg.simulation.compliance
    robot_arg = robot_option(nominal, NOMINAL_MODEL_FILE)
    main = result.main_scenario
    doc: dict[str, Any] = {
        "title": "kincal study: kinematic calibration of a virtual ARIA (paper sec. 4-5)",
        "kincal_version": __version__,
        "environment": environment(),
        "seed": cfg.seed,
        "units": {"position": "mm", "orientation": "deg", "lengths": "mm", "angles": "deg"},
        "requirement": {
            "tumor_radius_mm": cfg.requirement.tumor_radius * PER_METRE_MM,
            "needle_length_mm": cfg.requirement.needle_length * PER_METRE_MM,
            "position_error_xyz_mm": [v * PER_METRE_MM for v in cfg.requirement.position_error_xyz],
            "position_limit_mm": cfg.requirement.position_limit * PER_METRE_MM,
            "orientation_limit_deg": math.degrees(cfg.requirement.orientation_limit),
            "checked_on": "the largest error norm over the validation poses",
        },
        "robot": {
            "name": nominal.name,
            "parameters": [
                {
                    "name": n,
                    "unit": parameter_unit(nominal, n),
                    "nominal": display(nominal, n, nominal.parameter(n)),
                    "true": display(nominal, n, result.true.parameter(n)),
                }
                for n in nominal.identified_names
            ],
            "true_model_file": "models/true.yaml",
            "nominal_model_file": NOMINAL_MODEL_FILE,
            "cli_robot": robot_arg,
            "compliance": None
            if (comp is None or not cfg.nongeometric)
            else {
                "masses_kg": list(comp.masses),
                "total_moving_mass_kg": comp.total_mass,
                "stiffness_Nm_per_rad": list(comp.stiffness),
            },
        },
        "designs": {
            "standard": {
                "q_deg": np.degrees(designs.standard_q).tolist(),
                "tool_poses": design_doc(forward_kinematics(nominal, designs.standard_q)),
                "stacked_o2": designs.standard_index,
            },
            "clustering": {
                **design_doc(designs.clustering.poses),
                "stacked_o2": finite(designs.info.get("clustering_stacked_o2", float("nan"))),
            },
            "arbitrary": {
                **design_doc(designs.arbitrary.poses),
                "stacked_o2": finite(designs.info.get("arbitrary_stacked_o2", float("nan"))),
            },
        },
        "scenarios": scen_docs,
        "verdict": verdict(result, summaries).to_json(),
        "montecarlo": _montecarlo_doc(result),
        "experiment": _experiment_doc(result),
        "compliance": _compliance_doc(result),
        "tolerance": _tolerance_doc(result),
        "settings": _settings(result),
        "config_si": plain(cfg.to_dict()),
        "figures": figures,
        "commands": {
            "study": study_command(cfg, nominal),
            "followup": [
                {"what": what, "command": cmd}
                for what, cmd in followup_commands(
                    robot_arg, dataset_file(main, "arbitrary"), validation_file(main, "region")
                )
            ],
        },
    }
    out: dict[str, Any] = plain(doc)
    return out


def json_text(doc: Mapping[str, Any]) -> str:
    """The JSON text of a document (one space indent, no NaN, final newline)."""
    return json.dumps(doc, indent=1, allow_nan=False) + "\n"


def study_json_text(result: StudyResult) -> str:
    """The text of ``study.json``: :func:`study_document` as JSON (no timing, no date)."""
    return json_text(study_document(result))
