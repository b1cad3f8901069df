"""Motive's conventions: the export's labels, its length units, its Y-up axes and their change.

Shared by the reader and the writer. An axis change ``A`` is a signed permutation matrix with
``det = +1`` (``p_world = A @ p_motive``); points and quaternions are re-expressed by it
exactly (only signs and the order of components change), and NaN (occluded) rows stay NaN.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal._checks import float_array
from kincal.errors import InputError

__all__ = [
    "LENGTH_UNITS",
    "MARKER",
    "MARKER_ERROR_COMPONENTS",
    "RIGID_BODY",
    "RIGID_BODY_MARKER",
    "R_ZUP_YUP",
    "TIME_LABEL",
    "axes_for",
    "rotate_points",
    "rotate_quats",
    "signed_permutation",
]

Array = NDArray[np.float64]

#: Metres per unit of Motive's ``Length Units`` header values (matched case-insensitively).
LENGTH_UNITS: Mapping[str, float] = MappingProxyType(
    {"Meters": 1.0, "Centimeters": 0.01, "Millimeters": 0.001}
)

#: Rotation from Motive's Y-up world to a Z-up world: ``p_zup = R_ZUP_YUP @ p_yup``, i.e.
#: ``(x, y, z) -> (x, -z, y)``, a rotation of +90 deg about x (as ROS ``mocap_optitrack``).
R_ZUP_YUP: Array = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
R_ZUP_YUP.flags.writeable = False

#: Labels of the export's header rows: the time column and the asset types read and written.
TIME_LABEL = "Time (Seconds)"
RIGID_BODY = "Rigid Body"
RIGID_BODY_MARKER = "Rigid Body Marker"
MARKER = "Marker"
#: Components holding a rigid body's mean marker error (Motive versions differ).
MARKER_ERROR_COMPONENTS = ("Mean Marker Error", "Error Per Marker")


def signed_permutation(A: ArrayLike, key: str = "R_world_motive") -> Array:
    """``A`` as a float64 (3, 3) axis change: a signed permutation with ``det = +1``.

    Raises
    ------
    InputError
        With ``key``: not numeric, not (3, 3), not a signed permutation, or a reflection.
    """
    M = float_array(A, key, (3, 3), finite="any")
    is_perm = (
        np.all(np.isin(M, (-1.0, 0.0, 1.0)))
        and np.all(np.count_nonzero(M, axis=0) == 1)
        and np.all(np.count_nonzero(M, axis=1) == 1)
    )
    if not is_perm:
        raise InputError(
            f"must be a signed permutation matrix (one +-1 per row and column), received "
            f"{M.tolist()}",
            key=key,
        )
    if np.linalg.det(M) < 0:
        raise InputError(
            "must be a proper rotation (det +1): Motive's frame is right-handed and a "
            f"reflection would make the world frame left-handed; received {M.tolist()}",
            key=key,
        )
    return M


def axes_for(up_axis: str | None, axes: ArrayLike | None) -> Array:
    """The axis change ``p_world = A @ p_motive`` asked for by ``up_axis`` or ``axes``.

    ``up_axis="y"`` gives :data:`R_ZUP_YUP`, ``"z"`` or ``None`` the identity; ``axes`` is
    checked by :func:`signed_permutation`. Both at once is an :class:`InputError`.
    """
    if up_axis is not None and axes is not None:
        raise InputError("give up_axis or axes, not both", key="axes")
    if axes is not None:
        return signed_permutation(axes, "axes")
    if up_axis is None or up_axis == "z":
        return np.eye(3)
    if up_axis == "y":
        return np.array(R_ZUP_YUP)
    raise InputError(f"must be 'y', 'z' or None, received {up_axis!r}", key="up_axis")


def rotate_points(A: Array, positions: ArrayLike) -> Array:
    """Positions (..., 3) expressed in a frame rotated by A: ``p' = A p``."""
    return np.asarray(positions, dtype=np.float64) @ A.T


def rotate_quats(A: Array, quat_wxyz: ArrayLike) -> Array:
    """Orientations (..., 4) in a frame rotated by A (det +1): ``R' = A R A^T``.

    For a rotation ``A``, conjugation maps the quaternion's vector part ``v -> A v`` and
    keeps the scalar part (and the sign of the quaternion).
    """
    q = np.array(quat_wxyz, dtype=np.float64)
    q[..., 1:] = q[..., 1:] @ A.T
    return q
