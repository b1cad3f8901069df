"""The fit-quality gate: is the data plausible for this model, and can the fit be trusted?

A calibration that "converged" only says that the solver stopped. Before a model goes into a
controller, two questions are asked here, each answered with numbers and a named status.

**Before solving** (:func:`diagnose_data`): the nominal model's residual is compared with the
residual of the likeliest user mistakes. A mistake is *diagnosed* when undoing it explains the
data at least :data:`DIAGNOSIS_FACTOR` (10) times better (RMS) than the data as given:

* ``units``: positions 1000 times too small or too large (metres under ``_mm`` headers, or
  millimetres under ``_m``);
* ``quaternion_order``: the orientation reads right when the four quaternion values are taken
  as ``x, y, z, w`` instead of ``w, x, y, z``;
* ``joint_sign`` / ``joint_offset_pi``: joint ``qi`` reversed, or off by pi;
* ``measurement_frame``: the nominal residual is beyond :data:`BUDGET_MULTIPLE` (3) times
  what the manufacturing tolerances can produce (:func:`tolerance_budget`), and registering the
  base and tool frames in closed form explains the data: the measurement is in another frame
  and the model does not identify ``base_*`` / ``tool_*``. (A frame error within the tolerance
  budget cannot be told from manufacturing errors before solving; it shows as ``poor_fit``
  after, or as ``implausible_parameters`` when the link parameters take it up, and
  :func:`frame_hint` then says whether identifying the frames helps.)

**After solving** (:func:`assess_fit`), each check has a limit documented below:

* ``poor_fit``: the a-posteriori variance factor (chi-square per degree of freedom) exceeds
  ``max(MAX_NOISE_RATIO**2, chi2.isf(1e-3, dof) / dof)``: the residuals are more than
  :data:`MAX_NOISE_RATIO` (3) times the declared noise, and beyond the 99.9 % quantile of a fit
  whose sigmas are right. Wrong sigmas, a wrong frame, a wrong joint reading and unmodelled
  errors all land here.
* ``implausible_parameters``: a link parameter moved more than :data:`PLAUSIBLE_MULTIPLE` (3)
  times the manufacturing tolerance from its nominal value (paper sec. 2.4: 5 mm, 5 deg). Base
  and tool frames are not limited (they are unknowns of the measurement setup).
* ``ill_conditioned``: the condition number of the column-normalised Jacobian at the solution
  exceeds :data:`MAX_CONDITION`, or a parameter's standard error exceeds
  :data:`MAX_SE_FRACTION` of its manufacturing tolerance (the data determine it no better than
  the drawing does).

The status is ``"ok"`` when every check passes, else the name of the first failed check in
the order above. ``kincal calibrate`` writes no ``model.yaml`` for a failed gate unless the user
accepts it with a reason (``--accept REASON``), and exits 5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Literal, cast

import numpy as np
from numpy.typing import NDArray
from scipy import special

from kincal.dataset import Dataset
from kincal.errors import KincalError
from kincal.identification import CalibrationResult, identify, initial_frames
from kincal.jacobian import identification_jacobian
from kincal.kinematics import forward_kinematics
from kincal.markers import identify_markers, initial_offsets
from kincal.model import Robot
from kincal.observability import finite_or_none
from kincal.spatial import matrix_from_quat_wxyz, pose_error, quat_wxyz_from_matrix
from kincal.units import MANUFACTURING_ANGLE, MANUFACTURING_LENGTH, SIGMA_POS

__all__ = [
    "BUDGET_MULTIPLE",
    "DIAGNOSIS_FACTOR",
    "FRAME_SYMPTOMS",
    "MAX_CONDITION",
    "MAX_NOISE_RATIO",
    "MAX_SE_FRACTION",
    "PLAUSIBLE_MULTIPLE",
    "Diagnosis",
    "FitCheck",
    "FitQuality",
    "assess_fit",
    "coverage_notes",
    "diagnose_data",
    "frame_hint",
    "tolerance_budget",
]

Array = NDArray[np.float64]
QualityStatus = Literal["ok", "poor_fit", "implausible_parameters", "ill_conditioned"]

#: a mistake is diagnosed when undoing it lowers the residual RMS at least this many times
DIAGNOSIS_FACTOR = 10.0
#: rows of body 1 below which body data are not diagnosed (a closed-form frame needs 3)
_MIN_DIAGNOSIS_ROWS = 3
#: the nominal residual must exceed this many tolerance budgets for a frame diagnosis
BUDGET_MULTIPLE = 3.0
#: residual RMS allowed, in units of the declared noise (variance factor up to its square)
MAX_NOISE_RATIO = 3.0
#: link parameters may move this many manufacturing tolerances from nominal
PLAUSIBLE_MULTIPLE = 3.0
#: condition number of the column-normalised Jacobian at the solution
MAX_CONDITION = 1e3
#: standard error allowed, as a fraction of the manufacturing tolerance
MAX_SE_FRACTION = 0.5


# ----------------------------------------------------------------------------------------
# before solving
@dataclass(frozen=True)
class Diagnosis:
    """A likely input mistake, with the evidence.

    Attributes
    ----------
    name : str
        ``"units"``, ``"quaternion_order"``, ``"joint_sign"``, ``"joint_offset_pi"`` or
        ``"measurement_frame"``.
    message : str
        What it looks like and what to do.
    rms_as_given, rms_if_fixed : float
        Residual RMS of the nominal model on the data as given and with the mistake undone
        [m for positions, rad for orientations, as ``quantity`` says].
    quantity : str
        ``"position"`` or ``"orientation"``.
    """

    name: str
    message: str
    rms_as_given: float
    rms_if_fixed: float
    quantity: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record (SI)."""
        unit = "m" if self.quantity == "position" else "rad"
        return {
            "name": self.name,
            "message": self.message,
            f"rms_as_given_{unit}": self.rms_as_given,
            f"rms_if_fixed_{unit}": self.rms_if_fixed,
        }


def _rms(e: Array) -> float:
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


#: a started model: the robot with its frames registered in closed form, and for marker data
#: the closed-form marker offsets (K, 3) in the tool frame (None for pose data)
_Started = tuple[Robot, Array | None]


def _start(robot: Robot, data: Dataset) -> _Started:
    """The closed-form start of the fit: :func:`~kincal.identification.initial_frames` for
    poses, :func:`~kincal.markers.initial_offsets` (frames and marker offsets) for markers."""
    if data.markers is None:
        return initial_frames(robot, data), None
    return initial_offsets(robot, data)


def _residual(start: _Started, q: Array, data: Dataset) -> tuple[float, float]:
    """Position and orientation RMS of the started model on ``data`` at joints ``q``: per pose,
    or for markers per visible marker cell (orientation 0: points only)."""
    robot, offsets = start
    T = forward_kinematics(robot, q)
    if offsets is None or data.markers is None:
        e = pose_error(data.T, T)
        return _rms(e[:, :3]), _rms(e[:, 3:])
    points = T[:, None, :3, 3] + np.einsum("nij,kj->nki", T[:, :3, :3], offsets)
    seen = np.all(np.isfinite(data.markers), axis=2)
    return _rms((data.markers - points)[seen]), 0.0


def _frame_names(robot: Robot) -> tuple[str, ...]:
    return robot.parameter_names[5 * robot.n_joints : 5 * robot.n_joints + 12]


def _with_frames(robot: Robot, data: Dataset) -> _Started:
    """The robot with base and tool registered to the data in closed form."""
    names = {*robot.identified_names, *_frame_names(robot)}
    probe = robot.with_identify([n for n in robot.parameter_names if n in names])
    return _start(probe, data)


def _with_positions(data: Dataset, factor: float) -> Dataset:
    """``data`` with every measured position (pose or marker) times ``factor``."""
    T = data.T.copy()
    T[:, :3, 3] *= factor
    return replace(data, T=T, markers=None if data.markers is None else data.markers * factor)


def tolerance_budget(
    robot: Robot,
    q: Array,
    *,
    length_tolerance: float = MANUFACTURING_LENGTH,
    angle_tolerance: float = MANUFACTURING_ANGLE,
) -> float:
    """Position RMS [m] the manufacturing tolerances produce at ``q``, to first order.

    Every link parameter deviating by one tolerance (paper sec. 2.4: 5 mm, 5 deg) as an
    independent standard deviation: ``sqrt(mean_k sum_j (J_kj tol_j)^2)`` over the position
    rows of the identification Jacobian.
    """
    n5 = 5 * robot.n_joints
    J = identification_jacobian(robot, q, "all")[:, :3, :n5]
    tol = np.where(robot.is_length[:n5], length_tolerance, angle_tolerance)
    return float(np.sqrt(np.mean(np.sum((J * tol) ** 2, axis=(1, 2)))))


def diagnose_data(robot: Robot, dataset: Dataset) -> tuple[Diagnosis, ...]:
    """Likely input mistakes, each found by undoing it and seeing the data fit (module doc).

    The model's frames are registered in closed form first where the identify mask has them
    (as :func:`kincal.identification.identify` starts), so a measurement in an unknown frame
    that the model does identify is not a mistake. Marker data (``dataset.markers``) are
    checked the same way on their points, the marker offsets started in closed form as
    :func:`kincal.markers.identify_markers` starts (``units``, ``joint_sign``,
    ``joint_offset_pi``, ``measurement_frame``; no orientation, so no quaternion check).
    Data of several bodies per row (``dataset.bodies``) are checked on body 1, the tool frame,
    in the rows that measure it (too few such rows: nothing is checked).
    """
    if dataset.bodies is not None:
        seen = np.flatnonzero(np.all(np.isfinite(dataset.T), axis=(1, 2)))
        if seen.size < _MIN_DIAGNOSIS_ROWS:
            return ()
        one = dataset.subset(seen)
        dataset = replace(one, T=one.bodies[:, 0], bodies=None)  # type: ignore[index]
    start = _start(robot, dataset)
    q, T = dataset.q, dataset.T
    pos, rot = _residual(start, q, dataset)
    found: list[Diagnosis] = []

    def better(as_given: float, fixed: float) -> bool:
        return fixed * DIAGNOSIS_FACTOR < as_given

    for factor, text in ((1e3, "metres under _mm headers"), (1e-3, "millimetres under _m headers")):
        scaled = _with_positions(dataset, factor)
        p_fixed = _residual(_start(robot, scaled), q, scaled)[0]
        if better(pos, p_fixed):
            found.append(Diagnosis(
                "units", f"the positions look like {text}: scaled by {factor:g} they fit the "
                "model far better; fix the column units", pos, p_fixed, "position",
            ))  # fmt: skip
    if dataset.has_orientation:
        wxyz = quat_wxyz_from_matrix(T[:, :3, :3])
        Tq = T.copy()
        Tq[:, :3, :3] = matrix_from_quat_wxyz(wxyz[:, [3, 0, 1, 2]])
        fixed = replace(dataset, T=Tq)
        r_fixed = _residual(_start(robot, fixed), q, fixed)[1]
        if better(rot, r_fixed):
            found.append(Diagnosis(
                "quaternion_order", "the quaternion order looks like x, y, z, w under the "
                "columns qw, qx, qy, qz: write w first", rot, r_fixed, "orientation",
            ))  # fmt: skip
    joint_names = robot.joint_names or tuple(f"joint{i + 1}" for i in range(robot.n_joints))
    for i in range(robot.n_joints):
        if not robot.revolute[i]:
            continue
        for name, change in (("joint_sign", "reversed"), ("joint_offset_pi", "offset by pi")):
            qa = q.copy()
            qa[:, i] = -qa[:, i] if name == "joint_sign" else qa[:, i] + math.pi
            # marker offsets are always started from the data: start them from the fixed joints
            fixed_start = (
                start if dataset.markers is None else _start(robot, replace(dataset, q=qa))
            )
            p_fixed = _residual(fixed_start, qa, dataset)[0]
            if better(pos, p_fixed):
                found.append(Diagnosis(
                    name, f"joint q{i + 1} ({joint_names[i]}) looks {change}: check the "
                    "controller's sign and zero of that joint", pos, p_fixed, "position",
                ))  # fmt: skip
    frames_identified = all(n in robot.identified_names for n in _frame_names(robot)[:6])
    if not frames_identified and pos > BUDGET_MULTIPLE * tolerance_budget(robot, q):
        p_fixed = _residual(_with_frames(robot, dataset), q, dataset)[0]
        if better(pos, p_fixed):
            found.append(Diagnosis(
                "measurement_frame", "the measurement frame is not the model's base frame: "
                "identify base_* and tool_* (--identify default+base+tool) or register the "
                "frames first", pos, p_fixed, "position",
            ))  # fmt: skip
    return tuple(found)


# ----------------------------------------------------------------------------------------
# after solving
@dataclass(frozen=True)
class FitCheck:
    """One check of the gate: its value against its limit.

    Attributes
    ----------
    name : str
        ``"poor_fit"``, ``"implausible_parameters"`` or ``"ill_conditioned"``.
    passed : bool
    value, limit : float
        The checked number and its limit (same units; see ``message``).
    message : str
    """

    name: str
    passed: bool
    value: float
    limit: float
    message: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record."""
        return {
            "name": self.name,
            "passed": self.passed,
            "value": finite_or_none(self.value),
            "limit": finite_or_none(self.limit),
            "message": self.message,
        }


@dataclass(frozen=True)
class FitQuality:
    """The gate's verdict on a :class:`~kincal.identification.CalibrationResult`.

    Attributes
    ----------
    status : str
        ``"ok"`` or the first failed check's name.
    checks : tuple of FitCheck
    """

    status: QualityStatus
    checks: tuple[FitCheck, ...]

    @property
    def ok(self) -> bool:
        """True when every check passed."""
        return self.status == "ok"

    def message(self) -> str:
        """The failed checks' messages, or that all passed."""
        bad = [c.message for c in self.checks if not c.passed]
        return "; ".join(bad) if bad else "every fit-quality check passed"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record."""
        return {"status": self.status, "checks": [c.to_dict() for c in self.checks]}


def _tolerances(robot: Robot, names: tuple[str, ...], length: float, angle: float) -> Array:
    span = robot.parameter_spans(length, angle)
    return np.array([span[robot.index(n)] for n in names])


def assess_fit(
    result: CalibrationResult,
    *,
    length_tolerance: float = MANUFACTURING_LENGTH,
    angle_tolerance: float = MANUFACTURING_ANGLE,
) -> FitQuality:
    """Run the post-solve checks of the module doc on a calibration result.

    Parameters
    ----------
    result : CalibrationResult
    length_tolerance, angle_tolerance : float
        The manufacturing tolerance of a link parameter [m], [rad] (paper sec. 2.4).
    """
    checks: list[FitCheck] = []
    dof, vf = result.dof, result.variance_factor
    limit = MAX_NOISE_RATIO**2
    if dof > 0:
        limit = max(limit, float(special.chdtri(dof, 1e-3)) / dof)  # chi2.isf, no scipy.stats
    rms_ratio = math.sqrt(vf) if np.isfinite(vf) else math.inf
    fit_ok = bool(np.isfinite(vf) and vf <= limit)
    checks.append(FitCheck(
        "poor_fit", fit_ok, vf, limit,
        f"chi-square per degree of freedom {vf:.3g} <= {limit:.3g} (residuals {rms_ratio:.3g} "
        "times the declared noise)" if fit_ok else
        f"poor_fit: chi-square per degree of freedom {vf:.3g} > {limit:.3g} (residuals "
        f"{rms_ratio:.3g} times the declared noise): check the sigmas, the measurement frame, "
        "the joint readings, or model errors the geometry cannot absorb",
    ))  # fmt: skip
    robot = result.nominal
    names = result.names
    tol = _tolerances(robot, names, length_tolerance, angle_tolerance)
    link = np.array([robot.index(n) < 5 * robot.n_joints for n in names], dtype=bool)
    moved = np.abs(result.x - result.x0) / tol
    worst = int(np.argmax(np.where(link, moved, -np.inf))) if link.any() else -1
    value = float(moved[worst]) if worst >= 0 else 0.0
    largest = (
        f"largest: {names[worst]}, {value:.3g} tolerances" if worst >= 0 else "no link parameter"
    )
    far = [n for n, m, lk in zip(names, moved, link, strict=True) if lk and m > PLAUSIBLE_MULTIPLE]
    checks.append(FitCheck(
        "implausible_parameters", not far, value, PLAUSIBLE_MULTIPLE,
        f"implausible_parameters: {', '.join(far)} moved more than {PLAUSIBLE_MULTIPLE:g} "
        f"manufacturing tolerances from nominal ({largest}): check units, the robot model and "
        "the data" if far else
        f"every link parameter within {PLAUSIBLE_MULTIPLE:g} manufacturing tolerances of "
        f"nominal ({largest})",
    ))  # fmt: skip
    cond = result.identifiability.condition_number
    se_frac = result.standard_errors / tol
    loose = [n for n, f in zip(names, se_frac, strict=True) if not f <= MAX_SE_FRACTION]
    worst_se = float(np.nanmax(se_frac)) if se_frac.size else 0.0
    cond_ok = bool(cond <= MAX_CONDITION and not loose)
    checks.append(FitCheck(
        "ill_conditioned", cond_ok, cond, MAX_CONDITION,
        f"condition number {cond:.3g} <= {MAX_CONDITION:g}, largest standard error "
        f"{worst_se:.3g} tolerances <= {MAX_SE_FRACTION:g}" if cond_ok else
        f"ill_conditioned: condition number {cond:.3g} (limit {MAX_CONDITION:g}), largest "
        f"standard error {worst_se:.3g} tolerances (limit {MAX_SE_FRACTION:g})"
        + (f" for {', '.join(loose)}" if loose else "")
        + f"; weakest direction {result.identifiability.weakest_direction}: spread the poses",
    ))  # fmt: skip
    failed = [c.name for c in checks if not c.passed]
    status = cast(QualityStatus, failed[0] if failed else "ok")
    return FitQuality(status=status, checks=tuple(checks))


#: the gate failures a frame that is not the model's can cause (:func:`frame_hint`)
FRAME_SYMPTOMS = ("poor_fit", "implausible_parameters")


def _failed(quality: FitQuality, name: str) -> bool:
    return any(c.name == name and not c.passed for c in quality.checks)


def frame_hint(
    robot: Robot, dataset: Dataset, result: CalibrationResult, **identify_options: Any
) -> str | None:
    """After a ``poor_fit`` or ``implausible_parameters``: does identifying the base and tool
    frames explain the data?

    Refits with ``base_*`` / ``tool_*`` added to the mask (when they are not in it) and returns
    a hint when the variance factor falls at least :data:`DIAGNOSIS_FACTOR` times (a frame the
    geometry cannot absorb), or when the refit's link parameters are plausible where
    ``result``'s were not (a tool offset, say, that the last links' lengths took up), else
    None. Marker data are refitted with :func:`kincal.markers.identify_markers`
    (``sigma_pos`` of ``identify_options``; the tool rotation stays out, it is redundant for
    points).
    """
    frames = _frame_names(robot)
    if all(n in robot.identified_names for n in frames):
        return None
    if dataset.markers is not None:
        frames = frames[:9]  # for points the tool rotation is redundant with the offsets
        if all(n in robot.identified_names for n in frames):
            return None
    names = {*robot.identified_names, *frames}
    probe = robot.with_identify([n for n in robot.parameter_names if n in names])
    try:
        if dataset.markers is not None:
            refit = identify_markers(
                probe, dataset, result.method, drop_unidentifiable=True,
                sigma_pos=identify_options.get("sigma_pos", SIGMA_POS),
            ).result  # fmt: skip
        else:
            refit = identify(
                probe, dataset, result.method, drop_unidentifiable=True, **identify_options
            )
    except (KincalError, ValueError):
        return None
    if refit.variance_factor * DIAGNOSIS_FACTOR <= result.variance_factor:
        return (
            f"identifying base_* and tool_* lowers the chi-square per degree of freedom from "
            f"{result.variance_factor:.3g} to {refit.variance_factor:.3g}: the measurement frame "
            "is probably not the model's (--identify default+base+tool, or register the frames)"
        )
    before, after = assess_fit(result), assess_fit(refit)
    if (
        _failed(before, "implausible_parameters")
        and not _failed(after, "implausible_parameters")
        and not _failed(after, "poor_fit")
    ):
        return (
            "identifying base_* and tool_* brings every link parameter back within "
            f"{PLAUSIBLE_MULTIPLE:g} manufacturing tolerances of nominal: the measurement frame or "
            "the tool (a probe offset, say) is probably not the model's, and the link parameters "
            "took up the difference (--identify default+base+tool, or register the frames)"
        )
    return None


#: a revolute joint spanning less than this in the data gets a coverage note [rad]
MIN_JOINT_SPAN = math.radians(15.0)
#: ... a prismatic joint less than this fraction of its range
MIN_PRISMATIC_SPAN = 0.1


def coverage_notes(robot: Robot, dataset: Dataset) -> tuple[str, ...]:
    """Joints the poses barely move: the fit holds near those values only (not a failure).

    A revolute joint spanning less than :data:`MIN_JOINT_SPAN` (15 deg) in the data, or a
    prismatic one less than :data:`MIN_PRISMATIC_SPAN` of its range, is named: the
    calibrated model is validated for that neighbourhood of the joint space (the paper's local
    calibration does this on purpose), and extrapolates elsewhere.
    """
    span = dataset.q.max(axis=0) - dataset.q.min(axis=0)
    rng = robot.limits[:, 1] - robot.limits[:, 0]
    names = robot.joint_names or tuple(f"joint{i + 1}" for i in range(robot.n_joints))
    notes = []
    for i in range(robot.n_joints):
        if robot.revolute[i] and span[i] < MIN_JOINT_SPAN:
            notes.append(f"joint q{i + 1} ({names[i]}) spans {math.degrees(span[i]):.3g} deg in "
                         "these poses: the model is calibrated near those values only")  # fmt: skip
        elif not robot.revolute[i] and span[i] < MIN_PRISMATIC_SPAN * rng[i]:
            notes.append(f"joint q{i + 1} ({names[i]}) spans {span[i] * 1e3:.3g} mm of its "
                         f"{rng[i] * 1e3:.3g} mm range: the model is calibrated near those "
                         "values only")  # fmt: skip
    return tuple(notes)
