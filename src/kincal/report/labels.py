"""Names shown in the study report, the paper's experimental result, and the file layout."""

from __future__ import annotations

from collections.abc import Mapping

__all__ = [
    "COLUMN_LABELS",
    "PAPER_EXPERIMENT",
    "ROW_LABELS",
    "SCENARIO_LABELS",
    "VALIDATION_LABELS",
    "dataset_file",
    "validation_file",
]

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


def dataset_file(scenario: str, acquisition: str) -> str:
    """The report-relative path of a calibration data set."""
    return f"datasets/{scenario}_{acquisition}.csv"


def validation_file(scenario: str, validation_set: str) -> str:
    """The report-relative path of a validation data set."""
    return f"datasets/{scenario}_validation_{validation_set}.csv"
