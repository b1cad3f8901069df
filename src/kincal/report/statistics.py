"""Typed statistics of the study report, in display units (mm, deg).

These are the report's own statistics, not :func:`kincal.validation.error_statistics`: they
are computed *after* the conversion to mm and deg (``mean(x * 1e3)`` is not always bit-equal
to ``mean(x) * 1e3``), hold per-axis maxima and RMS besides the norm statistics, and accept
the NaN errors of a failed identification (a value that is not finite is None).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from kincal.report.numbers import PER_METRE_MM, finite
from kincal.study import Calibration, Requirement

__all__ = [
    "CalibrationSummary",
    "PartStatistics",
    "PoseStatistics",
    "calibration_summary",
    "part_statistics",
    "pose_statistics",
]

Array = NDArray[np.float64]
Number = float | None


@dataclass(frozen=True)
class PartStatistics:
    """Statistics of (N, 3) errors (positions in mm or orientations in deg); None: not finite.

    Attributes
    ----------
    max_abs, rms : tuple of 3
        Per axis x, y, z: largest absolute value and RMS.
    norm_mean, norm_rms, norm_p95, norm_max : float or None
        Of the per-pose norms (P95 with linear interpolation).
    """

    max_abs: tuple[Number, Number, Number]
    rms: tuple[Number, Number, Number]
    norm_mean: Number
    norm_rms: Number
    norm_p95: Number
    norm_max: Number

    def to_json(self) -> dict[str, Number]:
        """``{x_max_abs, x_rms, y_..., z_..., norm_mean, norm_rms, norm_p95, norm_max}``."""
        out: dict[str, Number] = {}
        for k, ax in enumerate("xyz"):
            out[f"{ax}_max_abs"] = self.max_abs[k]
            out[f"{ax}_rms"] = self.rms[k]
        out["norm_mean"] = self.norm_mean
        out["norm_rms"] = self.norm_rms
        out["norm_p95"] = self.norm_p95
        out["norm_max"] = self.norm_max
        return out


def part_statistics(v: Array) -> PartStatistics:
    """:class:`PartStatistics` of (N, 3) errors already in display units."""
    n = np.linalg.norm(v, axis=1)
    max_abs = tuple(finite(np.max(np.abs(v[:, k]))) for k in range(3))
    rms = tuple(finite(np.sqrt(np.mean(v[:, k] ** 2))) for k in range(3))
    return PartStatistics(
        max_abs=(max_abs[0], max_abs[1], max_abs[2]),
        rms=(rms[0], rms[1], rms[2]),
        norm_mean=finite(np.mean(n)),
        norm_rms=finite(np.sqrt(np.mean(n**2))),
        norm_p95=finite(np.percentile(n, 95.0)),
        norm_max=finite(np.max(n)),
    )


@dataclass(frozen=True)
class PoseStatistics:
    """Statistics of pose errors: position [mm] and orientation [deg] parts."""

    n: int
    position: PartStatistics
    orientation: PartStatistics

    def to_json(self) -> dict[str, object]:
        """``{n, position_mm, orientation_deg}``."""
        return {
            "n": self.n,
            "position_mm": self.position.to_json(),
            "orientation_deg": self.orientation.to_json(),
        }


def pose_statistics(e: Array) -> PoseStatistics:
    """Statistics of pose errors (N, 6) [m, rad], in mm and deg."""
    return PoseStatistics(
        n=int(e.shape[0]),
        position=part_statistics(e[:, :3] * PER_METRE_MM),
        orientation=part_statistics(np.degrees(e[:, 3:])),
    )


def _meets(requirement: Requirement, stats: PoseStatistics) -> bool:
    p, o = stats.position.norm_max, stats.orientation.norm_max
    if p is None or o is None:
        return False
    # back to SI exactly as the requirement was always checked: divided by the display factor
    return requirement.met(p / PER_METRE_MM, o / np.degrees(1.0))


@dataclass(frozen=True)
class CalibrationSummary:
    """One model (a Fig. 7 column) of one acquisition: fit, validation, requirement.

    Attributes
    ----------
    success : bool
    message : str
    fit_position_rms_mm, fit_orientation_rms_deg : float or None
        RMS of the error norms on the calibration data.
    validation : mapping of str to PoseStatistics
        Per validation set.
    meets_requirement : mapping of str to bool
        Largest norms within the requirement, per validation set.
    """

    success: bool
    message: str
    fit_position_rms_mm: Number
    fit_orientation_rms_deg: Number
    validation: Mapping[str, PoseStatistics]
    meets_requirement: Mapping[str, bool]

    def to_json(self) -> dict[str, object]:
        """The ``methods[col]`` entry of ``study.json``."""
        return {
            "success": self.success,
            "message": self.message,
            "fit": {
                "position_rms_mm": self.fit_position_rms_mm,
                "orientation_rms_deg": self.fit_orientation_rms_deg,
            },
            "validation": {vs: st.to_json() for vs, st in self.validation.items()},
            "meets_requirement": dict(self.meets_requirement),
        }


def calibration_summary(
    requirement: Requirement, cal: Calibration, sets: Iterable[str]
) -> CalibrationSummary:
    """:class:`CalibrationSummary` of a calibration on the given validation sets."""
    val = {vs: pose_statistics(cal.errors[vs]) for vs in sets}
    fit = cal.fit_errors
    return CalibrationSummary(
        success=bool(cal.success),
        message=cal.message,
        fit_position_rms_mm=finite(
            np.sqrt(np.mean(np.sum(fit[:, :3] ** 2, axis=1))) * PER_METRE_MM
        ),
        fit_orientation_rms_deg=finite(
            np.degrees(np.sqrt(np.mean(np.sum(fit[:, 3:] ** 2, axis=1))))
        ),
        validation=val,
        meets_requirement={vs: _meets(requirement, st) for vs, st in val.items()},
    )
