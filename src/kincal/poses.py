"""Optimal pose selection (paper eq. 18): m configurations maximising an observability index.

Two methods, both on the nominal model and both returning a frozen :class:`PoseSelection`:

* :func:`optimize_poses`, the paper's method (sec. 4.1.2, Matlab ``fmincon``): all ``m n``
  joint values at once, a bounded quasi-Newton optimiser (scipy L-BFGS-B) inside the joint
  limits, from several random starts, maximising ``log O``. The gradient is semi-analytic:
  each singular value moves by ``ds_i = u_i^T dA v_i`` (first-order perturbation of the SVD),
  and ``dA`` of one joint touches only its pose's 6 rows, obtained by central differences of
  the analytic Jacobian in one batched call.
* :func:`exchange_poses`, an exchange algorithm in the spirit of Mitchell's DETMAX and
  Fedorov's exchange: from a pool of candidate configurations, swap one selected pose for the
  pool pose that raises the index most, slot after slot, until a sweep changes nothing. Each
  swap updates the ``P x P`` information matrix ``A = sum J_l^T J_l``; candidates are
  shortlisted by the D-optimal gain ``log det(I + J_c A^-1 J_c^T)`` and by how much they excite
  the weakest direction, and the shortlist is evaluated exactly. An optional group label per
  candidate (a cube of the workspace) allows at most one selected pose per group, which is
  what workspace clustering (sec. 4.2) needs.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize

from kincal.jacobian import identification_jacobian
from kincal.model import Robot
from kincal.observability import check_index, index_from_singular_values, resolve_scaling

__all__ = [
    "PoseSelection",
    "exchange_poses",
    "optimize_poses",
    "random_configurations",
    "select_poses",
]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class PoseSelection:
    """A selected pose set.

    Attributes
    ----------
    q : ndarray, shape (m, n)
        Joint values of the selected poses [rad, m], inside the joint limits.
    value : float
        The index of the stacked Jacobian at ``q`` (on the model used).
    index : str
        Which index was maximised (``"O1"`` .. ``"O5"``).
    method : str
        ``"optimize"`` or ``"exchange"``.
    history : ndarray, shape (k,)
        Best index value found after each iteration (optimiser) or each swap (exchange),
        over all starts, non-decreasing.
    evaluations : int
        Index evaluations (optimiser: function calls; exchange: exact candidate evaluations).
    elapsed_s : float
        Wall time [s].
    success : bool
    message : str
    candidates : ndarray of int, shape (m,), optional
        Exchange only: indices of the selected poses in the candidate pool.
    info : dict
        Method settings (starts, pool size, scaling).
    """

    q: Array
    value: float
    index: str
    method: str
    history: Array
    evaluations: int
    elapsed_s: float
    success: bool
    message: str
    candidates: NDArray[np.int64] | None = None
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def m(self) -> int:
        """Number of poses."""
        return int(self.q.shape[0])


def _rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def _sampling_box(robot: Robot) -> tuple[Array, Array]:
    """Joint limits, with revolute ranges wider than one turn cut to [-pi, pi]."""
    lo, hi = robot.limits[:, 0].copy(), robot.limits[:, 1].copy()
    rev = robot.revolute
    wide = rev & (hi - lo > 2 * np.pi)
    lo[wide] = np.maximum(lo[wide], -np.pi)
    hi[wide] = np.minimum(hi[wide], np.pi)
    return lo, hi


def random_configurations(
    robot: Robot, count: int, rng: np.random.Generator | int | None = None
) -> Array:
    """``count`` configurations (count, n) uniform inside the joint limits [rad, m].

    Revolute joints with more than one turn of range are sampled in [-pi, pi].
    """
    if count < 1:
        raise ValueError(f"count: expected >= 1, got {count}")
    lo, hi = _sampling_box(robot)
    return _rng(rng).uniform(lo, hi, size=(int(count), robot.n_joints))


def _check_m(robot: Robot, m: int, parameters: str | Sequence[str]) -> int:
    if not isinstance(m, (int, np.integer)) or m < 1:
        raise ValueError(f"m: expected a positive number of poses, got {m!r}")
    P = identification_jacobian(robot, np.zeros((1, robot.n_joints)), parameters).shape[2]
    if 6 * m < P:
        raise ValueError(
            f"m: {m} poses give {6 * m} equations for {P} parameters; need m >= {-(-P // 6)}"
        )
    return int(m)


def _log_index_grad_weights(s: Array, index: str) -> tuple[float, Array]:
    """``log O`` and ``d log O / d s_i`` for descending singular values ``s`` (P,)."""
    P = s.size
    g = np.zeros(P)
    sP, s1 = s[-1], s[0]
    if index == "O1":
        val = float(np.mean(np.log(s)))  # the 1/sqrt(m) factor is constant
        g[:] = 1.0 / (P * s)
    elif index == "O2":
        val = float(np.log(sP) - np.log(s1))
        g[-1] += 1.0 / sP
        g[0] -= 1.0 / s1
    elif index == "O3":
        val = float(np.log(sP))
        g[-1] = 1.0 / sP
    elif index == "O4":
        val = float(2 * np.log(sP) - np.log(s1))
        g[-1] += 2.0 / sP
        g[0] -= 1.0 / s1
    else:
        inv = float(np.sum(1.0 / s))
        val = -float(np.log(inv))
        g[:] = (1.0 / s**2) / inv
    return val, g


class _Objective:
    """``-log O(q)`` and its gradient over flattened joint values (m n,)."""

    def __init__(self, robot: Robot, m: int, index: str, parameters: Any, sc: Array, h: float):
        self.robot, self.m, self.index, self.parameters, self.sc, self.h = (
            robot, m, index, parameters, sc, h,
        )  # fmt: skip
        self.n = robot.n_joints
        self.evaluations = 0
        self.best = -np.inf
        self.best_x: Array | None = None

    def __call__(self, x: Array) -> tuple[float, Array]:
        m, n, h = self.m, self.n, self.h
        q = x.reshape(m, n)
        # rows: the m poses, then q_k + h e_j and q_k - h e_j for every (k, j)
        eye = np.eye(n) * h
        plus = (q[:, None, :] + eye[None]).reshape(-1, n)
        minus = (q[:, None, :] - eye[None]).reshape(-1, n)
        J = identification_jacobian(self.robot, np.concatenate([q, plus, minus]), self.parameters)
        J *= self.sc[None, None, :]
        P = J.shape[2]
        J0 = J[:m]
        dJ = (J[m : m + m * n] - J[m + m * n :]).reshape(m, n, 6, P) / (2 * h)
        U, s, Vt = np.linalg.svd(J0.reshape(-1, P), full_matrices=False)
        self.evaluations += 1
        if s[-1] <= 1e-300:
            return 1e3, np.zeros(m * n)
        val, g = _log_index_grad_weights(s, self.index)
        Uk = U.reshape(m, 6, P)
        # ds[k, j, i] = u_i[rows of k]^T dJ[k, j] v_i
        W = np.einsum("kjrc,ic->kjri", dJ, Vt)
        ds = np.einsum("kri,kjri->kji", Uk, W)
        grad = ds @ g
        if val > self.best:
            self.best = val
            self.best_x = x.copy()
        return -val, -grad.ravel()


def optimize_poses(
    robot: Robot,
    m: int,
    *,
    index: str = "O2",
    parameters: str | Sequence[str] = "identified",
    scaling: Any = None,
    starts: int = 8,
    q0: ArrayLike | None = None,
    max_iter: int = 300,
    rng: np.random.Generator | int | None = None,
) -> PoseSelection:
    """Maximise an observability index over m configurations inside the joint limits (eq. 18).

    Parameters
    ----------
    robot : Robot
        The nominal model.
    m : int
        Number of poses (6 m >= P).
    index : {"O1", "O2", "O3", "O4", "O5"}
    parameters : "identified", "all" or sequence of str
    scaling : None, "range" or array_like (P,)
        Column scaling of the Jacobian (see :mod:`kincal.observability`).
    starts : int
        Random starts (uniform inside the limits); the best result is kept.
    q0 : array_like, shape (m, n), optional
        A first start to use in addition (``q_init`` of eq. 18).
    max_iter : int
        L-BFGS-B iterations per start.
    rng : numpy Generator, int or None

    Returns
    -------
    PoseSelection
    """
    t0 = time.perf_counter()
    check_index(index)
    m = _check_m(robot, m, parameters)
    if starts < 1 and q0 is None:
        raise ValueError(f"starts: expected >= 1 (or give q0), got {starts}")
    gen = _rng(rng)
    P = identification_jacobian(robot, np.zeros((1, robot.n_joints)), parameters).shape[2]
    sc = resolve_scaling(robot, parameters, scaling, P)
    lo, hi = robot.limits[:, 0], robot.limits[:, 1]
    bounds = list(zip(np.tile(lo, m), np.tile(hi, m), strict=True))
    inits = [] if q0 is None else [np.clip(robot.check_joints(q0, "q0"), lo, hi)]
    if q0 is not None and inits[0].shape[0] != m:
        raise ValueError(f"q0: expected shape ({m}, {robot.n_joints}), got {inits[0].shape}")
    inits += [random_configurations(robot, m, gen) for _ in range(int(starts))]
    obj = _Objective(robot, m, index, parameters, sc, 1e-6)
    history: list[float] = []
    messages = []

    def record(_: Array) -> None:
        history.append(obj.best)

    for x0 in inits:
        res = minimize(obj, x0.ravel(), jac=True, method="L-BFGS-B", bounds=bounds,
                       callback=record, options={"maxiter": int(max_iter)})  # fmt: skip
        messages.append(str(res.message))
        record(res.x)
    assert obj.best_x is not None  # at least one evaluation happened
    q = np.clip(obj.best_x.reshape(m, robot.n_joints), lo, hi)
    value = _index_of(robot, q, index, parameters, sc)
    hist = np.exp(np.maximum.accumulate(np.array(history)))
    if index == "O1":
        hist = hist / np.sqrt(m)
    return PoseSelection(
        q=q, value=value, index=index, method="optimize", history=hist,
        evaluations=obj.evaluations, elapsed_s=time.perf_counter() - t0,
        success=bool(value > 0), message="; ".join(sorted(set(messages))),
        info={"starts": len(inits), "scaling": _describe(scaling), "max_iter": int(max_iter)},
    )  # fmt: skip


def _describe(scaling: Any) -> str:
    return "none" if scaling is None else (scaling if isinstance(scaling, str) else "explicit")


def _index_of(robot: Robot, q: Array, index: str, parameters: Any, sc: Array) -> float:
    J = identification_jacobian(robot, q, parameters) * sc[None, None, :]
    s = np.linalg.svd(J.reshape(-1, J.shape[2]), compute_uv=False)
    return float(index_from_singular_values(s, q.shape[0], index))


def _index_from_gram(G: Array, m: int, index: str) -> Array:
    """Index values (...,) from information matrices ``A = J^T J`` (..., P, P)."""
    ev = np.linalg.eigvalsh(G)
    s = np.sqrt(np.clip(ev, 0.0, None))
    return index_from_singular_values(s, m, index)


def exchange_poses(
    robot: Robot,
    m: int,
    *,
    index: str = "O2",
    parameters: str | Sequence[str] = "identified",
    scaling: Any = None,
    candidates: ArrayLike | None = None,
    n_candidates: int = 2000,
    groups: ArrayLike | None = None,
    starts: int = 3,
    shortlist: int | None = 48,
    max_sweeps: int = 30,
    refine_sweeps: int = 10,
    refine_step: float = 0.2,
    refine_candidates: int = 32,
    group_fn: Callable[[Array], NDArray[np.int64]] | None = None,
    rng: np.random.Generator | int | None = None,
) -> PoseSelection:
    """Select m poses from a candidate pool by exchanges (DETMAX / Fedorov style).

    Parameters
    ----------
    robot : Robot
        The nominal model.
    m : int
        Number of poses.
    index, parameters, scaling
        As for :func:`optimize_poses`.
    candidates : array_like, shape (K, n), optional
        The pool [rad, m]; default ``n_candidates`` random configurations.
    groups : array_like of int, shape (K,), optional
        A label per candidate; at most one selected pose per label.
    starts : int
        Random initial selections; the best result is kept.
    shortlist : int or None
        Candidates evaluated exactly per slot (the best by D-optimal gain and by excitation
        of the weakest direction); None evaluates the whole pool.
    max_sweeps : int
        Sweeps over the m slots per start.
    refine_sweeps : int
        Sweeps of local exchanges after the pool phase: each slot is offered
        ``refine_candidates`` random neighbours of its pose (joint steps of ``refine_step``
        [rad, m], shrinking by 0.6 per sweep) and swapped for the best if it raises the
        index. 0 keeps the pool selection.
    group_fn : callable, optional
        Labels of configurations ``(k, n) -> (k,)`` (negative: not allowed). Used to label the
        pool when ``groups`` is not given and to keep neighbours in a free group; with
        ``groups`` but no ``group_fn`` the local phase is skipped.
    rng : numpy Generator, int or None

    Returns
    -------
    PoseSelection
        ``candidates`` holds the pool indices of the selection.
    """
    t0 = time.perf_counter()
    check_index(index)
    m = _check_m(robot, m, parameters)
    gen = _rng(rng)
    pool = (
        random_configurations(robot, n_candidates, gen)
        if candidates is None
        else robot.check_joints(candidates, "candidates")
    )
    K = pool.shape[0]
    if groups is None and group_fn is not None:
        groups = group_fn(pool)
    lab = np.arange(K) if groups is None else np.asarray(groups)
    if lab.shape != (K,):
        raise ValueError(f"groups: expected shape ({K},), got {lab.shape}")
    _, lab = np.unique(lab, return_inverse=True)
    n_groups = int(lab.max()) + 1
    if n_groups < m:
        raise ValueError(f"candidates: {n_groups} distinct groups, need at least m = {m}")
    if starts < 1:
        raise ValueError(f"starts: expected >= 1, got {starts}")
    J = identification_jacobian(robot, pool, parameters)
    P = J.shape[2]
    J *= resolve_scaling(robot, parameters, scaling, P)[None, None, :]
    G = np.einsum("kri,krj->kij", J, J)
    best_sel: NDArray[np.int64] | None = None
    best_val = -np.inf
    history: list[float] = []
    evaluations = 0
    sweeps_used = []
    for _ in range(int(starts)):
        # random initial selection with distinct groups
        order = gen.permutation(K)
        _, first = np.unique(lab[order], return_index=True)
        sel = order[np.sort(first)][gen.permutation(first.size)[:m]].astype(np.int64)
        A = G[sel].sum(axis=0)
        cur = float(_index_from_gram(A, m, index))
        evaluations += 1
        history.append(max(best_val, cur))
        for sweep in range(int(max_sweeps)):
            changed = False
            for i in range(m):
                Am = A - G[sel[i]]
                used = np.zeros(n_groups, dtype=bool)
                used[lab[np.delete(sel, i)]] = True
                ok = ~used[lab]
                ok[sel] = False
                cand = np.nonzero(ok)[0]
                if cand.size == 0:
                    continue
                if shortlist is not None and cand.size > shortlist:
                    cand = _shortlist(Am, J, cand, int(shortlist))
                vals = _index_from_gram(Am[None] + G[cand], m, index)
                evaluations += cand.size
                b = int(np.argmax(vals))
                if vals[b] > cur * (1.0 + 1e-9) and vals[b] > 0:
                    sel[i] = cand[b]
                    A = Am + G[cand[b]]
                    cur = float(vals[b])
                    changed = True
                    history.append(max(best_val, cur))
            if not changed:
                sweeps_used.append(sweep + 1)
                break
        else:
            sweeps_used.append(int(max_sweeps))
        if cur > best_val:
            best_val, best_sel = cur, sel.copy()
    assert best_sel is not None
    q = pool[best_sel].copy()
    q_labels = lab[best_sel] if group_fn is None else np.asarray(group_fn(q))
    refine = refine_sweeps > 0 and (groups is None or group_fn is not None)
    if refine:
        sc = resolve_scaling(robot, parameters, scaling, P)
        Gsel = G[best_sel].copy()
        A = Gsel.sum(axis=0)
        cur = best_val
        lo, hi = robot.limits[:, 0], robot.limits[:, 1]
        for sweep in range(int(refine_sweeps)):
            step = refine_step * 0.6**sweep
            for i in range(m):
                trial = np.clip(q[i] + step * gen.standard_normal((refine_candidates, q.shape[1])),
                                lo, hi)  # fmt: skip
                if group_fn is not None:
                    tl = np.asarray(group_fn(trial))
                    others = np.delete(q_labels, i)
                    keep = (tl >= 0) & ~np.isin(tl, others)
                    trial, tl = trial[keep], tl[keep]
                    if trial.shape[0] == 0:
                        continue
                Jt = identification_jacobian(robot, trial, parameters) * sc[None, None, :]
                Gt = np.einsum("kri,krj->kij", Jt, Jt)
                Am = A - Gsel[i]
                vals = _index_from_gram(Am[None] + Gt, m, index)
                evaluations += vals.size
                b = int(np.argmax(vals))
                if vals[b] > cur * (1.0 + 1e-12):
                    q[i], Gsel[i], A, cur = trial[b], Gt[b], Am + Gt[b], float(vals[b])
                    if group_fn is not None:
                        q_labels[i] = tl[b]
                    history.append(cur)
    value = _index_of(robot, q, index, parameters, resolve_scaling(robot, parameters, scaling, P))
    return PoseSelection(
        q=q, value=value, index=index, method="exchange",
        history=np.maximum.accumulate(np.array(history)), evaluations=evaluations,
        elapsed_s=time.perf_counter() - t0, success=bool(value > 0),
        message=f"pool phase: no improving swap after {sweeps_used} sweeps"
        + (f"; {int(refine_sweeps)} local sweeps" if refine else ""),
        candidates=best_sel,
        info={"starts": int(starts), "pool": K, "groups": n_groups, "shortlist": shortlist,
              "scaling": _describe(scaling), "refine_sweeps": int(refine_sweeps) if refine else 0,
              "labels": q_labels.tolist()},
    )  # fmt: skip


def _shortlist(Am: Array, J: Array, cand: NDArray[np.int64], k: int) -> NDArray[np.int64]:
    """The most promising candidates: D-optimal gain and excitation of the weakest direction."""
    w, V = np.linalg.eigh(Am)
    floor = max(float(w[-1]) * 1e-12, 1e-300)
    Jc = J[cand] @ (V / np.sqrt(np.maximum(w, floor))[None, :])  # whitened: Jc Jc^T = J A^-1 J^T
    # log det(I + J_c A^-1 J_c^T) by the matrix determinant lemma
    M = Jc @ np.swapaxes(Jc, 1, 2)
    M[:, np.arange(M.shape[1]), np.arange(M.shape[1])] += 1.0
    gain = np.linalg.slogdet(M)[1]
    weak = np.sum(Jc[:, :, 0] ** 2, axis=1)
    half = max(k // 2, 1)
    pick = np.union1d(
        np.argpartition(-gain, half)[:half], np.argpartition(-weak, k - half)[: k - half]
    )
    return cand[pick]


def select_poses(
    robot: Robot, m: int, *, method: str = "optimize", **options: Any
) -> PoseSelection:
    """Optimal pose selection (eq. 18) by ``method="optimize"`` or ``"exchange"``."""
    if method == "optimize":
        return optimize_poses(robot, m, **options)
    if method == "exchange":
        return exchange_poses(robot, m, **options)
    raise ValueError(f"method: expected 'optimize' or 'exchange', got {method!r}")
