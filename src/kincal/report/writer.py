"""Writing the study report folder: data sets, the true model, figures, ``study.json``, HTML.

The folder is written as a unit (:func:`kincal._files.staged_folder`): into a temporary
sibling, which replaces the previous report only when every file is written, with the
completion marker (:data:`kincal._files.MARKER`, ``command: study``) last. An interrupted or
failed run leaves the previous report whole. Figures are rendered in ``jobs`` processes (this
one and ``jobs - 1`` workers) through :func:`kincal._parallel.parallel_map`.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from kincal._files import staged_folder, write_bytes, write_text
from kincal._parallel import parallel_map, start_workers
from kincal.dataset import Dataset, write_csv
from kincal.io.model_file import dumps_robot
from kincal.report.data import figure_names
from kincal.report.document import NOMINAL_MODEL_FILE, json_text, study_document
from kincal.report.figures import DISPLAY_DPI, load_plotting, render_figures
from kincal.report.html import render_html
from kincal.report.labels import dataset_file, validation_file
from kincal.study import ACQUISITIONS, VALIDATION_SETS, StudyResult

__all__ = ["REPORT_COMMAND", "write_report"]

REPORT_COMMAND = "study"
"""The command named in the report folder's completion marker."""

Array = NDArray[np.float64]


def _validation_dataset(q: Array, T: Array, prefix: str) -> Dataset:
    ids = tuple(f"{prefix}{k + 1}" for k in range(q.shape[0]))
    return Dataset(q=q, T=T, ids=ids)


def write_report(
    result: StudyResult,
    out_dir: str | os.PathLike[str],
    *,
    progress: Callable[[str, int, int], None] | None = None,
    dpi: int = DISPLAY_DPI,
    jobs: int = 1,
) -> dict[str, Path]:
    """Write the report directory (see :mod:`kincal.report`); returns the main paths.

    Parameters
    ----------
    result : StudyResult
    out_dir : path
        A new folder (its missing parents are created), an empty folder, or the folder of a
        previous complete study report, which is replaced as a whole. Anything else (a file,
        a folder without the completion marker) is refused before any work.
    progress : callable, optional
        ``progress(stage, done, total)`` per file group.
    dpi : int
        Resolution of the PNG figures. The page shows every figure at its size in inches
        (:data:`kincal.report.figures.DISPLAY_DPI` CSS pixels per inch) whatever ``dpi``: a
        higher ``dpi`` is sharper, a lower one blurred, the text the same size.
    jobs : int
        Processes rendering the figures: this one and ``jobs - 1`` workers (1: this one).

    Returns
    -------
    dict
        ``report``, ``json``, ``figures``, ``datasets`` and ``models`` paths.

    Raises
    ------
    OutputError
        ``out_dir`` may not be replaced (:func:`kincal._files.check_output_folder`), or a file
        could not be written (full disk, permission, read-only): the previous report is whole.
    """
    final = Path(out_dir)
    # the workers import matplotlib (about 0.4 s) while this process writes the data files
    start_workers(jobs, load_plotting)
    with staged_folder(final, REPORT_COMMAND) as out:
        _write_files(result, out, progress, dpi, jobs)
    return {
        "report": final / "report.html",
        "json": final / "study.json",
        "figures": final / "figures",
        "datasets": final / "datasets",
        "models": final / "models",
    }


def _write_files(
    result: StudyResult,
    out: Path,
    progress: Callable[[str, int, int], None] | None,
    dpi: int,
    jobs: int,
) -> None:
    """Every file of the report into the (temporary) folder ``out``."""
    (out / "figures").mkdir(parents=True, exist_ok=True)
    (out / "datasets").mkdir(exist_ok=True)
    (out / "models").mkdir(exist_ok=True)
    names = figure_names(result)
    n_chunks = max(1, min(int(jobs), len(names)))
    total = n_chunks + 3
    done = 0

    def tick(stage: str) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(stage, done, total)

    nominal = result.nominal
    for scen, so in result.scenarios.items():
        for acq in ACQUISITIONS:
            write_csv(out / dataset_file(scen, acq), so.acquisitions[acq].dataset, nominal)
        for vs in VALIDATION_SETS:
            q = so.q_validation[vs]
            ds = _validation_dataset(q, so.robot.true_pose(q), f"{vs}")
            write_csv(out / validation_file(scen, vs), ds, nominal)
    if result.experiment is not None:
        write_csv(out / "datasets/experiment_calibration.csv", result.experiment.dataset, nominal)
        write_csv(out / "datasets/experiment_validation.csv", result.experiment.validation, nominal)
    write_text(out / "models" / "true.yaml", dumps_robot(result.true))
    write_text(out / NOMINAL_MODEL_FILE, dumps_robot(result.nominal))
    tick("datasets written")
    doc = study_document(result)
    tick("study.json assembled")
    # the first batch goes to this process, which has written the data files and the document
    # meanwhile the workers imported matplotlib: it gets the last, lightest one (of 2 batches
    # at the defaults: 8 figures, about 0.7 s against 1.05 s for the other 9)
    chunks = [names[k::n_chunks] for k in range(n_chunks)][::-1]
    rendered = parallel_map(
        render_figures,
        [(result, chunk, dpi) for chunk in chunks],
        jobs=n_chunks,
        chunk=1,
        on_done=lambda k: tick(f"figures: {k}/{n_chunks} batches rendered"),
    )
    images: dict[str, bytes] = {}
    for chunk, pngs in zip(chunks, rendered, strict=True):
        images.update(zip(chunk, pngs, strict=True))
    images = {name: images[name] for name in names}
    for name, png in images.items():
        write_bytes(out / "figures" / f"{name}.png", png)
    write_text(out / "study.json", json_text(doc))
    write_text(out / "report.html", render_html(doc, images, dpi=dpi))
    tick("report.html written")
