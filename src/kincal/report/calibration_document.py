"""The calibration report's typed document: what ``kincal report CAL_DIR`` shows, as records.

:func:`calibration_report` reads a folder written by ``kincal calibrate`` (``calibration.json``
and ``model.yaml``), finds the nominal model and the calibration data the record names, checks
that they are the ones the calibration used (sha256) and that the written model reproduces the
recorded fit, and computes the per-pose errors before (nominal model) and after (``model.yaml``)
on the calibration data and on held-out data. Every check that fails is an
:class:`~kincal.errors.InputError` naming the file: a report about other data than the
calibration's would be silently wrong.

A calibration on marker data (``m1_x_m ..``, :mod:`kincal.markers`) is reported per
observation (one entry per visible marker cell: its point error under the recorded marker
offsets, position only), with the offsets of :class:`MarkerSummary` (markers 2..K are
measurement fixtures, not part of the controller model); rotation errors do not apply (only
points were measured) and are left out, also for held-out pose data.

Numbers are SI inside the records (metres, radians) except where a name says its unit; the
requirement verdict (:class:`RequirementVerdict`) is computed here, and its sentence is built
from its numbers (:meth:`RequirementVerdict.sentence`).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kincal._version import __version__
from kincal.dataset import Dataset, read_csv, shared_rows
from kincal.errors import InputError
from kincal.io.model_file import dumps_robot, load_robot
from kincal.kinematics import forward_kinematics
from kincal.model import Robot, identify_mask_from_spec
from kincal.report.numbers import display, parameter_unit
from kincal.report.statistics import PartStatistics, part_statistics
from kincal.robots import BUILTIN, resolve_robot
from kincal.spatial import pose_error
from kincal.validation import Requirement

__all__ = [
    "DEFAULT_REQUIREMENT_DEG",
    "DEFAULT_REQUIREMENT_MM",
    "CalibrationReport",
    "FileRecord",
    "GateCheck",
    "MarkerRow",
    "MarkerSummary",
    "MethodRow",
    "ParameterRow",
    "PoseSet",
    "RequirementCheck",
    "RequirementVerdict",
    "calibration_report",
]

Array = NDArray[np.float64]

#: the position requirement of paper sec. 2.4 [mm]
DEFAULT_REQUIREMENT_MM = Requirement().position_limit * 1e3
#: the orientation requirement of paper eq. 3 at that position error [deg]
DEFAULT_REQUIREMENT_DEG = math.degrees(Requirement().orientation_limit)

#: relative agreement demanded between the recomputed and the recorded fit statistics
_REPRODUCE_RTOL = 1e-6


@dataclass(frozen=True)
class FileRecord:
    """One file the report rests on.

    Attributes
    ----------
    role : str
        What it is ("calibration data", "held-out data", "nominal model", ...).
    path : str
    sha256 : str or None
        Of the file as read now (None: not a file, e.g. a built-in model).
    checked : str
        How it was checked against the calibration record ("sha256 matches the record", ...).
    """

    role: str
    path: str
    sha256: str | None
    checked: str


@dataclass(frozen=True)
class PoseSet:
    """Per-pose errors of the nominal and the calibrated model on one data set.

    Attributes
    ----------
    name : str
        "calibration data" or the held-out file's name.
    file : str
    labels : tuple of str
        Each row as the CSV names it (line and id).
    q : ndarray, shape (N, n)
        Joint values [rad, m].
    positions : ndarray, shape (N, 3)
        Measured tool positions [m].
    before, after : ndarray, shape (N, 6)
        Pose errors ``(dp [m], dphi [rad])`` of the nominal and the calibrated model.
    has_orientation : bool
    outliers : tuple of int
        Entries (0-based) of the rows the calibration named as outliers (calibration data only).
    row, marker : ndarray of int, optional
        Marker data only: each entry is one visible marker cell; its dataset row and marker
        (0-based). ``labels``, ``q``, ``positions`` (the measured marker point), ``before`` and
        ``after`` are then per entry.
    """

    name: str
    file: str
    labels: tuple[str, ...]
    q: Array
    positions: Array
    before: Array
    after: Array
    has_orientation: bool
    outliers: tuple[int, ...] = ()
    row: NDArray[np.intp] | None = None
    marker: NDArray[np.intp] | None = None

    def __len__(self) -> int:
        return int(self.q.shape[0])

    @property
    def n_rows(self) -> int:
        """Dataset rows (poses): ``len(self)`` unless the entries are marker observations."""
        return len(self) if self.row is None else int(np.unique(self.row).size)

    @property
    def entries(self) -> str:
        """What one entry is, plural: ``"poses"`` or ``"marker observations"``."""
        return "poses" if self.row is None else "marker observations"

    def statistics(self, part: str, which: str) -> PartStatistics:
        """Statistics in mm (``part="position"``) or deg (``"orientation"``), ``which`` before/after."""
        e = self.before if which == "before" else self.after
        v = e[:, :3] * 1e3 if part == "position" else np.degrees(e[:, 3:])
        return part_statistics(v)


@dataclass(frozen=True)
class ParameterRow:
    """An identified parameter in display units (``unit``: mm or deg)."""

    name: str
    unit: str
    nominal: float | None
    identified: float | None
    standard_error: float | None
    standard_error_formal: float | None
    standard_error_bootstrap: float | None

    @property
    def change(self) -> float | None:
        """Identified minus nominal."""
        if self.nominal is None or self.identified is None:
            return None
        return self.identified - self.nominal


@dataclass(frozen=True)
class MethodRow:
    """One identification method of the calibration: how it ended and how it fits."""

    method: str
    status: str
    quality: str | None
    fit_rms_mm: float | None
    fit_max_mm: float | None
    variance_factor: float | None
    chosen: bool
    #: largest |difference| from the chosen method's parameters: lengths [mm], angles [deg]
    max_difference_mm: float | None
    max_difference_deg: float | None


@dataclass(frozen=True)
class GateCheck:
    """One check of the fit-quality gate (:mod:`kincal.quality`) of the chosen method."""

    name: str
    passed: bool
    value: float | None
    limit: float | None
    message: str


@dataclass(frozen=True)
class RequirementCheck:
    """One statistic of the held-out errors against its limit (display units)."""

    part: str  # "position" or "orientation"
    metric: str  # "maximum" or "95th percentile"
    value: float
    limit: float
    unit: str

    @property
    def passed(self) -> bool:
        """``value <= limit``."""
        return self.value <= self.limit


@dataclass(frozen=True)
class RequirementVerdict:
    """The requirement verdict on the pooled held-out poses, on the maximum and on the P95."""

    n_poses: int
    checks: tuple[RequirementCheck, ...]

    def passed(self, metric: str) -> bool:
        """Every check of ``metric`` passes."""
        return all(c.passed for c in self.checks if c.metric == metric)

    def sentence(self, metric: str) -> str:
        """The verdict on ``metric`` in one sentence made from the numbers."""
        checks = [c for c in self.checks if c.metric == metric]
        word = "PASS" if self.passed(metric) else "FAIL"
        parts = [
            f"{c.part} {c.value:.3g} {c.unit} {'<=' if c.passed else '>'} {c.limit:.3g} {c.unit}"
            f" ({'within' if c.passed else 'over'} the limit)"
            for c in checks
        ]
        which = "largest" if metric == "maximum" else "95th-percentile"
        return (
            f"{word} on the {metric}: over the {self.n_poses} held-out poses the calibrated "
            f"model's {which} errors are " + " and ".join(parts) + "."
        )


@dataclass(frozen=True)
class MarkerRow:
    """One marker of a marker calibration (display units: mm)."""

    marker: int  # 1-based, as the CSV's m<k>
    offset_mm: tuple[float, float, float]
    standard_error_mm: tuple[float, float, float]
    observations: int
    rms_before_mm: float | None
    rms_after_mm: float | None
    role: str


@dataclass(frozen=True)
class MarkerSummary:
    """The markers of a marker calibration: offsets in the tool frame and residuals per marker."""

    n_markers: int
    n_rows: int
    n_observations: int
    markers: tuple[MarkerRow, ...]
    note: str


@dataclass(frozen=True)
class CalibrationReport:
    """Everything the calibration report shows (see the module doc)."""

    title: str
    robot_name: str
    method: str
    quality_status: str
    accepted_reason: str | None
    joint_names: tuple[str, ...]
    joint_limits: Array  # (n, 2) [rad, m]
    joint_is_revolute: tuple[bool, ...]
    calibration: PoseSet
    heldout: tuple[PoseSet, ...]
    parameters: tuple[ParameterRow, ...]
    correlation: Array | None  # (P, P), rows in the order of ``parameters``
    methods: tuple[MethodRow, ...]
    gate: tuple[GateCheck, ...]
    dropped: tuple[str, ...]
    unidentifiable_start: tuple[str, ...]
    combinations: tuple[str, ...]
    condition_number: float | None
    weakest_direction: str | None
    high_correlations: tuple[tuple[str, str, float], ...]
    notes: tuple[str, ...]  # warnings of the fit, hints of the gate
    outlier_labels: tuple[str, ...]
    requirement_mm: float
    requirement_deg: float
    verdict: RequirementVerdict | None
    files: tuple[FileRecord, ...]
    calibration_command: str | None
    report_command: str | None
    calibration_version: str | None
    report_version: str
    bootstrap_resamples: int | None
    markers: MarkerSummary | None = None


# -- reading ------------------------------------------------------------------------------------
def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _read_record(cal_dir: Path) -> dict[str, Any]:
    path = cal_dir / "calibration.json"
    if not cal_dir.is_dir():
        raise InputError("not a folder (expected the --out folder of kincal calibrate)",
                         file=str(cal_dir))  # fmt: skip
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("no calibration.json: not a folder written by kincal calibrate",
                         file=str(cal_dir)) from None  # fmt: skip
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read: {exc}", file=str(path)) from exc
    if not isinstance(record, dict) or not isinstance(record.get("results"), dict):
        raise InputError("not a kincal calibrate record (no 'results')", file=str(path))
    best = record.get("best_method")
    if best not in record["results"]:
        raise InputError(f"best_method {best!r} has no result in the record", file=str(path))
    return record


def _nominal(
    record: Mapping[str, Any], robot: str | None, cal_json: str
) -> tuple[Robot, FileRecord]:
    """The nominal model the calibration started from, checked against the record's sha256."""
    nom = record.get("nominal_model")
    if nom is None and robot is None:
        raise InputError(
            "the record does not say which nominal model was used (written by an older "
            "kincal calibrate); pass --robot with the model given to kincal calibrate",
            file=cal_json,
        )
    nom = nom or {}
    if robot is not None:
        spec = robot
    elif nom.get("builtin"):
        spec = str(nom["spec"])
    else:
        spec = str(nom.get("file") or nom.get("spec"))
    try:
        model = resolve_robot(spec)
    except (InputError, ValueError, OSError) as exc:
        raise InputError(f"nominal model {spec!r}: {exc}; pass --robot with the model given to "
                         "kincal calibrate", file=cal_json) from exc  # fmt: skip
    if nom.get("identify"):
        model = model.with_identify(identify_mask_from_spec(str(nom["identify"]), model))
    sha = hashlib.sha256(dumps_robot(model).encode("utf-8")).hexdigest()
    if nom.get("sha256") is not None and sha != nom["sha256"]:
        raise InputError(
            f"the nominal model {spec!r} is not the one the calibration used (model sha256 "
            f"{sha[:12]}..., recorded {str(nom['sha256'])[:12]}...)",
            file=cal_json,
        )
    is_file = spec.lower() not in BUILTIN
    checked = ("model sha256 matches the record" if nom.get("sha256") is not None
               else "not recorded: taken as given by --robot")  # fmt: skip
    return model, FileRecord(
        "nominal model",
        str(Path(spec).absolute()) if is_file else f"built-in {spec!r}",
        _sha256(Path(spec)) if is_file else None,
        checked,
    )


def _calibration_data(
    record: Mapping[str, Any], nominal: Robot, data: str | os.PathLike[str] | None, cal_json: str
) -> tuple[Dataset, FileRecord]:
    inp = record.get("input") or {}
    candidates = [Path(data)] if data is not None else [
        Path(p) for p in (inp.get("path_absolute"), inp.get("file")) if p
    ]  # fmt: skip
    path = next((p for p in candidates if p.is_file()), None)
    if path is None:
        where = ", ".join(str(p) for p in candidates) or "(none recorded)"
        raise InputError(f"calibration data not found at {where}; pass --data with the CSV "
                         "given to kincal calibrate", file=cal_json)  # fmt: skip
    ds = read_csv(path, nominal)
    if inp.get("sha256") and ds.sha256 != inp["sha256"]:
        raise InputError(
            f"is not the calibration's data (sha256 {str(ds.sha256)[:12]}..., recorded "
            f"{str(inp['sha256'])[:12]}...)",
            file=str(path),
        )
    return ds, FileRecord("calibration data", str(path.absolute()), ds.sha256,
                          "sha256 matches the record")  # fmt: skip


def _pose_set(name: str, ds: Dataset, nominal: Robot, calibrated: Robot,
              outliers: Sequence[int] = ()) -> PoseSet:  # fmt: skip
    before = pose_error(ds.T, forward_kinematics(nominal, ds.q))
    after = pose_error(ds.T, forward_kinematics(calibrated, ds.q))
    if not ds.has_orientation:
        before[:, 3:] = 0.0
        after[:, 3:] = 0.0
    return PoseSet(
        name=name, file=str(ds.source), labels=tuple(ds.row_label(k) for k in range(len(ds))),
        q=np.asarray(ds.q), positions=np.asarray(ds.T[:, :3, 3]), before=before, after=after,
        has_orientation=ds.has_orientation, outliers=tuple(int(k) for k in outliers),
    )  # fmt: skip


def _marker_set(name: str, ds: Dataset, nominal: Robot, calibrated: Robot,
                offsets_before: Array, offsets_after: Array,
                outlier_rows: Sequence[int] = ()) -> PoseSet:  # fmt: skip
    """Per visible marker cell: the point errors of the nominal model (``offsets_before``) and
    the calibrated one (``offsets_after``), as :class:`kincal.markers.MarkerProblem` has them."""
    assert ds.markers is not None
    seen = np.all(np.isfinite(ds.markers), axis=2)
    row, marker = (a.astype(np.intp) for a in np.nonzero(seen))
    measured = ds.markers[row, marker]

    def errors(robot: Robot, offsets: Array) -> Array:
        T = forward_kinematics(robot, ds.q)[row]
        e = np.zeros((row.size, 6))
        e[:, :3] = measured - T[:, :3, 3] - np.einsum("mij,mj->mi", T[:, :3, :3], offsets[marker])
        return e

    return PoseSet(
        name=name, file=str(ds.source),
        labels=tuple(f"{ds.row_label(int(i))}, marker {int(k) + 1}" for i, k in zip(row, marker,
                                                                                    strict=True)),
        q=np.asarray(ds.q)[row], positions=measured, before=errors(nominal, offsets_before),
        after=errors(calibrated, offsets_after), has_orientation=False,
        outliers=tuple(int(j) for j in np.flatnonzero(np.isin(row, list(outlier_rows)))),
        row=row, marker=marker,
    )  # fmt: skip


def _recorded_offsets(res: Mapping[str, Any], calibrated: Robot, model_yaml: str,
                      n_markers: int) -> tuple[Array, Array]:  # fmt: skip
    """The chosen method's marker offsets (after, and their closed-form start) [m], checked
    against model.yaml's ``metadata.calibration.markers.offsets_m``."""
    table = (res.get("markers") or {}).get("offsets") or []
    try:
        after = np.array([m["offset_m"] for m in table], dtype=np.float64)
        start = np.array([m["offset_start_m"] for m in table], dtype=np.float64)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"the record's marker offsets are unreadable: {exc}",
                         file=model_yaml) from exc  # fmt: skip
    if after.shape != (n_markers, 3) or start.shape != (n_markers, 3):
        raise InputError(f"the record has {len(table)} marker offsets, the data {n_markers} "
                         "markers per row", file=model_yaml)  # fmt: skip
    cal = calibrated.metadata.get("calibration")
    rec = cal.get("markers") if isinstance(cal, Mapping) else None
    written = None if not isinstance(rec, Mapping) else rec.get("offsets_m")
    if (
        written is None
        or np.shape(written) != after.shape
        or not np.allclose(np.asarray(written, dtype=np.float64), after, rtol=0.0, atol=1e-12)
    ):
        raise InputError("the marker offsets of model.yaml (metadata.calibration.markers) are "
                         "not the record's", file=model_yaml)  # fmt: skip
    return start, after


def _marker_summary(res: Mapping[str, Any], ps: PoseSet, note: str) -> MarkerSummary:
    assert ps.marker is not None and ps.row is not None
    rows = []
    for k, m in enumerate((res.get("markers") or {}).get("offsets") or []):
        at = ps.marker == k
        nb = np.linalg.norm(ps.before[at, :3], axis=1)
        na = np.linalg.norm(ps.after[at, :3], axis=1)
        rows.append(MarkerRow(
            marker=k + 1, offset_mm=tuple(float(v) * 1e3 for v in m["offset_m"]),  # type: ignore[arg-type]
            standard_error_mm=tuple(float(v) * 1e3 for v in m["standard_error_m"]),  # type: ignore[arg-type]
            observations=int(at.sum()),
            rms_before_mm=float(np.sqrt(np.mean(nb**2))) * 1e3 if at.any() else None,
            rms_after_mm=float(np.sqrt(np.mean(na**2))) * 1e3 if at.any() else None,
            role="the tool point (tool_x, tool_y, tool_z of the model)" if k == 0 else
            "a measurement fixture in the tool frame, not part of the controller model",
        ))  # fmt: skip
    return MarkerSummary(n_markers=len(rows), n_rows=ps.n_rows, n_observations=len(ps),
                         markers=tuple(rows), note=note)  # fmt: skip


def _check_reproduced(ps: PoseSet, result: Mapping[str, Any], model_yaml: str) -> None:
    """The recomputed fit statistics equal the recorded ones, or InputError."""
    for which, key, e in (("before", "residuals_before", ps.before),
                          ("after", "residuals_after", ps.after)):  # fmt: skip
        rec = (result.get(key) or {}).get("position_m") or {}
        norms = np.linalg.norm(e[:, :3], axis=1)
        for stat, value in (
            ("rms", float(np.sqrt(np.mean(norms**2)))),
            ("max", float(norms.max())),
        ):
            want = rec.get(stat)
            if want is None:
                continue
            if not math.isclose(value, float(want), rel_tol=_REPRODUCE_RTOL, abs_tol=1e-12):
                raise InputError(
                    f"does not reproduce the recorded fit: position {stat} {which} calibration "
                    f"{value * 1e3:.6g} mm, recorded {float(want) * 1e3:.6g} mm (edited model, "
                    "or another nominal model or data set)",
                    file=model_yaml,
                )


def _requirement_verdict(
    sets: Sequence[PoseSet], requirement_mm: float, requirement_deg: float
) -> RequirementVerdict | None:
    if not sets:
        return None
    after = np.concatenate([s.after for s in sets])
    parts = [("position", np.linalg.norm(after[:, :3], axis=1) * 1e3, requirement_mm, "mm")]
    if all(s.has_orientation for s in sets):
        parts.append(("orientation", np.degrees(np.linalg.norm(after[:, 3:], axis=1)),
                      requirement_deg, "deg"))  # fmt: skip
    checks = []
    for metric in ("maximum", "95th percentile"):
        for part, norms, limit, unit in parts:
            v = float(norms.max() if metric == "maximum" else np.percentile(norms, 95.0))
            checks.append(RequirementCheck(part, metric, v, float(limit), unit))
    return RequirementVerdict(int(after.shape[0]), tuple(checks))


def _is_length(robot: Robot, name: str) -> bool:
    """A length parameter (a marker offset ``marker<k>_<x|y|z>`` is one)."""
    return name.startswith("marker") or bool(robot.is_length[robot.index(name)])


#: several full-pose bodies per row are calibrated and validated, not yet reported
_NO_BODIES = (
    "kincal report does not report data of several bodies per row (b2_x_m ..) yet; "
    "kincal validate checks such a calibration on held-out data"
)


def _is_angle(robot: Robot, name: str) -> bool:
    """An angle parameter (not a length, not a marker offset, not a compliance ``c_i``)."""
    return not name.startswith("marker") and bool(robot.is_angle[robot.index(name)])


def _display(robot: Robot, name: str, value: float | None) -> float | None:
    if value is None:
        return None
    if name.startswith("marker"):
        v = float(value) * 1e3
        return v if math.isfinite(v) else None
    return display(robot, name, value)


def _f(v: Any) -> float | None:
    return None if v is None else float(v)


def _methods(record: Mapping[str, Any], robot: Robot, best: str) -> tuple[MethodRow, ...]:
    chosen = {p["name"]: p["identified"] for p in record["results"][best]["parameters"]}
    rows = []
    for m, r in record["results"].items():
        q = (record.get("quality") or {}).get(m)
        after = (r.get("residuals_after") or {}).get("position_m") or {}
        dmm = ddeg = None
        other = {p["name"]: p["identified"] for p in r.get("parameters", [])}
        common = [n for n in other if n in chosen]
        if common and r.get("success"):
            d = {n: abs(float(other[n]) - float(chosen[n])) for n in common}
            lengths = [v for n, v in d.items() if _is_length(robot, n)]
            angles = [v for n, v in d.items() if _is_angle(robot, n)]
            dmm = max(lengths) * 1e3 if lengths else None
            ddeg = math.degrees(max(angles)) if angles else None
        rms, mx = after.get("rms"), after.get("max")
        rows.append(MethodRow(
            method=m, status=str(r.get("status")), quality=None if q is None else q["status"],
            fit_rms_mm=None if rms is None else rms * 1e3, fit_max_mm=None if mx is None else mx * 1e3,
            variance_factor=_f(r.get("variance_factor")), chosen=m == best,
            max_difference_mm=dmm, max_difference_deg=ddeg,
        ))  # fmt: skip
    return tuple(rows)


def _line(ds: Dataset, row: int) -> str:
    """``line N`` of a dataset row, ``row N`` (1-based) when its lines are unknown."""
    return f"line {ds.lines[row]}" if ds.lines else f"row {row + 1}"


def calibration_report(
    cal_dir: str | os.PathLike[str],
    *,
    validate: Sequence[str | os.PathLike[str]] = (),
    requirement_mm: float = DEFAULT_REQUIREMENT_MM,
    requirement_deg: float = DEFAULT_REQUIREMENT_DEG,
    data: str | os.PathLike[str] | None = None,
    robot: str | None = None,
    command: str | None = None,
) -> CalibrationReport:
    """The report document of a ``kincal calibrate`` folder.

    Parameters
    ----------
    cal_dir : path
        The ``--out`` folder of ``kincal calibrate`` (``calibration.json``, ``model.yaml``).
    validate : sequence of path
        Held-out dataset CSVs (not used by the calibration) for the requirement verdict.
    requirement_mm, requirement_deg : float
        Requirement on the held-out errors [mm], [deg] (default: paper sec. 2.4 and eq. 3).
    data : path, optional
        The calibration CSV, when it is no longer where the record says (its sha256 must match).
    robot : str, optional
        The nominal model (built-in name or file), when it is not where the record says or the
        record does not name it (its sha256 must match a recorded one).
    command : str, optional
        The command line that made the report (shown under provenance).

    Raises
    ------
    InputError
        A missing or unreadable file, a data file or nominal model other than the calibration's
        (sha256), a ``model.yaml`` that does not reproduce the recorded fit, a limit that is not
        a positive number.
    """
    for key, v in (("requirement_mm", requirement_mm), ("requirement_deg", requirement_deg)):
        if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
            raise InputError(f"expected a number > 0, got {v!r}", key=key)
    folder = Path(cal_dir)
    record = _read_record(folder)
    cal_json, model_yaml = folder / "calibration.json", folder / "model.yaml"
    best = str(record["best_method"])
    res = record["results"][best]
    if not model_yaml.is_file():
        raise InputError("no model.yaml beside calibration.json", file=str(folder))
    calibrated = load_robot(model_yaml)
    nominal, nominal_file = _nominal(record, robot, str(cal_json))
    ds, data_file = _calibration_data(record, nominal, data, str(cal_json))
    markers: MarkerSummary | None = None
    offsets: tuple[Array, Array] | None = None
    if ds.bodies is not None:
        raise InputError(_NO_BODIES, file=str(cal_json))
    if ds.markers is not None:
        if "markers" not in res:
            raise InputError("the calibration data have marker columns but the record has no "
                             "marker offsets", file=str(cal_json))  # fmt: skip
        offsets = _recorded_offsets(res, calibrated, str(model_yaml), ds.n_markers)
        cal_set = _marker_set("calibration data", ds, nominal, calibrated, *offsets,
                              res.get("outlier_rows", []))  # fmt: skip
        markers = _marker_summary(res, cal_set, str(record.get("markers_note", "")))
    else:
        cal_set = _pose_set("calibration data", ds, nominal, calibrated,
                            res.get("outlier_rows", []))  # fmt: skip
    _check_reproduced(cal_set, res, str(model_yaml))
    held: list[PoseSet] = []
    held_files: list[FileRecord] = []
    for p in validate:
        hd = read_csv(p, calibrated)
        if hd.sha256 == ds.sha256:
            raise InputError("is the calibration data itself, not held-out data", file=str(p))
        shared = shared_rows(ds, hd)
        if shared:
            pairs = ", ".join(f"{_line(hd, r)} = calibration {_line(ds, c)}"
                              for r, c in shared[:10])  # fmt: skip
            more = f" and {len(shared) - 10} more" if len(shared) > 10 else ""
            raise InputError(
                f"{len(shared)} of its {len(hd)} rows are rows of the calibration data "
                f"({pairs}{more}): held-out data are poses the calibration did not see",
                file=str(p),
            )
        if hd.bodies is not None:
            raise InputError(_NO_BODIES, file=str(p))
        if hd.markers is not None:
            if offsets is None or hd.n_markers != ds.n_markers:
                raise InputError(
                    f"held-out marker data ({hd.n_markers} markers per row) need the offsets of "
                    "a calibration on the same markers; this calibration "
                    + ("was on poses" if offsets is None else f"has {ds.n_markers}"),
                    file=str(p),
                )  # fmt: skip
            held.append(_marker_set(Path(p).name, hd, nominal, calibrated, *offsets))
        else:
            hs = _pose_set(Path(p).name, hd, nominal, calibrated)
            if markers is not None and hs.has_orientation:
                # the tool rotation is not identified from points: orientation does not apply
                hs = replace(hs, before=_positions_only(hs.before), after=_positions_only(hs.after),
                             has_orientation=False)  # fmt: skip
            held.append(hs)
        held_files.append(FileRecord("held-out data", str(Path(p).absolute()), hd.sha256,
                                     "differs from the calibration data (sha256)"))  # fmt: skip
    boot = record.get("bootstrap") or {}
    boot_se = boot.get("standard_errors") or {}
    # marker offsets follow the robot's parameters, as in the recorded correlation matrix
    marker_params = (res.get("markers") or {}).get("parameters") or []
    params = tuple(
        ParameterRow(
            name=p["name"],
            unit="mm" if p["name"].startswith("marker") else parameter_unit(calibrated, p["name"]),
            nominal=_display(calibrated, p["name"], p.get("nominal")),
            identified=_display(calibrated, p["name"], p["identified"]),
            standard_error=_display(calibrated, p["name"], p["standard_error"]),
            standard_error_formal=_display(calibrated, p["name"], p["standard_error_formal"]),
            standard_error_bootstrap=_display(calibrated, p["name"], boot_se.get(p["name"])),
        )
        for p in [*res["parameters"], *marker_params]
    )  # fmt: skip
    corr = res.get("correlation")
    correlation = (None if corr is None else
                   np.array([[np.nan if v is None else v for v in row] for row in corr], float))  # fmt: skip
    ident = res.get("identifiability") or {}
    start = res.get("identifiability_start") or {}
    quality = (record.get("quality") or {}).get(best) or {"status": "not assessed", "checks": []}
    gate = tuple(GateCheck(c["name"], bool(c["passed"]), _f(c.get("value")), _f(c.get("limit")),
                           str(c.get("message", ""))) for c in quality["checks"])  # fmt: skip
    accepted = record.get("accepted")
    notes = tuple(str(w) for w in res.get("warnings", [])) + tuple(
        f"hint: {h}" for h in record.get("hints", [])
    )
    files = (
        data_file, nominal_file,
        FileRecord("calibrated model", str(model_yaml.absolute()), _sha256(model_yaml),
                   "reproduces the recorded fit statistics"),
        FileRecord("calibration record", str(cal_json.absolute()), _sha256(cal_json), "read"),
        *held_files,
    )  # fmt: skip
    return CalibrationReport(
        title=f"Calibration report: {calibrated.name}",
        robot_name=calibrated.name, method=best, quality_status=str(quality["status"]),
        accepted_reason=None if not accepted else str(accepted.get("reason")),
        joint_names=tuple(calibrated.joint_names or ()), joint_limits=np.asarray(nominal.limits),
        joint_is_revolute=tuple(t == "revolute" for t in nominal.joint_types),
        calibration=cal_set, heldout=tuple(held), parameters=params, correlation=correlation,
        methods=_methods(record, calibrated, best), gate=gate,
        dropped=tuple(res.get("dropped", [])),
        unidentifiable_start=tuple(start.get("unidentifiable", [])),
        combinations=tuple(start.get("combinations", [])),
        condition_number=_f(ident.get("condition_number")),
        weakest_direction=ident.get("weakest_direction"),
        high_correlations=tuple((str(a), str(b), float(c)) for a, b, c in res.get("high_correlations", [])),
        notes=notes, outlier_labels=tuple(res.get("outliers", [])),
        requirement_mm=float(requirement_mm), requirement_deg=float(requirement_deg),
        verdict=_requirement_verdict(held, requirement_mm, requirement_deg),
        files=files, calibration_command=record.get("command"), report_command=command,
        calibration_version=record.get("kincal_version"), report_version=__version__,
        bootstrap_resamples=None if not boot else int(boot.get("resamples", 0)),
        markers=markers,
    )  # fmt: skip


def _positions_only(e: Array) -> Array:
    out = e.copy()
    out[:, 3:] = 0.0
    return out
