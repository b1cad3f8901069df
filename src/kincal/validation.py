"""Validation: pose-error statistics, ISO 9283-style accuracy/repeatability, the eq. 3 requirement.

* :func:`error_statistics` summarises pose errors ``(dp, dphi)`` (paper eq. 15-16, from
  :func:`kincal.spatial.pose_error`): per-pose position and orientation norms (mean, RMS, P95,
  max) and per-axis mean and standard deviation.
* :func:`pose_accuracy_repeatability` computes pose accuracy AP and repeatability RP in the
  manner of ISO 9283 (sec. 7.2-7.3) from repeated measurements at commanded poses. It follows
  the standard's formulas but is not a certified ISO 9283 test (the standard also prescribes
  the test poses, cycles, loads and speeds).
* :func:`allowed_orientation_error` is paper eq. 3: the needle orientation error a biopsy
  tolerates given the tumour radius, the needle length and the position error.

Everything is SI: metres and radians (:mod:`kincal.io.export` has the mm/deg display).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal.errors import InputError
from kincal.spatial import pose_error
from kincal.units import REQUIREMENT_POSITION

__all__ = [
    "ISO9283_LABEL",
    "ErrorStatistics",
    "PoseAccuracyRepeatability",
    "Requirement",
    "allowed_orientation_error",
    "error_statistics",
    "error_summary",
    "pose_accuracy_repeatability",
]

Array = NDArray[np.float64]

#: how results of :func:`pose_accuracy_repeatability` are labelled
ISO9283_LABEL = "ISO 9283-style pose accuracy and repeatability (not a certification)"


def _sample_std(x: Array, axis: int = 0) -> Array:
    """Sample standard deviation (ddof = 1); NaN where there is a single sample."""
    n = x.shape[axis]
    if n < 2:
        return np.full(np.delete(x.shape, axis), np.nan)
    return np.asarray(np.std(x, axis=axis, ddof=1))


def _finite_array(x: ArrayLike, name: str, shape_tail: tuple[int, ...]) -> Array:
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"expected numbers, got {type(x).__name__}", key=name) from None
    nd = 1 + len(shape_tail)
    if arr.ndim != nd or arr.shape[1:] != shape_tail or arr.shape[0] < 1:
        want = ", ".join(["N", *map(str, shape_tail)])
        raise InputError(f"expected shape ({want}) with N >= 1, got {arr.shape}", key=name)
    bad = ~np.isfinite(arr.reshape(arr.shape[0], -1)).all(axis=1)
    if bad.any():
        rows = np.nonzero(bad)[0]
        raise InputError(
            f"every value must be finite; row(s) {rows[:10].tolist()} are not", key=name
        )
    return arr


# -- error statistics -----------------------------------------------------------------------
@dataclass(frozen=True)
class ErrorStatistics:
    """Summary of pose errors ``(dp, dphi)``, SI units [m, rad].

    Attributes
    ----------
    n : int
        Number of poses.
    position_norm, orientation_norm : ndarray, shape (N,)
        Per-pose ``||dp||`` [m] and ``||dphi||`` [rad] (the rotation angle of the error).
    position_mean, position_rms, position_p95, position_max : float
        Of ``position_norm`` [m]; P95 is the 95th percentile with linear interpolation.
    orientation_mean, orientation_rms, orientation_p95, orientation_max : float
        Of ``orientation_norm`` [rad].
    axis_mean, axis_std : ndarray, shape (6,)
        Mean and sample standard deviation (ddof = 1; NaN for one pose) of each component
        ``dx, dy, dz`` [m], ``dphi_x, dphi_y, dphi_z`` [rad].
    """

    n: int
    position_norm: Array
    orientation_norm: Array
    position_mean: float
    position_rms: float
    position_p95: float
    position_max: float
    orientation_mean: float
    orientation_rms: float
    orientation_p95: float
    orientation_max: float
    axis_mean: Array
    axis_std: Array

    def to_dict(self) -> dict[str, Any]:
        """The summary (not the per-pose norms) as plain floats, SI units."""
        out: dict[str, Any] = {"n": self.n}
        for part, unit in (("position", "m"), ("orientation", "rad")):
            for k in ("mean", "rms", "p95", "max"):
                out[f"{part}_{k}_{unit}"] = float(getattr(self, f"{part}_{k}"))
        keys = ("x_m", "y_m", "z_m", "rx_rad", "ry_rad", "rz_rad")
        out["axis_mean"] = {k: float(v) for k, v in zip(keys, self.axis_mean, strict=True)}
        out["axis_std"] = {k: float(v) for k, v in zip(keys, self.axis_std, strict=True)}
        return out


def _norm_summary(v: Array) -> tuple[float, float, float, float]:
    """Mean, RMS, 95th percentile (linear interpolation) and maximum of per-pose norms."""
    return (float(np.mean(v)), float(np.sqrt(np.mean(v**2))),
            float(np.percentile(v, 95.0)), float(np.max(v)))  # fmt: skip


def error_summary(errors: Array, has_orientation: bool = True) -> dict[str, Any]:
    """JSON summary of pose errors: per-pose position [m] and orientation [rad] norms.

    ``{"position_m": {"mean", "rms", "p95", "max"}, "orientation_rad": {...}}`` (orientation
    only with ``has_orientation``), the statistics of :func:`error_statistics`; a non-finite
    value (a failed fit) is ``None``.
    """
    out: dict[str, Any] = {}
    parts = [("position_m", errors[:, :3])]
    if has_orientation:
        parts.append(("orientation_rad", errors[:, 3:]))
    for key, e in parts:
        values = _norm_summary(np.linalg.norm(e, axis=1))
        out[key] = {
            k: (v if np.isfinite(v) else None)
            for k, v in zip(("mean", "rms", "p95", "max"), values, strict=True)
        }
    return out


def error_statistics(errors: ArrayLike) -> ErrorStatistics:
    """Statistics of pose errors, as :func:`kincal.spatial.pose_error` returns them.

    Parameters
    ----------
    errors : array_like, shape (N, 6)
        ``(dp [m], dphi [rad])`` per pose (paper eq. 15-16).

    Returns
    -------
    ErrorStatistics
    """
    e = _finite_array(errors, "errors", (6,))
    pn = np.linalg.norm(e[:, :3], axis=1)
    on = np.linalg.norm(e[:, 3:], axis=1)
    p, o = _norm_summary(pn), _norm_summary(on)
    return ErrorStatistics(
        n=int(e.shape[0]), position_norm=pn, orientation_norm=on,
        position_mean=p[0], position_rms=p[1], position_p95=p[2], position_max=p[3],
        orientation_mean=o[0], orientation_rms=o[1], orientation_p95=o[2], orientation_max=o[3],
        axis_mean=np.mean(e, axis=0), axis_std=_sample_std(e),
    )  # fmt: skip


# -- ISO 9283-style AP / RP -----------------------------------------------------------------
@dataclass(frozen=True)
class PoseAccuracyRepeatability:
    """ISO 9283-style pose accuracy (AP) and repeatability (RP), one row per commanded pose.

    Positions follow ISO 9283 sec. 7.2.1 and 7.2.2; orientations use, for the angles
    ``a, b, c`` about the base axes x, y, z, the components of the base-frame rotation vector
    ``log(R_attained R_commanded^T)`` (kincal's pose error, paper eq. 15-16), so the commanded
    angles are 0 and angles never wrap; for the small deviations of a repeatability test they
    agree with differences of RPY angles to first order.

    Attributes
    ----------
    pose_ids : ndarray, shape (M,)
        The distinct pose ids, sorted.
    n : ndarray of int, shape (M,)
        Measurements per pose.
    ap_xyz : ndarray, shape (M, 3)
        ``AP_x, AP_y, AP_z``: mean attained minus commanded position [m].
    ap_p : ndarray, shape (M,)
        ``AP_P = ||ap_xyz||`` [m].
    l_mean, s_l : ndarray, shape (M,)
        Mean and sample standard deviation (ddof = 1) of the distances ``l_j`` of the attained
        positions to their mean [m].
    rp_l : ndarray, shape (M,)
        ``RP_l = l_mean + 3 s_l`` [m].
    ap_abc : ndarray, shape (M, 3)
        ``AP_a, AP_b, AP_c``: mean attained minus commanded angle [rad].
    s_abc : ndarray, shape (M, 3)
        Sample standard deviations (ddof = 1) of ``a, b, c`` [rad].
    rp_abc : ndarray, shape (M, 3)
        ``RP_a, RP_b, RP_c = 3 s_abc``: the half-widths of ``+-3 S`` [rad].
    """

    pose_ids: NDArray[Any]
    n: NDArray[np.int64]
    ap_xyz: Array
    ap_p: Array
    l_mean: Array
    s_l: Array
    rp_l: Array
    ap_abc: Array
    s_abc: Array
    rp_abc: Array

    label = ISO9283_LABEL

    def to_dict(self) -> dict[str, Any]:
        """Plain lists per pose, SI units [m, rad], with the label."""
        poses = []
        for k in range(len(self.pose_ids)):
            pid = self.pose_ids[k]
            poses.append({
                "pose_id": pid.item() if isinstance(pid, np.generic) else pid,
                "n": int(self.n[k]),
                "AP_P_m": float(self.ap_p[k]),
                "AP_xyz_m": self.ap_xyz[k].tolist(),
                "RP_l_m": float(self.rp_l[k]),
                "AP_abc_rad": self.ap_abc[k].tolist(),
                "RP_abc_rad": self.rp_abc[k].tolist(),
            })  # fmt: skip
        return {"label": self.label, "poses": poses}


def _show_id(v: Any) -> str:
    return repr(v.item() if isinstance(v, np.generic) else v)


def _check_transforms(T: ArrayLike, name: str) -> Array:
    arr = _finite_array(T, name, (4, 4))
    R = arr[:, :3, :3]
    err = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
    bottom = np.abs(arr[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1)
    bad = (err > 1e-6) | (bottom > 0.0) | (np.linalg.det(R) <= 0)
    if bad.any():
        rows = np.nonzero(bad)[0]
        raise InputError(f"row(s) {rows[:10].tolist()} are not rigid transforms", key=name)
    return arr


def pose_accuracy_repeatability(
    T_commanded: ArrayLike,
    T_attained: ArrayLike,
    pose_id: ArrayLike,
    *,
    tol: float = 1e-9,
) -> PoseAccuracyRepeatability:
    """ISO 9283-style AP and RP from repeated measurements at commanded poses.

    For each commanded pose c with attained poses j = 1..n (grouped by ``pose_id``), with
    ``dp_j = p_j - p_c`` and ``(a_j, b_j, c_j) = log(R_j R_c^T)`` (base frame):

    * ``AP_x,y,z = mean(dp_j)``, ``AP_P = ||AP_x,y,z||`` (distance of the barycentre of the
      attained positions to the commanded position);
    * ``l_j = ||dp_j - mean(dp)||``, ``RP_l = mean(l_j) + 3 S_l`` with ``S_l`` the sample
      standard deviation (ddof = 1) of ``l_j``;
    * ``AP_a,b,c = mean(a_j, b_j, c_j)``, ``RP_a,b,c = 3 S_a,b,c`` (reported as +- that).

    Labelled "ISO 9283-style": the formulas of the standard, not a certified test.

    Parameters
    ----------
    T_commanded : array_like, shape (N, 4, 4) or (M, 4, 4)
        The commanded pose of every measurement (rows with one id must agree to ``tol``), or
        one per distinct id in sorted id order [m].
    T_attained : array_like, shape (N, 4, 4)
        The measured (attained) poses [m].
    pose_id : array_like, shape (N,)
        Which commanded pose each measurement belongs to (ints or strings).
    tol : float
        Agreement required of the commanded poses of one id [m, rad].

    Returns
    -------
    PoseAccuracyRepeatability
    """
    Ta = _check_transforms(T_attained, "T_attained")
    N = Ta.shape[0]
    ids = np.asarray(pose_id)
    if ids.shape != (N,):
        raise InputError(f"expected shape ({N},) (one per attained pose), got {ids.shape}",
                         key="pose_id")  # fmt: skip
    if ids.dtype.kind == "f" and not np.all(np.isfinite(ids)):
        raise InputError("every id must be finite", key="pose_id")
    if ids.dtype.kind not in "iufUSO":
        raise InputError(f"expected integer or string ids, got dtype {ids.dtype}", key="pose_id")
    uniq, inverse, counts = np.unique(ids, return_inverse=True, return_counts=True)
    Tc = _check_transforms(T_commanded, "T_commanded")
    M = uniq.shape[0]
    if Tc.shape[0] == N:
        per_row = Tc
        first = np.zeros(M, dtype=np.int64)
        for k in range(M):
            first[k] = np.flatnonzero(inverse == k)[0]
        dev = pose_error(per_row, per_row[first][inverse])
        worst = np.maximum(np.linalg.norm(dev[:, :3], axis=1), np.linalg.norm(dev[:, 3:], axis=1))
        if np.any(worst > tol):
            r = int(np.argmax(worst))
            raise InputError(
                f"row {r} (pose_id {_show_id(ids[r])}) differs from the first commanded pose of its id "
                f"by {worst[r]:.3g} (tol {tol:g})",
                key="T_commanded",
            )
    elif Tc.shape[0] == M:
        per_row = Tc[inverse]
    else:
        raise InputError(
            f"expected {N} rows (one per measurement) or {M} (one per distinct pose_id), got "
            f"{Tc.shape[0]}",
            key="T_commanded",
        )
    few = uniq[counts < 2]
    if few.size:
        raise InputError(
            f"pose_id {_show_id(few[0])} has a single measurement (of {few.size} such); RP needs "
            "at least 2 per pose",
            key="pose_id",
        )
    e = pose_error(Ta, per_row)
    ap_xyz = np.zeros((M, 3))
    l_mean = np.zeros(M)
    s_l = np.zeros(M)
    ap_abc = np.zeros((M, 3))
    s_abc = np.zeros((M, 3))
    for k in range(M):
        g = e[inverse == k]
        ap_xyz[k] = np.mean(g[:, :3], axis=0)
        lj = np.linalg.norm(g[:, :3] - ap_xyz[k], axis=1)
        l_mean[k] = np.mean(lj)
        s_l[k] = np.std(lj, ddof=1)
        ap_abc[k] = np.mean(g[:, 3:], axis=0)
        s_abc[k] = np.std(g[:, 3:], axis=0, ddof=1)
    return PoseAccuracyRepeatability(
        pose_ids=uniq, n=counts.astype(np.int64), ap_xyz=ap_xyz,
        ap_p=np.linalg.norm(ap_xyz, axis=1), l_mean=l_mean, s_l=s_l, rp_l=l_mean + 3.0 * s_l,
        ap_abc=ap_abc, s_abc=s_abc, rp_abc=3.0 * s_abc,
    )  # fmt: skip


# -- paper eq. 3 ----------------------------------------------------------------------------
def allowed_orientation_error(
    tumor_radius: float, needle_length: float, position_error_xyz: ArrayLike
) -> Array:
    """The needle orientation error a biopsy tolerates, paper eq. 3 (sec. 2.4) [rad].

    ``dphi_Y = dphi_Z = 2 arcsin((r_t - d) / (2 sqrt(2) l_max))`` with ``d = ||position
    error||``: the worst case of Fig. 4, where the needle tip, inserted to ``l_max``, must stay
    inside a tumour of radius ``r_t``. With ``r_t = 5 mm``, ``l_max = 200 mm`` and a position
    error of ``(1, 1, 1) mm`` this is 0.66 deg (the paper's figure).

    Parameters
    ----------
    tumor_radius : float
        ``r_t`` [m], > 0.
    needle_length : float
        ``l_max``, the maximum insertion length [m], > 0.
    position_error_xyz : array_like, shape (..., 3)
        End-effector position error ``(d_x, d_y, d_z)`` at the puncture point [m].

    Returns
    -------
    ndarray, shape (...)
        Allowed orientation error about Y and Z [rad] (0-d for one position error; use
        ``float()``).

    Raises
    ------
    InputError
        Non-positive or non-finite inputs, or ``d >= r_t`` (no orientation error is allowed at
        all: the position error alone leaves the tumour).
    """
    r = float(tumor_radius)
    lmax = float(needle_length)
    if not (np.isfinite(r) and r > 0):
        raise InputError(f"expected a finite radius > 0 [m], got {tumor_radius!r}",
                         key="tumor_radius")  # fmt: skip
    if not (np.isfinite(lmax) and lmax > 0):
        raise InputError(f"expected a finite length > 0 [m], got {needle_length!r}",
                         key="needle_length")  # fmt: skip
    p = np.asarray(position_error_xyz, dtype=np.float64)
    if p.ndim == 0 or p.shape[-1] != 3:
        raise InputError(f"expected shape (..., 3), got {p.shape}", key="position_error_xyz")
    if not np.all(np.isfinite(p)):
        raise InputError("every value must be finite", key="position_error_xyz")
    d = np.linalg.norm(p, axis=-1)
    if np.any(d >= r):
        raise InputError(
            f"position error {float(np.max(d)):.6g} m >= tumour radius {r:.6g} m: the requirement "
            "cannot be met whatever the orientation error",
            key="position_error_xyz",
        )
    x = (r - d) / (2.0 * np.sqrt(2.0) * lmax)
    if np.any(x > 1.0):
        raise InputError(
            f"(r_t - d) / (2 sqrt(2) l_max) = {float(np.max(x)):.6g} > 1: eq. 3 needs "
            "l_max >= r_t / (2 sqrt 2)",
            key="needle_length",
        )
    return np.asarray(2.0 * np.arcsin(x))


@dataclass(frozen=True)
class Requirement:
    """The biopsy accuracy requirement of sec. 2.4 and eq. 3.

    The position limit is ``max(position_error_xyz)`` (1 mm, the paper's ``d_x = d_y = d_z``)
    and the orientation limit is eq. 3 at that position error (0.66 deg). Both are checked
    on the *norms* of the position and orientation errors, which is stricter than the
    paper's per-axis reading.

    Attributes
    ----------
    tumor_radius : float
        ``r_t`` [m] (0.5 mL tumour: 5 mm).
    needle_length : float
        ``l_max`` [m] (0.2 m).
    position_error_xyz : tuple of 3 float
        ``(d_x, d_y, d_z)`` [m] (1 mm each).
    """

    tumor_radius: float = 5e-3
    needle_length: float = 0.2
    position_error_xyz: tuple[float, float, float] = (
        REQUIREMENT_POSITION,
        REQUIREMENT_POSITION,
        REQUIREMENT_POSITION,
    )

    @property
    def position_limit(self) -> float:
        """Position limit [m]."""
        return float(max(self.position_error_xyz))

    @property
    def orientation_limit(self) -> float:
        """Orientation limit from eq. 3 [rad]."""
        return float(
            allowed_orientation_error(
                self.tumor_radius, self.needle_length, np.asarray(self.position_error_xyz)
            )
        )

    def met(self, position_max: float, orientation_max: float) -> bool:
        """True when both maxima are within the limits."""
        return bool(
            position_max <= self.position_limit and orientation_max <= self.orientation_limit
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain data (SI), with the derived limits."""
        d = asdict(self)
        d["position_limit"] = self.position_limit
        d["orientation_limit"] = self.orientation_limit
        return d
