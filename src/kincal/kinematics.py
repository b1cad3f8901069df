"""Batched forward kinematics, link frames and inverse kinematics (paper eq. 5-8).

``forward_kinematics(robot, q)`` maps joint values ``(N, n)`` to tool poses ``(N, 4, 4)``,
``T_base_tool = T_base_0 A_1(q_1) ... A_n(q_n) T_n_tool`` (eq. 6-8), through compiled
kernels (:mod:`kincal._kernels`): a per-pose kernel for a handful of poses, the two-pass block
kernel above, both giving the same bits for a pose whatever the batch. A robot with masses and
non-zero compliances is posed at its deflected joint values ``q + c * tau(q)``
(:mod:`kincal.compliance`): the pose the loaded arm really has when ``q`` is commanded;
``deflection=False`` gives the rigid pose.

Threads: the batch kernels run on one thread unless ``set_threads(n)`` (or the environment
variable ``KINCAL_THREADS=n`` at import) asks for more; batches of at least
``2 * kincal._kernels.CHUNK`` poses are then split over numba's thread pool (at most
``NUMBA_NUM_THREADS`` threads), with the same results as on one thread.
"""

from __future__ import annotations

import math
import os
import weakref
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal import _kernels
from kincal._checks import out_array
from kincal.compliance import deflected_joints, parameter_frames, torque_derivatives
from kincal.model import Robot
from kincal.spatial import pose_error, rot_x, rot_y

__all__ = [
    "THREADS_ENV",
    "IKResult",
    "KernelArguments",
    "forward_kinematics",
    "get_threads",
    "inverse_kinematics",
    "joint_parameter_columns",
    "kernel_arguments",
    "link_frames",
    "run_jacobian_kernel",
    "same_branch",
    "set_threads",
]

Array = NDArray[np.float64]

#: environment variable read at import: the number of threads of the batch kernels (default 1)
THREADS_ENV = "KINCAL_THREADS"
#: batches smaller than this run on one thread whatever the setting (a task is CHUNK poses)
_PARALLEL_MIN_POSES = 2 * _kernels.CHUNK


def _threads_from_env() -> int:
    raw = os.environ.get(THREADS_ENV, "").strip()
    if not raw:
        return 1
    try:
        value = int(raw)
    except ValueError:
        raise ValueError(f"{THREADS_ENV}: expected a positive integer, got {raw!r}") from None
    if value < 1:
        raise ValueError(f"{THREADS_ENV}: expected a positive integer, got {raw!r}")
    return value


_THREADS = [_threads_from_env()]


def set_threads(n: int) -> None:
    """Threads of the batch kernels (forward kinematics, link frames, Jacobians).

    One thread by default (or ``KINCAL_THREADS``). With ``n > 1``, batches of at least
    ``2 * _kernels.CHUNK`` poses are split into tasks of ``CHUNK`` poses on numba's thread pool
    (``min(n, NUMBA_NUM_THREADS)`` threads); every pose gets exactly the same result as on
    one thread. The parallel kernels compile on first use.
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ValueError(f"set_threads: expected a positive integer, got {n!r}")
    _THREADS[0] = int(n)


def get_threads() -> int:
    """The threads setting of :func:`set_threads`."""
    return _THREADS[0]


def _parallel(n_poses: int) -> bool:
    """True when this batch goes to the parallel kernels (and numba's pool is sized for it)."""
    if _THREADS[0] <= 1 or n_poses < _PARALLEL_MIN_POSES:
        return False
    numba.set_num_threads(min(_THREADS[0], numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]
    return True


@dataclass(frozen=True)
class KernelArguments:
    """A robot's constants laid out for the compiled kernels.

    ``packed`` is what the kernels take (layout in :mod:`kincal._kernels`: link columns, joint
    weights, ``cos/sin(beta)``, the ``Rx Ry`` products, base, tool and their rotation axes);
    the other fields are the same constants as separate arrays, the joint count and
    ``robot.deflects`` (read once, for the one-pose path).
    """

    theta: Array
    d: Array
    a: Array
    beta: Array
    Kr: Array
    rev: NDArray[np.bool_]
    Tb: Array
    Tt: Array
    base_rpy: Array
    tool_rpy: Array
    packed: Array
    n_joints: int
    deflects: bool


# Robots are immutable, so their kernel arguments are computed once per Robot object. The cache
# keeps no robot alive: the dictionary's keys are weak, and so is the reference to the last
# robot asked for (one identity test on the one-pose path), which is dropped when it dies.
_ARGUMENTS: weakref.WeakKeyDictionary[Robot, KernelArguments] = weakref.WeakKeyDictionary()
_LAST: list[tuple[weakref.ReferenceType[Robot], KernelArguments] | None] = [None]


def _forget_last(ref: weakref.ReferenceType[Robot]) -> None:
    last = _LAST[0]
    if last is not None and last[0] is ref:
        _LAST[0] = None


def kernel_arguments(robot: Robot) -> KernelArguments:
    """Kernel arguments of a robot, computed once per (immutable) Robot object.

    The cache holds weak references only: it never keeps a robot (or its arguments, once the
    robot is gone) alive.
    """
    last = _LAST[0]
    if last is not None and last[0]() is robot:
        return last[1]
    pr = _ARGUMENTS.get(robot)
    if pr is None:
        pr = _ARGUMENTS[robot] = _compute_arguments(robot)
    _LAST[0] = (weakref.ref(robot, _forget_last), pr)
    return pr


def _rotation_axes(rpy: Array) -> Array:
    """Axes of ``Rz(rz) Ry(ry) Rx(rx)``'s three rotations (rows): rx -> Rz Ry e_x, ry -> Rz e_y,
    rz -> e_z."""
    cz, sz = math.cos(float(rpy[2])), math.sin(float(rpy[2]))
    cy, sy = math.cos(float(rpy[1])), math.sin(float(rpy[1]))
    return np.array([[cz * cy, sz * cy, -sy], [-sz, cz, 0.0], [0.0, 0.0, 1.0]])


def _compute_arguments(robot: Robot) -> KernelArguments:
    L = robot.links
    Kr = np.ascontiguousarray(rot_x(L[:, 3]) @ rot_y(L[:, 4]))
    Tb = np.ascontiguousarray(robot.T_base_0)
    Tt = np.ascontiguousarray(robot.T_n_tool)
    base_rpy = np.ascontiguousarray(robot.base[3:])
    tool_rpy = np.ascontiguousarray(robot.tool[3:])
    weight = robot.revolute.astype(np.float64)
    cos_beta = np.array([math.cos(float(b)) for b in L[:, 4]])
    sin_beta = np.array([math.sin(float(b)) for b in L[:, 4]])
    packed = np.concatenate([
        L[:, 0], L[:, 1], L[:, 2], weight, cos_beta, sin_beta, Kr.ravel(),
        Tb[:3].ravel(), Tt[:3].ravel(),
        (_rotation_axes(base_rpy) @ Tb[:3, :3]).ravel(),  # rows R0^T u: on frame 0's axes
        _rotation_axes(tool_rpy)[:2].ravel(), (0.0, 1.0),
    ])  # fmt: skip
    assert packed.size == _kernels.P_TAIL * robot.n_joints + _kernels.P_SIZE_TAIL
    return KernelArguments(
        theta=np.ascontiguousarray(L[:, 0]),
        d=np.ascontiguousarray(L[:, 1]),
        a=np.ascontiguousarray(L[:, 2]),
        beta=np.ascontiguousarray(L[:, 4]),
        Kr=Kr,
        rev=robot.revolute,
        Tb=Tb,
        Tt=Tt,
        base_rpy=base_rpy,
        tool_rpy=tool_rpy,
        packed=np.ascontiguousarray(packed),
        n_joints=robot.n_joints,
        deflects=robot.deflects,
    )


_F64 = np.dtype(np.float64)


def _joints(robot: Robot, q: ArrayLike, n_joints: int) -> Array:
    """``q`` as the kernels take it, shape (N, n).

    A C-contiguous float64 array of shape (N, n) or (n,) is used as is (a view): its
    finiteness is checked by the kernels, which return NaN for a non-finite value (see
    :func:`_finite`). Anything else goes through ``robot.check_joints``.
    """
    if type(q) is np.ndarray and q.dtype is _F64 and q.flags.c_contiguous:
        shape = q.shape
        if len(shape) == 2:
            if shape[1] == n_joints:
                return q
        elif len(shape) == 1 and shape[0] == n_joints:
            view: Array = q[None]  # (1, n); a 40 ns cheaper view than q.reshape(1, n)
            return view
    return robot.check_joints(q)


def _finite(check: float, name: str = "q") -> None:
    """Raise the ``check_joints`` error when a kernel's finiteness check is NaN."""
    if check != 0.0:
        raise ValueError(f"{name}: every value must be finite")


#: batches up to this many poses go to the per-pose scalar kernel (no block set-up)
_SMALL_BATCH = 4


def _run_fk(q: Array, packed: Array, out: Array) -> float:
    """``fk_kernel`` (or its per-pose or parallel twin) on validated arrays; its check value."""
    N = q.shape[0]
    if N <= _SMALL_BATCH:
        return _ENTRY["fk_pose_kernel"](q, packed, out)
    if _THREADS[0] > 1 and _parallel(N):
        return _kernels.fk_kernel_parallel(_readonly(q), packed, out)
    flat = out.reshape(-1)  # chain_range: the kernel every mode shares (one cold compile)
    return _ENTRY["chain_range"](q, packed, _kernels.NO_PLAN, _kernels.MODE_FK, flat, flat, 0, N)


class _Entries(dict[str, Callable[..., float]]):
    """Compiled entry points of kernels for C-contiguous float64 arrays (and int64 columns).

    The first call of a kernel goes through its numba dispatcher (compile or load from the
    cache); later calls use the compiled overload directly, skipping the dispatcher's type
    matching of the arguments (the callers have checked dtype, layout and shape).
    """

    def __missing__(self, name: str) -> Callable[..., float]:
        kernel = getattr(_kernels, name)

        def first_call(q: Array, *rest: object) -> float:
            args = (_readonly(q), *rest)  # one signature, whatever the caller's q
            check = float(kernel(*args))
            sig = tuple(numba.typeof(x) for x in args)  # type: ignore[no-untyped-call]
            overload = kernel.overloads.get(sig)
            if overload is not None:
                self[name] = overload.entry_point
            return check

        return first_call


_ENTRY = _Entries()


def _readonly(q: Array) -> Array:
    """A read-only view of ``q`` (``q`` itself when it is read-only).

    numba types a read-only array apart from a writeable one, so each kernel would be compiled
    (and cached) twice: for the data sets' joint values, which are read-only, and for a
    caller's own array (3 s more for ``chain_range`` on a first run). Every kernel call passes its
    joint values read-only, so one signature serves both (``kincal compile`` compiles it).
    """
    if not q.flags.writeable:
        return q
    view = q.view()
    view.setflags(write=False)
    return view


def forward_kinematics(
    robot: Robot, q: ArrayLike, *, out: Array | None = None, deflection: bool = True
) -> Array:
    """Tool poses ``T_base_tool`` of joint values (paper eq. 6-8).

    Parameters
    ----------
    robot : Robot
    q : array_like, shape (N, n) or (n,)
        Joint values [rad for revolute, m for prismatic joints] (commanded ones).
    deflection : bool
        For a robot with masses and non-zero compliances, pose the arm at its deflected joint
        values ``q + c * tau(q)`` (default True; :mod:`kincal.compliance`); False gives the
        rigid pose at ``q``. No effect on other robots.

    out : ndarray, shape (N, 4, 4), optional
        Where to write the result (saves the allocation in a loop).

    Returns
    -------
    T : ndarray, shape (N, 4, 4)
        Tool frame in the base frame [m].
    """
    pr = kernel_arguments(robot)
    qa = _joints(robot, q, pr.n_joints)
    if deflection and pr.deflects:
        qa = deflected_joints(robot, robot.check_joints(qa))
    N = qa.shape[0]
    out = np.empty((N, 4, 4)) if out is None else out_array(out, (N, 4, 4))
    if N <= _SMALL_BATCH:  # one pose per call: the per-pose kernel's compiled entry, inline
        check = _ENTRY["fk_pose_kernel"](qa, pr.packed, out)
    else:
        check = _run_fk(qa, pr.packed, out)
    if check != 0.0:
        _finite(np.nan)
    return out


def link_frames(robot: Robot, q: ArrayLike, *, deflection: bool = True) -> Array:
    """All link frames ``T_base_i`` for i = 0..n, shape (N, n + 1, 4, 4) [m].

    Frame 0 is ``T_base_0``; frame i is ``T_base_0 A_1 ... A_i``. The tool frame is
    ``link_frames(...)[:, -1] @ robot.T_n_tool``. ``deflection`` as in
    :func:`forward_kinematics`.
    """
    pr = kernel_arguments(robot)
    qa = _joints(robot, q, pr.n_joints)
    if deflection and pr.deflects:
        qa = deflected_joints(robot, robot.check_joints(qa))
    N = qa.shape[0]
    out = np.empty((N, robot.n_joints + 1, 4, 4))
    flat = out.reshape(-1)
    _finite(
        _ENTRY["chain_range"](
            qa, pr.packed, _kernels.NO_PLAN, _kernels.MODE_FRAMES, flat, flat, 0, N
        )
    )
    return out


def joint_parameter_columns(robot: Robot) -> NDArray[np.int64]:
    """Parameter index each joint value adds to: ``theta_i`` (revolute) or ``d_i`` (prismatic)."""
    return np.array(
        [5 * i + (0 if rev else 1) for i, rev in enumerate(robot.revolute)], dtype=np.int64
    )


def run_jacobian_kernel(
    q: Array, pr: KernelArguments, cols: NDArray[np.int64], out: Array | None = None
) -> Array:
    """Columns ``cols`` (indices into the full parameter vector) of the identification
    Jacobian ``(N, 6, len(cols))`` of validated joint values (one or more threads).

    ``out`` (optional): a writeable C-contiguous float64 array of that shape to write into. For
    large batches a fresh output costs as much as the kernel: 100,000 poses x 24 columns are
    115 MB, beyond glibc's reuse of freed blocks (32 MB), so every call maps and zeroes new
    pages (``benchmarks/bench_kinematics.py`` prints both).
    """
    shape = (q.shape[0], 6, cols.size)
    out = out_array(out, shape)
    N = q.shape[0]
    plan = _kernels.column_plan(pr.n_joints, cols)
    if _parallel(N):
        check = _kernels.jacobian_kernel_parallel(_readonly(q), pr.packed, plan, out)
    else:
        flat = out.reshape(-1)  # C-contiguous (out_array): a view
        check = _ENTRY["chain_range"](q, pr.packed, plan, _kernels.MODE_JACOBIAN, flat, flat, 0, N)
    _finite(check)
    return out


def _fk_and_joint_jacobian(robot: Robot, pr: KernelArguments, q: Array) -> tuple[Array, Array]:
    """Tool poses and joint Jacobian at commanded ``q``, of the deflected arm when it deflects.

    With compliance, ``d FK(q + c tau(q)) / dq = J(q_d) (I + diag(c) d tau / d q)``.
    """
    if robot.deflects:
        _, J_q = _rigid_fk_and_joint_jacobian(robot, pr, q)
        T, J = _rigid_fk_and_joint_jacobian(robot, pr, deflected_joints(robot, q))
        cols = joint_parameter_columns(robot)
        D = torque_derivatives(robot, q, J_q, parameter_frames(robot, cols))  # (N, n, n)
        return T, J + J @ (robot.joint_compliance[None, :, None] * D)
    return _rigid_fk_and_joint_jacobian(robot, pr, q)


def _rigid_fk_and_joint_jacobian(
    robot: Robot, pr: KernelArguments, q: Array
) -> tuple[Array, Array]:
    T = np.empty((q.shape[0], 4, 4))
    if _run_fk(q, pr.packed, T) != 0.0:
        _finite(np.nan)
    return T, run_jacobian_kernel(q, pr, joint_parameter_columns(robot))


@dataclass(frozen=True)
class IKResult:
    """Result of :func:`inverse_kinematics`.

    Attributes
    ----------
    q : ndarray, shape (N, n)
        Joint values; where ``success`` is False, the best configuration found (do not use it).
    success : ndarray of bool, shape (N,)
        True where the pose was reached within tolerance and joint limits.
    position_error : ndarray, shape (N,)
        Remaining position error [m].
    rotation_error : ndarray, shape (N,)
        Remaining rotation error [rad].
    iterations : ndarray of int, shape (N,)
    restarts : ndarray of int, shape (N,)
        Random restarts used (0 where the seed converged).
    """

    q: Array
    success: NDArray[np.bool_]
    position_error: Array
    rotation_error: Array
    iterations: NDArray[np.int64]
    restarts: NDArray[np.int64]

    @property
    def all_success(self) -> bool:
        """True when every pose was reached."""
        return bool(np.all(self.success))


def _solve_batch(
    robot: Robot,
    pr: KernelArguments,
    T_target: Array,
    q0: Array,
    *,
    tol_pos: float,
    tol_rot: float,
    max_iter: int,
    length_scale: float,
) -> tuple[Array, Array, Array, NDArray[np.int64]]:
    """Damped Gauss-Newton (Levenberg-Marquardt) in joint space with projection on the limits."""
    lo, hi = robot.limits[:, 0], robot.limits[:, 1]
    q = np.clip(q0, lo, hi)
    N, n = q.shape
    w = np.array([1.0, 1.0, 1.0, length_scale, length_scale, length_scale])
    lam = np.full(N, 1e-3)
    T, J = _fk_and_joint_jacobian(robot, pr, q)
    e = pose_error(T_target, T)
    cost = np.sum((e * w) ** 2, axis=1)
    iters = np.zeros(N, dtype=np.int64)
    active = np.ones(N, dtype=bool)
    eye = np.eye(n)
    for _ in range(max_iter):
        done = (np.linalg.norm(e[:, :3], axis=1) < tol_pos) & (
            np.linalg.norm(e[:, 3:], axis=1) < tol_rot
        )
        active &= ~done
        idx = np.nonzero(active)[0]
        if idx.size == 0:
            break
        Jw = J[idx] * w[None, :, None]
        ew = e[idx] * w
        JtJ = np.swapaxes(Jw, 1, 2) @ Jw
        g = np.einsum("kij,ki->kj", Jw, ew)
        diag = np.einsum("kii->ki", JtJ)
        A = JtJ + lam[idx, None, None] * (eye * (1.0 + diag[:, :, None]))
        dq = np.linalg.solve(A, g[..., None])[..., 0]
        q_new = np.clip(q[idx] + dq, lo, hi)
        T_new, J_new = _fk_and_joint_jacobian(robot, pr, q_new)
        e_new = pose_error(T_target[idx], T_new)
        cost_new = np.sum((e_new * w) ** 2, axis=1)
        better = cost_new < cost[idx]
        acc = idx[better]
        q[acc] = q_new[better]
        T[acc] = T_new[better]
        J[acc] = J_new[better]
        e[acc] = e_new[better]
        cost[acc] = cost_new[better]
        lam[acc] = np.maximum(lam[acc] * 0.2, 1e-12)
        rej = idx[~better]
        lam[rej] = lam[rej] * 10.0
        iters[idx] += 1
        # stuck: damping exploded without progress
        active[rej[lam[rej] > 1e8]] = False
    return q, np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1), iters


def inverse_kinematics(
    robot: Robot,
    T_target: ArrayLike,
    q_seed: ArrayLike,
    *,
    tol_pos: float = 1e-11,
    tol_rot: float = 1e-11,
    max_iter: int = 100,
    restarts: int = 32,
    sequential: bool = False,
    rng: np.random.Generator | int | None = 0,
) -> IKResult:
    """Joint values reaching target tool poses within the joint limits.

    Each target is solved by damped Newton steps from its seed, projected on the joint limits,
    so the solution is the one on the seed's branch. Targets the seed does not reach are
    retried from ``restarts`` random configurations inside the limits, keeping the converged
    solution nearest the seed. A target that is still not reached has ``success=False`` and
    its remaining error; it is never returned as a solution.

    Parameters
    ----------
    robot : Robot
    T_target : array_like, shape (N, 4, 4) or (4, 4)
        Target tool poses in the base frame [m].
    q_seed : array_like, shape (N, n) or (n,)
        Seed configurations [rad, m]; one seed is used for every target.
    tol_pos, tol_rot : float
        Convergence tolerances [m], [rad].
    max_iter : int
        Newton iterations per start.
    restarts : int
        Random restarts for targets the seed does not reach.
    sequential : bool
        Solve targets one after another, seeding each with the previous solution, so a
        sequence of nearby poses (a fixture's slots) stays on one branch.
    rng : numpy Generator, int or None
        Randomness of the restarts.
    """
    T_arr = np.asarray(T_target, dtype=np.float64)
    if T_arr.ndim == 2:
        T_arr = T_arr[None]
    if T_arr.ndim != 3 or T_arr.shape[1:] != (4, 4):
        raise ValueError(f"T_target: expected shape (N, 4, 4), got {T_arr.shape}")
    if not np.all(np.isfinite(T_arr)):
        raise ValueError("T_target: every value must be finite")
    N = T_arr.shape[0]
    seeds = robot.check_joints(q_seed, "q_seed")
    if seeds.shape[0] == 1:
        seeds = np.repeat(seeds, N, axis=0)
    if seeds.shape[0] != N:
        raise ValueError(f"q_seed: expected 1 or {N} rows, got {seeds.shape[0]}")
    gen = np.random.default_rng(rng)
    kw = dict(tol_pos=tol_pos, tol_rot=tol_rot, max_iter=max_iter, length_scale=1.0)
    pr = kernel_arguments(robot)
    if sequential:
        parts = []
        prev = seeds[0]
        for k in range(N):
            res = _ik_with_restarts(robot, pr, T_arr[k : k + 1], prev[None], gen, restarts, kw)
            parts.append(res)
            if res.success[0]:
                prev = res.q[0]
        return IKResult(*(np.concatenate([getattr(r, f) for r in parts]) for f in _IK_FIELDS))
    return _ik_with_restarts(robot, pr, T_arr, seeds, gen, restarts, kw)


_IK_FIELDS = ("q", "success", "position_error", "rotation_error", "iterations", "restarts")


def _ik_with_restarts(
    robot: Robot,
    pr: KernelArguments,
    T_arr: Array,
    seeds: Array,
    gen: np.random.Generator,
    restarts: int,
    kw: dict[str, float],
) -> IKResult:
    tol_pos, tol_rot = kw["tol_pos"], kw["tol_rot"]
    q, ep, er, it = _solve_batch(
        robot, pr, T_arr, seeds.copy(), tol_pos=tol_pos, tol_rot=tol_rot,
        max_iter=int(kw["max_iter"]), length_scale=kw["length_scale"],
    )  # fmt: skip
    ok = (ep < tol_pos * 10) & (er < tol_rot * 10)
    n_restart = np.zeros(T_arr.shape[0], dtype=np.int64)
    failed = np.nonzero(~ok)[0]
    if failed.size and restarts > 0:
        lo, hi = robot.limits[:, 0], robot.limits[:, 1]
        span_lo = np.maximum(lo, -np.pi * robot.revolute - 10.0 * ~robot.revolute)
        span_hi = np.minimum(hi, np.pi * robot.revolute + 10.0 * ~robot.revolute)
        R = restarts
        starts = gen.uniform(span_lo, span_hi, size=(failed.size, R, robot.n_joints))
        qs, eps, ers, its = _solve_batch(
            robot, pr, np.repeat(T_arr[failed], R, axis=0), starts.reshape(-1, robot.n_joints),
            tol_pos=tol_pos, tol_rot=tol_rot, max_iter=int(kw["max_iter"]),
            length_scale=kw["length_scale"],
        )  # fmt: skip
        qs = qs.reshape(failed.size, R, -1)
        conv = ((eps < tol_pos * 10) & (ers < tol_rot * 10)).reshape(failed.size, R)
        dist = np.linalg.norm(qs - seeds[failed][:, None, :], axis=2)
        dist = np.where(conv, dist, np.inf)
        best = np.argmin(dist, axis=1)
        for j, k in enumerate(failed):
            b = best[j]
            n_restart[k] = R
            if conv[j, b]:
                q[k] = qs[j, b]
                ep[k] = eps.reshape(failed.size, R)[j, b]
                er[k] = ers.reshape(failed.size, R)[j, b]
                it[k] += its.reshape(failed.size, R)[j].sum()
                ok[k] = True
    ok &= robot.within_limits(q, tol=1e-9)
    return IKResult(q=q, success=ok, position_error=ep, rotation_error=er, iterations=it,
                    restarts=n_restart)  # fmt: skip


def same_branch(robot: Robot, q_a: ArrayLike, q_b: ArrayLike, *, steps: int = 64) -> bool:
    """True when the straight joint-space path from ``q_a`` to ``q_b`` crosses no singularity.

    Two inverse-kinematics solutions are on the same branch when they are connected without
    passing through a singular configuration; along the sampled path the determinant of the
    (square) joint Jacobian keeps its sign. Only for arms with 6 joints.
    """
    qa = robot.check_joints(q_a, "q_a")[0]
    qb = robot.check_joints(q_b, "q_b")[0]
    if robot.n_joints != 6:
        raise ValueError(f"same_branch: needs a 6-joint arm, got {robot.n_joints} joints")
    t = np.linspace(0.0, 1.0, steps + 1)[:, None]
    path = qa[None] + t * (qb - qa)[None]
    _, J = _fk_and_joint_jacobian(robot, kernel_arguments(robot), np.ascontiguousarray(path))
    det = np.linalg.det(J)
    return bool(np.all(det > 0) or np.all(det < 0))
