"""The two-pass block kernels of ``kincal._kernels`` against the per-pose scalar reference.

The reference kernels below are the per-pose scalar kernels the block kernels replaced
(kincal before issue 15), kept verbatim: ``sincos`` inside the link loop, a branch on the joint
type, the generic frame product and all columns of the Jacobian gathered afterwards.
Every new kernel must equal them to 1e-13 on random robots (revolute and prismatic joints,
beta != 0, base and tool, 1 to 8 joints), at every batch size around the block edges.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from conftest import random_joints, random_robot
from kincal import _kernels
from kincal._kernels import sincos
from kincal.jacobian import identification_jacobian, joint_jacobian, parameter_columns
from kincal.kinematics import (
    forward_kinematics,
    get_threads,
    kernel_arguments,
    link_frames,
    set_threads,
)
from kincal.model import Robot
from kincal.spatial import log_so3

TOL = 1e-13

_REF = numba.njit(cache=False, fastmath={"contract"})
_REF_INLINE = numba.njit(cache=False, fastmath={"contract"}, inline="always")


# -- the reference: the per-pose scalar kernels before issue 15, verbatim ------------------------
@_REF
def ref_fk_kernel(q, theta, d, a, Kr, rev, Tb, Tt, out):  # type: ignore[no-untyped-def]
    """End-effector transforms ``out[k] = Tb A_1 ... A_n Tt`` for every row of ``q``.

    The link product is written out in scalars here on purpose rather than shared with
    :func:`_pose_frames`: factoring the joint-angle step into an inlined helper measured 30 %
    slower (4.7 vs 6.8 M poses/s, ``benchmarks/bench_kinematics.py``).
    """
    N, n = q.shape
    for k in range(N):
        r00 = Tb[0, 0]
        r01 = Tb[0, 1]
        r02 = Tb[0, 2]
        r10 = Tb[1, 0]
        r11 = Tb[1, 1]
        r12 = Tb[1, 2]
        r20 = Tb[2, 0]
        r21 = Tb[2, 1]
        r22 = Tb[2, 2]
        px = Tb[0, 3]
        py = Tb[1, 3]
        pz = Tb[2, 3]
        for i in range(n):
            if rev[i]:
                phi = theta[i] + q[k, i]
                dz = d[i]
            else:
                phi = theta[i]
                dz = d[i] + q[k, i]
            s, c = sincos(phi)
            # rotation of A_i: rows (c K0 - s K1, s K0 + c K1, K2) with K = Rx(alpha) Ry(beta)
            a00 = c * Kr[i, 0, 0] - s * Kr[i, 1, 0]
            a01 = c * Kr[i, 0, 1] - s * Kr[i, 1, 1]
            a02 = c * Kr[i, 0, 2] - s * Kr[i, 1, 2]
            a10 = s * Kr[i, 0, 0] + c * Kr[i, 1, 0]
            a11 = s * Kr[i, 0, 1] + c * Kr[i, 1, 1]
            a12 = s * Kr[i, 0, 2] + c * Kr[i, 1, 2]
            a20 = Kr[i, 2, 0]
            a21 = Kr[i, 2, 1]
            a22 = Kr[i, 2, 2]
            tx = a[i] * c
            ty = a[i] * s
            tz = dz
            px, py, pz = (
                px + r00 * tx + r01 * ty + r02 * tz,
                py + r10 * tx + r11 * ty + r12 * tz,
                pz + r20 * tx + r21 * ty + r22 * tz,
            )
            r00, r01, r02 = (
                r00 * a00 + r01 * a10 + r02 * a20,
                r00 * a01 + r01 * a11 + r02 * a21,
                r00 * a02 + r01 * a12 + r02 * a22,
            )
            r10, r11, r12 = (
                r10 * a00 + r11 * a10 + r12 * a20,
                r10 * a01 + r11 * a11 + r12 * a21,
                r10 * a02 + r11 * a12 + r12 * a22,
            )
            r20, r21, r22 = (
                r20 * a00 + r21 * a10 + r22 * a20,
                r20 * a01 + r21 * a11 + r22 * a21,
                r20 * a02 + r21 * a12 + r22 * a22,
            )
        # tool
        tx = Tt[0, 3]
        ty = Tt[1, 3]
        tz = Tt[2, 3]
        out[k, 0, 3] = px + r00 * tx + r01 * ty + r02 * tz
        out[k, 1, 3] = py + r10 * tx + r11 * ty + r12 * tz
        out[k, 2, 3] = pz + r20 * tx + r21 * ty + r22 * tz
        for j in range(3):
            out[k, 0, j] = r00 * Tt[0, j] + r01 * Tt[1, j] + r02 * Tt[2, j]
            out[k, 1, j] = r10 * Tt[0, j] + r11 * Tt[1, j] + r12 * Tt[2, j]
            out[k, 2, j] = r20 * Tt[0, j] + r21 * Tt[1, j] + r22 * Tt[2, j]
        out[k, 3, 0] = 0.0
        out[k, 3, 1] = 0.0
        out[k, 3, 2] = 0.0
        out[k, 3, 3] = 1.0


@_REF_INLINE
def _pose_frames(q, k, theta, d, a, Kr, rev, Tb, F, A):  # type: ignore[no-untyped-def]
    """Link frames of pose ``k`` into ``F`` (n + 1, 4, 4); ``A`` is a (4, 4) work array."""
    n = q.shape[1]
    for r in range(4):
        for c_ in range(4):
            F[0, r, c_] = Tb[r, c_]
    for i in range(n):
        if rev[i]:
            phi = theta[i] + q[k, i]
            dz = d[i]
        else:
            phi = theta[i]
            dz = d[i] + q[k, i]
        s, c = sincos(phi)
        for j in range(3):
            A[0, j] = c * Kr[i, 0, j] - s * Kr[i, 1, j]
            A[1, j] = s * Kr[i, 0, j] + c * Kr[i, 1, j]
            A[2, j] = Kr[i, 2, j]
        A[0, 3] = a[i] * c
        A[1, 3] = a[i] * s
        A[2, 3] = dz
        for r in range(3):
            for c_ in range(4):
                F[i + 1, r, c_] = (
                    F[i, r, 0] * A[0, c_]
                    + F[i, r, 1] * A[1, c_]
                    + F[i, r, 2] * A[2, c_]
                    + F[i, r, 3] * A[3, c_]
                )
        F[i + 1, 3, 0] = 0.0
        F[i + 1, 3, 1] = 0.0
        F[i + 1, 3, 2] = 0.0
        F[i + 1, 3, 3] = 1.0


@_REF
def ref_frames_kernel(q, theta, d, a, Kr, rev, Tb, out):  # type: ignore[no-untyped-def]
    """Link frames ``out[k, i] = Tb A_1 ... A_i`` for i = 0..n (frame 0 is the base transform)."""
    A = np.zeros((4, 4))
    A[3, 3] = 1.0
    for k in range(q.shape[0]):
        _pose_frames(q, k, theta, d, a, Kr, rev, Tb, out[k], A)


@_REF
def _cross_into(u0, u1, u2, v0, v1, v2, J, row, col):  # type: ignore[no-untyped-def]
    J[row, col] = u1 * v2 - u2 * v1
    J[row + 1, col] = u2 * v0 - u0 * v2
    J[row + 2, col] = u0 * v1 - u1 * v0


@_REF
def ref_jacobian_kernel(q, theta, d, a, beta, Kr, rev, Tb, Tt, base_rpy, tool_rpy, cols, out):  # type: ignore[no-untyped-def]
    """Identification Jacobian (N, 6, len(cols)) of the tool pose w.r.t. the named parameters.

    Rows are ``(dp, dphi)``: the change of the tool position and the spatial rotation vector
    of the tool orientation (both in the base frame) per unit change of each parameter.
    Exact for any ``beta`` (see ``docs/conventions.md``).
    """
    N, n = q.shape
    P = 5 * n + 12
    F = np.zeros((n + 1, 4, 4))
    Jbuf = np.zeros((6, P))
    A = np.zeros((4, 4))
    A[3, 3] = 1.0
    cbz = math.cos(base_rpy[2])
    sbz = math.sin(base_rpy[2])
    cby = math.cos(base_rpy[1])
    sby = math.sin(base_rpy[1])
    # base rotation axes: rz -> e_z, ry -> Rz e_y, rx -> Rz Ry e_x
    wbz0, wbz1, wbz2 = 0.0, 0.0, 1.0
    wby0, wby1, wby2 = -sbz, cbz, 0.0
    wbx0, wbx1, wbx2 = cbz * cby, sbz * cby, -sby
    ctz = math.cos(tool_rpy[2])
    stz = math.sin(tool_rpy[2])
    cty = math.cos(tool_rpy[1])
    sty = math.sin(tool_rpy[1])
    # tool rotation axes in the flange frame
    lty0, lty1, lty2 = -stz, ctz, 0.0
    ltx0, ltx1, ltx2 = ctz * cty, stz * cty, -sty
    # all columns in vector order: write each pose's Jacobian in place, no gather
    identity = cols.shape[0] == P
    for j in range(cols.shape[0]):
        if cols[j] != j:
            identity = False
    for k in range(N):
        Jf = out[k] if identity else Jbuf
        _pose_frames(q, k, theta, d, a, Kr, rev, Tb, F, A)
        # tool point
        Fn = F[n]
        pe0 = Fn[0, 3] + Fn[0, 0] * Tt[0, 3] + Fn[0, 1] * Tt[1, 3] + Fn[0, 2] * Tt[2, 3]
        pe1 = Fn[1, 3] + Fn[1, 0] * Tt[0, 3] + Fn[1, 1] * Tt[1, 3] + Fn[1, 2] * Tt[2, 3]
        pe2 = Fn[2, 3] + Fn[2, 0] * Tt[0, 3] + Fn[2, 1] * Tt[1, 3] + Fn[2, 2] * Tt[2, 3]
        for i in range(n):
            Fp = F[i]
            Fi = F[i + 1]
            col = 5 * i
            # theta_i: rotation about z_{i-1} through o_{i-1}
            z0 = Fp[0, 2]
            z1 = Fp[1, 2]
            z2 = Fp[2, 2]
            _cross_into(z0, z1, z2, pe0 - Fp[0, 3], pe1 - Fp[1, 3], pe2 - Fp[2, 3], Jf, 0, col)
            Jf[3, col] = z0
            Jf[4, col] = z1
            Jf[5, col] = z2
            # d_i: translation along z_{i-1}
            Jf[0, col + 1] = z0
            Jf[1, col + 1] = z1
            Jf[2, col + 1] = z2
            Jf[3, col + 1] = 0.0
            Jf[4, col + 1] = 0.0
            Jf[5, col + 1] = 0.0
            # a_i: translation along x'_i = cos(beta) x_i + sin(beta) z_i (x before Ry(beta))
            cb = math.cos(beta[i])
            sb = math.sin(beta[i])
            x0 = cb * Fi[0, 0] + sb * Fi[0, 2]
            x1 = cb * Fi[1, 0] + sb * Fi[1, 2]
            x2 = cb * Fi[2, 0] + sb * Fi[2, 2]
            Jf[0, col + 2] = x0
            Jf[1, col + 2] = x1
            Jf[2, col + 2] = x2
            Jf[3, col + 2] = 0.0
            Jf[4, col + 2] = 0.0
            Jf[5, col + 2] = 0.0
            # alpha_i: rotation about x'_i through o_i
            r0 = pe0 - Fi[0, 3]
            r1 = pe1 - Fi[1, 3]
            r2 = pe2 - Fi[2, 3]
            _cross_into(x0, x1, x2, r0, r1, r2, Jf, 0, col + 3)
            Jf[3, col + 3] = x0
            Jf[4, col + 3] = x1
            Jf[5, col + 3] = x2
            # beta_i: rotation about y_i through o_i
            y0 = Fi[0, 1]
            y1 = Fi[1, 1]
            y2 = Fi[2, 1]
            _cross_into(y0, y1, y2, r0, r1, r2, Jf, 0, col + 4)
            Jf[3, col + 4] = y0
            Jf[4, col + 4] = y1
            Jf[5, col + 4] = y2
        # base: translations along the base-frame axes, rotations about the rpy axes through b
        cb_ = 5 * n
        for j in range(3):
            for r in range(6):
                Jf[r, cb_ + j] = 0.0
            Jf[j, cb_ + j] = 1.0
        rb0 = pe0 - Tb[0, 3]
        rb1 = pe1 - Tb[1, 3]
        rb2 = pe2 - Tb[2, 3]
        _cross_into(wbx0, wbx1, wbx2, rb0, rb1, rb2, Jf, 0, cb_ + 3)
        Jf[3, cb_ + 3] = wbx0
        Jf[4, cb_ + 3] = wbx1
        Jf[5, cb_ + 3] = wbx2
        _cross_into(wby0, wby1, wby2, rb0, rb1, rb2, Jf, 0, cb_ + 4)
        Jf[3, cb_ + 4] = wby0
        Jf[4, cb_ + 4] = wby1
        Jf[5, cb_ + 4] = wby2
        _cross_into(wbz0, wbz1, wbz2, rb0, rb1, rb2, Jf, 0, cb_ + 5)
        Jf[3, cb_ + 5] = wbz0
        Jf[4, cb_ + 5] = wbz1
        Jf[5, cb_ + 5] = wbz2
        # tool: translations along the flange axes, rotations about axes through the tool point
        ct_ = 5 * n + 6
        for j in range(3):
            for r in range(3):
                Jf[r, ct_ + j] = Fn[r, j]
                Jf[r + 3, ct_ + j] = 0.0
        for r in range(3):
            Jf[r, ct_ + 3] = 0.0
            Jf[r, ct_ + 4] = 0.0
            Jf[r, ct_ + 5] = 0.0
            Jf[r + 3, ct_ + 3] = Fn[r, 0] * ltx0 + Fn[r, 1] * ltx1 + Fn[r, 2] * ltx2
            Jf[r + 3, ct_ + 4] = Fn[r, 0] * lty0 + Fn[r, 1] * lty1 + Fn[r, 2] * lty2
            Jf[r + 3, ct_ + 5] = Fn[r, 2]
        if not identity:
            for j in range(cols.shape[0]):
                cj = cols[j]
                for r in range(6):
                    out[k, r, j] = Jf[r, cj]


def ref_fk(robot: Robot, q: np.ndarray) -> np.ndarray:
    pr = kernel_arguments(robot)
    out = np.empty((q.shape[0], 4, 4))
    ref_fk_kernel(q, pr.theta, pr.d, pr.a, pr.Kr, pr.rev, pr.Tb, pr.Tt, out)
    return out


def ref_frames(robot: Robot, q: np.ndarray) -> np.ndarray:
    pr = kernel_arguments(robot)
    out = np.empty((q.shape[0], robot.n_joints + 1, 4, 4))
    ref_frames_kernel(q, pr.theta, pr.d, pr.a, pr.Kr, pr.rev, pr.Tb, out)
    return out


def ref_jacobian(robot: Robot, q: np.ndarray, cols: np.ndarray) -> np.ndarray:
    pr = kernel_arguments(robot)
    out = np.empty((q.shape[0], 6, cols.size))
    ref_jacobian_kernel(q, pr.theta, pr.d, pr.a, pr.beta, pr.Kr, pr.rev, pr.Tb, pr.Tt,
                        pr.base_rpy, pr.tool_rpy, cols, out)  # fmt: skip
    return out


# -- random robots of 1 to 8 joints ---------------------------------------------------------------
def any_robot(rng: np.random.Generator, n: int) -> Robot:
    """n joints, each revolute or prismatic at random, random DH + beta (|beta| <= 0.3), base, tool."""
    links = np.column_stack([
        rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.3, 0.3, n), rng.uniform(-0.5, 0.5, n),
        rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.3, 0.3, n),
    ])  # fmt: skip
    types = tuple(str(t) for t in rng.choice(["revolute", "prismatic"], size=n, p=[0.7, 0.3]))
    limits = np.array([[-np.pi, np.pi] if t == "revolute" else [-0.4, 0.4] for t in types])
    base = np.r_[rng.uniform(-1, 1, 3), rng.uniform(-np.pi, np.pi, 3)]
    tool = np.r_[rng.uniform(-0.2, 0.2, 3), rng.uniform(-np.pi, np.pi, 3)]
    return Robot(links=links, joint_types=types, limits=limits, base=base, tool=tool)  # type: ignore[arg-type]


def robots(rng: np.random.Generator) -> list[Robot]:
    """ARIA-like robots (revolute; one prismatic) and random robots of 1 to 8 joints."""
    out = [random_robot(rng, beta_max=0.3), random_robot(rng, beta_max=0.3, prismatic=True)]
    return out + [any_robot(rng, n) for n in (1, 2, 3, 5, 7, 8)]


#: batch sizes around the kernels' edges: the per-pose path, a block, a Jacobian block, chunks
SIZES = (1, 2, _kernels.BLOCK - 1, _kernels.BLOCK + 1, 3 * _kernels.BLOCK + 5, 517)


def test_fk_equals_scalar_reference() -> None:
    """forward_kinematics (per-pose kernel for small batches, block kernel otherwise) equals
    the per-pose scalar reference to 1e-13, at every batch size, on random robots."""
    rng = np.random.default_rng(1501)
    for robot in robots(rng):
        for N in SIZES:
            q = random_joints(robot, rng, N)
            T = forward_kinematics(robot, q)
            np.testing.assert_allclose(T, ref_fk(robot, q), rtol=0, atol=TOL)
            assert np.all(T[:, 3] == [0.0, 0.0, 0.0, 1.0])


def test_fk_pose_kernel_equals_block_kernel_bitwise() -> None:
    """The per-pose kernel (small batches) and the block kernel give the same bits: a pose's
    result does not depend on the size of the batch it comes in."""
    rng = np.random.default_rng(1502)
    for robot in robots(rng):
        q = random_joints(robot, rng, 2 * _kernels.BLOCK + 3)
        P = kernel_arguments(robot).packed
        a = np.empty((q.shape[0], 4, 4))
        b = np.empty_like(a)
        assert _kernels.fk_kernel(q, P, a) == 0.0
        assert _kernels.fk_pose_kernel(q, P, b) == 0.0
        np.testing.assert_array_equal(a, b)
        for k in (0, 1, _kernels.BLOCK, q.shape[0] - 1):
            np.testing.assert_array_equal(forward_kinematics(robot, q[k])[0], a[k])


def test_link_frames_equal_scalar_reference() -> None:
    """link_frames equals the reference's generic frame product to 1e-13; frame 0 is T_base_0."""
    rng = np.random.default_rng(1503)
    for robot in robots(rng):
        for N in SIZES:
            q = random_joints(robot, rng, N)
            F = link_frames(robot, q)
            np.testing.assert_allclose(F, ref_frames(robot, q), rtol=0, atol=TOL)
            np.testing.assert_array_equal(F[:, 0], np.broadcast_to(robot.T_base_0, (N, 4, 4)))


def test_jacobian_equals_scalar_reference_for_any_columns() -> None:
    """identification_jacobian equals the reference (which computes every column and gathers)
    to 1e-13: all columns, the identified ones, the joint columns and random subsets in random
    order with repeats, at batch sizes around the block edges."""
    rng = np.random.default_rng(1504)
    for robot in robots(rng):
        P = robot.n_parameters
        subsets = [np.arange(P), parameter_columns(robot), rng.permutation(P)[: max(1, P // 3)],
                   rng.integers(0, P, size=7)]  # fmt: skip
        for N in (1, _kernels.JBLOCK + 1, 517):
            q = random_joints(robot, rng, N)
            for cols in subsets:
                cols = np.ascontiguousarray(cols, dtype=np.int64)
                names = [robot.parameter_names[c] for c in cols]
                J = identification_jacobian(robot, q, names)
                np.testing.assert_allclose(J, ref_jacobian(robot, q, cols), rtol=0, atol=TOL)
            Jq = joint_jacobian(robot, q)
            jcols = np.array([5 * i + (0 if r else 1) for i, r in enumerate(robot.revolute)])
            np.testing.assert_allclose(Jq, ref_jacobian(robot, q, jcols), rtol=0, atol=TOL)


def _numeric_columns(robot: Robot, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central differences of the tool pose; rotations differenced on the manifold."""
    p0 = robot.parameters
    J = np.zeros((q.shape[0], 6, p0.size))
    for j in range(p0.size):
        dp = np.zeros_like(p0)
        dp[j] = h
        Tp = forward_kinematics(robot.with_parameters(p0 + dp), q)
        Tm = forward_kinematics(robot.with_parameters(p0 - dp), q)
        J[:, :3, j] = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
        J[:, 3:, j] = log_so3(Tp[:, :3, :3] @ np.swapaxes(Tm[:, :3, :3], 1, 2)) / (2 * h)
    return J


def test_jacobian_matches_central_differences_across_blocks() -> None:
    """Every column of robots with 1 to 8 mixed joints, over more than one block of poses,
    against central differences of forward_kinematics (rotations on the manifold)."""
    rng = np.random.default_rng(1505)
    for n in (1, 3, 8):
        robot = any_robot(rng, n)
        q = random_joints(robot, rng, _kernels.JBLOCK + 3)
        Ja = identification_jacobian(robot, q, "all")
        Jn = _numeric_columns(robot, q)
        scale = np.maximum(np.linalg.norm(Jn, axis=1, keepdims=True), 1e-3)
        assert (np.abs(Ja - Jn) / scale).max() < 1e-6


def test_sincos_lanes_equals_sincos_bitwise() -> None:
    """The branch-free sine/cosine of the block kernels equals the scalar ``sincos`` bit for bit
    on |x| < 1e5, including the quadrant boundaries and signed zeros around them."""

    @numba.njit
    def both(x, s, c, s2, c2):  # type: ignore[no-untyped-def]
        for i in range(x.size):
            s[i], c[i] = sincos(x[i])
            s2[i], c2[i] = _kernels._sincos_lanes(x[i])

    rng = np.random.default_rng(1506)
    quarter = np.arange(-400, 401) * (np.pi / 4)
    x = np.concatenate([rng.uniform(-np.pi, np.pi, 100_000), rng.uniform(-9e4, 9e4, 20_000),
                        quarter, np.nextafter(quarter, np.inf), np.nextafter(quarter, -np.inf),
                        [0.0, -0.0, 1e-300]])  # fmt: skip
    s, c, s2, c2 = (np.empty_like(x) for _ in range(4))
    both(x, s, c, s2, c2)
    np.testing.assert_array_equal(s2, s)
    np.testing.assert_array_equal(c2, c)


def test_huge_angles_fall_back_to_libm_and_non_finite_raises() -> None:
    """Joint angles beyond the reduction range (|theta + q| >= 1e5) use libm in every kernel and
    still equal the reference; a NaN or infinite joint value raises on the fast path (float64
    C-contiguous input, checked inside the kernel) as it does through check_joints."""
    rng = np.random.default_rng(1507)
    robot = random_robot(rng)
    q = random_joints(robot, rng, 2 * _kernels.BLOCK)
    q[3, 1] = 2.5e5
    q[70, 4] = -3e7
    np.testing.assert_allclose(forward_kinematics(robot, q), ref_fk(robot, q), rtol=0, atol=1e-9)
    np.testing.assert_allclose(forward_kinematics(robot, q[3:4]), ref_fk(robot, q[3:4]),
                               rtol=0, atol=1e-9)  # fmt: skip
    np.testing.assert_allclose(link_frames(robot, q), ref_frames(robot, q), rtol=0, atol=1e-9)
    cols = np.arange(robot.n_parameters, dtype=np.int64)
    np.testing.assert_allclose(identification_jacobian(robot, q, "all"),
                               ref_jacobian(robot, q, cols), rtol=0, atol=1e-9)  # fmt: skip
    for bad in (np.nan, np.inf, -np.inf):
        for N in (1, 3, 2 * _kernels.BLOCK + 1):
            qb = random_joints(robot, rng, N)
            qb[N - 1, 2] = bad
            with pytest.raises(ValueError, match="q: every value must be finite"):
                forward_kinematics(robot, qb)
            with pytest.raises(ValueError, match="q: every value must be finite"):
                forward_kinematics(robot, qb[N - 1])
            with pytest.raises(ValueError, match="q: every value must be finite"):
                link_frames(robot, qb)
    # 1e308 is finite: the kernels' finiteness check must not overflow on it
    robot_r = any_robot(rng, 2)
    T = forward_kinematics(robot_r, np.full((1, 2), 1e308))
    assert T.shape == (1, 4, 4)


def test_fast_path_inputs_equal_checked_inputs() -> None:
    """1-D, list, float32, Fortran-ordered and strided inputs give the same poses as the
    C-contiguous float64 fast path; wrong shapes still raise check_joints' error."""
    rng = np.random.default_rng(1508)
    robot = random_robot(rng, prismatic=True)
    q = random_joints(robot, rng, 10)
    T = forward_kinematics(robot, q)
    np.testing.assert_array_equal(forward_kinematics(robot, q[4]), T[4:5])
    np.testing.assert_array_equal(forward_kinematics(robot, q[4].tolist()), T[4:5])
    np.testing.assert_array_equal(forward_kinematics(robot, np.asfortranarray(q)), T)
    np.testing.assert_array_equal(forward_kinematics(robot, np.repeat(q, 2, 0)[::2]), T)
    q32 = q.astype(np.float32)
    np.testing.assert_array_equal(forward_kinematics(robot, q32), ref_fk(robot, q32.astype(float)))
    with pytest.raises(ValueError, match=r"q: expected shape \(N, 6\)"):
        forward_kinematics(robot, np.zeros(5))
    with pytest.raises(ValueError, match=r"q: expected shape \(N, 6\)"):
        forward_kinematics(robot, np.zeros((2, 7)))


def test_threads_setting_gives_the_same_bits() -> None:
    """With set_threads(2) the parallel kernels (batches of at least 2 chunks) give exactly the
    single-thread results; set_threads validates its argument and get_threads reports it."""
    rng = np.random.default_rng(1509)
    robot = random_robot(rng, prismatic=True)
    q = random_joints(robot, rng, 2 * _kernels.CHUNK + 37)
    T1 = forward_kinematics(robot, q)
    J1 = identification_jacobian(robot, q)
    before = get_threads()
    try:
        set_threads(2)
        assert get_threads() == 2
        np.testing.assert_array_equal(forward_kinematics(robot, q), T1)
        np.testing.assert_array_equal(identification_jacobian(robot, q), J1)
    finally:
        set_threads(before)
    assert get_threads() == before
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="set_threads: expected a positive integer"):
            set_threads(bad)  # type: ignore[arg-type]


def test_jacobian_out_equals_fresh_output_and_is_checked() -> None:
    """``identification_jacobian(..., out=buf)`` writes the fresh call's values into ``buf``
    (returning it), for a rigid robot and across block edges; an out of the wrong shape, dtype
    or layout raises instead of being written."""
    rng = np.random.default_rng(1521)
    robot = random_robot(rng)
    for N in (1, _kernels.BLOCK + 1):
        q = random_joints(robot, rng, N)
        J = identification_jacobian(robot, q, "all")
        buf = np.full(J.shape, np.nan)
        got = identification_jacobian(robot, q, "all", out=buf)
        assert got is buf
        np.testing.assert_array_equal(buf, J)
    q = random_joints(robot, rng, 3)
    P = robot.n_parameters
    for bad in (np.empty((3, 6, P - 1)), np.empty((3, 6, P), dtype=np.float32),
                np.empty((3, P, 6)).transpose(0, 2, 1)):  # fmt: skip
        with pytest.raises(ValueError, match="out"):
            identification_jacobian(robot, q, "all", out=bad)


@numba.njit(cache=False)
def _store_rows_of(k0, m, E, G, out):  # type: ignore[no-untyped-def]
    _kernels._store_rows(k0, m, E, G, out)


def test_store_rows_equals_a_plain_transpose() -> None:
    """The block's lanes written out by 8 x 8 register transposes (and the remainder rows and
    poses one by one) equal numpy's transpose bit for bit and touch no other entry: pose counts
    and row counts on both sides of a multiple of 8, at an offset into the output."""
    rng = np.random.default_rng(1522)
    for E in (1, 6, 8, 12, 16, 144, 252):
        for m in (1, 7, 8, 9, 16, 63, _kernels.BLOCK):
            G = rng.standard_normal((E, _kernels.BLOCK + _kernels.PAD))
            k0 = 3
            out = np.full((k0 + m + 2) * E, np.nan)
            _store_rows_of(k0, m, E, G, out)
            want = np.full_like(out, np.nan)
            want[k0 * E : (k0 + m) * E] = G[:, :m].T.reshape(-1)
            np.testing.assert_array_equal(out, want)


def test_chain_range_sub_ranges_and_the_fused_mode() -> None:
    """``chain_range`` over rows ``start .. end`` writes exactly those rows, equal bit for bit
    to a call over all rows, in every mode; the fused mode (Jacobian and tool poses from the
    same block frames) equals the Jacobian mode and the FK mode bit for bit, for column sets
    whose 6 x nc rows are and are not a multiple of 8, with beta != 0 and a prismatic joint."""
    rng = np.random.default_rng(1523)
    robot = random_robot(rng, beta_max=0.3, prismatic=True)
    P = kernel_arguments(robot).packed
    N = 2 * _kernels.BLOCK + 13
    q = random_joints(robot, rng, N)
    ks = _kernels
    for cols in (parameter_columns(robot), np.arange(robot.n_parameters), np.array([4, 0, 4, 31])):
        cols = np.ascontiguousarray(cols, dtype=np.int64)
        nc = cols.size
        plan = ks.column_plan(robot.n_joints, cols)
        J = np.empty(N * 6 * nc)
        T = np.empty(N * 16)
        assert ks.chain_range(q, P, plan, ks.MODE_JACOBIAN, J, J, 0, N) == 0.0
        assert ks.chain_range(q, P, ks.NO_PLAN, ks.MODE_FK, T, T, 0, N) == 0.0
        np.testing.assert_allclose(
            J.reshape(N, 6, nc), ref_jacobian(robot, q, cols), rtol=0, atol=TOL
        )
        Jf, Tf = np.full_like(J, np.nan), np.full_like(T, np.nan)
        assert ks.chain_range(q, P, plan, ks.MODE_JACOBIAN_POSE, Jf, Tf, 0, N) == 0.0
        np.testing.assert_array_equal(Jf, J)
        np.testing.assert_array_equal(Tf, T)
        for start, end in ((0, 1), (5, 5 + _kernels.BLOCK + 3), (N - 9, N)):
            Js, Ts = np.full_like(J, np.nan), np.full_like(T, np.nan)
            ks.chain_range(q, P, plan, ks.MODE_JACOBIAN_POSE, Js, Ts, start, end)
            rows = slice(start * 6 * nc, end * 6 * nc)
            np.testing.assert_array_equal(Js[rows], J[rows])
            np.testing.assert_array_equal(Ts[start * 16 : end * 16], T[start * 16 : end * 16])
            assert np.isnan(np.delete(Js, np.arange(N * 6 * nc)[rows])).all()
            assert np.isnan(np.delete(Ts, np.arange(start * 16, end * 16))).all()


def test_column_plan_is_shared_read_only_and_names_a_bad_column() -> None:
    """The column plan holds indices into the packed constants, not values: robots with the
    same joint count share one read-only plan per column set (made once), every index is
    inside the packed vector, and a column that is not a geometric parameter is an error that
    names it (a compliance column never reaches the kernel)."""
    rng = np.random.default_rng(1530)
    a, b = random_robot(rng), random_robot(rng, prismatic=True)
    cols = parameter_columns(a)
    plan = _kernels.column_plan(6, cols)
    assert plan is _kernels.column_plan(6, cols.copy())  # made once per column set
    assert not plan.flags.writeable and plan.shape == (cols.size, _kernels.PLAN_SIZE)
    for robot in (a, b):
        size = kernel_arguments(robot).packed.size
        assert (
            0 <= plan[:, _kernels.PLAN_AXIS :].min() and plan[:, _kernels.PLAN_AXIS :].max() < size
        )
        J = np.empty((9, 6, cols.size))
        q = random_joints(robot, rng, 9)
        assert _kernels.jacobian_kernel(q, kernel_arguments(robot).packed, plan, J) == 0.0
        names = [robot.parameter_names[c] for c in cols]
        np.testing.assert_array_equal(J, identification_jacobian(robot, q, names))
    n5 = 5 * 6 + 12
    with pytest.raises(ValueError, match=f"column {n5}: not a geometric parameter"):
        _kernels.column_plan(6, np.array([0, n5]))
    with pytest.raises(ValueError, match="column -1"):
        _kernels.column_plan(6, np.array([-1]))
