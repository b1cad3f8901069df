"""Observability indices of the identification Jacobian (paper eq. 17; Sun & Hollerbach 2008).

For ``m`` poses the identification Jacobians ``J_l`` (6 x P each, :func:`kincal.jacobian.
identification_jacobian`) are stacked into one ``6 m x P`` matrix with singular values
``s_1 >= ... >= s_P``. The five indices gathered by Sun & Hollerbach (ICRA 2008) are

======  ======================================  =========================================
name    value                                   source
======  ======================================  =========================================
``O1``  ``(s_1 s_2 ... s_P)^(1/P) / sqrt(m)``   Borm & Menq (the volume of the ellipsoid)
``O2``  ``s_P / s_1``                           inverse condition number, paper eq. 17
``O3``  ``s_P``                                 minimum singular value
``O4``  ``s_P**2 / s_1``                        noise amplification, Nahvi & Hollerbach
``O5``  ``1 / (1/s_1 + ... + 1/s_P)``           Sun & Hollerbach
======  ======================================  =========================================

Every index is 0 for a rank-deficient Jacobian and grows as the parameters become better
observable. ``O1`` and ``O2`` are invariant to the number of poses in the sense that repeating
a pose set leaves them unchanged; ``O3 .. O5`` grow with ``sqrt(m)``.

Column scaling is explicit (``scaling=``): ``None`` uses the Jacobian in SI units (m and rad
mixed, so a length column and an angle column are compared as if 1 m and 1 rad were the same
size), ``"range"`` multiplies each column by the parameter's expected error range (default
5 mm for lengths, 5 deg for angles, paper sec. 2.4) so that every column is the pose change
caused by a typical manufacturing error, and an array gives the factors directly.

The *stacked* index is the default. The per-pose variant (:func:`pose_indices`) uses one
pose's 6 x P Jacobian, whose rank is at most 6: for ARIA's P = 24 its ``s_7 .. s_24`` are 0,
so every per-pose index over all P singular values is 0 and says nothing. With
``nonzero=True`` it is computed from the first ``min(6, P)`` singular values instead, a
measure of how evenly one pose excites its six task directions, used to find configurations
of near-equal observability (workspace clustering, sec. 4.2).

Identifiability (:func:`analyze_columns`, :class:`Identifiability`) is the structural side of
the same Jacobian: its rank after column normalisation, the parameters a greedy rank-revealing
pass drops (in :func:`keep_order`) and, for each, the combination the data do determine.
:func:`kincal.identification.analyze_identifiability` applies it to the weighted Jacobian of a
dataset.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal._memo import Recent
from kincal.jacobian import identification_jacobian, parameter_columns
from kincal.model import Robot, default_identify_mask
from kincal.units import MANUFACTURING_ANGLE, MANUFACTURING_LENGTH

__all__ = [
    "CONDITION_WARNING",
    "INDICES",
    "RANK_RTOL",
    "Identifiability",
    "IndexName",
    "analyze_columns",
    "check_index",
    "column_scales",
    "finite_or_none",
    "index_from_singular_values",
    "keep_order",
    "observability",
    "observability_index",
    "pose_indices",
    "resolve_scaling",
    "stack_jacobian",
]

Array = NDArray[np.float64]
IndexName = Literal["O1", "O2", "O3", "O4", "O5"]
Scaling = Literal["range"] | ArrayLike | None

#: the index names, in order
INDICES: tuple[str, ...] = ("O1", "O2", "O3", "O4", "O5")
#: default expected error ranges of column scaling (paper sec. 2.4): 5 mm, 5 deg
DEFAULT_LENGTH_RANGE = MANUFACTURING_LENGTH
DEFAULT_ANGLE_RANGE = MANUFACTURING_ANGLE


def check_index(index: str) -> str:
    """``index`` if it is one of :data:`INDICES`, else ValueError."""
    if index not in INDICES:
        raise ValueError(f"index: expected one of {', '.join(INDICES)}, got {index!r}")
    return index


def index_from_singular_values(s: ArrayLike, m: int | ArrayLike, index: str = "O2") -> Array:
    """An observability index from singular values.

    Parameters
    ----------
    s : array_like, shape (..., P)
        Singular values of a stacked Jacobian, in any order, >= 0.
    m : int or array_like, shape (...)
        Number of poses stacked (used by ``O1`` only).
    index : {"O1", "O2", "O3", "O4", "O5"}

    Returns
    -------
    value : ndarray, shape (...)
        The index; 0 where the smallest singular value is 0.
    """
    check_index(index)
    sv = np.sort(np.asarray(s, dtype=np.float64), axis=-1)[..., ::-1]
    if sv.ndim == 0 or sv.shape[-1] < 1:
        raise ValueError(f"s: expected shape (..., P) with P >= 1, got {np.shape(s)}")
    if np.any(sv < 0) or not np.all(np.isfinite(sv)):
        raise ValueError("s: singular values must be finite and >= 0")
    s1, sP = sv[..., 0], sv[..., -1]
    P = sv.shape[-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        if index == "O1":
            mm = np.asarray(m, dtype=np.float64)
            if np.any(mm < 1):
                raise ValueError(f"m: expected >= 1 poses, got {mm.tolist()}")
            # geometric mean through logs: the product of 24 singular values under/overflows
            logs = np.log(np.where(sv > 0, sv, 1.0))
            val = np.where(sP > 0, np.exp(np.sum(logs, axis=-1) / P), 0.0) / np.sqrt(mm)
        elif index == "O2":
            val = np.where(s1 > 0, sP / np.where(s1 > 0, s1, 1.0), 0.0)
        elif index == "O3":
            val = sP
        elif index == "O4":
            val = np.where(s1 > 0, sP**2 / np.where(s1 > 0, s1, 1.0), 0.0)
        else:
            inv = np.sum(1.0 / np.where(sv > 0, sv, 1.0), axis=-1)
            val = np.where(sP > 0, 1.0 / inv, 0.0)
    return np.asarray(val, dtype=np.float64)


def column_scales(
    robot: Robot,
    parameters: str | Sequence[str] = "identified",
    *,
    length_range: float = DEFAULT_LENGTH_RANGE,
    angle_range: float = DEFAULT_ANGLE_RANGE,
) -> Array:
    """Column factors (P,): each parameter's expected error range [m or rad].

    Lengths get ``length_range`` [m] (default 5 mm), angles ``angle_range`` [rad] (default
    5 deg), the manufacturing errors of paper sec. 2.4.
    """
    if not (length_range > 0 and angle_range > 0):
        raise ValueError(
            f"length_range, angle_range: expected > 0, got {length_range}, {angle_range}"
        )
    cols = parameter_columns(robot, parameters)
    return robot.parameter_spans(length_range, angle_range)[cols]


def resolve_scaling(
    robot: Robot, parameters: str | Sequence[str], scaling: Scaling, P: int
) -> Array:
    """The column factors (P,) a ``scaling`` argument stands for.

    None: ones; ``"range"``: :func:`column_scales`; an array: checked, as given.
    """
    if scaling is None:
        return np.ones(P)
    if isinstance(scaling, str):
        if scaling != "range":
            raise ValueError(f"scaling: expected None, 'range' or an array, got {scaling!r}")
        return column_scales(robot, parameters)
    arr = np.asarray(scaling, dtype=np.float64)
    if arr.shape != (P,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"scaling: expected {P} finite factors > 0, got shape {arr.shape}")
    return arr


def stack_jacobian(J: ArrayLike) -> Array:
    """The ``(6 m, P)`` stack of per-pose Jacobians ``(m, 6, P)``."""
    arr = np.asarray(J, dtype=np.float64)
    if arr.ndim != 3:
        raise ValueError(f"J: expected shape (m, rows, P), got {arr.shape}")
    return arr.reshape(-1, arr.shape[2])


def observability_index(
    J: ArrayLike, index: str = "O2", *, scales: ArrayLike | None = None
) -> float:
    """Index of a stacked Jacobian given as ``(m, 6, P)`` per-pose blocks.

    Parameters
    ----------
    J : array_like, shape (m, 6, P)
        Per-pose identification Jacobians (any number of rows per pose).
    index : {"O1", "O2", "O3", "O4", "O5"}
    scales : array_like, shape (P,), optional
        Column factors (see :func:`column_scales`).
    """
    check_index(index)
    arr = np.asarray(J, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[0] < 1:
        raise ValueError(f"J: expected shape (m, 6, P) with m >= 1, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("J: every value must be finite")
    A = stack_jacobian(arr)
    if scales is not None:
        A = A * np.asarray(scales, dtype=np.float64)[None, :]
    P = A.shape[1]
    s = np.linalg.svd(A, compute_uv=False)
    if s.size < P:  # fewer rows than columns: the missing singular values are 0
        s = np.concatenate([s, np.zeros(P - s.size)])
    return float(index_from_singular_values(s, arr.shape[0], index))


def observability(
    robot: Robot,
    q: ArrayLike,
    index: str = "O2",
    *,
    parameters: str | Sequence[str] = "identified",
    scaling: Scaling = None,
) -> float:
    """Observability index of a pose set on ``robot`` (stacked Jacobian, the default form).

    Parameters
    ----------
    robot : Robot
        Usually the nominal model (eq. 17 uses ``Phi_nom``).
    q : array_like, shape (m, n)
        Joint values of the m poses [rad, m].
    index : {"O1", "O2", "O3", "O4", "O5"}
    parameters : "identified", "all" or sequence of str
        Jacobian columns (default: the robot's identify mask).
    scaling : None, "range" or array_like (P,)
        Column scaling: none (SI units), each parameter's expected error range (5 mm /
        5 deg), or explicit factors.

    Returns
    -------
    value : float
    """
    J = identification_jacobian(robot, q, parameters)
    return observability_index(
        J, index, scales=resolve_scaling(robot, parameters, scaling, J.shape[2])
    )


def pose_indices(
    robot: Robot,
    q: ArrayLike,
    index: str = "O2",
    *,
    parameters: str | Sequence[str] = "identified",
    scaling: Scaling = None,
    nonzero: bool = False,
) -> Array:
    """Per-pose indices (N,) from each pose's own 6 x P Jacobian.

    With ``nonzero=False`` all P singular values are used; for P > 6 the smallest is 0 and so
    is every index (a single pose cannot observe more than 6 parameter combinations). With
    ``nonzero=True`` only the first ``min(6, P)`` singular values are used (``m = 1``).
    """
    check_index(index)
    J = identification_jacobian(robot, q, parameters)
    P = J.shape[2]
    J = J * resolve_scaling(robot, parameters, scaling, P)[None, None, :]
    s = np.linalg.svd(J, compute_uv=False)  # (N, min(6, P))
    if not nonzero and s.shape[1] < P:
        s = np.concatenate([s, np.zeros((s.shape[0], P - s.shape[1]))], axis=1)
    return index_from_singular_values(s, 1, index)


# ----------------------------------------------------------------------------------------
# identifiability: rank, named combinations, conditioning
#: relative singular value (column-normalised Jacobian) below which a direction is unidentifiable
RANK_RTOL = 1e-8
#: column-normalised condition number above which the result carries a conditioning warning
CONDITION_WARNING = 1e3


@dataclass(frozen=True)
class Identifiability:
    """Rank analysis of the column-normalised, weighted identification Jacobian.

    Attributes
    ----------
    names : tuple of str
        Parameters analysed.
    singular_values : ndarray
        Of the column-normalised Jacobian, descending.
    rank : int
    condition_number : float
        ``s_max / s_min`` of the column-normalised Jacobian (inf when rank deficient).
    unidentifiable : tuple of str
        Parameters to drop for a full-rank problem (a greedy choice in vector order: the later
        parameter of a redundant group is dropped).
    combinations : tuple of str
        For each dropped parameter, what the data do determine, e.g. ``only d2 + d3 is
        identifiable``.
    weakest_direction : str
        The parameter combination of the smallest singular value (worked out when first
        read, from ``scaled_jacobian``: a Monte Carlo loop of fits never reads it).
    scaled_jacobian : ndarray
        The column-normalised Jacobian analysed (zero columns zero).
    """

    names: tuple[str, ...]
    singular_values: Array
    rank: int
    condition_number: float
    unidentifiable: tuple[str, ...]
    combinations: tuple[str, ...]
    scaled_jacobian: Array = field(repr=False)
    null_vectors: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def weakest_direction(self) -> str:
        """The parameter combination of the smallest singular value (right singular vector of
        the scaled Jacobian), its largest four terms above 0.05."""
        known = self.__dict__.get("_weakest")
        if known is None:
            _, _, Vt = np.linalg.svd(self.scaled_jacobian, full_matrices=False)
            v = Vt[-1]
            top = np.argsort(-np.abs(v))[:4]
            names = self.names
            known = _format_combination({names[i]: float(v[i]) for i in top if abs(v[i]) > 0.05})
            known = f"{known} (scaled)"
            object.__setattr__(self, "_weakest", known)
        return str(known)

    @property
    def deficient(self) -> bool:
        """True when some parameter (combination) is structurally unidentifiable."""
        return bool(self.unidentifiable)

    @property
    def poorly_conditioned(self) -> bool:
        """True when the condition number exceeds :data:`CONDITION_WARNING`."""
        return bool(self.condition_number > CONDITION_WARNING)

    def message(self) -> str:
        """Human-readable summary."""
        if self.deficient:
            return (
                f"{len(self.unidentifiable)} parameter(s) not identifiable from these data "
                f"(rank {self.rank} of {len(self.names)}): " + "; ".join(self.combinations)
            )
        return (
            f"all {len(self.names)} parameters identifiable; condition number "
            f"{self.condition_number:.3g}; weakest direction {self.weakest_direction}"
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {
            "rank": self.rank,
            "n_parameters": len(self.names),
            "condition_number": finite_or_none(self.condition_number),
            "unidentifiable": list(self.unidentifiable),
            "combinations": list(self.combinations),
            "weakest_direction": self.weakest_direction,
            "singular_values": [float(s) for s in self.singular_values],
        }


def finite_or_none(v: float) -> float | None:
    """``v`` as a float, or ``None`` when it is not finite (for JSON)."""
    return float(v) if np.isfinite(v) else None


def _format_combination(terms: dict[str, float], digits: int = 3, *, by_size: bool = True) -> str:
    parts = []
    items = sorted(terms.items(), key=lambda t: -abs(t[1])) if by_size else list(terms.items())
    for k, (name, c) in enumerate(items):
        sign = "-" if c < 0 else "+"
        mag = abs(c)
        coef = "" if abs(mag - 1.0) < 1e-6 else f"{mag:.{digits}g} "
        if k == 0:
            parts.append(f"{'-' if c < 0 else ''}{coef}{name}")
        else:
            parts.append(f"{sign} {coef}{name}")
    return " ".join(parts)


def _in_order(terms: dict[str, float], names: tuple[str, ...]) -> dict[str, float]:
    return dict(sorted(terms.items(), key=lambda t: names.index(t[0])))


def _greedy_columns(
    Js: Array, seq: Sequence[int], zero: NDArray[np.bool_], tol: float
) -> tuple[list[int], list[int]]:
    """Kept and dropped columns (sorted) of the greedy pass of :func:`analyze_columns`.

    In priority order ``seq``, a column is dropped when its part orthogonal to the columns
    kept before it (Gram-Schmidt, orthogonalised twice) is at most ``tol`` long; ``zero``
    columns are dropped. The columns of ``Js`` have unit or zero length.

    Fast path: when the Householder QR of the non-zero columns in that order has every
    ``|R_kk|`` (the same orthogonal parts, to rounding: ~1e-15 against ``tol >= 1e-11``)
    above ``2 tol``, the pass keeps them all, and so does the loop; otherwise the loop
    decides.
    """
    live = [j for j in seq if not zero[j]]
    zeros = sorted(j for j in seq if zero[j])
    if live and len(live) <= Js.shape[0]:
        R = np.linalg.qr(Js[:, live], mode="r")
        if bool(np.all(np.abs(np.diag(R)) > 2.0 * tol)):
            return sorted(live), zeros
    kept: list[int] = []
    dropped: list[int] = []
    # the orthonormal basis so far is Q[:, :k], written in place (no copy per column)
    Q = np.zeros((Js.shape[0], Js.shape[1]))
    k = 0
    for j in seq:
        if zero[j]:
            dropped.append(j)
            continue
        col = Js[:, j]
        Qk = Q[:, :k]
        res = col - Qk @ (Qk.T @ col)
        res = res - Qk @ (Qk.T @ res)
        nres = math.sqrt(res @ res)  # = np.linalg.norm(res), bit for bit
        if nres <= tol:
            dropped.append(j)
        else:
            kept.append(j)
            Q[:, k] = res / nres
            k += 1
    kept.sort()
    dropped.sort()
    return kept, dropped


def analyze_columns(
    J: Array, names: tuple[str, ...], rtol: float = RANK_RTOL, order: ArrayLike | None = None
) -> Identifiability:
    """Rank analysis of the columns of ``J`` (named ``names``), kept in ``order`` of priority.

    The columns are normalised (metres and radians do not matter), then a greedy
    rank-revealing orthogonalisation in ``order`` (:func:`keep_order`) drops each column that
    adds nothing to the span of those before it, and names what the data determine instead.
    """
    if J.shape[0] > 2 * J.shape[1]:
        # same column geometry (J^T J = R^T R), far fewer rows to orthogonalise
        J = np.asarray(np.linalg.qr(J, mode="r"), dtype=np.float64)
    norms = np.linalg.norm(J, axis=0)
    zero = norms <= rtol * (norms.max() if norms.size else 1.0)
    scale = np.where(zero, 1.0, norms)
    Js = np.where(zero[None, :], 0.0, J / scale)
    s = np.linalg.svd(Js, compute_uv=False)
    smax = s[0] if s.size and s[0] > 0 else 1.0
    # greedy rank-revealing pass in priority order: a column that adds nothing to the span of
    # the columns before it is dropped (the later, lower-priority member of a redundant group)
    tol = max(rtol * smax, 1e-12) * 10
    seq = range(Js.shape[1]) if order is None else [int(i) for i in np.asarray(order)]
    kept, dropped = _greedy_columns(Js, seq, zero, tol)
    combos: list[str] = []
    nulls: dict[str, dict[str, float]] = {}
    for d in dropped:
        if zero[d]:
            combos.append(f"{names[d]} has no effect on any measurement")
            nulls[names[d]] = {names[d]: 1.0}
            continue
        coef, *_ = np.linalg.lstsq(J[:, kept], J[:, d], rcond=None)
        partners = {
            names[kept[i]]: float(c)
            for i, c in enumerate(coef)
            if abs(c) * norms[kept[i]] > 1e-6 * norms[d]
        }
        nulls[names[d]] = {names[d]: 1.0, **{k: -v for k, v in partners.items()}}
        if len(partners) == 1:
            ((pj, cj),) = partners.items()
            combos.append(
                f"{names[d]} and {pj} cannot be separated: only "
                f"{_format_combination(_in_order({pj: 1.0, names[d]: cj}, names), by_size=False)} "
                "is identifiable"
            )
        else:
            combos.append(
                f"{names[d]} is not identifiable: its effect equals that of "
                f"{_format_combination(partners)}"
            )
    rank = len(kept)
    cond = float(s[0] / s[-1]) if s.size and s[-1] > rtol * smax else float("inf")
    Js.setflags(write=False)
    return Identifiability(
        names=names, singular_values=np.asarray(s, dtype=np.float64), rank=rank, condition_number=cond,
        unidentifiable=tuple(names[d] for d in dropped), combinations=tuple(combos),
        scaled_jacobian=Js, null_vectors=nulls,
    )  # fmt: skip


#: default masks kept (:func:`_default_mask`): a Monte Carlo loop asks for its nominal's at
#: every fit
_KEEP_MASKS = 4
_MASKS: Recent[bytes, NDArray[np.bool_]] = Recent(_KEEP_MASKS)


def _default_mask(robot: Robot) -> NDArray[np.bool_]:
    """``default_identify_mask`` of ``robot``'s links and joint types, kept per their values
    (its parallel-axis tests cost about 20 us a call)."""
    key = robot.links.tobytes() + "/".join(robot.joint_types).encode()
    m = _MASKS.get(key)
    if m is None:
        m = default_identify_mask(robot.links, robot.joint_types)
        m.setflags(write=False)
        _MASKS.put(key, m)
    return m


def keep_order(robot: Robot, structure: Robot | None = None) -> NDArray[np.intp]:
    """Order in which identified parameters are kept when some are redundant.

    Base and tool frames first (an unknown measurement frame is better estimated than frozen
    at a rough value), then the parameters of the default mask (:func:`default_identify_mask`,
    e.g. ``d3`` before ``d2`` for ARIA, whose link 2 has parallel axes), then the rest; vector
    order inside each group; the compliances ``c_i`` of a robot with masses come last. The
    dropped parameters stay at their nominal values.

    ``structure`` (default ``robot``) is the model whose default mask ranks the parameters:
    the nominal model of which ``robot`` is a calibrated or perturbed copy (a warm start).
    The default mask is a property of the arm's design, not of a copy's values: a copy's
    manufacturing errors make its nearly parallel axes fail the parallel test (1e-4 rad), so
    its own default mask would prefer ``d2`` to ``beta2`` (ARIA), and computing it costs a
    complex-step Jacobian for every new set of values.
    """
    ref = robot if structure is None else structure
    if ref.n_joints != robot.n_joints or tuple(ref.joint_types) != tuple(robot.joint_types):
        raise ValueError(
            f"structure: expected a model of the same {robot.n_joints} joints "
            f"{list(robot.joint_types)}, got {list(ref.joint_types)}"
        )
    mask = robot.identify_mask
    full = np.nonzero(mask)[0]
    n5 = 5 * robot.n_joints
    default = _default_mask(ref)
    # the joint compliances c_i (a robot with masses) last: aliased with a joint offset (a
    # constant torque) or another c_i, the geometric parameter is kept
    in_default = default[np.minimum(full, default.size - 1)] & (full < default.size)
    rank = np.where(full >= n5 + 12, 3, np.where(full >= n5, 0, np.where(in_default, 1, 2)))
    return np.lexsort((np.arange(full.size), rank)).astype(np.intp)
