"""The robot model: a Hayati/mDH link table, joint types and limits, base and tool, identify mask.

A link transform is paper eq. 8,
``A_i(q_i) = Rz(q_i + theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i) Ry(beta_i)`` for a revolute joint
(for a prismatic joint ``q_i`` adds to ``d_i`` instead), and the end-effector pose is eq. 6,
``T_base_tool(q) = T_base_0 A_1(q_1) ... A_n(q_n) T_n_tool``.

The full parameter vector has ``5 n + 12`` entries in a fixed order with stable names:
``theta1, d1, a1, alpha1, beta1, ..., thetan, ..., betan`` followed by
``base_x, base_y, base_z, base_rx, base_ry, base_rz`` and ``tool_x, ..., tool_rz``, where
the base and tool frames are ``Trans(x, y, z) Rz(rz) Ry(ry) Rx(rx)`` (RPY/zyx).
Lengths are metres and angles radians everywhere in this module.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal.spatial import transform_from_xyz_rpy

__all__ = [
    "FRAME_PARAMETERS",
    "LINK_PARAMETERS",
    "JointType",
    "Robot",
    "default_identify_mask",
    "parameter_names",
]

Array = NDArray[np.float64]
JointType = Literal["revolute", "prismatic"]

LINK_PARAMETERS: tuple[str, ...] = ("theta", "d", "a", "alpha", "beta")
FRAME_PARAMETERS: tuple[str, ...] = ("x", "y", "z", "rx", "ry", "rz")
#: which link parameters are lengths (the others are angles)
_LINK_IS_LENGTH = (False, True, True, False, False)
_FRAME_IS_LENGTH = (True, True, True, False, False, False)


def parameter_names(n_joints: int) -> tuple[str, ...]:
    """Names of the full parameter vector of an ``n_joints`` arm, in order (5 n + 12)."""
    names = [f"{p}{i + 1}" for i in range(n_joints) for p in LINK_PARAMETERS]
    names += [f"base_{p}" for p in FRAME_PARAMETERS]
    names += [f"tool_{p}" for p in FRAME_PARAMETERS]
    return tuple(names)


def _frozen(a: ArrayLike, shape: tuple[int | None, ...], name: str) -> Array:
    """A read-only float64 copy of ``a`` with the given shape (``None``: any length), finite."""
    arr = np.array(a, dtype=np.float64)
    if arr.ndim != len(shape) or any(
        s is not None and s != t for s, t in zip(shape, arr.shape, strict=True)
    ):
        want = ", ".join("m" if s is None else str(s) for s in shape)
        want = f"({want},)" if len(shape) == 1 else f"({want})"
        raise ValueError(f"{name}: expected shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: every value must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Robot:
    """A serial arm in the paper's Hayati/mDH convention (eq. 6-9).

    Parameters
    ----------
    links : array_like, shape (n, 5)
        ``theta, d, a, alpha, beta`` of each link [rad, m, m, rad, rad].
    joint_types : sequence of {"revolute", "prismatic"}, length n
    limits : array_like, shape (n, 2)
        Lower and upper joint limits [rad or m].
    base : array_like, shape (6,)
        ``x, y, z, rx, ry, rz`` of ``T_base_0 = Trans(x, y, z) Rz(rz) Ry(ry) Rx(rx)`` [m, rad].
    tool : array_like, shape (6,)
        The same for ``T_n_tool``.
    identify : array_like of bool, shape (5 n + 12,)
        Which parameters are identified, in :attr:`parameter_names` order; default
        :func:`default_identify_mask`.
    name : str
    joint_names : sequence of str, optional
        Names of the joints (default ``joint1 .. jointn``), used by exports and importers.
    metadata : mapping
        Free-form provenance (source file, calibration, date); kept by the YAML round trip.
    """

    links: Array
    joint_types: tuple[JointType, ...]
    limits: Array
    base: Array = field(default_factory=lambda: np.zeros(6))
    tool: Array = field(default_factory=lambda: np.zeros(6))
    identify: NDArray[np.bool_] | None = None
    name: str = "robot"
    joint_names: tuple[str, ...] | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        links = np.asarray(self.links, dtype=np.float64)
        if links.ndim != 2 or links.shape[1] != 5 or links.shape[0] < 1:
            raise ValueError(f"links: expected shape (n, 5) with n >= 1, got {links.shape}")
        n = links.shape[0]
        object.__setattr__(self, "links", _frozen(links, (n, 5), "links"))
        types = tuple(self.joint_types)
        if len(types) != n:
            raise ValueError(f"joint_types: expected {n} entries, got {len(types)}")
        for i, t in enumerate(types):
            if t not in ("revolute", "prismatic"):
                raise ValueError(f"joint_types[{i}]: expected 'revolute' or 'prismatic', got {t!r}")
        object.__setattr__(self, "joint_types", types)
        limits = _frozen(self.limits, (n, 2), "limits")
        bad = np.nonzero(limits[:, 0] > limits[:, 1])[0]
        if bad.size:
            raise ValueError(f"limits: lower > upper for joint(s) {(bad + 1).tolist()}")
        object.__setattr__(self, "limits", limits)
        object.__setattr__(self, "base", _frozen(self.base, (6,), "base"))
        object.__setattr__(self, "tool", _frozen(self.tool, (6,), "tool"))
        P = 5 * n + 12
        if self.identify is None:
            mask = default_identify_mask(links, types)
        else:
            mask = np.array(self.identify, dtype=bool)
            if mask.shape != (P,):
                raise ValueError(f"identify: expected shape ({P},), got {mask.shape}")
        mask.setflags(write=False)
        object.__setattr__(self, "identify", mask)
        names = (
            tuple(f"joint{i + 1}" for i in range(n))
            if self.joint_names is None
            else tuple(str(x) for x in self.joint_names)
        )
        if len(names) != n or len(set(names)) != n:
            raise ValueError(f"joint_names: expected {n} distinct names, got {list(names)}")
        object.__setattr__(self, "joint_names", names)
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))

    # -- sizes and names -------------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        """Number of joints ``n``."""
        return int(self.links.shape[0])

    @property
    def n_parameters(self) -> int:
        """Length of the full parameter vector, ``5 n + 12``."""
        return 5 * self.n_joints + 12

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Names of the full parameter vector."""
        return parameter_names(self.n_joints)

    @property
    def identified_names(self) -> tuple[str, ...]:
        """Names of the identified parameters, in vector order."""
        mask = self.identify_mask
        return tuple(n for n, m in zip(self.parameter_names, mask, strict=True) if m)

    @property
    def identify_mask(self) -> NDArray[np.bool_]:
        """The identify mask (never None after construction)."""
        assert self.identify is not None  # set in __post_init__
        return self.identify

    @property
    def is_length(self) -> NDArray[np.bool_]:
        """Boolean (5 n + 12,): True where a parameter is a length [m], False for angles."""
        return np.array(_LINK_IS_LENGTH * self.n_joints + _FRAME_IS_LENGTH * 2, dtype=bool)

    @property
    def revolute(self) -> NDArray[np.bool_]:
        """Boolean (n,): True for revolute joints."""
        return np.array([t == "revolute" for t in self.joint_types], dtype=bool)

    # -- frames ---------------------------------------------------------------------------
    @property
    def T_base_0(self) -> Array:
        """Base transform (4, 4), frame 0 in the base (measurement) frame."""
        return transform_from_xyz_rpy(self.base[:3], self.base[3:])

    @property
    def T_n_tool(self) -> Array:
        """Tool transform (4, 4), tool frame in the last link frame."""
        return transform_from_xyz_rpy(self.tool[:3], self.tool[3:])

    # -- parameter vector -----------------------------------------------------------------
    @property
    def parameters(self) -> Array:
        """The full parameter vector (5 n + 12,) [m, rad]."""
        return np.concatenate([self.links.ravel(), self.base, self.tool])

    def parameter(self, name: str) -> float:
        """Value of one named parameter."""
        return float(self.parameters[self.index(name)])

    def index(self, name: str) -> int:
        """Position of a named parameter in the full vector."""
        try:
            return self.parameter_names.index(name)
        except ValueError:
            raise ValueError(
                f"unknown parameter {name!r}; expected one of {', '.join(self.parameter_names)}"
            ) from None

    def with_parameters(self, values: ArrayLike | Mapping[str, float]) -> Robot:
        """A copy with new parameter values: a full vector (5 n + 12,) or a name -> value map."""
        p = self.parameters.copy()
        if isinstance(values, Mapping):
            for k, v in values.items():
                p[self.index(k)] = float(v)
        else:
            arr = np.asarray(values, dtype=np.float64)
            if arr.shape != p.shape:
                raise ValueError(f"values: expected shape {p.shape}, got {arr.shape}")
            p = arr.copy()
        n = self.n_joints
        return dataclasses.replace(
            self, links=p[: 5 * n].reshape(n, 5), base=p[5 * n : 5 * n + 6], tool=p[5 * n + 6 :]
        )

    def with_identified(self, values: ArrayLike) -> Robot:
        """A copy with the identified parameters (in :attr:`identified_names` order) replaced."""
        p = self.parameters.copy()
        mask = self.identify_mask
        arr = np.asarray(values, dtype=np.float64)
        if arr.shape != (int(mask.sum()),):
            raise ValueError(f"values: expected shape ({int(mask.sum())},), got {arr.shape}")
        p[mask] = arr
        return self.with_parameters(p)

    def with_identify(self, names: str | Iterable[str] | NDArray[np.bool_]) -> Robot:
        """A copy identifying exactly the given parameter names (or a full boolean mask)."""
        if isinstance(names, np.ndarray) and names.dtype == bool:
            return dataclasses.replace(self, identify=names.copy())
        if isinstance(names, str):
            names = [names]
        mask = np.zeros(self.n_parameters, dtype=bool)
        for name in names:
            mask[self.index(name)] = True
        return dataclasses.replace(self, identify=mask)

    def with_base(self, base: ArrayLike) -> Robot:
        """A copy with a new base ``(x, y, z, rx, ry, rz)`` [m, rad]."""
        return dataclasses.replace(self, base=np.asarray(base, dtype=np.float64))

    def with_tool(self, tool: ArrayLike) -> Robot:
        """A copy with a new tool ``(x, y, z, rx, ry, rz)`` [m, rad]."""
        return dataclasses.replace(self, tool=np.asarray(tool, dtype=np.float64))

    # -- joint values ---------------------------------------------------------------------
    def check_joints(self, q: ArrayLike, name: str = "q") -> Array:
        """Validate joint values: returns a float64 array (N, n); a 1-D input is one pose."""
        arr = np.asarray(q, dtype=np.float64)
        if arr.ndim == 1:
            arr = arr[None, :]
        if arr.ndim != 2 or arr.shape[1] != self.n_joints:
            raise ValueError(f"{name}: expected shape (N, {self.n_joints}), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: every value must be finite")
        return np.ascontiguousarray(arr)

    def within_limits(self, q: ArrayLike, *, tol: float = 1e-12) -> NDArray[np.bool_]:
        """Boolean (N,): True where every joint is inside its limits (with ``tol``)."""
        arr = self.check_joints(q)
        lo, hi = self.limits[:, 0] - tol, self.limits[:, 1] + tol
        inside: NDArray[np.bool_] = np.all((arr >= lo) & (arr <= hi), axis=1)
        return inside

    def __repr__(self) -> str:
        return (
            f"Robot(name={self.name!r}, n_joints={self.n_joints}, "
            f"identified={len(self.identified_names)}/{self.n_parameters})"
        )

    def equals(self, other: Robot, *, atol: float = 0.0) -> bool:
        """True when every field agrees (parameters and limits to ``atol``)."""
        return (
            self.n_joints == other.n_joints
            and self.joint_types == other.joint_types
            and self.name == other.name
            and self.joint_names == other.joint_names
            and dict(self.metadata) == dict(other.metadata)
            and bool(np.allclose(self.parameters, other.parameters, atol=atol, rtol=0.0))
            and bool(np.allclose(self.limits, other.limits, atol=atol, rtol=0.0))
            and bool(np.array_equal(self.identify_mask, other.identify_mask))
        )


def default_identify_mask(
    links: ArrayLike, joint_types: Sequence[str] | None = None, *, parallel_tol: float = 1e-6
) -> NDArray[np.bool_]:
    """The default identify mask, as the paper chooses it (sec. 3.1, 5.2).

    ``theta, d, a, alpha`` of every link, except that for a link ``i < n`` whose twist
    ``alpha_i`` is 0 or pi (joint axes ``i`` and ``i + 1`` parallel) Hayati's ``beta_i``
    replaces ``d_i``, which is then not identifiable. For a prismatic joint ``d_i`` is kept
    and ``theta_i`` is kept too. Base and tool are not identified. For ARIA this gives the
    paper's 24 parameters (``beta2`` instead of ``d2``).
    """
    links = np.asarray(links, dtype=np.float64)
    n = links.shape[0]
    mask = np.zeros(5 * n + 12, dtype=bool)
    for i in range(n):
        mask[5 * i : 5 * i + 4] = True
        alpha = float(links[i, 3])
        parallel = abs(np.sin(alpha)) < parallel_tol
        revolute = joint_types is None or joint_types[i] == "revolute"
        if parallel and i < n - 1 and revolute:
            mask[5 * i + 1] = False
            mask[5 * i + 4] = True
    return mask
