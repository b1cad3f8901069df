"""Rigid-body poses from the mocap: bodies from their markers, the probe in the robot base.

The registration side of a take (paper, sec. 5.1, Fig. 9): the base markers relate the optical
frame to the manipulator base, the cross-shaped probe gives the end-effector frame, and a body
whose solved pose is not trusted can be refitted from its markers and their known layout
(:func:`kincal.registration.register_batch`). NaN (occluded) frames stay NaN throughout.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal._checks import float_array
from kincal.errors import InputError
from kincal.registration import COLLINEAR_RTOL, register_batch
from kincal.spatial import invert_transform, transform_from_rotation_translation

__all__ = ["MarkerPoseFit", "pose_from_markers", "probe_pose_in_base"]

Array = NDArray[np.float64]


def _as_transforms(T: ArrayLike, name: str, n: int | None = None) -> Array:
    """``T`` as float64 rigid transforms (F, 4, 4) (one (4, 4) becomes F = 1); NaN frames allowed.

    ``n``: the number of frames expected (1 is accepted too, for broadcasting).
    """
    arr = float_array(T, name, finite="any")
    if arr.shape == (4, 4):
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise InputError(f"expected shape (F, 4, 4) or (4, 4), received {arr.shape}", key=name)
    if n is not None and arr.shape[0] not in (1, n):
        raise InputError(f"expected {n} (or 1) transforms, received {arr.shape[0]}", key=name)
    float_array(arr, name, finite="no_inf")
    ok = np.all(np.isfinite(arr), axis=(1, 2))
    if np.any(ok):
        good = arr[ok]
        last = np.abs(good[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1)
        R = good[:, :3, :3]
        orth = np.abs(np.einsum("fji,fjk->fik", R, R) - np.eye(3)).max(axis=(1, 2))
        det = np.linalg.det(R)
        bad = (last > 1e-9) | (orth > 1e-6) | (det < 0)
        if np.any(bad):
            i = int(np.flatnonzero(ok)[np.flatnonzero(bad)[0]])
            raise InputError(
                f"transform {i} is not rigid (rotation orthonormal with det +1, last row "
                "[0, 0, 0, 1])",
                key=name,
            )
    return arr


def probe_pose_in_base(
    T_mocap_base: ArrayLike, T_mocap_probe: ArrayLike, T_probe_ee: ArrayLike | None = None
) -> Array:
    """End-effector poses in the robot base frame from mocap poses of the base and the probe.

    ``T_base_ee = inv(T_mocap_base) @ T_mocap_probe @ T_probe_ee`` (paper, sec. 5.1, Fig. 9:
    the base markers synchronise the optical frame with the manipulator base, the cross-shaped
    probe gives the end-effector frame).

    Parameters
    ----------
    T_mocap_base : array_like, shape (F, 4, 4) or (4, 4)
        Pose of the robot-base rigid body in the mocap world [m]; one pose is broadcast
        (e.g. an average over a static recording).
    T_mocap_probe : array_like, shape (F, 4, 4)
        Pose of the probe rigid body in the mocap world [m].
    T_probe_ee : array_like, shape (4, 4), optional
        End-effector frame in the probe frame, known from the probe design. Default identity.

    Returns
    -------
    ndarray, shape (F, 4, 4)
        ``T_base_ee`` [m]. NaN (occluded) input frames give NaN output frames.

    Raises
    ------
    InputError
        Wrong shapes, infinite values, or finite transforms that are not rigid.
    """
    probe = _as_transforms(T_mocap_probe, "T_mocap_probe")
    base = _as_transforms(T_mocap_base, "T_mocap_base", probe.shape[0])
    if T_probe_ee is None:
        ee = np.eye(4)
    else:
        ee = _as_transforms(T_probe_ee, "T_probe_ee", 1)[0]
        if not np.all(np.isfinite(ee)):
            raise InputError("must be finite", key="T_probe_ee")
    return np.asarray(invert_transform(base) @ probe @ ee, dtype=np.float64)


@dataclass(frozen=True, eq=False)
class MarkerPoseFit:
    """Result of :func:`pose_from_markers`.

    Attributes
    ----------
    T_world_body : ndarray, shape (F, 4, 4)
        Pose of the body frame in the world [m]; NaN in frames with fewer than 3 visible
        non-collinear markers.
    residuals : ndarray, shape (F, M)
        Distance of each measured marker from its fitted position [m]; NaN if occluded.
    rms : ndarray, shape (F,)
        Root mean square of the visible residuals per frame [m].
    n_visible : ndarray of int, shape (F,)
        Markers used per frame.
    """

    T_world_body: Array
    residuals: Array
    rms: Array
    n_visible: NDArray[np.int64]


def pose_from_markers(
    markers_world: ArrayLike | Mapping[str, ArrayLike],
    layout_body: ArrayLike | Mapping[str, ArrayLike],
) -> MarkerPoseFit:
    """Rigid-body poses from measured marker positions and the known marker layout.

    Per frame, the rigid transform best mapping the layout onto the visible measured markers
    (:func:`kincal.registration.register_batch`, Kabsch with reflection fix).

    Parameters
    ----------
    markers_world : array_like, shape (F, M, 3) or (M, 3), or mapping name -> (F, 3)
        Measured marker positions in the world [m]; NaN rows are occlusions. With mappings,
        markers are matched by name (e.g. ``MotiveRigidBody.markers``).
    layout_body : array_like, shape (M, 3), or mapping name -> (3,)
        Marker positions in the body frame from the design [m].

    Returns
    -------
    MarkerPoseFit
        ``T_world_body`` (F, 4, 4), per-marker residuals (F, M) [m], rms (F,) [m], markers
        used (F,). Residual columns follow ``layout_body``'s order.

    Raises
    ------
    InputError
        Shape mismatch, marker names missing from ``markers_world``, fewer than 3 markers in
        the layout, a collinear layout, or infinite values.
    """
    if isinstance(layout_body, Mapping):
        names = list(layout_body)
        layout = np.array(
            [float_array(layout_body[k], f"layout_body[{k!r}]", finite="any") for k in names]
        )
        if not isinstance(markers_world, Mapping):
            raise InputError("must be a mapping when layout_body is one", key="markers_world")
        missing = [k for k in names if k not in markers_world]
        if missing:
            raise InputError(
                f"markers {missing} of the layout are not measured; available: "
                f"{list(markers_world)}",
                key="markers_world",
            )
        meas = np.stack(
            [float_array(markers_world[k], f"markers_world[{k!r}]", finite="any") for k in names],
            axis=1,
        )
    else:
        if isinstance(markers_world, Mapping):
            raise InputError("must be an array when layout_body is one", key="markers_world")
        layout = float_array(layout_body, "layout_body", finite="any")
        meas = float_array(markers_world, "markers_world", finite="any")
    if layout.ndim != 2 or layout.shape[1] != 3 or layout.shape[0] < 3:
        raise InputError(
            f"expected shape (M, 3) with M >= 3, received {layout.shape}", key="layout_body"
        )
    float_array(layout, "layout_body")  # every value finite
    if meas.ndim == 2:
        meas = meas[None]
    if meas.ndim != 3 or meas.shape[1:] != layout.shape:
        raise InputError(
            f"expected shape (F, {layout.shape[0]}, 3), received {meas.shape}", key="markers_world"
        )
    float_array(meas, "markers_world", finite="no_inf")
    extent = np.linalg.svd(layout - layout.mean(axis=0), compute_uv=False)
    if not extent[1] > COLLINEAR_RTOL * extent[0]:
        raise InputError("markers are collinear; need 3 non-collinear markers", key="layout_body")
    valid = np.all(np.isfinite(meas), axis=2)
    R, t, residuals = register_batch(layout, meas, valid)
    T = transform_from_rotation_translation(R, t)
    n_visible = valid.sum(axis=1)
    with np.errstate(invalid="ignore"):
        sq = np.where(np.isnan(residuals), 0.0, residuals**2).sum(axis=1)
        rms = np.where(np.isfinite(t[:, 0]), np.sqrt(sq / np.maximum(n_visible, 1)), np.nan)
    return MarkerPoseFit(
        T_world_body=T, residuals=residuals, rms=rms, n_visible=n_visible.astype(np.int64)
    )
