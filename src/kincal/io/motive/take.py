"""The take model: typed, read-only records of a Motive take (rigid bodies, markers, frames).

Arrays are SI (metres, seconds), NaN where a body or marker is occluded, never zero. A take
knows the axis change it was read with (``R_world_motive``) so that it can be written back.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal._checks import float_array
from kincal.errors import InputError
from kincal.io.motive.conventions import signed_permutation
from kincal.spatial import matrix_from_quat_wxyz

__all__ = ["MotiveRigidBody", "MotiveTake"]

Array = NDArray[np.float64]


def _frozen(a: ArrayLike, name: str, shape: tuple[int | None, ...]) -> Array:
    """A read-only float64 copy of ``a`` with the given shape; NaN (occlusion) allowed."""
    return float_array(a, name, shape, finite="any", frozen=True, letters="F")


def _frozen_ints(a: ArrayLike) -> NDArray[np.int64]:
    arr: NDArray[np.int64] = np.array(a, dtype=np.int64)  # a private copy
    arr.flags.writeable = False
    return arr


def _frozen_markers(
    markers: Mapping[str, ArrayLike] | None, n: int, what: str
) -> Mapping[str, Array]:
    out: dict[str, Array] = {}
    for name, pos in (markers or {}).items():
        out[str(name)] = _frozen(pos, f"{what}[{name!r}]", (n, 3))
    return MappingProxyType(out)


def _matrix_from_quat_wxyz(quat_wxyz: Array) -> Array:
    """:func:`kincal.spatial.matrix_from_quat_wxyz` on the frames that hold a rotation.

    spatial (through scipy) refuses NaN and zero quaternions; here those frames (occlusions)
    give NaN matrices, and the others are normalised and converted by spatial.
    """
    q = np.asarray(quat_wxyz, dtype=np.float64)
    R = np.full((*q.shape[:-1], 3, 3), np.nan)
    ok = np.all(np.isfinite(q), axis=-1) & np.any(q != 0.0, axis=-1)
    if np.any(ok):
        R[ok] = matrix_from_quat_wxyz(q[ok])
    return R


@dataclass(frozen=True, eq=False, kw_only=True)
class MotiveRigidBody:
    """One rigid body of a Motive take; arrays are read-only, NaN where occluded.

    Attributes
    ----------
    name : str
        Asset name in Motive, e.g. ``"device02"``.
    positions : ndarray, shape (F, 3)
        Position of the rigid-body frame (its pivot) in the take's world frame [m].
    quat_wxyz : ndarray, shape (F, 4)
        Orientation of the rigid body in the world frame, scalar first, as exported (unit to
        the file's rounding).
    id : str
        Motive's asset ID (a hex string in format 1.23), ``""`` if not exported.
    mean_marker_error : ndarray, shape (F,)
        Mean distance between the measured and the expected markers [m]; NaN if absent.
    markers : mapping of str to ndarray, shape (F, 3)
        Measured (reconstructed) positions of the markers labelled to this body [m], keyed by
        marker name without the ``"<body>:"`` prefix.
    solved_markers : mapping of str to ndarray, shape (F, 3)
        Motive's ``Rigid Body Marker`` columns: where the markers should be according to the
        solved pose [m], keyed like ``markers``.
    """

    name: str
    positions: Array
    quat_wxyz: Array
    id: str = ""
    mean_marker_error: Array | None = None
    markers: Mapping[str, Array] | None = None
    solved_markers: Mapping[str, Array] | None = None

    def __post_init__(self) -> None:
        pos = _frozen(self.positions, "positions", (None, 3))
        n = pos.shape[0]
        quat = _frozen(self.quat_wxyz, "quat_wxyz", (n, 4))
        if self.mean_marker_error is None:
            err = _frozen(np.full(n, np.nan), "mean_marker_error", (n,))
        else:
            err = _frozen(self.mean_marker_error, "mean_marker_error", (n,))
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "quat_wxyz", quat)
        object.__setattr__(self, "mean_marker_error", err)
        object.__setattr__(self, "markers", _frozen_markers(self.markers, n, "markers"))
        object.__setattr__(
            self, "solved_markers", _frozen_markers(self.solved_markers, n, "solved_markers")
        )

    @property
    def n_frames(self) -> int:
        """Number of frames ``F``."""
        return int(self.positions.shape[0])

    def transforms(self) -> Array:
        """Poses ``T_world_body`` of the rigid body.

        Returns
        -------
        ndarray, shape (F, 4, 4)
            Homogeneous transforms [m]; the quaternion is normalised first. Frames where the
            body is occluded are NaN (except the last row ``[0, 0, 0, 1]``).
        """
        T = np.zeros((self.n_frames, 4, 4))
        T[:, :3, :3] = _matrix_from_quat_wxyz(self.quat_wxyz)
        T[:, :3, 3] = self.positions
        T[:, 3, 3] = 1.0
        return T


@dataclass(frozen=True, eq=False, kw_only=True)
class MotiveTake:
    """A Motive take: frame numbers, times and tracked assets, SI units, read-only arrays.

    Attributes
    ----------
    time : ndarray, shape (F,)
        Time since the start of the take [s], strictly increasing.
    rigid_bodies : tuple of MotiveRigidBody
        In the order of the file.
    frames : ndarray of int64, shape (F,)
        Motive frame numbers; default ``0 .. F-1``.
    frame_rate : float
        Export frame rate [Hz]; default (``None``) estimated from ``time``.
    markers : mapping of str to ndarray, shape (F, 3)
        Markers not labelled to a rigid body (full Motive names) [m].
    metadata : mapping of str to str
        The key/value pairs of the first header line, verbatim.
    R_world_motive : ndarray, shape (3, 3)
        Axis change applied on reading: ``p_world = R_world_motive @ p_motive``. Identity
        when the data are in Motive's own frame; :data:`R_ZUP_YUP` after ``up_axis="y"``.
    source : str
        The file the take was read from, ``""`` if built in memory.
    """

    time: Array
    rigid_bodies: tuple[MotiveRigidBody, ...]
    frames: NDArray[np.int64] | None = None
    frame_rate: float | None = None
    markers: Mapping[str, Array] | None = None
    metadata: Mapping[str, str] | None = None
    R_world_motive: Array | None = None
    source: str = ""

    def __post_init__(self) -> None:
        time = _frozen(self.time, "time", (None,))
        n = time.shape[0]
        if not np.all(np.isfinite(time)) or np.any(np.diff(time) <= 0):
            raise InputError("must be finite and strictly increasing", key="time")
        if self.frames is None:
            frames = _frozen_ints(np.arange(n))
        else:
            frames = _frozen_ints(self.frames)
            if frames.shape != (n,):
                raise InputError(f"expected shape ({n},), received {frames.shape}", key="frames")
        bodies = tuple(self.rigid_bodies)
        for body in bodies:
            if not isinstance(body, MotiveRigidBody):
                raise InputError("must hold MotiveRigidBody objects", key="rigid_bodies")
        names = [b.name for b in bodies]
        for body in bodies:
            if body.n_frames != n:
                raise InputError(
                    f"has {body.n_frames} frames, the take has {n}",
                    key=f"rigid_bodies[{body.name!r}]",
                )
        dup = sorted({x for x in names if names.count(x) > 1})
        if dup:
            raise InputError(f"duplicate rigid-body names {dup}", key="rigid_bodies")
        if self.frame_rate is None:
            rate = float(1.0 / np.median(np.diff(time))) if n > 1 else math.nan
        else:
            rate = float(self.frame_rate)
            if not rate > 0 or not math.isfinite(rate):
                raise InputError(f"must be positive and finite, received {rate}", key="frame_rate")
        R = np.eye(3) if self.R_world_motive is None else signed_permutation(self.R_world_motive)
        object.__setattr__(self, "time", time)
        object.__setattr__(self, "frames", frames)
        object.__setattr__(self, "rigid_bodies", bodies)
        object.__setattr__(self, "frame_rate", rate)
        object.__setattr__(self, "markers", _frozen_markers(self.markers, n, "markers"))
        object.__setattr__(
            self,
            "metadata",
            MappingProxyType({str(k): str(v) for k, v in (self.metadata or {}).items()}),
        )
        object.__setattr__(self, "R_world_motive", _frozen(R, "R_world_motive", (3, 3)))

    @property
    def n_frames(self) -> int:
        """Number of frames ``F`` (counted from the data rows)."""
        return int(self.time.shape[0])

    @property
    def rigid_body_names(self) -> tuple[str, ...]:
        """Names of the rigid bodies, in file order."""
        return tuple(b.name for b in self.rigid_bodies)

    def rigid_body(self, name: str) -> MotiveRigidBody:
        """The rigid body called ``name``.

        Raises
        ------
        InputError
            If there is none; the message lists the available names.
        """
        for body in self.rigid_bodies:
            if body.name == name:
                return body
        where = f" in {self.source}" if self.source else ""
        raise InputError(
            f"no rigid body {name!r}{where}; available: {list(self.rigid_body_names)}",
            key="rigid_body",
        )
