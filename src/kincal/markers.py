"""Several markers or bodies per row: points or poses at unknown tool offsets, identified together.

A dataset with marker columns (``m1_x_m .. mK_z_m``, :attr:`kincal.dataset.Dataset.markers`)
measures ``K`` points per row, some occluded. Marker 1 is the tool point (the robot's
``tool_x, tool_y, tool_z``); marker ``k >= 2`` sits at an unknown offset ``p_k`` in the tool
frame, three nuisance parameters ``marker<k>_x, marker<k>_y, marker<k>_z`` [m] identified with
the robot's identified parameters (docs/conventions.md, "Several markers per row"). The model
of marker ``k`` in row ``i`` is

    ``x_ik = p_tool(q_i) + R_tool(q_i) p_k``        (``p_1 = 0``)

and its residual ``(m_ik - x_ik) / sigma_pos``; occluded cells give no residual (the row's
other markers still count). The Jacobian of a robot parameter ``c`` is the tool point's column
moved to the marker, ``dx/dc = J_p[:, c] - [R_tool p_k]_x J_phi[:, c]`` (``J`` of
:func:`kincal.jacobian.identification_jacobian`, rows ``(dp, dphi)``), and that of ``p_k`` is
``R_tool``.

Several full-pose bodies per row (``bodies``, the pose columns and ``b2_x_m ..``,
docs/conventions.md, "Several bodies per row") go through the same problem with a pose in
place of a point: body 1 is the tool frame; body ``k >= 2`` sits at an unknown 6-D offset
``T_tool_k = Trans(t_k) exp([phi_k]^)`` (six nuisance parameters ``body<k>_x .. body<k>_rz``,
the rotation a rotation vector), its model pose ``T_tool(q_i) T_tool_k`` and its residual the
weighted log-map pose error ``(dp / sigma_pos, log(R_meas R_model^T) / sigma_rot)`` of
eq. 15-16; a missing body gives no residual.

:func:`identify_markers` is a pipeline like :func:`kincal.identification.identify`: check;
start (closed-form base frame and marker offsets, :func:`initial_offsets`); identifiability at
the start; solve (``ols`` Gauss-Newton, ``opt1`` bounded, ``opt2`` Levenberg-Marquardt); rank,
first-order optimality and variance factor at the solution; standard errors. It returns a
:class:`MarkerCalibration`: the robot part as a :class:`~kincal.identification.CalibrationResult`
(its ``errors`` and ``residuals`` are per observation, one per visible marker cell) and the
marker offsets with their standard errors. :func:`identify_markers` runs no outlier test;
:func:`robust_identify_markers` leaves out the rows :func:`marker_outliers` names, and
:func:`bootstrap_markers` resamples rows.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any, Literal, cast

import numpy as np
from numpy.typing import NDArray
from scipy import special

from kincal._checks import choice, integer, number
from kincal.dataset import Dataset
from kincal.errors import IdentifiabilityError, InputError
from kincal.identification import (
    CORRELATION_WARNING,
    OUTLIER_MAX_FRACTION,
    STATUS_MESSAGES,
    Bootstrap,
    CalibrationResult,
)
from kincal.jacobian import identification_jacobian
from kincal.kinematics import forward_kinematics, link_frames
from kincal.model import Robot
from kincal.observability import RANK_RTOL, Identifiability, analyze_columns, keep_order
from kincal.registration import register_points
from kincal.spatial import (
    exp_so3,
    log_so3,
    pose_error,
    right_jacobian_inv_so3,
    rpy_zyx_from_matrix,
    transform_from_rotation_translation,
)
from kincal.units import SIGMA_POS, SIGMA_ROT

__all__ = [
    "BODY_SPAN_RAD",
    "MARKER_METHODS",
    "MARKER_OUTLIER_ALPHA",
    "MARKER_OUTLIER_MAX_FRACTION",
    "MARKER_SPAN_M",
    "MIN_MARKER_ROWS",
    "MarkerCalibration",
    "MarkerOutliers",
    "MarkerProblem",
    "body_parameter_names",
    "bootstrap_markers",
    "identify_markers",
    "initial_offsets",
    "marker_outliers",
    "marker_parameter_names",
    "offset_transforms",
    "robust_identify_markers",
]

Array = NDArray[np.float64]
Status = Literal["converged", "max_iterations", "not_converged", "rank_deficient",
                 "numerical_failure"]  # fmt: skip
MARKER_METHODS: tuple[str, ...] = ("ols", "opt1", "opt2")
#: OPT1's interval of a marker offset: its closed-form start +- this [m]
MARKER_SPAN_M = 0.05
#: OPT1's interval of a body's offset rotation (each rotation-vector component): start +- this [rad]
BODY_SPAN_RAD = math.radians(20.0)
#: a marker seen in fewer rows than this is named in a warning
MIN_MARKER_ROWS = 3
#: OLS tries this many growing dampings of a step that raises the cost
_DAMPING_TRIES = 12


def marker_parameter_names(n_markers: int) -> tuple[str, ...]:
    """``marker2_x, marker2_y, marker2_z, ..., marker<K>_z``: the offsets of markers 2..K."""
    return tuple(f"marker{k}_{s}" for k in range(2, n_markers + 1) for s in "xyz")


def _skew(v: Array) -> Array:
    """Skew matrices (M, 3, 3) of vectors (M, 3): ``skew(v) @ w = v x w``."""
    S = np.zeros((*v.shape[:-1], 3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def body_parameter_names(n_bodies: int) -> tuple[str, ...]:
    """``body2_x, body2_y, body2_z, body2_rx, body2_ry, body2_rz, ..``: offsets of bodies 2..K."""
    return tuple(f"body{k}_{s}" for k in range(2, n_bodies + 1)
                 for s in ("x", "y", "z", "rx", "ry", "rz"))  # fmt: skip


def offset_transforms(offsets: Array) -> Array:
    """Body offsets (K, 6) ``[x, y, z, rx, ry, rz]`` as transforms ``T_tool_body`` (K, 4, 4).

    ``T = Trans(x, y, z) exp([rx, ry, rz]^)``: the rotation part is a rotation vector (axis times
    angle [rad]), not RPY, so that a body may sit at any orientation on the tool without a
    gimbal lock (docs/conventions.md, "Several bodies per row").
    """
    o = np.asarray(offsets, dtype=np.float64)
    out: Array = transform_from_rotation_translation(exp_so3(o[:, 3:]), o[:, :3])
    return out


def _left_jacobian(phi: Array) -> Array:
    """Left Jacobian of SO(3) (M, 3, 3): ``exp(phi + d) = exp(Jl(phi) d) exp(phi)`` to first order."""
    t = np.linalg.norm(phi, axis=-1)
    S = _skew(phi)
    small = t < 1e-5
    ts = np.where(small, 1.0, t)
    a = np.where(small, 0.5 - t**2 / 24.0, (1.0 - np.cos(ts)) / ts**2)
    b = np.where(small, 1.0 / 6.0 - t**2 / 120.0, (ts - np.sin(ts)) / ts**3)
    out: Array = np.eye(3) + a[:, None, None] * S + b[:, None, None] * (S @ S)
    return out


class MarkerProblem:
    """The stacked, weighted problem of several points or several poses per row (pure functions
    of the parameter vector).

    With ``markers`` (points): the vector is ``x = [robot's identified parameters, p_2, ..,
    p_K]`` [m, rad], each ``p_k`` a marker offset in the tool frame; three residual rows per
    visible marker. With ``bodies`` (poses): ``x = [robot's, o_2, .., o_K]``, each ``o_k =
    [x, y, z, rx, ry, rz]`` a body offset from the tool frame (:func:`offset_transforms`); six
    residual rows per measured body, the log-map pose error of eq. 15-16. The robot's
    parameters are in its identify-mask order (``robot.identified_names``).

    Parameters
    ----------
    robot : Robot
        Its identify mask says which robot parameters are unknown; its values are the point of
        the non-identified ones.
    dataset : Dataset
        With ``markers`` (N, K, 3) or ``bodies`` (N, K, 4, 4).
    sigma_pos : float
        Position noise std of one coordinate [m].
    sigma_rot : float
        Orientation noise std of one rotation-vector component [rad] (bodies only).
    """

    def __init__(
        self, robot: Robot, dataset: Dataset, sigma_pos: float, sigma_rot: float = SIGMA_ROT
    ) -> None:
        if dataset.markers is None and dataset.bodies is None:
            raise InputError("the dataset has neither marker columns (m1_x_m ..) nor body "
                             "columns (b2_x_m ..)", key="dataset")  # fmt: skip
        if dataset.n_joints != robot.n_joints:
            raise InputError(f"dataset has {dataset.n_joints} joints, the model {robot.name!r} "
                             f"{robot.n_joints}", key="dataset")  # fmt: skip
        self.robot = robot
        self.data = dataset
        self.kind: Literal["points", "poses"] = "points" if dataset.bodies is None else "poses"
        self.K = dataset.n_markers if dataset.bodies is None else dataset.n_bodies
        self.n_offset = 3 if self.kind == "points" else 6
        self.full0 = robot.parameters
        self.mask = robot.identify_mask.copy()
        self.P = int(self.mask.sum())
        self.names = robot.identified_names + (
            marker_parameter_names(self.K) if self.kind == "points"
            else body_parameter_names(self.K)
        )  # fmt: skip
        if dataset.bodies is None:
            assert dataset.markers is not None
            seen = np.isfinite(dataset.markers).all(axis=2)
            self.row, self.marker = (a.astype(np.intp) for a in np.nonzero(seen))
            self.measured: Array = dataset.markers[self.row, self.marker]
            self.weights: Array = np.full(3, 1.0 / sigma_pos)
        else:
            seen = np.isfinite(dataset.bodies).all(axis=(2, 3))
            self.row, self.marker = (a.astype(np.intp) for a in np.nonzero(seen))
            self.measured = dataset.bodies[self.row, self.marker]  # (M, 4, 4)
            self.weights = np.array([1.0 / sigma_pos] * 3 + [1.0 / sigma_rot] * 3)
        #: the position weight ``1 / sigma_pos`` (the weight of every row for points)
        self.w = 1.0 / sigma_pos
        self.n_obs = int(self.row.size)
        self.rows_per_observation = self.n_offset

    def model(self, x: Array) -> Robot:
        """The robot at parameter vector ``x`` (offsets left out)."""
        p = self.full0.copy()
        p[self.mask] = x[: self.P]
        return self.robot.with_parameters(p)

    def offsets(self, x: Array) -> Array:
        """Offsets (K, 3) of the markers or (K, 6) of the bodies in the tool frame [m, rad]; row 0
        (marker 1 / body 1, the tool itself) is 0."""
        c = self.n_offset
        return np.vstack([np.zeros((1, c)), x[self.P :].reshape(self.K - 1, c)])

    def points(self, x: Array) -> Array:
        """Model points of the observations (M, 3) [m] (with bodies: the body origins)."""
        T = forward_kinematics(self.model(x), self.data.q)[self.row]
        v = np.einsum("mij,mj->mi", T[:, :3, :3], self.offsets(x)[self.marker, :3])
        out: Array = T[:, :3, 3] + v
        return out

    def poses(self, x: Array) -> Array:
        """Model poses of the observed bodies (M, 4, 4) [m] (bodies only)."""
        T = forward_kinematics(self.model(x), self.data.q)[self.row]
        out: Array = T @ offset_transforms(self.offsets(x))[self.marker]
        return out

    def errors(self, x: Array) -> Array:
        """Measured minus model per observation: points (M, 3) [m], poses (M, 6) ``(dp, dphi)``
        [m, rad] (eq. 15-16, log map)."""
        if self.kind == "poses":
            return pose_error(self.measured, self.poses(x))
        out: Array = self.measured - self.points(x)
        return out

    def residuals(self, x: Array) -> Array:
        """Weighted residuals (3 M,) or (6 M,), observation-major."""
        r: Array = (self.errors(x) * self.weights).ravel()
        return r

    def point_jacobian(self, x: Array) -> Array:
        """Jacobian of the model points (M, 3, P + 3 (K - 1)) [m per unit] (markers)."""
        return self.model_jacobian(x)

    def model_jacobian(self, x: Array) -> Array:
        """Jacobian of the model points (M, 3, P + 3 (K - 1)) or of the model body poses
        (M, 6, P + 6 (K - 1)), rows ``(dp, dphi)`` in the base frame as
        :func:`~kincal.jacobian.identification_jacobian`'s.

        A robot column is the tool's moved to the point or body origin ``v = R_tool t_k``,
        ``dp = J_p - [v]x J_phi``, ``dphi = J_phi``; an offset translation's is ``dp = R_tool``;
        a body's rotation vector ``phi_k``'s is ``dphi = R_tool Jl(phi_k)`` (``Jl`` the left
        Jacobian of SO(3)), ``dp = 0``.
        """
        robot = self.model(x)
        q = self.data.q
        T = forward_kinematics(robot, q)[self.row]
        J = identification_jacobian(robot, q)[self.row]  # (M, 6, P): (dp, dphi) of the tool
        off = self.offsets(x)
        R = T[:, :3, :3]
        v = np.einsum("mij,mj->mi", R, off[self.marker, :3])
        c = self.n_offset
        out = np.zeros((self.n_obs, c, self.P + c * (self.K - 1)))
        out[:, :3, : self.P] = J[:, :3, :] - _skew(v) @ J[:, 3:, :]
        if c == 6:
            out[:, 3:, : self.P] = J[:, 3:, :]
        for k in range(1, self.K):
            at = self.marker == k
            col = self.P + c * (k - 1)
            out[at, :3, col : col + 3] = R[at]
            if c == 6:
                out[at, 3:, col + 3 : col + 6] = R[at] @ _left_jacobian(off[k : k + 1, 3:])
        return out

    def residuals_and_jacobian(self, x: Array) -> tuple[Array, Array]:
        """Weighted residuals (M c,) and their Jacobian (M c, P + c (K - 1)), ``c`` = 3 / 6.

        For poses the orientation rows are those of the log-map error,
        ``d log(R_meas R_model^T) = -Jr^-1(e_phi) dphi_model``.
        """
        J = self.model_jacobian(x)
        e = self.errors(x)
        if self.kind == "poses":
            J[:, 3:, :] = right_jacobian_inv_so3(e[:, 3:]) @ J[:, 3:, :]
        r: Array = (e * self.weights).ravel()
        Jr = (-self.weights[None, :, None] * J).reshape(r.size, -1)
        return r, Jr


# ----------------------------------------------------------------------------------------
# closed-form start
def _params_from_T(T: Array) -> Array:
    return np.concatenate([T[:3, 3], rpy_zyx_from_matrix(T[:3, :3])])


def initial_offsets(robot: Robot, dataset: Dataset, *, iterations: int = 8) -> tuple[Robot, Array]:
    """Closed-form start: the base frame (when all of ``base_*`` is identified), the tool
    (``tool_x, tool_y, tool_z`` when they are identified; with bodies also ``tool_rx .. tool_rz``)
    and the offsets of markers or bodies 2..K.

    Each point's position in the flange frame (a marker, or a body's origin) is the linear
    least-squares solution of ``R_F,i w_k = m_ik - p_F,i`` over its visible rows (flange pose
    ``F`` of the current model); marker/body 1 gives the tool translation, point ``k >= 2`` its
    offset ``R_tool^T (w_k - t_tool)``. With the base identified, a Kabsch registration of the
    model points onto the measured ones and the least squares alternate ``iterations`` times.
    A body's orientation in the flange frame is the rotation nearest (SVD) to the mean of
    ``R_F,i^T R_ik`` over its rows; body 1's is the tool rotation (when identified), body
    ``k``'s offset rotation ``R_tool^T R_F,k`` (as a rotation vector).

    Returns
    -------
    (Robot, ndarray (K, 3) or (K, 6))
        The robot with the started frames, and the offsets [m, rad] (row 0 is 0).
    """
    if dataset.markers is None and dataset.bodies is None:
        raise InputError("the dataset has neither marker columns (m1_x_m ..) nor body columns "
                         "(b2_x_m ..)", key="dataset")  # fmt: skip
    n = robot.n_joints
    mask = robot.identify_mask
    base_all = bool(mask[5 * n : 5 * n + 6].all())
    tool_t = bool(mask[5 * n + 6 : 5 * n + 9].all())
    tool_r = bool(mask[5 * n + 9 : 5 * n + 12].all())
    B = dataset.bodies
    M = dataset.markers if B is None else B[:, :, :3, 3]
    assert M is not None
    K = M.shape[1]
    seen: NDArray[np.bool_] = np.all(np.isfinite(M), axis=2)
    offsets = np.zeros((K, 3))
    r = robot
    for _ in range(iterations if base_all else 1):
        if base_all:
            T = forward_kinematics(r, dataset.q)
            model_pts = T[:, None, :3, 3] + np.einsum("nij,kj->nki", T[:, :3, :3], offsets)
            reg = register_points(model_pts[seen], M[seen])
            G = np.eye(4)
            G[:3, :3] = reg.R
            G[:3, 3] = reg.t
            r = r.with_base(_params_from_T(G @ r.T_base_0))
        F = link_frames(r, dataset.q)[:, -1]
        w = np.zeros((K, 3))
        for k in range(K):
            rows = seen[:, k]
            if not rows.any():
                continue
            A = F[rows, :3, :3].reshape(-1, 3)
            b = (M[rows, k] - F[rows, :3, 3]).reshape(-1)
            w[k] = np.linalg.lstsq(A, b, rcond=None)[0]
        tool = r.tool.copy()
        if tool_t and seen[:, 0].any():
            tool[:3] = w[0]
            r = r.with_tool(tool)
        R_tool = r.T_n_tool[:3, :3]
        for k in range(1, K):
            if seen[:, k].any():
                offsets[k] = R_tool.T @ (w[k] - r.tool[:3])
    if B is None:
        return r, offsets
    # the bodies' orientations in the flange frame: chordal means of R_F^T R_meas
    F = link_frames(r, dataset.q)[:, -1]
    R_flange = np.tile(np.eye(3), (K, 1, 1))
    for k in range(K):
        rows = seen[:, k]
        if rows.any():
            A = np.einsum("nji,njk->ik", F[rows, :3, :3], B[rows, k, :3, :3])
            U, _, Vt = np.linalg.svd(A)
            R_flange[k] = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    if tool_r and seen[:, 0].any():
        r = r.with_tool(np.r_[r.tool[:3], rpy_zyx_from_matrix(R_flange[0])])
    R_tool = r.T_n_tool[:3, :3]
    out = np.zeros((K, 6))
    for k in range(1, K):
        if seen[:, k].any():
            out[k, :3] = R_tool.T @ (w[k] - r.tool[:3])
            out[k, 3:] = log_so3(R_tool.T @ R_flange[k])
    return r, out


# ----------------------------------------------------------------------------------------
# solvers (scaled variables z = x * scale)
def _lowers(prob: MarkerProblem, x: Array, cost: float) -> bool:
    r = prob.residuals(x)
    return bool(np.all(np.isfinite(r)) and float(r @ r) <= cost * (1.0 + 1e-9))


def _gn_step(r: Array, J: Array, scale: Array) -> Array:
    dz, *_ = np.linalg.lstsq(J / scale, -r, rcond=None)
    return np.asarray(dz / scale)


def _solve_ols(
    prob: MarkerProblem, x0: Array, scale: Array, max_iter: int, xtol: float
) -> tuple[Array, str, int]:
    """Gauss-Newton with minimum-norm steps; a step that raises the cost is Levenberg-damped."""
    x = x0.copy()
    for it in range(1, max_iter + 1):
        r, J = prob.residuals_and_jacobian(x)
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(J))):
            return x, "numerical_failure", it
        dx = _gn_step(r, J, scale)
        if np.linalg.norm(dx * scale) <= xtol * (1.0 + np.linalg.norm((x + dx) * scale)):
            return x + dx, "converged", it
        cost = float(r @ r)
        if not _lowers(prob, x + dx, cost):
            Js = J / scale
            A, g = Js.T @ Js, Js.T @ r
            lam = 1e-6 * float(np.max(np.diag(A)))
            for _ in range(_DAMPING_TRIES):
                dx = np.asarray(np.linalg.solve(A + lam * np.eye(A.shape[0]), -g) / scale)
                if _lowers(prob, x + dx, cost):
                    break
                lam *= 10.0
            else:
                return x, "not_converged", it
        x = x + dx
    return x, "max_iterations", max_iter


def _solve_scipy(
    prob: MarkerProblem, x0: Array, scale: Array, max_iter: int, xtol: float,
    bounds: tuple[Array, Array] | None,
) -> tuple[Array, str, int]:  # fmt: skip
    """``opt1`` (trust-region reflective within ``bounds``) or ``opt2`` (Levenberg-Marquardt)."""
    cache: dict[str, Any] = {}

    def evaluate(z: Array) -> tuple[Array, Array]:
        if cache.get("key") != z.tobytes():
            r, J = prob.residuals_and_jacobian(z / scale)
            cache.update(key=z.tobytes(), r=r, J=J / scale)
        return cache["r"], cache["J"]

    kwargs: dict[str, Any] = {"method": "lm"}
    if bounds is not None:
        kwargs = {"method": "trf", "bounds": (bounds[0] * scale, bounds[1] * scale)}
    from scipy import optimize  # OPT1 / OPT2 only: scipy.optimize takes ~0.5 s to import

    res = optimize.least_squares(
        lambda z: evaluate(z)[0], x0 * scale, jac=lambda z: evaluate(z)[1], xtol=xtol,
        ftol=1e-15, gtol=1e-15, max_nfev=max_iter, **kwargs,
    )  # fmt: skip
    status = "converged" if res.status > 0 else "max_iterations"
    if not np.all(np.isfinite(res.x)):
        status = "numerical_failure"
    return np.asarray(res.x / scale), status, int(res.nfev)


# ----------------------------------------------------------------------------------------
# result
@dataclass(frozen=True, eq=False)
class MarkerCalibration:
    """Result of :func:`identify_markers`.

    Attributes
    ----------
    result : CalibrationResult
        The robot part: ``robot`` (tool = marker 1), its identified ``names``, ``x``,
        ``standard_errors`` (the robot block of the joint covariance), ``identifiability`` of
        the whole stacked problem, and ``errors`` (M, 6) / ``residuals`` (3 M,) per observation
        (one per visible marker cell; orientation columns zero). ``errors_before`` is the
        nominal robot with the closed-form offsets.
    names : tuple of str
        Every identified parameter: the robot's, then ``marker2_x .. marker<K>_z``.
    x, standard_errors, standard_errors_formal : ndarray, shape (P + 3 (K - 1),)
        [m, rad]; scaled by the variance factor / from the declared sigma alone.
    covariance, correlation : ndarray, shape (P + 3 (K - 1), P + 3 (K - 1))
    offsets : ndarray, shape (K, 3)
        Marker offsets in the tool frame [m]; row 0 is marker 1, the tool point itself (0).
    offsets_start : ndarray, shape (K, 3)
        Their closed-form start [m].
    offset_standard_errors, offset_standard_errors_formal : ndarray, shape (K, 3)
        [m]; row 0 is 0 (marker 1 is the tool point by definition).
    observation_row, observation_marker : ndarray of int, shape (M,)
        Dataset row and marker (0-based) of each observation.
    n_markers : int
    kind : {"points", "poses"}
        ``"poses"`` for several bodies per row: then ``offsets`` and their standard errors are
        (K, 6) ``[x, y, z, rx, ry, rz]`` [m, rad] (:func:`offset_transforms`; row 0 is body 1,
        the tool frame), ``n_markers`` is the number of bodies K, ``observation_marker`` the
        body, ``result.errors`` (M, 6) the pose errors per measured body and ``names`` end in
        ``body2_x .. body<K>_rz``.
    """

    result: CalibrationResult
    names: tuple[str, ...]
    x: Array
    standard_errors: Array
    standard_errors_formal: Array
    covariance: Array
    correlation: Array
    offsets: Array
    offsets_start: Array
    offset_standard_errors: Array
    offset_standard_errors_formal: Array
    observation_row: NDArray[np.intp]
    observation_marker: NDArray[np.intp]
    n_markers: int
    kind: str = "points"

    @property
    def n_bodies(self) -> int:
        """Number of bodies per row (0 for markers)."""
        return self.n_markers if self.kind == "poses" else 0

    def offset_transforms(self) -> Array:
        """Body offsets as ``T_tool_body`` (K, 4, 4) [m] (bodies only; row 0 the identity)."""
        if self.kind != "poses":
            raise InputError("offset transforms are of body calibrations; markers are points",
                             key="kind")  # fmt: skip
        return offset_transforms(self.offsets)

    @property
    def robot(self) -> Robot:
        """The calibrated robot (its tool is marker 1)."""
        return self.result.robot

    @property
    def success(self) -> bool:
        """As the robot part's ``success``."""
        return self.result.success

    def body_table(self) -> list[dict[str, Any]]:
        """One entry per body: offset from the tool frame (translation [m], rotation vector and
        RPY [rad]) and the standard errors of ``[x, y, z, rx, ry, rz]``."""
        T = offset_transforms(self.offsets)
        return [
            {"body": k + 1, "offset_m": [float(v) for v in self.offsets[k, :3]],
             "offset_rotation_vector_rad": [float(v) for v in self.offsets[k, 3:]],
             "offset_rpy_zyx_rad": [float(v) for v in rpy_zyx_from_matrix(T[k, :3, :3])],
             "offset_start": [float(v) for v in self.offsets_start[k]],
             "standard_error": [float(v) for v in self.offset_standard_errors[k]],
             "standard_error_formal": [float(v) for v in self.offset_standard_errors_formal[k]],
             "observations": int(np.count_nonzero(self.observation_marker == k)),
             "note": "the tool frame (tool_x .. tool_rz of the model)" if k == 0 else
             "a measurement fixture on the tool, not part of the controller model"}
            for k in range(self.n_markers)
        ]  # fmt: skip

    def marker_table(self) -> list[dict[str, Any]]:
        """One entry per marker: offset in the tool frame and its standard errors [m] (for
        bodies: :meth:`body_table`)."""
        if self.kind == "poses":
            return self.body_table()
        return [
            {"marker": k + 1, "offset_m": [float(v) for v in self.offsets[k]],
             "offset_start_m": [float(v) for v in self.offsets_start[k]],
             "standard_error_m": [float(v) for v in self.offset_standard_errors[k]],
             "standard_error_formal_m": [float(v) for v in self.offset_standard_errors_formal[k]],
             "observations": int(np.count_nonzero(self.observation_marker == k)),
             "note": "the tool point (tool_x, tool_y, tool_z of the model)" if k == 0 else
             "a measurement fixture in the tool frame, not part of the controller model"}
            for k in range(self.n_markers)
        ]  # fmt: skip

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record (SI): the robot part's record with a ``markers`` block (for
        bodies a ``bodies`` block)."""
        rec = self.result.to_dict()
        e = np.linalg.norm(self.result.errors[:, :3], axis=1)
        if self.kind == "poses":
            a = np.linalg.norm(self.result.errors[:, 3:], axis=1)

            def rms(v: Array, k: int) -> float | None:
                at = self.observation_marker == k
                return float(np.sqrt(np.mean(v[at] ** 2))) if np.any(at) else None

            rec["bodies"] = {
                "n_bodies": self.n_markers,
                "observations": int(self.observation_row.size),
                "offsets": self.body_table(),
                "parameters": [
                    {"name": n, "identified": float(v), "standard_error": float(s),
                     "standard_error_formal": float(f)}
                    for n, v, s, f in zip(self.names, self.x, self.standard_errors,
                                          self.standard_errors_formal, strict=True)
                    if n.startswith("body")
                ],
                "residual_rms_per_body_m": [rms(e, k) for k in range(self.n_markers)],
                "residual_rms_per_body_rad": [rms(a, k) for k in range(self.n_markers)],
                "note": "errors and residuals are per observation (one per measured body pose); "
                "bodies 2..K are measurement fixtures, not part of the controller model; an "
                "offset's rotation is a rotation vector, T_tool_body = Trans(x, y, z) "
                "exp([rx, ry, rz]^)",
            }  # fmt: skip
            return rec
        rec["markers"] = {
            "n_markers": self.n_markers,
            "observations": int(self.observation_row.size),
            "offsets": self.marker_table(),
            "parameters": [
                {
                    "name": n,
                    "identified": float(v),
                    "standard_error": float(s),
                    "standard_error_formal": float(f),
                }
                for n, v, s, f in zip(
                    self.names,
                    self.x,
                    self.standard_errors,
                    self.standard_errors_formal,
                    strict=True,
                )
                if n.startswith("marker")
            ],
            "residual_rms_per_marker_m": [
                float(np.sqrt(np.mean(e[self.observation_marker == k] ** 2)))
                if np.any(self.observation_marker == k)
                else None
                for k in range(self.n_markers)
            ],
            "note": "errors and residuals are per observation (one per visible marker cell); "
            "markers 2..K are measurement fixtures, not part of the controller model",
        }
        return rec


# ----------------------------------------------------------------------------------------
# the pipeline
def _check(
    method: str, sigma_pos: float, max_iter: int, xtol: float, dataset: Dataset,
    sigma_rot: float = SIGMA_ROT,
) -> None:  # fmt: skip
    choice(method, "method", MARKER_METHODS)
    number(sigma_pos, "sigma_pos", low=0.0, strict=True, unit="m")
    number(sigma_rot, "sigma_rot", low=0.0, strict=True, unit="rad")
    integer(max_iter, "max_iter", low=1)
    number(xtol, "xtol", low=0.0, strict=True)
    if dataset.markers is None and dataset.bodies is None:
        raise InputError("the dataset has no marker columns (m1_x_m ..) and no body columns "
                         "(b2_x_m ..); use kincal.identification.identify", key="dataset")  # fmt: skip


def _order(robot: Robot, K: int, n_offset: int = 3) -> NDArray[np.intp]:
    """Which parameters are kept when some are redundant: the offsets of markers or bodies
    2..K first, then the robot's identified parameters in their keep order
    (:func:`kincal.observability.keep_order`), then (points) the tool rotation.

    The offsets are unknown (no nominal value to fix them at, and
    :func:`identify_markers` never drops one), as an unknown measurement frame is kept first on
    the pose path. With points the turn of the end-effector body about the tool point is carried
    by the offsets, so a robot parameter that only turns it (``tool_rx .. tool_rz``, and on the
    full-pose default mask combinations of ``theta6``, ``alpha6``, ...) is the one lost, named,
    and fixed at nominal by ``drop_unidentifiable``.
    """
    P = int(robot.identify_mask.sum())
    names = robot.identified_names
    rot = [i for i in keep_order(robot) if n_offset == 3 and names[i] in _TOOL_ROTATION]
    first = [i for i in keep_order(robot) if i not in rot]
    return np.array([*range(P, P + n_offset * (K - 1)), *first, *rot], dtype=np.intp)


_TOOL_ROTATION = ("tool_rx", "tool_ry", "tool_rz")


def _rank_message(ident: Identifiability, points: bool) -> str:
    """The rank check's message, with the reason when on points a robot parameter is lost to
    the marker offsets (it only turns the end-effector body about the tool point)."""
    text = ident.message()
    if not points:
        return text
    turn = [n for n in ident.unidentifiable if not n.startswith("marker") and all(
        p == n or p.startswith("marker") for p in ident.null_vectors.get(n, {}))]  # fmt: skip
    rot = [n for n in ident.unidentifiable if n in _TOOL_ROTATION]
    if rot:
        text += (". With marker data (points) the rotation of the tool is redundant with the "
                 "marker offsets (a rotation about the tool point moves every offset alike): "
                 f"remove {', '.join(rot)} from the parameters to identify")  # fmt: skip
    if [n for n in turn if n not in rot]:
        text += (f". {', '.join(n for n in turn if n not in rot)}: on these data only turn the "
                 "end-effector body about the tool point, which with points the marker offsets "
                 "carry")  # fmt: skip
    return text


def identify_markers(
    robot: Robot,
    dataset: Dataset,
    method: str = "ols",
    *,
    sigma_pos: float = SIGMA_POS,
    sigma_rot: float = SIGMA_ROT,
    offsets: NDArray[np.float64] | None = None,
    span_length: float = 0.010,
    span_angle: float = float(np.deg2rad(10.0)),
    drop_unidentifiable: bool = False,
    max_iter: int = 100,
    xtol: float = 1e-13,
    rtol: float = RANK_RTOL,
) -> MarkerCalibration:
    """Identify the robot's identified parameters and the offsets of markers or bodies 2..K
    together.

    Parameters
    ----------
    robot : Robot
        Nominal model and identify mask (tool translation = marker 1's point; identify
        ``tool_x .. tool_z`` when it is unknown). Tool rotation parameters are redundant with
        the offsets for points and are refused by the rank check.
    dataset : Dataset
        With ``markers`` (``m1_x_m ..`` columns) or ``bodies`` (``b2_x_m ..``).
    method : {"ols", "opt1", "opt2"}
    sigma_pos : float
        Noise std of one marker / body position coordinate [m].
    sigma_rot : float
        Noise std of one body orientation component [rad] (bodies only).
    offsets : ndarray, shape (K, 3) or (K, 6), optional
        Starting marker offsets in the tool frame [m], or body offsets ``[x, y, z, rx, ry,
        rz]`` [m, rad] (:func:`offset_transforms`) (default: closed form,
        :func:`initial_offsets`); row 0 is ignored.
    span_length, span_angle : float
        OPT1's intervals around the nominal values of the robot's parameters [m], [rad]; base
        and tool frames started in closed form get +- 0.1 m / 20 deg, the offsets
        +- :data:`MARKER_SPAN_M` (and a body's rotation +- :data:`BODY_SPAN_RAD`) around their
        start.
    drop_unidentifiable : bool
        Fix structurally unidentifiable robot parameters at nominal instead of raising.
    max_iter, xtol, rtol
        Iteration limit, relative step tolerance (column-scaled), rank tolerance.

    Raises
    ------
    IdentifiabilityError
        A parameter or combination is unidentifiable from these observations (named); an
        unidentifiable marker or body offset always raises (one seen in too few rows).
    InputError
        A bad argument, named.
    """
    _check(method, sigma_pos, max_iter, xtol, dataset, sigma_rot)
    t0 = time.perf_counter()
    poses = dataset.bodies is not None
    K = dataset.n_bodies if poses else dataset.n_markers
    c = 6 if poses else 3
    start, offsets0 = initial_offsets(robot, dataset)
    if offsets is not None:
        given = np.array(offsets, dtype=np.float64)
        if given.shape != (K, c) or not np.all(np.isfinite(given)):
            raise InputError(f"expected a finite array of shape ({K}, {c})", key="offsets")
        offsets0 = given.copy()
        offsets0[0] = 0.0
    prob = MarkerProblem(start, dataset, sigma_pos, sigma_rot)
    x_start = np.concatenate([start.parameters[start.identify_mask], offsets0[1:].ravel()])
    _, J0 = prob.residuals_and_jacobian(x_start)
    ident0 = analyze_columns(J0, prob.names, rtol, _order(start, K, c))
    dropped: tuple[str, ...] = ()
    if ident0.deficient:
        bad = ident0.unidentifiable
        if not drop_unidentifiable or any(b.startswith(("marker", "body")) for b in bad):
            raise IdentifiabilityError(_rank_message(ident0, not poses), identifiability=ident0)
        dropped = bad
        start = start.with_identify([n for n in start.identified_names if n not in dropped])
        start = start.with_parameters(
            {n: robot.parameter(n) for n in dropped if robot.index(n) < 5 * robot.n_joints}
        )
        prob = MarkerProblem(start, dataset, sigma_pos, sigma_rot)
        x_start = np.concatenate([start.parameters[start.identify_mask], offsets0[1:].ravel()])
        _, J0 = prob.residuals_and_jacobian(x_start)
        ident0 = analyze_columns(J0, prob.names, rtol, _order(start, K, c))
    m = c * prob.n_obs
    if m <= x_start.size:
        what = "measured body poses" if poses else "visible marker cells"
        raise IdentifiabilityError(
            f"{prob.n_obs} {what} give {m} residuals for {x_start.size} "
            "parameters: no degrees of freedom left to check the fit", identifiability=ident0,
        )  # fmt: skip
    scale = np.maximum(np.linalg.norm(J0, axis=0), 1e-300)
    nominal_x = np.concatenate([robot.parameters[start.identify_mask], offsets0[1:].ravel()])
    bounds = _bounds(start, x_start, nominal_x, span_length, span_angle, c)
    if method == "ols":
        x, status, iterations = _solve_ols(prob, x_start, scale, max_iter, xtol)
    else:
        x, status, iterations = _solve_scipy(
            prob, x_start, scale, max_iter, xtol, bounds if method == "opt1" else None
        )
    # at the solution: first-order optimality, rank, variance factor
    r, J = prob.residuals_and_jacobian(x)
    cost = float(r @ r)
    at_bound = np.zeros(x.size, dtype=bool)
    if method == "opt1":
        tol = 1e-9 * (bounds[1] - bounds[0])
        at_bound = (x <= bounds[0] + tol) | (x >= bounds[1] - tol)
    if status == "converged" and np.all(np.isfinite(r)):
        free = ~at_bound
        dx = _gn_step(r, J[:, free], scale[free])
        if float(np.sum((J[:, free] @ dx) ** 2)) > 1e-6 * max(cost, 1.0):
            status = "not_converged"
    ident = analyze_columns(J, prob.names, rtol, _order(start, K, c))
    if status == "converged" and ident.deficient:
        status = "rank_deficient"
    dof = max(m - x.size, 0)
    vf = cost / dof if dof > 0 else float("nan")
    try:
        JtJ_inv = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        JtJ_inv = np.full((x.size, x.size), np.nan)
    cov: Array = np.asarray((vf if dof > 0 else 1.0) * JtJ_inv, dtype=np.float64)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    se_f = np.sqrt(np.clip(np.diag(JtJ_inv), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    P = prob.P
    names = prob.names
    high = tuple((names[i], names[j], float(corr[i, j])) for i in range(P) for j in range(i + 1, P)
                 if abs(corr[i, j]) > CORRELATION_WARNING)  # fmt: skip
    message = STATUS_MESSAGES[status].format(max_iter=max_iter)
    if status == "rank_deficient":
        message += _rank_message(ident, not poses)
    warns: list[str] = []
    if at_bound.any():
        warns.append("held at an OPT1 bound: " + ", ".join(n for n, b in zip(names, at_bound,
                                                                            strict=True) if b))  # fmt: skip
    if ident.poorly_conditioned:
        warns.append(f"poorly conditioned: condition number {ident.condition_number:.3g}; "
                     f"weakest direction {ident.weakest_direction}")  # fmt: skip
    item = "body" if poses else "marker"
    for k in range(1, K):
        count = int(np.count_nonzero(prob.marker == k))
        if count < MIN_MARKER_ROWS:
            warns.append(f"{item} {k + 1} is seen in {count} row(s): its offset takes up its "
                         "residuals (it adds little or nothing to the robot's parameters)")  # fmt: skip
    occluded = K * len(dataset) - prob.n_obs
    if occluded:
        what = "missing body pose(s)" if poses else "occluded marker cell(s)"
        warns.append(f"{occluded} {what} of {K * len(dataset)} left out")
    e_before = np.zeros((prob.n_obs, 6))
    e_before[:, :c] = MarkerProblem(robot, dataset, sigma_pos, sigma_rot).errors(
        np.concatenate([robot.parameters[robot.identify_mask], offsets0[1:].ravel()])
    )
    e_after = np.zeros((prob.n_obs, 6))
    e_after[:, :c] = prob.errors(x)
    res = CalibrationResult(
        method=method, success=status == "converged", status=cast(Status, status),
        message=message, robot=prob.model(x), nominal=robot, names=names[:P], x=x[:P],
        x0=nominal_x[:P], standard_errors=se[:P], standard_errors_formal=se_f[:P],
        covariance=cov[:P, :P], correlation=corr[:P, :P], high_correlations=high,
        errors_before=e_before, errors=e_after,
        cost_before=float(np.sum((e_before[:, :c] * prob.weights) ** 2)), cost=cost,
        variance_factor=vf, dof=dof, iterations=iterations, identifiability=ident,
        dropped=dropped, outliers=(), outlier_labels=(), row_weights=np.ones(prob.n_obs),
        warnings=tuple(warns), sigma_pos=sigma_pos, sigma_rot=sigma_rot,
        elapsed_s=time.perf_counter() - t0, has_orientation=poses, residuals=r,
        identifiability_start=ident0,
    )  # fmt: skip
    off_se = np.vstack([np.zeros((1, c)), se[P:].reshape(K - 1, c)])
    off_se_f = np.vstack([np.zeros((1, c)), se_f[P:].reshape(K - 1, c)])
    return MarkerCalibration(
        result=res, names=names, x=x, standard_errors=se, standard_errors_formal=se_f,
        covariance=cov, correlation=corr, offsets=prob.offsets(x), offsets_start=offsets0,
        offset_standard_errors=off_se, offset_standard_errors_formal=off_se_f,
        observation_row=prob.row, observation_marker=prob.marker, n_markers=K,
        kind=prob.kind,
    )  # fmt: skip


def _bounds(
    start: Robot, x_start: Array, nominal_x: Array, span_length: float,
    span_angle: float, n_offset: int = 3,
) -> tuple[Array, Array]:  # fmt: skip
    """OPT1's intervals: nominal +- span; frames started in closed form and offsets: wider."""
    number(span_length, "span_length", low=0.0, strict=True, unit="m")
    number(span_angle, "span_angle", low=0.0, strict=True, unit="rad")
    idx = np.nonzero(start.identify_mask)[0]
    P = idx.size
    is_len = start.is_length[idx]
    span = start.parameter_spans(span_length, span_angle)[idx]
    frame = (idx >= 5 * start.n_joints) & ~start.is_compliance[idx]
    moved = frame & (x_start[:P] != nominal_x[:P])
    span = np.where(moved, np.where(is_len, 0.1, np.deg2rad(20.0)), span)
    centre = np.where(moved, x_start[:P], nominal_x[:P])
    unit = [MARKER_SPAN_M] * 3 + [BODY_SPAN_RAD] * (n_offset - 3)
    off_span = np.tile(unit, (x_start.size - P) // n_offset)
    low = np.where(start.is_compliance[idx], np.maximum(centre - span, 0.0), centre - span)
    lo = np.concatenate([low, x_start[P:] - off_span])
    hi = np.concatenate([centre + span, x_start[P:] + off_span])
    return lo, hi


# ----------------------------------------------------------------------------------------
# outliers, the robust fit and the pose bootstrap on marker data
#: the outlier test names a row on clean data with about this chance (over all the rows)
MARKER_OUTLIER_ALPHA = 0.01
#: at most this fraction of the rows is named; reaching it makes the robust fit fail
MARKER_OUTLIER_MAX_FRACTION = OUTLIER_MAX_FRACTION


@dataclass(frozen=True)
class MarkerOutliers:
    """Rows of a marker dataset whose deleted residual is far beyond the noise
    (:func:`marker_outliers`).

    Attributes
    ----------
    rows : ndarray of int
        The named rows (0-based, ascending).
    labels : tuple of str
        Each named row as the CSV names it (``dataset.row_label``).
    statistic : ndarray, shape (N,)
        Deleted (leave-one-row-out) residual ``d_i`` of every row at the fit on all rows
        (weighted units: chi-square with ``dof[i]`` degrees of freedom under the declared noise).
    dof : ndarray of int, shape (N,)
        Residuals of each row (3 per visible marker).
    threshold : ndarray, shape (N,)
        The limit of each row at that fit (``chi2.isf(alpha / N, dof) * scale``).
    capped : bool
        The elimination stopped at ``max_fraction`` of the rows: the bad rows cannot be told
        from the good ones, the robust fit must not be trusted.
    """

    rows: NDArray[np.intp]
    labels: tuple[str, ...]
    statistic: Array
    dof: NDArray[np.intp]
    threshold: Array
    capped: bool


def _row_statistics(fit: MarkerCalibration, dataset: Dataset) -> tuple[Array, NDArray[np.intp]]:
    """Deleted residual ``d_i = r_i^T (I - H_ii)^-1 r_i`` and residual count of each row.

    ``H_ii`` is the row's diagonal block of the hat matrix of the stacked problem at ``fit``
    (all of the row's visible markers together), from the SVD of the residual Jacobian.
    """
    prob = MarkerProblem(fit.robot, dataset, fit.result.sigma_pos)
    x = np.concatenate([fit.robot.parameters[fit.robot.identify_mask], fit.offsets[1:].ravel()])
    r, J = prob.residuals_and_jacobian(x)
    U, s, _ = np.linalg.svd(J, full_matrices=False)
    U = U[:, s > s[0] * 1e-12]
    N = len(dataset)
    d = np.zeros(N)
    k = np.zeros(N, dtype=np.intp)
    for i in range(N):
        obs = np.flatnonzero(prob.row == i)
        idx = (3 * obs[:, None] + np.arange(3)).ravel()
        Ui, ri = U[idx], r[idx]
        A = np.eye(idx.size) - Ui @ Ui.T
        try:
            z = np.linalg.solve(A, ri)
        except np.linalg.LinAlgError:  # a row of leverage 1 (it alone fixes some offset)
            z = np.linalg.pinv(A) @ ri
        d[i] = float(ri @ z)
        k[i] = idx.size
    return d, k


def marker_outliers(
    robot: Robot,
    dataset: Dataset,
    method: str = "ols",
    *,
    sigma_pos: float = SIGMA_POS,
    alpha: float = MARKER_OUTLIER_ALPHA,
    max_fraction: float = MARKER_OUTLIER_MAX_FRACTION,
    fit: MarkerCalibration | None = None,
    **identify_options: Any,
) -> MarkerOutliers:
    """Rows whose deleted residual is far beyond the noise, by elimination (as the pose path's
    outlier test, :func:`kincal.identification.identify`, on whole rows).

    For each row ``i`` the statistic is the residual a fit without that row would leave at its
    visible markers, ``d_i = r_i^T (I - H_ii)^-1 r_i``, chi-square with ``3 m_i`` degrees of
    freedom (``m_i`` visible markers) under the declared noise. The noise scale is taken
    robustly, ``max(1, median(d / chi2.median(dof)))``, so a wrongly declared sigma does not
    name every row; the limit is ``chi2.isf(alpha / N, dof) * scale``. The worst row beyond its
    limit is set aside, the rest refitted (OLS), and so on, at most ``max_fraction`` of the
    rows.

    Parameters
    ----------
    robot, dataset, method, sigma_pos
        As :func:`identify_markers`.
    alpha : float
        Chance that a clean dataset has any row named (1 %).
    max_fraction : float
        At most this fraction of the rows is named; reaching it sets ``capped``.
    fit : MarkerCalibration, optional
        The fit on all rows, when it is at hand (else it is made here).
    identify_options
        Further options of :func:`identify_markers` (``drop_unidentifiable``, ...).
    """
    number(alpha, "alpha", low=0.0, high=1.0, strict=True)
    number(max_fraction, "max_fraction", low=0.0, high=1.0, strict=True)
    if fit is None:
        fit = identify_markers(robot, dataset, method, sigma_pos=sigma_pos, **identify_options)
    N = len(dataset)
    d_all, k_all = _row_statistics(fit, dataset)
    live = np.ones(N, dtype=bool)
    flagged: list[int] = []
    d = d_all
    threshold_all = np.zeros(N)
    capped = True
    for step in range(int(max_fraction * N)):
        if step:
            rows = np.flatnonzero(live)
            sub = dataset.subset(rows)
            try:
                refit = identify_markers(robot, sub, "ols", sigma_pos=sigma_pos, **identify_options)
            except (IdentifiabilityError, InputError):
                capped = False  # the rest no longer determines the problem: stop here
                break
            d = np.full(N, -np.inf)
            d[rows] = _row_statistics(refit, sub)[0]
        # chi-square quantiles by scipy.special (what scipy.stats.chi2's median and isf call,
        # without importing scipy.stats: 1.8 s of every kincal calibrate)
        scale = max(1.0, float(np.median(d[live] / special.chdtri(k_all[live], 0.5))))
        threshold = special.chdtri(k_all, alpha / N) * scale
        if not step:
            threshold_all = threshold
        ratio = np.where(live, d / threshold, -np.inf)
        worst = int(np.argmax(ratio))
        if ratio[worst] <= 1.0:
            capped = False
            break
        flagged.append(worst)
        live[worst] = False
    else:
        capped = bool(flagged)
    rows_out = np.array(sorted(flagged), dtype=np.intp)
    return MarkerOutliers(
        rows=rows_out, labels=tuple(dataset.row_label(int(i)) for i in rows_out),
        statistic=d_all, dof=k_all, threshold=threshold_all, capped=capped,
    )  # fmt: skip


def robust_identify_markers(
    robot: Robot,
    dataset: Dataset,
    method: str = "ols",
    *,
    sigma_pos: float = SIGMA_POS,
    alpha: float = MARKER_OUTLIER_ALPHA,
    max_fraction: float = MARKER_OUTLIER_MAX_FRACTION,
    **identify_options: Any,
) -> tuple[MarkerCalibration, MarkerOutliers]:
    """:func:`identify_markers` with the outlier rows of :func:`marker_outliers` left out.

    The fit is made on the other rows; the returned record describes every row as the pose
    path's does for rows it leaves out: ``result.errors`` / ``errors_before`` and
    ``observation_row`` / ``observation_marker`` cover every visible cell of ``dataset``,
    ``result.row_weights`` is 0 for the cells of the rows left out (1 else), ``result.outliers``
    / ``outlier_labels`` name those rows, and a warning lists them. The degrees of freedom, cost,
    variance factor and standard errors are those of the fit without them. When the elimination
    reaches ``max_fraction`` of the rows the status is ``"too_many_outliers"`` (not a success).

    Returns
    -------
    (MarkerCalibration, MarkerOutliers)
    """
    full = identify_markers(robot, dataset, method, sigma_pos=sigma_pos, **identify_options)
    if not full.success:
        return full, marker_outliers(robot, dataset, method, sigma_pos=sigma_pos, alpha=alpha,
                                     max_fraction=max_fraction, fit=full, **identify_options)  # fmt: skip
    out = marker_outliers(robot, dataset, method, sigma_pos=sigma_pos, alpha=alpha,
                          max_fraction=max_fraction, fit=full, **identify_options)  # fmt: skip
    if out.rows.size == 0:
        return full, out
    keep = np.setdiff1d(np.arange(len(dataset)), out.rows)
    fit = identify_markers(robot, dataset.subset(keep), method, sigma_pos=sigma_pos,
                           **identify_options)  # fmt: skip
    res = fit.result
    prob_all = MarkerProblem(fit.robot, dataset, sigma_pos)
    x_all = np.concatenate([fit.robot.parameters[fit.robot.identify_mask], fit.offsets[1:].ravel()])
    nom = MarkerProblem(robot, dataset, sigma_pos)
    x_nom = np.concatenate([robot.parameters[robot.identify_mask], fit.offsets_start[1:].ravel()])
    e_after = np.zeros((prob_all.n_obs, 6))
    e_after[:, :3] = prob_all.errors(x_all)
    e_before = np.zeros((prob_all.n_obs, 6))
    e_before[:, :3] = nom.errors(x_nom)
    weights = np.where(np.isin(prob_all.row, out.rows), 0.0, 1.0)
    status = res.status
    message = res.message
    if out.capped and res.success:
        status = "too_many_outliers"
        message = (STATUS_MESSAGES[status] + f"{out.rows.size} of {len(dataset)} rows named "
                   f"(the cap, {max_fraction:.0%}): " + "; ".join(out.labels))  # fmt: skip
    warning = (f"left out of the fit as outliers (deleted residual beyond the chi-square limit "
               f"at alpha {alpha:g}): " + "; ".join(out.labels))  # fmt: skip
    res = replace(
        res, status=status, success=status == "converged", message=message, errors=e_after,
        errors_before=e_before, residuals=prob_all.residuals(x_all) * np.repeat(weights, 3),
        cost_before=float(np.sum((e_before[:, :3] * prob_all.w) ** 2)),
        outliers=tuple(int(i) for i in out.rows), outlier_labels=out.labels,
        row_weights=weights, warnings=(*res.warnings, warning),
    )  # fmt: skip
    fit = replace(fit, result=res, observation_row=prob_all.row,
                  observation_marker=prob_all.marker)  # fmt: skip
    return fit, out


def bootstrap_markers(
    robot: Robot,
    dataset: Dataset,
    method: str = "ols",
    *,
    resamples: int = 200,
    rng: np.random.Generator | int | None = None,
    rows: NDArray[np.intp] | None = None,
    **identify_options: Any,
) -> Bootstrap:
    """Row bootstrap of :func:`identify_markers`: its spread over ``resamples`` draws of the
    rows with replacement, robot parameters and marker offsets (``names`` as the fit's).

    The spread is the uncertainty the data themselves show, model errors included, without
    trusting the declared sigma; compare it with the scaled and formal standard errors. Rows
    are drawn from ``rows`` (default: every row; give the rows the fit kept, so that outliers
    left out stay out). A resample that is not identifiable (a marker drawn in no row) or does
    not converge is counted in ``failed``.
    """
    integer(resamples, "resamples", low=2)
    gen = np.random.default_rng(rng)
    kept = np.arange(len(dataset)) if rows is None else np.asarray(rows, dtype=np.intp)
    if kept.size < 2:
        raise InputError(f"expected at least 2 rows to draw from, got {kept.size}", key="rows")
    names: tuple[str, ...] | None = None
    xs: list[Array] = []
    failed = 0
    for _ in range(resamples):
        draw = kept[gen.integers(0, kept.size, kept.size)]
        try:
            fit = identify_markers(robot, dataset.subset(draw), method, **identify_options)
        except IdentifiabilityError:
            failed += 1
            continue
        if names is None:
            names = fit.names
        if not fit.success or fit.names != names:
            failed += 1
            continue
        xs.append(fit.x)
    if names is None:
        names = robot.identified_names + marker_parameter_names(dataset.n_markers)
    samples = np.array(xs).reshape(-1, len(names))
    se = samples.std(axis=0, ddof=1) if len(xs) > 1 else np.full(len(names), np.nan)
    return Bootstrap(names, se, samples, resamples, failed)
