"""Figures and the HTML report of a :class:`~kincal.study.StudyResult`.

:func:`write_report` writes, into one directory, each file atomically:

* ``report.html``: self-contained (every figure embedded as a base64 PNG, shown at its
  natural size with no text below 9 pt), a table of contents, then top-down: what was
  simulated, the verdict against the requirement (every sentence computed from the largest
  errors, PASS or FAIL), figures, tables (methods that agree to 1e-5 shown once), settings
  and seed, files and the commands that use them, software version;
* ``figures/*.png``: the same figures as files;
* ``study.json``: every number of the report (:func:`study_document`), in mm and deg with
  the unit in every key; it holds no timing or date, so two runs with the same settings
  write identical files;
* ``datasets/*.csv``: every generated data set in the dataset CSV format
  (:func:`kincal.dataset.write_csv`), so ``kincal calibrate FILE --robot aria`` reproduces
  the study's identified parameters (:mod:`~kincal.report.commands` makes the commands the
  report prints; a test runs them);
* ``models/true.yaml``: the virtual robot's geometric truth; ``models/nominal.yaml``: the
  nominal model.

Figures are built on :class:`matplotlib.figure.Figure` (no pyplot state). The numbers behind
each figure are returned by the ``*_data`` functions and stored in ``study.json`` under
``figures``.

The package, by concern:

* :mod:`~kincal.report.labels`: names shown in the report, the paper's result, file names;
* :mod:`~kincal.report.numbers`: display units (mm, deg) and JSON-safe numbers;
* :mod:`~kincal.report.statistics`: typed error statistics and calibration summaries;
* :mod:`~kincal.report.agreement`: identification methods whose numbers agree, shown once;
* :mod:`~kincal.report.verdict`: the typed verdict against the requirement and its sentences;
* :mod:`~kincal.report.commands`: the command lines the report prints;
* :mod:`~kincal.report.markdown`: the generated results section of ``docs/study.md``;
* :mod:`~kincal.report.data`: the numbers behind each figure;
* :mod:`~kincal.report.document`: the document (``study.json``), JSON made at this edge;
* :mod:`~kincal.report.figures`: the figures (matplotlib, imported on use);
* :mod:`~kincal.report.html`: the HTML page;
* :mod:`~kincal.report.writer`: writing the report folder.
"""

from __future__ import annotations

from kincal.report.data import (
    comparison_data,
    experiment_data,
    fig7_data,
    montecarlo_data,
)
from kincal.report.document import study_document, study_json_text
from kincal.report.figures import (
    figure_comparison,
    figure_deflection,
    figure_experiment,
    figure_fig7,
    figure_montecarlo,
)
from kincal.report.html import render_html
from kincal.report.labels import COLUMN_LABELS, PAPER_EXPERIMENT, ROW_LABELS
from kincal.report.statistics import CalibrationSummary, PartStatistics, PoseStatistics
from kincal.report.verdict import Verdict
from kincal.report.writer import write_report

__all__ = [
    "COLUMN_LABELS",
    "PAPER_EXPERIMENT",
    "ROW_LABELS",
    "CalibrationSummary",
    "PartStatistics",
    "PoseStatistics",
    "Verdict",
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
