"""Figures and the HTML report of a :class:`~kincal.study.StudyResult`.

:func:`write_report` writes, into one directory, each file atomically:

* ``report.html``: self-contained (every figure embedded as a base64 PNG), reading top-down:
  what was simulated, the verdict against the requirement, figures, tables, settings and
  seed, software version;
* ``figures/*.png``: the same figures as files;
* ``study.json``: every number of the report (:func:`study_document`), in mm and deg with
  the unit in every key; it holds no timing or date, so two runs with the same settings
  write identical files;
* ``datasets/*.csv``: every generated data set in the dataset CSV format
  (:func:`kincal.dataset.write_csv`), so ``kincal calibrate --robot aria --data FILE``
  reproduces the study's identified parameters;
* ``models/true.yaml``: the virtual robot's geometric truth.

Figures are built on :class:`matplotlib.figure.Figure` (no pyplot state). The numbers behind
each figure are returned by the ``*_data`` functions and stored in ``study.json`` under
``figures``.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, SupportsFloat

import numpy as np
from numpy.typing import NDArray

from kincal import __version__
from kincal.dataset import Dataset, write_csv
from kincal.io.model_file import dumps_robot
from kincal.model import Robot
from kincal.study import (
    ACQUISITION_LABELS,
    ACQUISITIONS,
    VALIDATION_SETS,
    Calibration,
    StudyResult,
)

__all__ = [
    "COLUMN_LABELS",
    "PAPER_EXPERIMENT",
    "ROW_LABELS",
    "comparison_data",
    "experiment_data",
    "fig7_data",
    "figure_comparison",
    "figure_deflection",
    "figure_experiment",
    "figure_fig7",
    "figure_montecarlo",
    "montecarlo_data",
    "render_html",
    "study_document",
    "study_json_text",
    "write_report",
]

Array = NDArray[np.float64]
MM = 1e3
DEG = 180.0 / math.pi

#: Fig. 7 rows
ROW_LABELS: tuple[str, ...] = ("X", "Y", "Z", "norm")
#: Fig. 7 column titles
COLUMN_LABELS: Mapping[str, str] = {"nom": "NOM", "ols": "OLS", "opt1": "OPT1", "opt2": "OPT2"}
SCENARIO_LABELS: Mapping[str, str] = {
    "geometric": "pure geometric errors",
    "nongeometric": "geometric and non-geometric errors",
}
VALIDATION_LABELS: Mapping[str, str] = {
    "region": "working region around the fixture",
    "workspace": "whole workspace",
}
#: the paper's experimental result (sec. 5.3)
PAPER_EXPERIMENT: Mapping[str, float] = {
    "reduction_factor": 5.0,
    "position_after_mm": 0.5,
    "orientation_after_deg": 0.43,
}


# ----------------------------------------------------------------------------------------
# numbers


def _f(x: SupportsFloat) -> float | None:
    """A JSON-safe float (NaN and inf become None)."""
    v = float(x)
    return v if math.isfinite(v) else None


def _fl(a: Iterable[float]) -> list[float | None]:
    return [_f(v) for v in a]


def _stats_part(v: Array) -> dict[str, float | None]:
    """Per-axis and norm statistics of (N, 3) errors (already in display units)."""
    n = np.linalg.norm(v, axis=1)
    out: dict[str, float | None] = {}
    for k, ax in enumerate("xyz"):
        out[f"{ax}_max_abs"] = _f(np.max(np.abs(v[:, k])))
        out[f"{ax}_rms"] = _f(np.sqrt(np.mean(v[:, k] ** 2)))
    out["norm_mean"] = _f(np.mean(n))
    out["norm_rms"] = _f(np.sqrt(np.mean(n**2)))
    out["norm_p95"] = _f(np.percentile(n, 95.0))
    out["norm_max"] = _f(np.max(n))
    return out


def _stats(e: Array) -> dict[str, Any]:
    """Statistics of pose errors (N, 6) [m, rad] in mm and deg."""
    return {
        "n": int(e.shape[0]),
        "position_mm": _stats_part(e[:, :3] * MM),
        "orientation_deg": _stats_part(e[:, 3:] * DEG),
    }


def _unit(robot: Robot, name: str) -> str:
    return "mm" if robot.is_length[robot.index(name)] else "deg"


def _display(robot: Robot, name: str, value: float) -> float | None:
    return _f(value * (MM if robot.is_length[robot.index(name)] else DEG))


def _meets(result: StudyResult, stats: Mapping[str, Any]) -> bool:
    p, o = stats["position_mm"]["norm_max"], stats["orientation_deg"]["norm_max"]
    if p is None or o is None:
        return False
    return result.config.requirement.met(p / MM, o / DEG)


def fig7_data(result: StudyResult, scenario: str, acquisition: str, kind: str) -> Array:
    """The numbers of one Fig. 7 array: (4, C, N) errors at the region validation poses.

    Rows X, Y, Z and the norm of the position [mm] (``kind="position"``) or orientation
    [deg] (``kind="orientation"``) error ``true - model``; columns NOM, OLS, OPT1, OPT2.
    """
    if kind not in ("position", "orientation"):
        raise ValueError(f"kind: expected 'position' or 'orientation', got {kind!r}")
    acq = result.scenarios[scenario].acquisitions[acquisition]
    cols = result.config.columns
    sl, scale = (slice(0, 3), MM) if kind == "position" else (slice(3, 6), DEG)
    N = result.scenarios[scenario].q_validation["region"].shape[0]
    out = np.empty((4, len(cols), N))
    for c, col in enumerate(cols):
        e = acq.calibrations[col].errors["region"][:, sl] * scale
        out[:3, c] = e.T
        out[3, c] = np.linalg.norm(e, axis=1)
    return out


def comparison_data(result: StudyResult) -> dict[str, dict[str, dict[str, dict[str, float]]]]:
    """Max position error norm [mm] per scenario, validation set, acquisition and column."""
    out: dict[str, dict[str, dict[str, dict[str, float]]]] = {}
    for scen, so in result.scenarios.items():
        out[scen] = {}
        for vs in VALIDATION_SETS:
            out[scen][vs] = {}
            for acq in ACQUISITIONS:
                cals = so.acquisitions[acq].calibrations
                out[scen][vs][acq] = {
                    col: float(np.max(np.linalg.norm(cals[col].errors[vs][:, :3], axis=1)) * MM)
                    for col in result.config.columns
                }
    return out


def montecarlo_data(result: StudyResult) -> dict[str, Any]:
    """Per-robot maxima [mm, deg] per validation set, acquisition and column (K values each)."""
    mc = result.montecarlo
    if mc is None:
        return {}
    out: dict[str, Any] = {}
    for vs in VALIDATION_SETS:
        out[vs] = {}
        for a, acq in enumerate(ACQUISITIONS):
            out[vs][acq] = {
                col: {
                    "position_max_mm": (mc.position_max[vs][:, a, c] * MM).tolist(),
                    "orientation_max_deg": (mc.orientation_max[vs][:, a, c] * DEG).tolist(),
                    "position_rms_mm": (mc.position_rms[vs][:, a, c] * MM).tolist(),
                }
                for c, col in enumerate(mc.columns)
            }
    return out


def experiment_data(result: StudyResult) -> dict[str, Any]:
    """Per-pose error norms of the simulated experiment [mm, deg], as measured and true."""
    ex = result.experiment
    if ex is None:
        return {}
    out: dict[str, Any] = {}
    for col, cal in ex.calibrations.items():
        out[col] = {}
        for k in ("measured", "true"):
            e = cal.errors[k]
            out[col][f"{k}_position_mm"] = _fl(np.linalg.norm(e[:, :3], axis=1) * MM)
            out[col][f"{k}_orientation_deg"] = _fl(np.linalg.norm(e[:, 3:], axis=1) * DEG)
    return out


def _deflection_data(result: StudyResult) -> dict[str, Any]:
    so = result.scenarios.get("nongeometric")
    if so is None or so.robot.compliance is None:
        return {}
    return {
        vs: {
            "position_mm": (np.linalg.norm(so.deflection[vs][:, :3], axis=1) * MM).tolist(),
            "orientation_deg": (np.linalg.norm(so.deflection[vs][:, 3:], axis=1) * DEG).tolist(),
        }
        for vs in VALIDATION_SETS
    }


# ----------------------------------------------------------------------------------------
# the document (study.json)


def _calibration_doc(result: StudyResult, cal: Calibration, sets: Iterable[str]) -> dict[str, Any]:
    val = {vs: _stats(cal.errors[vs]) for vs in sets}
    return {
        "success": bool(cal.success),
        "message": cal.message,
        "fit": {
            "position_rms_mm": _f(
                np.sqrt(np.mean(np.sum(cal.fit_errors[:, :3] ** 2, axis=1))) * MM
            ),
            "orientation_rms_deg": _f(
                np.sqrt(np.mean(np.sum(cal.fit_errors[:, 3:] ** 2, axis=1))) * DEG
            ),
        },
        "validation": val,
        "meets_requirement": {vs: _meets(result, st) for vs, st in val.items()},
    }


def _table3(result: StudyResult, scenario: str, acquisition: str) -> list[dict[str, Any]]:
    """Identified parameters beside the true and nominal ones (paper Table 3), mm/deg."""
    nominal, true = result.nominal, result.true
    cals = result.scenarios[scenario].acquisitions[acquisition].calibrations
    rows = []
    for name in nominal.identified_names:
        row: dict[str, Any] = {
            "name": name,
            "unit": _unit(nominal, name),
            "nominal": _display(nominal, name, nominal.parameter(name)),
            "true": _display(nominal, name, true.parameter(name)),
        }
        for m in result.config.methods:
            cal = cals[m]
            k = cal.names.index(name) if name in cal.names else None
            row[m] = None if k is None else _display(nominal, name, cal.x[k])
            row[f"{m}_standard_error"] = (
                None if k is None else _display(nominal, name, cal.standard_errors[k])
            )
            row[f"{m}_minus_true"] = (
                None if k is None else _display(nominal, name, cal.x[k] - true.parameter(name))
            )
        rows.append(row)
    return rows


def _dataset_file(scenario: str, acquisition: str) -> str:
    return f"datasets/{scenario}_{acquisition}.csv"


def _figure_names(result: StudyResult) -> list[str]:
    names = [
        f"fig7_{scen}_{acq}_{kind}"
        for scen in result.scenarios
        for acq in ACQUISITIONS
        for kind in ("position", "orientation")
    ]
    names.append("comparison")
    if result.montecarlo is not None:
        names.append("montecarlo")
    if result.experiment is not None:
        names.append("experiment")
    if _deflection_data(result):
        names.append("deflection")
    return names


def _settings(result: StudyResult) -> list[dict[str, Any]]:
    """The settings as (name, value, unit) rows in display units."""
    cfg = result.config
    sim = cfg.simulation
    rows: list[tuple[str, Any, str]] = [
        ("seed", cfg.seed, ""),
        ("robot (nominal)", result.nominal.name, "paper Table 1"),
        ("manufacturing error, lengths (uniform +-)", sim.manufacturing.length * MM, "mm"),
        ("manufacturing error, angles (uniform +-)", sim.manufacturing.angle * DEG, "deg"),
        ("poses per data set m", cfg.m, ""),
        ("identification methods", ", ".join(m.upper() for m in cfg.methods), ""),
        ("validation poses, working region", cfg.n_region, ""),
        ("validation poses, whole workspace", cfg.n_workspace, ""),
        ("working region centre", ", ".join(f"{v * MM:.0f}" for v in cfg.region.center), "mm"),
        (
            "working region half-size",
            ", ".join(f"{v * MM:.0f}" for v in cfg.region.half_extent),
            "mm",
        ),
        (
            "working region RPY centre",
            ", ".join(f"{v * DEG:.0f}" for v in cfg.region.rpy_center),
            "deg",
        ),
        (
            "working region RPY half-range",
            ", ".join(f"{v * DEG:.0f}" for v in cfg.region.rpy_half_range),
            "deg",
        ),
        ("eq. 18 optimiser starts", cfg.pose_starts, ""),
        ("workspace-clustering cube side L", cfg.cluster_size * MM, "mm"),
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
            ("encoder noise (std)", sim.joint_noise_std * DEG, "deg"),
            ("acquisition measurement", ms.name, ""),
            ("acquisition position noise (std per axis)", ms.position_std * MM, "mm"),
            ("acquisition rotation noise (std per axis)", ms.rotation_std * DEG, "deg"),
        ]
    if cfg.experiment.enabled:
        em = cfg.experiment.measurement
        rows += [
            ("experiment measurement", em.name, ""),
            ("experiment position noise (std per axis)", em.position_std * MM, "mm"),
            ("experiment rotation noise (std per axis)", em.rotation_std * DEG, "deg"),
            (
                "experiment registration error, translation (std per axis)",
                em.registration_position_std * MM,
                "mm",
            ),
            (
                "experiment registration error, rotation (std per axis)",
                em.registration_rotation_std * DEG,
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
        ("Monte Carlo worker processes", cfg.jobs, ""),
    ]
    return [
        {"name": n, "value": (_f(v) if isinstance(v, float) else v), "unit": u} for n, v, u in rows
    ]


def _compare(acq_docs: Mapping[str, Any], method: str, vs: str) -> dict[str, Any]:
    """The standard calibration against each fixture on one validation set (max norms)."""

    def get(acq: str, part: str) -> float:
        v = acq_docs[acq]["methods"][method]["validation"][vs][part]["norm_max"]
        return float("nan") if v is None else float(v)

    out: dict[str, Any] = {
        "method": method,
        "standard_position_max_mm": _f(get("standard", "position_mm")),
        "standard_orientation_max_deg": _f(get("standard", "orientation_deg")),
    }
    s = get("standard", "position_mm")
    for acq in ("clustering", "arbitrary"):
        f = get(acq, "position_mm")
        tiny = max(abs(s), abs(f)) < 1e-6
        out[acq] = {
            "position_max_mm": _f(f),
            "orientation_max_deg": _f(get(acq, "orientation_deg")),
            "standard_over_fixture": _f(s / f) if f > 0 else None,
            "standard_is": "equal (both ~0)" if tiny else ("worse" if s > f else "better"),
        }
    return out


def _verdict(result: StudyResult, scen_docs: Mapping[str, Any]) -> dict[str, Any]:
    cfg = result.config
    main = result.main_scenario
    req = cfg.requirement
    lim_p, lim_o = req.position_limit * MM, req.orientation_limit * DEG
    acq_docs = scen_docs[main]["acquisitions"]
    table: dict[str, Any] = {}
    for acq in ACQUISITIONS:
        table[acq] = {}
        for col in cfg.columns:
            st = acq_docs[acq]["methods"][col]["validation"]["region"]
            table[acq][col] = {
                "position_max_mm": st["position_mm"]["norm_max"],
                "orientation_max_deg": st["orientation_deg"]["norm_max"],
                "meets": acq_docs[acq]["methods"][col]["meets_requirement"]["region"],
            }
    fixtures = ("clustering", "arbitrary")
    fixture_meet = all(table[a][m]["meets"] for a in fixtures for m in cfg.methods)
    standard_meet = all(table["standard"][m]["meets"] for m in cfg.methods)
    ref = cfg.methods[0]
    region, workspace = _compare(acq_docs, ref, "region"), _compare(acq_docs, ref, "workspace")
    geo = scen_docs["geometric"]["acquisitions"]
    geo_p = max(
        geo[a]["methods"][m]["validation"][vs]["position_mm"]["norm_max"] or float("inf")
        for a in ACQUISITIONS
        for m in cfg.methods
        for vs in VALIDATION_SETS
    )
    geo_o = max(
        geo[a]["methods"][m]["validation"][vs]["orientation_deg"]["norm_max"] or float("inf")
        for a in ACQUISITIONS
        for m in cfg.methods
        for vs in VALIDATION_SETS
    )
    text = [
        f"Pure geometric errors: every identification method recovers the model from every "
        f"data set; the largest calibrated error over all validation poses, in the working "
        f"region and over the whole workspace, is {geo_p:.3g} mm and {geo_o:.3g} deg."
    ]
    if main == "nongeometric":
        worst_p = max(
            table[a][m]["position_max_mm"] or float("inf") for a in fixtures for m in cfg.methods
        )
        worst_o = max(
            table[a][m]["orientation_max_deg"] or float("inf")
            for a in fixtures
            for m in cfg.methods
        )
        text.append(
            f"With non-geometric errors the fixture-based calibrations "
            f"{'meet' if fixture_meet else 'do not all meet'} the requirement ({lim_p:.3g} mm, "
            f"{lim_o:.3g} deg) in the working region: their largest errors there are "
            f"{worst_p:.3g} mm and {worst_o:.3g} deg. The whole-workspace (standard) "
            f"calibration {'meets' if standard_meet else 'does not meet'} it there "
            f"({region['standard_position_max_mm']:.3g} mm, "
            f"{region['standard_orientation_max_deg']:.3g} deg)."
        )
        for comp, where in (
            (region, "Inside the working region"),
            (workspace, "Over the whole workspace"),
        ):
            parts = [
                f"{comp[a]['position_max_mm']:.3g} mm with the {a} fixture "
                f"(the standard calibration is {comp[a]['standard_is']}, "
                f"{comp[a]['standard_over_fixture']:.3g} times the fixture's error)"
                for a in fixtures
            ]
            text.append(
                f"{where} ({ref.upper()}, largest position error): standard "
                f"{comp['standard_position_max_mm']:.3g} mm against " + "; ".join(parts) + "."
            )
        mc = result.montecarlo
        if mc is not None and mc.columns.count(ref):
            c = mc.columns.index(ref)
            s = ACQUISITIONS.index("standard")
            frac = {
                a: float(
                    np.mean(
                        mc.position_max["region"][:, ACQUISITIONS.index(a), c]
                        < mc.position_max["region"][:, s, c]
                    )
                )
                for a in fixtures
            }
            text.append(
                f"Over {mc.robots} virtual robots the fixture's largest error in the working "
                f"region is below the standard calibration's on {frac['arbitrary']:.0%} of the "
                f"robots (arbitrary choice) and {frac['clustering']:.0%} (clustering)."
            )
    return {
        "scenario": main,
        "requirement_position_mm": lim_p,
        "requirement_orientation_deg": lim_o,
        "region": table,
        "fixture_methods_meet_requirement": bool(fixture_meet),
        "standard_meets_requirement": bool(standard_meet),
        "standard_vs_fixture": {"region": region, "workspace": workspace},
        "geometric_max_position_error_mm": _f(geo_p),
        "geometric_max_orientation_error_deg": _f(geo_o),
        "text": text,
    }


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
                p = mc.position_max[vs][:, a, c] * MM
                o = mc.orientation_max[vs][:, a, c] * DEG
                meets = (p <= cfg.requirement.position_limit * MM) & (
                    o <= cfg.requirement.orientation_limit * DEG
                )
                summary[vs][acq][col] = {
                    "position_max_mm": {
                        "median": _f(np.median(p)),
                        "p90": _f(np.percentile(p, 90)),
                        "max": _f(np.max(p)),
                    },
                    "orientation_max_deg": {
                        "median": _f(np.median(o)),
                        "p90": _f(np.percentile(o, 90)),
                        "max": _f(np.max(o)),
                    },
                    "position_rms_mm_median": _f(np.median(mc.position_rms[vs][:, a, c] * MM)),
                    "meets_requirement_fraction": _f(np.mean(meets)),
                    "success_fraction": _f(np.mean(mc.success[:, a, c])),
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
                vs: _f(np.mean(mc.position_max[vs][:, a, c] < mc.position_max[vs][:, s, c]))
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
            "measured": _stats(cal.errors["measured"]),
            "true": _stats(cal.errors["true"]),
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
                        _f(b / a) if (a and b is not None) else None
                    )
        reduction[col] = red
    reg = ex.registration
    from kincal.spatial import log_so3

    return {
        "measurement": {
            "name": ms.name,
            "position_std_mm": ms.position_std * MM,
            "rotation_std_deg": ms.rotation_std * DEG,
            "registration_position_std_mm": ms.registration_position_std * MM,
            "registration_rotation_std_deg": ms.registration_rotation_std * DEG,
        },
        "registration_error": {
            "translation_mm": _fl(reg[:3, 3] * MM),
            "rotation_deg": _f(np.linalg.norm(log_so3(reg[:3, :3])) * DEG),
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


def study_document(result: StudyResult) -> dict[str, Any]:
    """Every number of the report, JSON-ready, in mm and deg (units in the keys).

    The document has no timing and no date: it is a function of the study settings.
    """
    cfg = result.config
    nominal = result.nominal
    scen_docs: dict[str, Any] = {}
    for scen, so in result.scenarios.items():
        acqs: dict[str, Any] = {}
        for acq in ACQUISITIONS:
            ao = so.acquisitions[acq]
            acqs[acq] = {
                "label": ACQUISITION_LABELS[acq],
                "dataset": {
                    "file": _dataset_file(scen, acq),
                    "rows": len(ao.dataset),
                    "requested": ao.requested,
                },
                "methods": {
                    col: _calibration_doc(result, ao.calibrations[col], VALIDATION_SETS)
                    for col in cfg.columns
                },
                "table3": _table3(result, scen, acq),
            }
        defl = {
            vs: {
                "position_max_mm": _f(
                    np.max(np.linalg.norm(so.deflection[vs][:, :3], axis=1)) * MM
                ),
                "position_rms_mm": _f(
                    np.sqrt(np.mean(np.sum(so.deflection[vs][:, :3] ** 2, axis=1))) * MM
                ),
                "orientation_max_deg": _f(
                    np.max(np.linalg.norm(so.deflection[vs][:, 3:], axis=1)) * DEG
                ),
            }
            for vs in VALIDATION_SETS
        }
        scen_docs[scen] = {
            "label": SCENARIO_LABELS[scen],
            "compliance_deflection": defl,
            "validation_files": {
                vs: f"datasets/{scen}_validation_{vs}.csv" for vs in VALIDATION_SETS
            },
            "acquisitions": acqs,
        }
    designs = result.designs
    from kincal.spatial import rpy_zyx_from_matrix

    def design_doc(poses: Array) -> dict[str, Any]:
        return {
            "xyz_mm": (poses[:, :3, 3] * MM).tolist(),
            "rpy_zyx_deg": (rpy_zyx_from_matrix(poses[:, :3, :3]) * DEG).tolist(),
        }

    from kincal.kinematics import forward_kinematics

    figures: dict[str, Any] = {}
    for name in _figure_names(result):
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
                        cfg.requirement.position_limit * MM
                        if kind == "position"
                        else cfg.requirement.orientation_limit * DEG
                    ),
                    "data": fig7_data(result, scen, acq, kind).tolist(),
                }
            )
        elif name == "comparison":
            figures[name].update(
                {
                    "unit": "mm",
                    "quantity": "max position error norm",
                    "data": comparison_data(result),
                }
            )
        elif name == "montecarlo":
            figures[name].update({"data": montecarlo_data(result)})
        elif name == "experiment":
            figures[name].update({"data": experiment_data(result)})
        elif name == "deflection":
            figures[name].update({"data": _deflection_data(result)})
    comp = cfg.simulation.compliance
    doc: dict[str, Any] = {
        "title": "kincal study: kinematic calibration of a virtual ARIA (paper sec. 4-5)",
        "kincal_version": __version__,
        "seed": cfg.seed,
        "units": {"position": "mm", "orientation": "deg", "lengths": "mm", "angles": "deg"},
        "requirement": {
            "tumor_radius_mm": cfg.requirement.tumor_radius * MM,
            "needle_length_mm": cfg.requirement.needle_length * MM,
            "position_error_xyz_mm": [v * MM for v in cfg.requirement.position_error_xyz],
            "position_limit_mm": cfg.requirement.position_limit * MM,
            "orientation_limit_deg": cfg.requirement.orientation_limit * DEG,
            "checked_on": "the largest error norm over the validation poses",
        },
        "robot": {
            "name": nominal.name,
            "parameters": [
                {
                    "name": n,
                    "unit": _unit(nominal, n),
                    "nominal": _display(nominal, n, nominal.parameter(n)),
                    "true": _display(nominal, n, result.true.parameter(n)),
                }
                for n in nominal.identified_names
            ],
            "true_model_file": "models/true.yaml",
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
                "q_deg": (designs.standard_q * DEG).tolist(),
                "tool_poses": design_doc(forward_kinematics(nominal, designs.standard_q)),
                "stacked_o2": designs.standard_index,
            },
            "clustering": {
                **design_doc(designs.clustering.poses),
                "stacked_o2": _f(designs.info.get("clustering_stacked_o2", float("nan"))),
            },
            "arbitrary": {
                **design_doc(designs.arbitrary.poses),
                "stacked_o2": _f(designs.info.get("arbitrary_stacked_o2", float("nan"))),
            },
        },
        "scenarios": scen_docs,
        "verdict": _verdict(result, scen_docs),
        "montecarlo": _montecarlo_doc(result),
        "experiment": _experiment_doc(result),
        "settings": _settings(result),
        "config_si": _plain(cfg.to_dict()),
        "figures": figures,
    }
    return _plain(doc)  # type: ignore[no-any-return]


def _json_text(doc: Mapping[str, Any]) -> str:
    return json.dumps(doc, indent=1, allow_nan=False) + "\n"


def study_json_text(result: StudyResult) -> str:
    """The text of ``study.json``: :func:`study_document` as JSON (no timing, no date)."""
    return _json_text(study_document(result))


def _plain(obj: Any) -> Any:
    """JSON-ready copy: tuples to lists, numpy scalars to Python, NaN/inf to None."""
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return _plain(obj.item())
    if isinstance(obj, float):
        return _f(obj)
    return obj


# ----------------------------------------------------------------------------------------
# figures


def _new_figure(w: float, h: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


def figure_fig7(result: StudyResult, scenario: str, acquisition: str, kind: str) -> Any:
    """One 4 x 4 array of Fig. 7: rows X, Y, Z, norm; columns NOM, OLS, OPT1, OPT2."""
    data = fig7_data(result, scenario, acquisition, kind)
    cfg = result.config
    unit = "mm" if kind == "position" else "deg"
    lim = (
        cfg.requirement.position_limit * MM
        if kind == "position"
        else (cfg.requirement.orientation_limit * DEG)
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
            cfg.requirement.position_limit * MM, color="C3", ls="--", lw=0.8, label="requirement"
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
            ("position_max_mm", "mm", cfg.requirement.position_limit * MM),
            ("orientation_max_deg", "deg", cfg.requirement.orientation_limit * DEG),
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
            ("position", "mm", cfg.requirement.position_limit * MM),
            ("orientation", "deg", cfg.requirement.orientation_limit * DEG),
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
    data = _deflection_data(result)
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


def _figure(result: StudyResult, name: str) -> Any:
    if name.startswith("fig7_"):
        _, scen, acq, kind = name.split("_")
        return figure_fig7(result, scen, acq, kind)
    return {
        "comparison": figure_comparison,
        "montecarlo": figure_montecarlo,
        "experiment": figure_experiment,
        "deflection": figure_deflection,
    }[name](result)


def _render_figures(result: StudyResult, names: list[str], dpi: int) -> list[bytes]:
    """PNG bytes of the named figures (run in a worker process when ``jobs > 1``)."""
    return [_png(_figure(result, name), dpi) for name in names]


def _png(fig: Any, dpi: int = 80) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    return buf.getvalue()


# ----------------------------------------------------------------------------------------
# HTML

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
        f"within &plusmn;{man['length'] * MM:.3g} mm and &plusmn;{man['angle'] * DEG:.3g} deg, "
        "the manufacturing tolerances of sec. 2.4, is calibrated from three data sets of "
        f"m = {cfg['m']} poses each (sec. 4.1.2):</p><ul>"
        f"<li><b>standard</b>: configurations over the whole workspace maximising the "
        f"inverse condition number of the stacked identification Jacobian (eq. 17-18), "
        f"O2 = {doc['designs']['standard']['stacked_o2']:.3g};</li>"
        f"<li><b>clustering</b>: a workspace-clustering fixture (sec. 4.2), one pose per cube "
        f"of side {cfg['cluster_size'] * MM:.0f} mm of the working region, O2 = "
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
            f"{comp_txt}; encoder noise {sim['joint_noise_std'] * DEG:.2g} deg; pose "
            f"measurement noise {sim['measurement']['position_std'] * MM:.2g} mm and "
            f"{sim['measurement']['rotation_std'] * DEG:.2g} deg per axis, the same for all "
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


# ----------------------------------------------------------------------------------------
# writing


def _write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write through a temporary file in the same directory, then ``os.replace``.

    The file is made readable by all (0644), not mkstemp's 0600: a report is meant to be shared.
    """
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _validation_dataset(q: Array, T: Array, prefix: str) -> Dataset:
    ids = tuple(f"{prefix}{k + 1}" for k in range(q.shape[0]))
    return Dataset(q=q, T=T, ids=ids)


def write_report(
    result: StudyResult,
    out_dir: str | os.PathLike[str],
    *,
    progress: Callable[[str, int, int], None] | None = None,
    dpi: int = 80,
    jobs: int = 1,
) -> dict[str, Path]:
    """Write the report directory (see the module docstring); returns the main paths.

    Parameters
    ----------
    result : StudyResult
    out_dir : path
        Created if missing; existing files of the same names are replaced atomically.
    progress : callable, optional
        ``progress(stage, done, total)`` per file group.
    dpi : int
        Resolution of the PNG figures.
    jobs : int
        Worker processes rendering the figures (1: in this process).

    Returns
    -------
    dict
        ``report``, ``json``, ``figures``, ``datasets`` and ``models`` paths.
    """
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    (out / "datasets").mkdir(exist_ok=True)
    (out / "models").mkdir(exist_ok=True)
    names = _figure_names(result)
    total = max(1, min(int(jobs), len(names))) + 3
    done = 0

    def tick(stage: str) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(stage, done, total)

    nominal = result.nominal
    for scen, so in result.scenarios.items():
        for acq in ACQUISITIONS:
            write_csv(out / _dataset_file(scen, acq), so.acquisitions[acq].dataset, nominal)
        for vs in VALIDATION_SETS:
            q = so.q_validation[vs]
            ds = _validation_dataset(q, so.robot.true_pose(q), f"{vs}")
            write_csv(out / f"datasets/{scen}_validation_{vs}.csv", ds, nominal)
    if result.experiment is not None:
        write_csv(out / "datasets/experiment_calibration.csv", result.experiment.dataset, nominal)
        write_csv(out / "datasets/experiment_validation.csv", result.experiment.validation, nominal)
    _write_bytes_atomic(out / "models" / "true.yaml", dumps_robot(result.true).encode("utf-8"))
    tick("datasets written")
    doc = study_document(result)
    tick("study.json assembled")
    from kincal.study import _run_tasks

    n_chunks = max(1, min(int(jobs), len(names)))
    chunks = [names[k::n_chunks] for k in range(n_chunks)]
    rendered = _run_tasks(
        [(_render_figures, (result, chunk, dpi)) for chunk in chunks],
        n_chunks,
        lambda k: tick(f"figures: {k}/{n_chunks} batches rendered"),
    )
    images: dict[str, bytes] = {}
    for chunk, pngs in zip(chunks, rendered, strict=True):
        images.update(zip(chunk, pngs, strict=True))
    images = {name: images[name] for name in names}
    for name, png in images.items():
        _write_bytes_atomic(out / "figures" / f"{name}.png", png)
    _write_bytes_atomic(out / "study.json", _json_text(doc).encode("utf-8"))
    _write_bytes_atomic(out / "report.html", render_html(doc, images).encode("utf-8"))
    tick("report.html written")
    return {
        "report": out / "report.html",
        "json": out / "study.json",
        "figures": out / "figures",
        "datasets": out / "datasets",
        "models": out / "models",
    }
