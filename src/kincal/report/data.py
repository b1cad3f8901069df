"""The numbers behind each figure of the study report (also stored in ``study.json``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from kincal.report.agreement import Groups, method_groups
from kincal.report.numbers import PER_METRE_MM, finite_list, to_display
from kincal.study import ACQUISITIONS, VALIDATION_SETS, StudyResult

__all__ = [
    "comparison_data",
    "comparison_groups",
    "deflection_data",
    "experiment_data",
    "experiment_groups",
    "fig7_data",
    "fig7_groups",
    "figure_names",
    "montecarlo_data",
    "montecarlo_groups",
]

Array = NDArray[np.float64]


def fig7_data(result: StudyResult, scenario: str, acquisition: str, kind: str) -> Array:
    """The numbers of one Fig. 7 array: (4, C, N) errors at the region validation poses.

    Rows X, Y, Z and the norm of the position [mm] (``kind="position"``) or orientation
    [deg] (``kind="orientation"``) error ``true - model``; columns NOM, OLS, OPT1, OPT2.
    """
    if kind not in ("position", "orientation"):
        raise ValueError(f"kind: expected 'position' or 'orientation', got {kind!r}")
    acq = result.scenarios[scenario].acquisitions[acquisition]
    cols = result.config.columns
    sl = slice(0, 3) if kind == "position" else slice(3, 6)
    N = result.scenarios[scenario].q_validation["region"].shape[0]
    out = np.empty((4, len(cols), N))
    for c, col in enumerate(cols):
        e = to_display(acq.calibrations[col].errors["region"][:, sl], kind)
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
                    col: float(np.max(np.linalg.norm(cals[col].errors[vs][:, :3], axis=1)))
                    * PER_METRE_MM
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
                    "position_max_mm": (mc.position_max[vs][:, a, c] * PER_METRE_MM).tolist(),
                    "orientation_max_deg": np.degrees(mc.orientation_max[vs][:, a, c]).tolist(),
                    "position_rms_mm": (mc.position_rms[vs][:, a, c] * PER_METRE_MM).tolist(),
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
            out[col][f"{k}_position_mm"] = finite_list(
                np.linalg.norm(e[:, :3], axis=1) * PER_METRE_MM
            )
            out[col][f"{k}_orientation_deg"] = finite_list(
                np.degrees(np.linalg.norm(e[:, 3:], axis=1))
            )
    return out


def deflection_data(result: StudyResult) -> dict[str, Any]:
    """Tool displacement norms [mm, deg] caused by joint compliance, per validation set."""
    so = result.scenarios.get("nongeometric")
    if so is None or so.robot.compliance is None:
        return {}
    return {
        vs: {
            "position_mm": (
                np.linalg.norm(so.deflection[vs][:, :3], axis=1) * PER_METRE_MM
            ).tolist(),
            "orientation_deg": np.degrees(
                np.linalg.norm(so.deflection[vs][:, 3:], axis=1)
            ).tolist(),
        }
        for vs in VALIDATION_SETS
    }


def figure_names(result: StudyResult) -> list[str]:
    """The report's figures, in order (``figures/<name>.png``)."""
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
    if deflection_data(result):
        names.append("deflection")
    if result.tolerance is not None:
        names.append("tolerance")
    return names


# -- methods shown as one (kincal.report.agreement) -----------------------------------------------
def fig7_groups(result: StudyResult, scenario: str, acquisition: str, kind: str) -> Groups:
    """The method columns of one Fig. 7 array, grouped where every number agrees to
    :data:`kincal.report.agreement.AGREE_TOL`."""
    data = fig7_data(result, scenario, acquisition, kind)
    cols = result.config.columns
    return method_groups({col: data[:, c] for c, col in enumerate(cols) if col != "nom"})


def comparison_groups(result: StudyResult, scenario: str) -> Groups:
    """The methods of one panel of the comparison figure, grouped where their bars agree."""
    data = comparison_data(result)[scenario]
    return method_groups(
        {
            m: [data[vs][a][m] for vs in VALIDATION_SETS for a in ACQUISITIONS]
            for m in result.config.methods
        }
    )


def montecarlo_groups(result: StudyResult) -> Groups:
    """The methods of the Monte Carlo figure, grouped where every robot's maxima agree."""
    data = montecarlo_data(result)
    if not data:
        return ()
    return method_groups(
        {
            m: [
                x
                for a in ACQUISITIONS
                for key in ("position_max_mm", "orientation_max_deg")
                for x in data["region"][a][m][key]
            ]
            for m in result.config.methods
        }
    )


def experiment_groups(result: StudyResult) -> Groups:
    """The methods of the experiment figure, grouped where every per-pose norm agrees."""
    data = experiment_data(result)
    return method_groups(
        {
            m: [x for key in sorted(data[m]) for x in data[m][key]]
            for m in result.config.methods
            if m in data
        }
    )
