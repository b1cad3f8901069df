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

A robot may also carry its mass distribution (optional): a mass and a centre of mass per link
(link ``i`` is the body moved by joint ``i``, its centre of mass in frame ``i`` of eq. 8), a
payload (mass, centre of mass in the tool frame) and the gravity vector in the base frame. Such
a robot has ``n`` more parameters, the joint compliances ``c1 .. cn`` [rad/(N m) for a revolute
joint, m/N for a prismatic one] after the tool's (``6 n + 12`` in all), none identified by
default; ``kincal.compliance`` gives the deflection ``dq_i = c_i tau_i(q)`` they cause. A robot
without masses has exactly the ``5 n + 12`` parameters above.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from types import MappingProxyType
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal.errors import InputError
from kincal.spatial import transform_from_xyz_rpy
from kincal.units import COMPLIANCE_SPAN_PRISMATIC, COMPLIANCE_SPAN_REVOLUTE

__all__ = [
    "FRAME_PARAMETERS",
    "GRAVITY",
    "LINK_PARAMETERS",
    "PARALLEL_TOL_RAD",
    "JointType",
    "Robot",
    "default_identify_mask",
    "identify_mask_from_spec",
    "parameter_names",
]

Array = NDArray[np.float64]
JointType = Literal["revolute", "prismatic"]

LINK_PARAMETERS: tuple[str, ...] = ("theta", "d", "a", "alpha", "beta")
#: consecutive joint axes closer than this angle [rad] are parallel: Hayati's ``beta`` instead
#: of ``d`` (and, in the URDF import, instead of a common normal that would lie more than
#: ~1e4 times the axes' offset away, where its rounding would no longer be exact)
PARALLEL_TOL_RAD = 1e-4
FRAME_PARAMETERS: tuple[str, ...] = ("x", "y", "z", "rx", "ry", "rz")
#: which link parameters are lengths (the others are angles)
_LINK_IS_LENGTH = (False, True, True, False, False)
_FRAME_IS_LENGTH = (True, True, True, False, False, False)
#: default gravity vector in the base frame [m/s^2] (9.81 m/s^2, base z up)
GRAVITY: tuple[float, float, float] = (0.0, 0.0, -9.81)


def parameter_names(n_joints: int, *, compliance: bool = False) -> tuple[str, ...]:
    """Names of the full parameter vector of an ``n_joints`` arm, in order (5 n + 12).

    With ``compliance`` (a robot with masses) the joint compliances ``c1 .. cn`` follow.
    """
    names = [f"{p}{i + 1}" for i in range(n_joints) for p in LINK_PARAMETERS]
    names += [f"base_{p}" for p in FRAME_PARAMETERS]
    names += [f"tool_{p}" for p in FRAME_PARAMETERS]
    if compliance:
        names += [f"c{i + 1}" for i in range(n_joints)]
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
    masses : array_like, shape (n,), optional
        Mass of each link [kg] (link ``i`` is moved by joint ``i``). Giving masses adds the
        compliances ``c1 .. cn`` to the parameter vector.
    coms : array_like, shape (n, 3), optional
        Centre of mass of each link in its link frame ``i`` (eq. 8) [m]; default the origin.
        Only with ``masses``.
    payload_mass : float
        Mass of the payload (probe, tool) [kg], default 0. Only with ``masses``.
    payload_com : array_like, shape (3,)
        Centre of mass of the payload in the tool frame [m].
    gravity : array_like, shape (3,)
        Gravity vector in the base frame [m/s^2], default :data:`GRAVITY`.
    compliance : array_like, shape (n,), optional
        Joint compliances ``c_i`` [rad/(N m) or m/N], default 0. Only with ``masses``.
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
    masses: Array | None = None
    coms: Array | None = None
    payload_mass: float = 0.0
    payload_com: Array = field(default_factory=lambda: np.zeros(3))
    gravity: Array = field(default_factory=lambda: np.array(GRAVITY))
    compliance: Array | None = None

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
        self._check_masses(n)
        P = self.n_parameters
        if self.identify is None:
            mask = default_identify_mask(links, types)
        else:
            mask = np.array(self.identify, dtype=bool)
        if mask.shape == (5 * n + 12,) and P > 5 * n + 12:
            mask = np.concatenate([mask, np.zeros(P - mask.size, dtype=bool)])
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

    def _check_masses(self, n: int) -> None:
        """Validate and freeze the optional mass distribution, gravity and compliances."""
        object.__setattr__(self, "gravity", _frozen(self.gravity, (3,), "gravity"))
        object.__setattr__(self, "payload_com", _frozen(self.payload_com, (3,), "payload_com"))
        pm = float(self.payload_mass)
        if not (np.isfinite(pm) and pm >= 0.0):
            raise ValueError(f"payload_mass: expected a finite mass >= 0 [kg], got {pm!r}")
        object.__setattr__(self, "payload_mass", pm)
        if self.masses is None:
            for key, val in (("coms", self.coms), ("compliance", self.compliance)):
                if val is not None:
                    raise ValueError(f"{key}: needs the link masses (masses=...)")
            if pm != 0.0:
                raise ValueError("payload_mass: needs the link masses (masses=...)")
            return
        masses = _frozen(self.masses, (n,), "masses")
        if np.any(masses < 0.0):
            raise ValueError(f"masses: expected masses >= 0 [kg], got {masses.tolist()}")
        object.__setattr__(self, "masses", masses)
        coms = np.zeros((n, 3)) if self.coms is None else self.coms
        object.__setattr__(self, "coms", _frozen(coms, (n, 3), "coms"))
        c = np.zeros(n) if self.compliance is None else self.compliance
        object.__setattr__(self, "compliance", _frozen(c, (n,), "compliance"))

    # -- sizes and names -------------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        """Number of joints ``n``."""
        return int(self.links.shape[0])

    @property
    def has_masses(self) -> bool:
        """True when the robot carries link masses (and so the compliances ``c1 .. cn``)."""
        return self.masses is not None

    @property
    def deflects(self) -> bool:
        """True when gravity deflects the joints: masses and some non-zero compliance."""
        return self.compliance is not None and bool(np.any(self.compliance != 0.0))

    @property
    def joint_compliance(self) -> Array:
        """The compliances ``c1 .. cn`` (n,) [rad/(N m), m/N]; zeros without masses."""
        return np.zeros(self.n_joints) if self.compliance is None else self.compliance

    @property
    def n_parameters(self) -> int:
        """Length of the full parameter vector, ``5 n + 12`` (``6 n + 12`` with masses)."""
        return 5 * self.n_joints + 12 + (self.n_joints if self.has_masses else 0)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Names of the full parameter vector."""
        return parameter_names(self.n_joints, compliance=self.has_masses)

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
        """Boolean (P,): True where a parameter is a length [m], False for angles (and ``c_i``)."""
        extra = (False,) * (self.n_parameters - 5 * self.n_joints - 12)
        return np.array(_LINK_IS_LENGTH * self.n_joints + _FRAME_IS_LENGTH * 2 + extra, dtype=bool)

    @property
    def is_angle(self) -> NDArray[np.bool_]:
        """Boolean (P,): True where a parameter is an angle [rad] (not a length, not a ``c_i``)."""
        return ~(self.is_length | self.is_compliance)

    def parameter_unit(self, name: str) -> str:
        """SI unit of a named parameter: ``"m"``, ``"rad"``, ``"rad/(N m)"`` or ``"m/N"``."""
        k = self.index(name)
        if self.is_compliance[k]:
            return "rad/(N m)" if self.revolute[k - 5 * self.n_joints - 12] else "m/N"
        return "m" if self.is_length[k] else "rad"

    def parameter_spans(self, length: float, angle: float) -> Array:
        """Per-parameter scale (P,): ``length`` [m] for lengths, ``angle`` [rad] for angles, and
        for the compliances ``units.COMPLIANCE_SPAN_REVOLUTE`` [rad/(N m)] or
        ``COMPLIANCE_SPAN_PRISMATIC`` [m/N] by joint type (a compliance is neither)."""
        span = np.where(self.is_length, float(length), float(angle))
        if self.has_masses:
            span[5 * self.n_joints + 12 :] = np.where(
                self.revolute, COMPLIANCE_SPAN_REVOLUTE, COMPLIANCE_SPAN_PRISMATIC
            )
        return span

    @property
    def is_compliance(self) -> NDArray[np.bool_]:
        """Boolean (P,): True for the compliances ``c1 .. cn`` (only a robot with masses has them)."""
        out = np.zeros(self.n_parameters, dtype=bool)
        out[5 * self.n_joints + 12 :] = True
        return out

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
        """The full parameter vector (5 n + 12,) [m, rad]; with masses ``c1 .. cn`` follow."""
        extra = () if self.compliance is None else (self.compliance,)
        return np.concatenate([self.links.ravel(), self.base, self.tool, *extra])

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
            self, links=p[: 5 * n].reshape(n, 5), base=p[5 * n : 5 * n + 6],
            tool=p[5 * n + 6 : 5 * n + 12],
            compliance=p[5 * n + 12 :] if self.has_masses else None,
        )  # fmt: skip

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
            and self._same_masses(other, atol)
        )

    def _same_masses(self, other: Robot, atol: float) -> bool:
        if self.masses is None or other.masses is None:
            return self.masses is None and other.masses is None
        assert self.coms is not None and other.coms is not None  # set with the masses
        pairs = [(self.masses, other.masses), (self.coms, other.coms),
                 (self.payload_com, other.payload_com), (self.gravity, other.gravity)]  # fmt: skip
        return self.payload_mass == other.payload_mass and all(
            np.allclose(a, b, atol=atol, rtol=0.0) for a, b in pairs
        )


def _parallel_next(links: Array, parallel_tol: float) -> NDArray[np.bool_]:
    """Boolean (n,): joint axes i and i + 1 parallel within ``parallel_tol`` [rad] (i < n).

    The angle between ``z_(i-1)`` and ``z_i = Rz(theta) Rx(alpha) Ry(beta) z_(i-1)`` has cosine
    ``cos(alpha) cos(beta)``; antiparallel axes (``alpha = pi``) count as parallel.
    """
    c = np.clip(np.abs(np.cos(links[:, 3]) * np.cos(links[:, 4])), 0.0, 1.0)
    out: NDArray[np.bool_] = np.sqrt(1.0 - c * c) < np.sin(parallel_tol)
    out[-1] = False
    return out


def _hom_rot(axis: int, ang: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """Elementary rotations (..., 4, 4) about x, y or z (complex angles allowed)."""
    c, s = np.cos(ang), np.sin(ang)
    T = np.zeros((*ang.shape, 4, 4), dtype=np.complex128)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    T[..., axis, axis] = 1.0
    T[..., 3, 3] = 1.0
    T[..., i, i] = c
    T[..., j, j] = c
    T[..., i, j] = -s
    T[..., j, i] = s
    return T


def _hom_trans(axis: int, dist: NDArray[np.complex128]) -> NDArray[np.complex128]:
    T = np.zeros((*dist.shape, 4, 4), dtype=np.complex128)
    T[..., range(4), range(4)] = 1.0
    T[..., axis, 3] = dist
    return T


def _frame(v: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """``Trans(x, y, z) Rz(rz) Ry(ry) Rx(rx)`` from (..., 6)."""
    T = _hom_rot(2, v[..., 5]) @ _hom_rot(1, v[..., 4]) @ _hom_rot(0, v[..., 3])
    T[..., :3, 3] = v[..., :3]
    return T


#: fixed seed of the joint values at which :func:`default_identify_mask` tests ranks
_MASK_SEED = 20240611
#: at least this many poses, and always more rows (6 or 3 a pose) than parameters
_MASK_POSES = 12
#: a parameter whose scaled column is within this relative distance of the span of the
#: columns already chosen is redundant (a condition number of 1e5 at the nominal model)
_MASK_RANK_TOL = 1e-5
_COMPLEX_STEP = 1e-30


def _scaled_jacobian(
    params: Array, revolute: NDArray[np.bool_], position_only: bool
) -> NDArray[np.float64]:
    """Complex-step identification Jacobian, (rows, 5 n + 12), dimensionless (see below)."""
    n = revolute.size
    P = params.size
    L = max(0.1, float(np.abs(params[: 5 * n].reshape(n, 5)[:, 1:3]).sum()))
    N = max(_MASK_POSES, -(-P // (3 if position_only else 6)) + 4)
    rng = np.random.default_rng(_MASK_SEED)
    q = np.where(revolute, rng.uniform(-np.pi, np.pi, (N, n)),
                 rng.uniform(-0.5 * L, 0.5 * L, (N, n)))  # fmt: skip
    phi = np.tile(params.astype(np.complex128), (P, 1))
    phi[np.arange(P), np.arange(P)] += 1j * _COMPLEX_STEP
    phi = phi[:, None, :]  # (P, 1, 5n+12), broadcast against poses (N,)
    T = np.broadcast_to(_frame(phi[..., 5 * n : 5 * n + 6]), (P, N, 4, 4))
    for i in range(n):
        th, d, a, al, be = (phi[..., 5 * i + k] for k in range(5))
        if revolute[i]:
            th = th + q[:, i]
        else:
            d = d + q[:, i]
        th, d = np.broadcast_arrays(th, d)
        A = _hom_rot(2, th) @ _hom_trans(2, d) @ _hom_trans(0, np.broadcast_to(a, th.shape))
        A = (
            A
            @ _hom_rot(0, np.broadcast_to(al, th.shape))
            @ _hom_rot(1, np.broadcast_to(be, th.shape))
        )
        T = T @ A
    T = T @ _frame(phi[..., 5 * n + 6 :])
    dT = T.imag / _COMPLEX_STEP
    R0 = T.real[..., :3, :3]
    S = dT[..., :3, :3] @ np.swapaxes(R0, -1, -2)
    w = 0.5 * np.stack([S[..., 2, 1] - S[..., 1, 2], S[..., 0, 2] - S[..., 2, 0],
                        S[..., 1, 0] - S[..., 0, 1]], axis=-1)  # fmt: skip
    rows = dT[..., :3, 3] / L if position_only else np.concatenate([dT[..., :3, 3] / L, w], -1)
    J = rows.reshape(P, -1).T  # (N * rows, P)
    is_len = np.array(_LINK_IS_LENGTH * n + _FRAME_IS_LENGTH * 2, dtype=bool)
    J[:, is_len] *= L
    return J


@lru_cache(maxsize=256)
def _greedy_mask(
    key: bytes, n: int, revolute_key: bytes, base: bool, tool: bool, position_only: bool,
    parallel_tol: float,
) -> bytes:  # fmt: skip
    params = np.frombuffer(key, dtype=np.float64)
    revolute = np.frombuffer(revolute_key, dtype=bool)
    links = params[: 5 * n].reshape(n, 5)
    par = _parallel_next(links, parallel_tol)
    order: list[int] = []
    if base:
        order += range(5 * n, 5 * n + 6)
    if tool:
        order += range(5 * n + 6, 5 * n + 12)
    for i in range(n):
        order += (
            [5 * i, 5 * i + 2, 5 * i + 3, 5 * i + 4] if par[i] else [5 * i + k for k in range(4)]
        )
    order += [5 * i + 1 for i in range(n) if par[i]]  # demoted: d_i of parallel axes
    # last resort: beta_i of non-parallel links, redundant for 6-D data except beta_n with a
    # known tool (left out, the paper's choice); position-only data may need them
    order += [5 * i + 4 for i in range(n) if not par[i] and (i < n - 1 or tool)]
    J = _scaled_jacobian(params, revolute, position_only)
    mask = np.zeros(5 * n + 12, dtype=bool)
    basis = np.zeros((J.shape[0], 0))
    for k in order:
        c = J[:, k]
        nc = float(np.linalg.norm(c))
        if nc < 1e-12:
            continue
        r = c - basis @ (basis.T @ c)
        r = r - basis @ (basis.T @ r)
        nr = float(np.linalg.norm(r))
        if nr > _MASK_RANK_TOL * nc:
            mask[k] = True
            basis = np.column_stack([basis, r / nr])
    return mask.tobytes()


def default_identify_mask(
    links: ArrayLike,
    joint_types: Sequence[str] | None = None,
    *,
    parallel_tol: float = PARALLEL_TOL_RAD,
    base: bool = False,
    tool: bool = False,
    position_only: bool = False,
    frames: ArrayLike | None = None,
) -> NDArray[np.bool_]:
    """The default identify mask: a maximal identifiable set in the paper's parametrisation.

    Candidates, in order of preference (sec. 3.1, 5.2 of the paper): the base and tool frames
    when asked for (``base``, ``tool``), then ``theta, d, a, alpha`` of every link, except that
    for a link ``i < n`` whose axes ``i`` and ``i + 1`` are parallel within ``parallel_tol``
    [rad] (default 1e-4) Hayati's ``beta_i`` is preferred to ``d_i`` (``d_i`` is tried after the others);
    ``beta_i`` of a non-parallel link comes last (for 6-D data it is always redundant; position-
    only data may need it) and ``beta_n`` of the last link is not a candidate unless the tool is
    identified (the paper's choice; add it with ``+beta<n>``). A
    candidate is kept when its column of the identification Jacobian at fixed, well spread
    joint values (complex-step derivatives, exact; lengths scaled by the arm's size) is not in
    the span of the columns kept before it, to a relative ``1e-5``. The result is therefore
    full rank at the nominal model and maximal among the candidates: for any chain (prismatic
    joints, parallel axes after a prismatic joint: ``beta`` and one ``d``; intersecting wrist
    axes; with the base and tool frames, whose redundant link parameters ``theta1, d1`` and
    those of the last link are dropped). For ARIA this gives the paper's 24 parameters
    (``beta2`` instead of ``d2``).

    Parameters
    ----------
    links : array_like, shape (n, 5)
    joint_types : sequence of {"revolute", "prismatic"}, optional
        Default all revolute.
    parallel_tol : float
        Axis angle [rad] below which consecutive axes count as parallel.
    base, tool : bool
        Also identify the base / tool frame (6 parameters each).
    position_only : bool
        Rank for position measurements only (tool orientation then drops out).
    frames : array_like, shape (12,), optional
        ``base`` and ``tool`` values (only position-only ranks depend on them); default zero.
    """
    links = np.asarray(links, dtype=np.float64)
    if links.ndim != 2 or links.shape[1] != 5 or links.shape[0] < 1:
        raise ValueError(f"links: expected shape (n, 5) with n >= 1, got {links.shape}")
    n = links.shape[0]
    types = ["revolute"] * n if joint_types is None else list(joint_types)
    if len(types) != n:
        raise ValueError(f"joint_types: expected {n} entries, got {len(types)}")
    fr = np.zeros(12) if frames is None else np.asarray(frames, dtype=np.float64).reshape(12)
    params = np.ascontiguousarray(np.concatenate([links.ravel(), fr]) + 0.0)
    revolute = np.array([t == "revolute" for t in types], dtype=bool)
    raw = _greedy_mask(params.tobytes(), n, revolute.tobytes(), bool(base), bool(tool),
                       bool(position_only), float(parallel_tol))  # fmt: skip
    return np.frombuffer(raw, dtype=bool).copy()


_SPEC_TERM = re.compile(r"\s*([+\-,]?)\s*([A-Za-z_][A-Za-z0-9_]*)\s*")


def identify_mask_from_spec(spec: str, robot: Robot) -> NDArray[np.bool_]:
    """An identify mask from a spec like ``default+base+tool-theta1`` (the ``--identify`` syntax).

    Terms are joined by ``+`` (identify), ``-`` (do not identify) or ``,`` (same as ``+``);
    the first term needs no sign. ``default`` is :func:`default_identify_mask` of the robot,
    computed together with ``base`` and/or ``tool`` when ``+base``/``+tool`` appear in the spec
    (so ``default+base+tool`` is maximal and full rank: ``theta1, d1`` and the last link's
    parameters give way to the frames); ``base`` / ``tool`` alone stand for their six
    parameters; any other term is a parameter name (``beta6``, ``tool_rz``). Terms apply left to
    right after ``default``. ``theta1,d1,a1`` (a plain list) still works.

    Raises
    ------
    InputError
        An unknown term or a malformed spec (callers add where it came from).
    """
    text = str(spec)
    terms: list[tuple[str, str]] = []
    pos = 0
    while pos < len(text):
        m = _SPEC_TERM.match(text, pos)
        if m is None or m.end() == pos:
            raise InputError(f"cannot read {text!r} at {text[pos:]!r}; expected terms like "
                             "default+base+tool-theta1")  # fmt: skip
        terms.append((m.group(1) or "+", m.group(2)))
        pos = m.end()
    if not terms:
        raise InputError("empty identify spec; expected e.g. 'default'")
    names = robot.parameter_names
    n = robot.n_joints
    groups = {"base": names[5 * n : 5 * n + 6], "tool": names[5 * n + 6 : 5 * n + 12]}
    for k, (sign, term) in enumerate(terms):
        if term == "default" and (sign == "-" or k > 0):
            raise InputError(f"'default' must be the first term of {text!r}")
        if term != "default" and term not in groups and term not in names:
            raise InputError(
                f"unknown parameter {term!r} in {text!r}; expected default, base, tool or a "
                f"parameter name (theta1 .. beta{n}, base_x .. base_rz, tool_x .. tool_rz"
                + (f", c1 .. c{n}" if robot.has_masses else "")
                + ")"
            )
    mask = np.zeros(robot.n_parameters, dtype=bool)
    rest = terms
    if terms[0][1] == "default":
        plus = {t for s, t in terms if s in "+,"}
        mask = default_identify_mask(robot.links, robot.joint_types, base="base" in plus,
                                     tool="tool" in plus, frames=np.concatenate(
                                         [robot.base, robot.tool]))  # fmt: skip
        mask = np.concatenate([mask, np.zeros(robot.n_parameters - mask.size, dtype=bool)])
        rest = [(s, t) for s, t in terms[1:] if not (t in groups and s in "+,")]
    for sign, term in rest:
        for name in groups.get(term, (term,)):
            mask[names.index(name)] = sign != "-"
    return mask
