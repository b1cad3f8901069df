"""Identification of kinematic parameters (paper sec. 3.3, 4.1.3): OLS, OPT1, OPT2.

The residual of pose ``k`` is the weighted pose error of eq. 15-16,
``r_k = (dp_k / sigma_pos, dphi_k / sigma_rot)`` (position rows only for position-only data),
and the cost is eq. 19, ``E = sum_k |r_k|^2``. Three solvers minimise it over the parameters in
the robot's identify mask:

* ``"ols"``: Gauss-Newton whose step is a minimum-norm least-squares solve (SVD), as Matlab's
  ``lsqminnorm`` in the paper's custom algorithm;
* ``"opt1"``: a bounded optimiser with prior intervals per parameter (default nominal
  +- 10 mm / +- 10 deg), the role of the paper's ``fmincon``: the trust-region reflective
  method of ``scipy.optimize.least_squares`` (an interior-point ``trust-constr`` run was 20
  times slower and stalled when a bound was active);
* ``"opt2"``: Levenberg-Marquardt (MINPACK through ``scipy.optimize.least_squares``), as
  ``lsqnonlin``.

Before solving, the column-scaled Jacobian at the start is analysed
(:func:`analyze_identifiability`); a structural rank deficiency raises
:class:`~kincal.errors.IdentifiabilityError` naming the parameters and the combination that is
identifiable, unless ``drop_unidentifiable=True``.

The ``6 m x P`` Jacobian of all poses is never built (issue 15): each linearisation streams the
poses in chunks of :data:`CHUNK_POSES` (one kernel for the chunk's tool poses and
identification Jacobian, one for the log-map residuals and the weighted rows, symmetric BLAS
products while they are in cache; the rotation rows without the length columns, where they are
zero) into a small factor ``R`` (P x P, ``J^T J = R^T R``) with ``Q^T r``: by the normal
equations while the column-normalised condition number is at most
:data:`NORMAL_EQUATIONS_MAX_CONDITION`, else by a tall-skinny QR merged chunk by chunk. The solvers see the small system ``[R; 0] dx ~ -[Q^T r;
|r_perp|]``, the same least-squares problem (same gradient, Gauss-Newton model and cost), so
OLS keeps its minimum-norm step (cut-off as ``lstsq`` of the full matrix), OPT1 its bounded
trust region and OPT2 MINPACK's Levenberg-Marquardt, on P + 1 rows. The rank analysis uses
``R``; the outlier statistics take the diagonal hat blocks ``J_k V S^-1`` from its SVD in a
second pass. OLS evaluates a full step by the linearisation at the new point (the cost comes
with the next factor), so a Gauss-Newton iteration is one pass over the poses, and the point
returned is the last one linearised (the analysis at the solution needs no pass of its own);
the outlier statistics are one more pass. The dense path is kept (``_Problem.streamed =
False``) for what the streamed accumulation does not cover and as the tests' reference.
"""

from __future__ import annotations

import hashlib
import math
import time
import weakref
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import Any, Literal, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import linalg, special
from scipy.linalg import lapack

from kincal import _accumulate, _kernels
from kincal._checks import choice, integer, number
from kincal._memo import Recent
from kincal.dataset import Dataset
from kincal.errors import IdentifiabilityError, InputError
from kincal.jacobian import identification_jacobian, parameter_columns
from kincal.kinematics import forward_kinematics, kernel_arguments, link_frames
from kincal.model import Robot
from kincal.observability import (
    CONDITION_WARNING,
    RANK_RTOL,
    Identifiability,
    analyze_columns,
    keep_order,
)
from kincal.registration import register_points
from kincal.spatial import pose_error, right_jacobian_inv_so3, rpy_zyx_from_matrix
from kincal.units import SIGMA_POS, SIGMA_ROT
from kincal.validation import error_summary

__all__ = [
    "METHODS",
    "Bootstrap",
    "CalibrationResult",
    "analyze_identifiability",
    "bootstrap",
    "identify",
    "initial_frames",
]

Array = NDArray[np.float64]
Method = Literal["ols", "opt1", "opt2"]
METHODS: tuple[str, ...] = ("ols", "opt1", "opt2")

#: the outlier elimination names at most this fraction of the rows; reaching it hands the
#: fit to the robust (IRLS) one
OUTLIER_MAX_FRACTION = 0.3
#: a named outlier is left out of the fit when its residual exceeds this many times the
#: median residual (a gross error, not the tail of a model error)
GROSS_FACTOR = 10.0
#: a robust fit that down-weights more than this fraction of the rows is refused
ROBUST_MAX_FRACTION = 0.5
#: OLS tries this many growing dampings of a step that raises the cost
MAX_DAMPING_TRIES = 12
#: OPT1's default interval of a base/tool parameter started in closed form: +- this [m], [deg]
FRAME_SPAN_M = 0.1
FRAME_SPAN_DEG = 20.0
#: a parameter pair whose estimates correlate beyond this is listed
CORRELATION_WARNING = 0.95


# ----------------------------------------------------------------------------------------
# the weighted problem
#: poses per chunk of the streamed accumulation: the chunk's Jacobian and weighted rows (about
#: 300 kB each for 24 parameters) stay in the core's L2 cache between the kernels that write
#: them and the BLAS products that accumulate them (512 and 1,024 measured within 3 % of it on
#: a 1 MB L2)
CHUNK_POSES = 256
#: the streamed factor comes from the normal equations (one BLAS product per chunk, half the
#: work of a QR) only while the column-normalised factor's condition number stays at or below
#: this: they lose ``eps * cond^2`` relative (2e-10 here) in the smallest singular value and the
#: step, where a QR loses ``eps * cond``. Beyond it (a poorly conditioned or rank-deficient
#: problem, whose rank the identifiability analysis must resolve to 1e-8) or when the Cholesky
#: factorisation fails, the pass is redone as a tall-skinny QR merged chunk by chunk.
NORMAL_EQUATIONS_MAX_CONDITION = 1e3
#: today's dense path (the full ``6 m x P`` Jacobian) instead of the streamed one: for tests
_DENSE = False
#: linearisations kept per problem, most recent first: a solver that evaluates a trial point
#: and then returns to a better one finds the latter's still there (each is (P + 1)^2 floats)
_KEEP_POINTS = 3
#: pose errors kept per problem (each is N x 6 floats: 48 MB for a million poses)
_KEEP_ERRORS = 1
#: models kept per problem: the point linearised last is asked for again (the outlier pass,
#: the result's model), each a new Robot whose kernel constants are computed again
_KEEP_MODELS = 2
#: linearisations of a rigid arm kept per dataset, shared by the problems on it: a warm start
#: (:func:`kincal.fixture.evaluate_design`: OPT1 and OPT2 from the OLS solution) linearises
#: the same data at the point the previous fit ended on, bit for bit the same pass. Keyed by
#: everything the pass reads (the dataset is immutable: its arrays are read-only copies)
_SHARED_POINTS = 3
_SHARED: weakref.WeakKeyDictionary[Dataset, Recent[bytes, tuple[Array, Array]]] = (
    weakref.WeakKeyDictionary()
)


class _Problem:
    """The weighted least-squares problem of eq. 19 on one dataset.

    ``linearise(x)`` returns the residuals and residual Jacobian at ``x`` as ``(f, J)``: on the
    dense path the full ``r`` (M,) and ``J`` (M, P), ``M = rows * N``; on the streamed path
    (default) a small equivalent ``f`` (P + 1,), ``J`` (P + 1, P) with ``J^T J``, ``J^T f`` and
    ``|f|^2`` those of the full problem (``J = [R; 0]``, ``f = [Q^T r; |r - Q Q^T r|]`` of
    ``J_full = Q R``), accumulated over chunks of :data:`CHUNK_POSES` poses. Every solver
    stage works on either: a minimum-norm step, a Levenberg step, trust-region and
    Levenberg-Marquardt iterations and the rank analysis see the same least-squares problem.
    A problem the streamed accumulation does not cover sets ``streamed = False``.
    """

    def __init__(
        self,
        robot: Robot,
        data: Dataset,
        sigma_pos: float,
        sigma_rot: float,
        row_weights: Array | None = None,
    ) -> None:
        if data.n_joints != robot.n_joints:
            raise ValueError(
                f"dataset has {data.n_joints} joints, the model {robot.name!r} {robot.n_joints}"
            )
        if not (sigma_pos > 0 and sigma_rot > 0):
            raise ValueError(f"sigma_pos, sigma_rot: expected > 0, got {sigma_pos}, {sigma_rot}")
        self.robot = robot
        self.data = data
        self.mask = robot.identify_mask.copy()
        self.full0 = robot.parameters
        self.names = robot.identified_names
        self.rows = 6 if data.has_orientation else 3
        self.w = np.array([1 / sigma_pos] * 3 + [1 / sigma_rot] * 3)[: self.rows]
        N = len(data)
        # a copy, read-only: the shared linearisations are keyed by its values (below)
        self.row_w = np.ones(N) if row_weights is None else np.array(row_weights, dtype=float)
        self.row_w.setflags(write=False)
        self.streamed = not _DENSE
        self.n_residuals = self.rows * N
        # validated once: the chunks are C-contiguous views the kernels take as they are
        self.q = robot.check_joints(data.q)
        self.T = np.ascontiguousarray(data.T, dtype=np.float64)
        self.sw = np.sqrt(self.row_w)
        self.cols = parameter_columns(robot)
        # the fused kernel's column plan (a rigid arm's: with masses the columns go through
        # kincal.jacobian)
        self.plan = None if robot.has_masses else _kernels.column_plan(robot.n_joints, self.cols)
        # the columns whose rotation rows can be non-zero, for the split normal equations of
        # a rigid arm with orientation data (:meth:`_gram`): a length parameter translates the
        # chain after it and leaves the orientation alone (the kernel writes exact zeros;
        # tests/test_streaming.py checks). None: all rows whole (position-only data, or an arm
        # with masses, whose deflection turns with the lengths).
        self.rot_cols = (
            np.flatnonzero(~robot.is_length[self.mask])
            if self.rows == 6 and not robot.has_masses
            else None
        )
        self._last: Recent[bytes, tuple[Array, Array]] = Recent(_KEEP_POINTS)
        self._errors: list[tuple[bytes, Array]] = []
        self._start_key = self.full0[self.mask].tobytes()  # the start model is robot itself
        self._models: Recent[bytes, Robot] = Recent(_KEEP_MODELS)
        # what the pass depends on besides the parameter values (None: not shared, an arm
        # with masses, whose deflection reads more of the model), as a 256-bit digest: the row
        # weights are a double per pose (8 MB at 10^6 poses, and every key held kept a copy)
        self._shared_key: bytes | None = None
        if not robot.has_masses:
            parts = ["/".join(robot.joint_types).encode(), self.mask.tobytes(), self.w.tobytes()]
            parts += [self.row_w.tobytes(), bytes([self.streamed])]
            digest = hashlib.blake2b(digest_size=32)
            for part in parts:
                digest.update(len(part).to_bytes(8, "little"))
                digest.update(part)
            self._shared_key = digest.digest()

    def _full(self, x: Array) -> Array:
        """The full parameter vector with the identified values ``x``."""
        p = self.full0.copy()
        p[self.mask] = x
        return p

    def model(self, x: Array) -> Robot:
        """The robot at identified values ``x`` (the start model itself at its own values:
        the same parameters bit for bit)."""
        key = x.tobytes()
        if key == self._start_key:
            return self.robot
        robot = self._models.get(key)
        if robot is None:
            robot = self.robot.with_parameters(self._full(x))
            self._models.put(key, robot)
        return robot

    def _chunks(self) -> range:
        return range(0, len(self.data), CHUNK_POSES)

    def _keep_errors(self, key: bytes, e: Array) -> None:
        self._errors = [(key, e), *[c for c in self._errors if c[0] != key]][:_KEEP_ERRORS]

    def _errors_buffer(self) -> Array:
        """An (N, 6) array for the pose errors of a new pass: the oldest kept one, dropped from
        the cache first (it is about to be overwritten), once the cache is full; else a new
        one. A new array of a million poses (48 MB) would be fresh pages to fault and zero
        on every pass."""
        if len(self._errors) >= _KEEP_ERRORS:
            return self._errors.pop()[1]
        return np.empty((len(self.data), 6))

    def _pose_errors(self, x: Array) -> Array:
        """:meth:`errors` without the copy: the kept array itself, read only, valid until the
        next pass over the poses (streamed path)."""
        key = x.tobytes()
        for k, e in self._errors:
            if k == key:
                return e
        robot = self.model(x)
        N = len(self.data)
        out = self._errors_buffer()
        Tk = np.empty((min(CHUNK_POSES, N), 4, 4))
        for a in self._chunks():
            b = min(a + CHUNK_POSES, N)
            Tb = forward_kinematics(robot, self.q[a:b], out=Tk[: b - a])
            _accumulate.pose_errors(self.T[a:b], Tb, out[a:b])
        self._keep_errors(key, out)
        return out

    def errors(self, x: Array) -> Array:
        """Unweighted pose errors (N, 6) [m, rad]."""
        if not self.streamed:
            return pose_error(self.data.T, forward_kinematics(self.model(x), self.data.q))
        return self._pose_errors(x).copy()

    def residuals(self, x: Array) -> Array:
        """Weighted residuals (M,), pose-major (one temporary of M floats, the result)."""
        e = self._pose_errors(x) if self.streamed else self.errors(x)
        r = np.multiply(e[:, : self.rows], self.w)
        r *= self.sw[:, None]
        out: Array = r.reshape(-1)
        return out

    def residuals_and_jacobian(self, x: Array) -> tuple[Array, Array]:
        """The full residuals (M,) and residual Jacobian (M, P) (the dense path).

        :meth:`row_blocks` builds the same rows chunk by chunk for the streamed path: a change
        of the residual here (more rows per pose, more columns) needs the same change there,
        or ``streamed = False`` for the problems it does not cover (tests/test_streaming.py
        checks the two agree).
        """
        robot = self.model(x)
        T = forward_kinematics(robot, self.data.q)
        e = pose_error(self.data.T, T)
        J = identification_jacobian(robot, self.data.q)  # (N, 6, P)
        dr = -J
        if self.rows == 6:
            dr[:, 3:, :] = -right_jacobian_inv_so3(e[:, 3:]) @ J[:, 3:, :]
        sw = np.sqrt(self.row_w)[:, None]
        r = (e[:, : self.rows] * self.w * sw).ravel()
        Jr = (dr[:, : self.rows, :] * (self.w[None, :, None] * sw[:, :, None])).reshape(r.size, -1)
        return r, Jr

    def linearise(self, x: Array) -> tuple[Array, Array]:
        """``(f, J)`` at ``x``: the full problem (dense) or its small equivalent (streamed)."""
        key = x.tobytes()
        kept = self._last.get(key)
        if kept is not None:
            return kept
        shared = None
        if self._shared_key is not None:
            p = self._full(x)
            # the settings of the pass too (tests change them to compare its variants)
            setting = np.array([CHUNK_POSES, NORMAL_EQUATIONS_MAX_CONDITION]).tobytes()
            shared = b"|".join([self._shared_key, setting, p.tobytes()])
            on_data = _SHARED.setdefault(self.data, Recent(_SHARED_POINTS))
            kept = on_data.get(shared)
            if kept is not None:
                self._last.put(key, kept)
                return kept
        out = self._small(x) if self.streamed else self.residuals_and_jacobian(x)
        for a in out:
            a.setflags(write=False)  # shared: by the problems on this dataset
        self._last.put(key, out)
        if shared is not None:
            _SHARED[self.data].put(shared, out)
        return out

    def cost_at(self, x: Array) -> float:
        """Eq. 19 at a trial point ``x``. Streamed: by the linearisation there (the same pass
        over the poses gives the cost and, if the point is taken, the next step's factor);
        dense: from the residuals alone."""
        if self.streamed:
            f = self.linearise(x)[0]
        else:
            f = self.residuals(x)
        return float(f @ f) if np.all(np.isfinite(f)) else float("inf")

    def _chunk_model(
        self, robot: Robot, packed: Array | None, a: int, b: int, Tk: Array, Jk: Array
    ) -> tuple[Array, Array]:
        """Tool poses and identification Jacobian of the poses ``a:b`` (into ``Tk``, ``Jk`` for
        a rigid arm, whose kernel constants are ``packed``: one kernel computes both from the
        same link frames)."""
        q = self.q[a:b]
        if packed is None:
            return forward_kinematics(robot, q, out=Tk[: b - a]), identification_jacobian(robot, q)
        T, J = Tk[: b - a], Jk[: b - a]
        assert self.plan is not None  # packed: a rigid arm
        if _kernels.jacobian_pose_kernel(q, packed, self.plan, J, T) != 0:
            raise ValueError("q: every value must be finite")
        return T, J

    def row_blocks(self, x: Array, *, reuse: bool = False) -> Iterator[tuple[int, int, Array]]:
        """``(a, b, A)`` per chunk of poses ``a:b``: ``A`` (rows (b - a), P + 1) holds the
        weighted residual-Jacobian rows (first P columns) and the residuals (last column).

        With ``reuse`` every chunk is written into the same buffer (valid until the next
        chunk); the pose errors at ``x`` are kept (:meth:`errors`) once all chunks are read.
        """
        P, N = self.cols.size, len(self.data)
        buf = np.empty((self.rows * min(CHUNK_POSES, N), P + 1)) if reuse else None
        for a, b, Tb, J, e in self._chunk_models(x):
            A = (
                np.empty((self.rows * (b - a), P + 1))
                if buf is None
                else buf[: self.rows * (b - a)]
            )
            _accumulate.weighted_rows(self.T[a:b], Tb, J, self.w, self.sw[a:b], self.rows, A, 0, e)
            yield a, b, A

    def split_row_blocks(self, x: Array) -> Iterator[tuple[int, int, Array, Array]]:
        """``(a, b, Ap, Ar)`` per chunk of poses ``a:b`` (needs :attr:`rot_cols`): the rows of
        :meth:`row_blocks` as two blocks (:func:`kincal._accumulate.split_weighted_rows`), the
        position rows ``Ap`` (3 (b - a), P + 1) and the rotation rows ``Ar`` in the columns
        ``rot_cols`` then the residual (3 (b - a), len(rot_cols) + 1). Both are written into
        the same buffers chunk after chunk (valid until the next one)."""
        assert self.rot_cols is not None
        P, c = self.cols.size, 3 * min(CHUNK_POSES, len(self.data))
        Ap, Ar = np.empty((c, P + 1)), np.empty((c, self.rot_cols.size + 1))
        for a, b, Tb, J, e in self._chunk_models(x):
            m = 3 * (b - a)
            _accumulate.split_weighted_rows(
                self.T[a:b], Tb, J, self.w, self.sw[a:b], self.rot_cols, Ap[:m], Ar[:m], e
            )
            yield a, b, Ap[:m], Ar[:m]

    def _chunk_models(self, x: Array) -> Iterator[tuple[int, int, Array, Array, Array]]:
        """``(a, b, T, J, e)`` per chunk of poses ``a:b``: the tool poses and identification
        Jacobian at ``x`` (buffers reused from chunk to chunk) and the chunk's rows of the
        pose-error array, for the caller to fill; once every chunk is read, the errors are
        kept (:meth:`errors`: they come free with the rows)."""
        robot = self.model(x)
        # looked up once per pass, not per chunk (None: a robot with masses, no fused kernel)
        packed = None if robot.has_masses else kernel_arguments(robot).packed
        P, N = self.cols.size, len(self.data)
        e = self._errors_buffer()
        c = min(CHUNK_POSES, N)
        Tk, Jk = np.empty((c, 4, 4)), np.empty((c, 6, P))
        for a in self._chunks():
            b = min(a + CHUNK_POSES, N)
            Tb, J = self._chunk_model(robot, packed, a, b, Tk, Jk)
            yield a, b, Tb, J, e[a:b]
        self._keep_errors(x.tobytes(), e)

    def _gram(self, x: Array) -> Array:
        """``[J r]^T [J r]`` (P + 1, P + 1) of all poses, chunk by chunk: BLAS products per
        chunk while its rows are in cache.

        ``A.T @ A`` of one array is a symmetric rank-k update (numpy's ``matmul`` calls
        ``dsyrk`` when both operands are the same memory: half the work of a ``dgemm``). With
        :attr:`rot_cols` the position rows and the rotation rows are two blocks, the latter
        without the length columns, whose rotation rows are zero: the sum of the two Grams
        is the same matrix (to rounding) for a third fewer products at ARIA's 24 parameters
        (1290 instead of 1950 per pose)."""
        P = self.cols.size
        G = np.zeros((P + 1, P + 1))
        part = np.empty((P + 1, P + 1))
        if self.rot_cols is None:
            for _, _, A in self.row_blocks(x, reuse=True):
                G += np.matmul(A.T, A, out=part)
            return G
        # six rows per pose: the position rows whole, the rotation rows in the columns that
        # are not lengths (the others are zero), each block's Gram apart
        cr = np.append(self.rot_cols, P)
        Gr = np.zeros((cr.size, cr.size))
        part_r = np.empty_like(Gr)
        for _, _, Ap, Ar in self.split_row_blocks(x):
            G += np.matmul(Ap.T, Ap, out=part)
            Gr += np.matmul(Ar.T, Ar, out=part_r)
        G[np.ix_(cr, cr)] += Gr
        return G

    def _small(self, x: Array) -> tuple[Array, Array]:
        """The streamed ``(f, J)``: normal equations with a conditioning guard, else QR."""
        P = int(self.mask.sum())
        G = self._gram(x)
        # a NaN or inf anywhere in a column reaches its diagonal entry (a sum of squares)
        if not np.all(np.isfinite(np.diag(G))):
            return np.full(P + 1, np.nan), np.full((P + 1, P), np.nan)
        cost = float(G[P, P])
        R = _cholesky_guarded(G[:P, :P])
        if R is not None:
            f = np.empty(P + 1)
            f[:P] = linalg.solve_triangular(R, G[:P, P], trans="T", check_finite=False)
            f[P] = np.sqrt(max(cost - float(f[:P] @ f[:P]), 0.0))
            J = np.zeros((P + 1, P))
            J[:P] = R
            return f, J
        return self._small_qr(x, cost)

    def _small_qr(self, x: Array, cost: float) -> tuple[Array, Array]:
        """The streamed ``(f, J)`` by a tall-skinny QR of ``[J r]`` merged chunk by chunk."""
        P = int(self.mask.sum())
        Ra = np.zeros((P + 1, P + 1))
        for _, _, A in self.row_blocks(x, reuse=True):
            # stack the running factor over the chunk's rows and factor again: R stays small
            S = np.empty((P + 1 + A.shape[0], P + 1), order="F")
            S[: P + 1] = Ra
            S[P + 1 :] = A
            qr, _, _, info = lapack.dgeqrf(S, overwrite_a=1)
            if info != 0:
                raise np.linalg.LinAlgError(f"dgeqrf failed (info {info})")
            Ra = np.triu(qr[: P + 1])
        f = Ra[:, P].copy()
        f[P] = np.sqrt(max(cost - float(f[:P] @ f[:P]), 0.0))
        J = np.zeros((P + 1, P))
        J[:P] = Ra[:P, :P]
        return f, J


def _cholesky_guarded(G: Array) -> Array | None:
    """Upper Cholesky factor ``R`` of ``G = J^T J`` (upper triangle given), or None when the
    column-normalised factor's condition number exceeds :data:`NORMAL_EQUATIONS_MAX_CONDITION`
    (or ``G`` is not numerically positive definite)."""
    d = np.sqrt(np.diag(G))
    if not np.all(d > 0) or not np.all(np.isfinite(d)):
        return None
    # dpotrf reads the upper triangle only (and clean=1 zeroes the lower one of the factor)
    Gs = G / np.outer(d, d)
    Rs, info = lapack.dpotrf(Gs, lower=0, clean=1)
    if info != 0:
        return None
    if not _condition_below(Rs, NORMAL_EQUATIONS_MAX_CONDITION):
        s = np.linalg.svd(Rs, compute_uv=False)
        if not s[-1] > 0 or s[0] / s[-1] > NORMAL_EQUATIONS_MAX_CONDITION:
            return None
    R: Array = Rs * d[None, :]
    return R


def _condition_below(Rs: Array, limit: float) -> bool:
    """True when the upper triangular ``Rs`` provably has a condition number below ``limit``:
    ``cond = s_max / s_min <= |Rs|_F |Rs^-1|_F``, a triangular inverse instead of an SVD
    (about 2.6 times the condition number on the Table 2 problems, 164 there). The margin
    of 1e-6 covers the rounding of both norms (relative ``eps * cond``), so where this says
    True the SVD's ratio is below ``limit`` too: the same decision. False: undecided."""
    inv, info = lapack.dtrtri(Rs, lower=0)
    if info != 0:
        return False
    bound = math.sqrt(float(np.sum(Rs * Rs)) * float(np.sum(inv * inv)))
    return bool(bound <= limit * (1.0 - 1e-6))


# ----------------------------------------------------------------------------------------
# identifiability
#: rank analyses kept (:func:`_analysis`)
_KEEP_ANALYSES = 4
_ANALYSES: Recent[bytes, Identifiability] = Recent(_KEEP_ANALYSES)


def _analysis(J: Array, names: tuple[str, ...], order: NDArray[np.intp]) -> Identifiability:
    """:func:`analyze_columns` of ``J`` in ``order``, kept for the same arguments: a warm
    start analyses at its start the Jacobian the previous fit analysed where it ended (the
    same linearisation, :data:`_SHARED`), two SVDs and a QR of the small factor each."""
    key = b"|".join([np.array(J.shape).tobytes(), J.tobytes(), "/".join(names).encode(),
                     np.asarray(order).tobytes()])  # fmt: skip
    ident = _ANALYSES.get(key)
    if ident is None:
        ident = analyze_columns(J, names, order=order)
        _ANALYSES.put(key, ident)
    return ident


def analyze_identifiability(
    robot: Robot,
    dataset: Dataset,
    *,
    sigma_pos: float = 1e-4,
    sigma_rot: float = np.deg2rad(0.05),
    rtol: float = RANK_RTOL,
) -> Identifiability:
    """Rank and conditioning of the identified parameters at the robot's current values.

    The weighted identification Jacobian of every data row is column-normalised (so metres and
    radians do not matter) and analysed by SVD and a greedy rank-revealing orthogonalisation.
    """
    prob = _Problem(robot, dataset, sigma_pos, sigma_rot)
    _, J = prob.linearise(robot.parameters[robot.identify_mask])
    return analyze_columns(J, prob.names, rtol, keep_order(robot))


# ----------------------------------------------------------------------------------------
# closed-form start of unknown base and tool frames
def _params_from_T(T: Array) -> Array:
    return np.concatenate([T[:3, 3], rpy_zyx_from_matrix(T[:3, :3])])


def initial_frames(robot: Robot, dataset: Dataset, *, iterations: int = 8) -> Robot:
    """Closed-form estimates of the base and tool frames where the mask identifies them all.

    The base is registered (Kabsch) from model tool positions to measured ones; the tool
    translation follows by linear least squares and the tool rotation by rotation averaging;
    the two alternate a few times. Frames not fully in the mask are left as they are.
    """
    n = robot.n_joints
    mask = robot.identify_mask
    base_all = bool(mask[5 * n : 5 * n + 6].all())
    tool_t = bool(mask[5 * n + 6 : 5 * n + 9].all())
    tool_r = bool(mask[5 * n + 9 : 5 * n + 12].all()) and dataset.has_orientation
    if not (base_all or tool_t or tool_r):
        return robot
    r = robot
    for _ in range(iterations):
        if base_all:
            p_model = forward_kinematics(r, dataset.q)[:, :3, 3]
            reg = register_points(p_model, dataset.T[:, :3, 3])
            G = np.eye(4)
            G[:3, :3] = reg.R
            G[:3, 3] = reg.t
            r = r.with_base(_params_from_T(G @ r.T_base_0))
        F = link_frames(r, dataset.q)[:, -1]  # flange in the base (measurement) frame
        tool = r.tool.copy()
        if tool_t:
            A = F[:, :3, :3].reshape(-1, 3)
            b = (dataset.T[:, :3, 3] - F[:, :3, 3]).reshape(-1)
            tool[:3] = np.linalg.lstsq(A, b, rcond=None)[0]
        if tool_r:
            Rrel = np.swapaxes(F[:, :3, :3], 1, 2) @ dataset.T[:, :3, :3]
            from scipy.spatial.transform import Rotation  # only here: its import is slow

            tool[3:] = rpy_zyx_from_matrix(Rotation.from_matrix(Rrel).mean().as_matrix())
        r = r.with_tool(tool)
        if not base_all:
            break
    return r


# ----------------------------------------------------------------------------------------
# result
Status = Literal[
    "converged",
    "max_iterations",
    "not_converged",
    "rank_deficient",
    "numerical_failure",
    "too_many_outliers",
]


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """Result of :func:`identify` (like scipy's ``OptimizeResult``, frozen).

    Attributes
    ----------
    method : str
        ``"ols"``, ``"opt1"`` or ``"opt2"``.
    success : bool
        ``status == "converged"``: the solver converged, the first-order optimality check
        passed and the Jacobian at the solution has full rank.
    status : str
        ``"converged"``, ``"max_iterations"``, ``"not_converged"``, ``"rank_deficient"`` or
        ``"numerical_failure"``.
    message : str
        :data:`STATUS_MESSAGES` of the status.
    robot : Robot
        The calibrated model (the nominal one with the identified values).
    nominal : Robot
        The starting model.
    names : tuple of str
        Identified parameters.
    x, x0 : ndarray, shape (P,)
        Identified and nominal values [m, rad].
    standard_errors : ndarray, shape (P,)
        Scaled by the a-posteriori variance factor: ``sqrt(diag(s^2 (J^T W J)^-1))`` with
        ``s^2 = variance_factor`` [m, rad]. These are the ones written to ``model.yaml`` and
        shown first: they follow the residuals actually seen, model errors included.
    standard_errors_formal : ndarray, shape (P,)
        From the declared sigmas alone, ``sqrt(diag((J^T W J)^-1))`` [m, rad]; smaller than the
        scaled ones when the residuals exceed the declared noise.
    covariance, correlation : ndarray, shape (P, P)
    high_correlations : tuple of (str, str, float)
        Pairs with ``|rho| > 0.95``.
    errors_before, errors : ndarray, shape (N, 6)
        Pose errors of the nominal and of the calibrated model [m, rad].
    cost_before, cost : float
        Eq. 19 in weighted units.
    variance_factor : float
        ``cost / dof``: about 1 when the declared sigmas are right (NaN for ``dof = 0``).
    dof : int
        Degrees of freedom, residuals minus identified parameters.
    iterations : int
        Gauss-Newton iterations (OLS) or residual evaluations (OPT1, OPT2), robust refits
        included.
    identifiability : Identifiability
        Rank analysis of the weighted Jacobian at the solution: its ``rank``,
        ``singular_values`` and ``condition_number`` are those of the fit reported.
    identifiability_start : Identifiability
        The same at the starting point, where unidentifiable parameters were found (and
        dropped with ``drop_unidentifiable``).
    dropped : tuple of str
        Parameters removed from the mask as unidentifiable (``drop_unidentifiable=True``).
    outliers : tuple of int
        Data rows (0-based) whose residual is far beyond the noise (see :func:`identify`).
    outlier_labels : tuple of str
        The same rows as the dataset names them (CSV line and id).
    row_weights : ndarray, shape (N,)
        Robust weights (all 1 without ``robust=True``).
    warnings : tuple of str
    sigma_pos, sigma_rot : float
        The declared measurement standard deviations used as weights [m], [rad].
    elapsed_s : float
        Wall time of :func:`identify` [s].
    has_orientation : bool
        False for position-only data (3 residuals per pose).
    residuals : ndarray, shape (M,)
        Weighted residuals at the solution, ``M = 6 N`` (or ``3 N``), pose-major.
    """

    method: str
    success: bool
    status: Status
    message: str
    robot: Robot
    nominal: Robot
    names: tuple[str, ...]
    x: Array
    x0: Array
    standard_errors: Array
    standard_errors_formal: Array
    covariance: Array
    correlation: Array
    high_correlations: tuple[tuple[str, str, float], ...]
    errors_before: Array
    errors: Array
    cost_before: float
    cost: float
    variance_factor: float
    dof: int
    iterations: int
    identifiability: Identifiability
    dropped: tuple[str, ...]
    outliers: tuple[int, ...]
    outlier_labels: tuple[str, ...]
    row_weights: Array
    warnings: tuple[str, ...]
    sigma_pos: float
    sigma_rot: float
    elapsed_s: float
    has_orientation: bool
    residuals: Array
    identifiability_start: Identifiability

    def parameter_table(self) -> list[dict[str, Any]]:
        """One entry per identified parameter (SI): nominal, identified, both standard errors.

        ``standard_error`` is scaled by the variance factor (the one carried to ``model.yaml``);
        ``standard_error_formal`` uses the declared sigmas alone.
        """
        return [
            {"name": n, "nominal": float(a), "identified": float(b), "standard_error": float(c),
             "standard_error_formal": float(f)}
            for n, a, b, c, f in zip(self.names, self.x0, self.x, self.standard_errors,
                                     self.standard_errors_formal, strict=True)
        ]  # fmt: skip

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record (SI units)."""
        return {
            "method": self.method,
            "success": self.success,
            "status": self.status,
            "message": self.message,
            "parameters": self.parameter_table(),
            "dropped": list(self.dropped),
            "identifiability": self.identifiability.to_dict(),
            "identifiability_start": self.identifiability_start.to_dict(),
            "high_correlations": [list(h) for h in self.high_correlations],
            "residuals_before": error_summary(self.errors_before, self.has_orientation),
            "residuals_after": error_summary(self.errors, self.has_orientation),
            "cost_before": self.cost_before,
            "cost": self.cost,
            "variance_factor": self.variance_factor,
            "dof": self.dof,
            "iterations": self.iterations,
            "outlier_rows": list(self.outliers),
            "outliers": list(self.outlier_labels),
            "robust_weights": [float(w) for w in self.row_weights],
            "warnings": list(self.warnings),
            "sigma_pos_m": self.sigma_pos,
            "sigma_rot_rad": self.sigma_rot,
            "elapsed_s": self.elapsed_s,
        }


# ----------------------------------------------------------------------------------------
# solvers
def _default_bounds(
    robot: Robot, x0: Array, span_length: float, span_angle: float
) -> tuple[Array, Array]:
    mask = robot.identify_mask
    span = robot.parameter_spans(span_length, span_angle)[mask]
    # a compliance is never negative: its interval stops at 0
    lo = np.where(robot.is_compliance[mask], np.maximum(x0 - span, 0.0), x0 - span)
    return lo, x0 + span


def _gn_step(r: Array, J: Array, scale: Array, n_residuals: int) -> Array:
    """Minimum-norm least-squares step of ``J dx = -r`` in column-scaled units; singular values
    below ``eps * max(n_residuals, P)`` of the largest are cut (numpy's ``lstsq`` default for
    the full ``n_residuals x P`` matrix, also when ``(r, J)`` is its small equivalent)."""
    rcond = np.finfo(np.float64).eps * max(n_residuals, J.shape[1])
    dx_s, *_ = np.linalg.lstsq(J / scale, -r, rcond=rcond)
    return np.asarray(dx_s / scale)


def _lowers(prob: _Problem, x: Array, cost: float) -> bool:
    """True when the cost at ``x`` is finite and not above ``cost`` beyond rounding."""
    r = prob.residuals(x)
    return bool(np.all(np.isfinite(r)) and float(r @ r) <= cost * (1.0 + 1e-9))


def _lowers_full_step(prob: _Problem, x: Array, cost: float) -> bool:
    """:func:`_lowers` for a full Gauss-Newton step: on the streamed path by the linearisation
    at ``x`` (one pass gives the cost and, the step taken, the next iteration's factor)."""
    return prob.cost_at(x) <= cost * (1.0 + 1e-9)


def _damped_step(
    prob: _Problem, x: Array, r: Array, J: Array, scale: Array, cost: float
) -> Array | None:
    """A Levenberg step ``(Js^T Js + lam I) dz = -Js^T r`` that lowers the cost, or None."""
    Js = J / scale
    A = Js.T @ Js
    g = Js.T @ r
    lam = 1e-6 * float(np.max(np.diag(A)))
    for _ in range(MAX_DAMPING_TRIES):
        dz = np.linalg.solve(A + lam * np.eye(A.shape[0]), -g)
        dx = np.asarray(dz / scale)
        if _lowers(prob, x + dx, cost):
            return dx
        lam *= 10.0
    return None


def _solve_ols(
    prob: _Problem, x0: Array, scale: Array, max_iter: int, xtol: float
) -> tuple[Array, str, int]:
    """Gauss-Newton with minimum-norm steps (the paper's OLS), with step control.

    A full step that raises the cost (eq. 19) by more than rounding (1e-9 relative) is
    replaced by a Levenberg-damped one, the damping growing tenfold until the cost falls (at
    most :data:`MAX_DAMPING_TRIES` times); where none helps, the fit stops as
    ``not_converged``. Where every full step lowers the cost (a start near the solution) the
    steps are the plain minimum-norm Gauss-Newton ones.

    Converged when the step is below ``xtol`` (relative, in column-scaled units): the point
    returned is the one where that step was computed, whose linearisation is at hand (the
    step itself, below ``xtol``, is not taken: a step at that point would need one more pass
    over the poses for a change below rounding of the result).
    """
    x = x0.copy()
    status = "max_iterations"
    it = 0
    for it in range(1, max_iter + 1):
        r, J = prob.linearise(x)
        if not np.all(np.isfinite(r)) or not np.all(np.isfinite(J)):
            return x, "numerical_failure", it
        dx = _gn_step(r, J, scale, prob.n_residuals)
        if np.linalg.norm(dx * scale) <= xtol * (1.0 + np.linalg.norm((x + dx) * scale)):
            return x, "converged", it
        cost = float(r @ r)
        if not _lowers_full_step(prob, x + dx, cost):
            damped = _damped_step(prob, x, r, J, scale, cost)
            if damped is None:
                return x, "not_converged", it
            dx = damped
        x = x + dx
    return x, status, it


def _solve_opt1(
    prob: _Problem,
    x0: Array,
    scale: Array,
    bounds: tuple[Array, Array],
    max_iter: int,
    xtol: float,
) -> tuple[Array, str, int]:
    """Bounded trust-region reflective least squares: the role of the paper's ``fmincon``."""
    lo, hi = bounds
    if np.any(x0 < lo) or np.any(x0 > hi):
        raise ValueError("opt1: the starting values lie outside the bounds")
    evaluate = _cached(prob, scale, x0)
    from scipy import optimize  # OPT1 / OPT2 only: scipy.optimize takes ~0.5 s to import

    res = optimize.least_squares(
        lambda z: evaluate(z)[0], x0 * scale, jac=lambda z: evaluate(z)[1], method="trf",
        bounds=(lo * scale, hi * scale), xtol=xtol, ftol=1e-15, gtol=1e-15, max_nfev=max_iter,
        x_scale=1.0,
    )  # fmt: skip
    status = "converged" if res.status > 0 else "max_iterations"
    if not np.all(np.isfinite(res.x)):
        status = "numerical_failure"
    return res.x / scale, status, int(res.nfev)


def _cached(prob: _Problem, scale: Array, x0: Array) -> Callable[[Array], tuple[Array, Array]]:
    """Residuals and Jacobian in scaled variables, evaluated once per point; the start
    ``x0 * scale`` maps back to ``x0`` itself (its linearisation is the start analysis's)."""
    cache: dict[str, Any] = {}
    z0 = (x0 * scale).tobytes()

    def evaluate(z: Array) -> tuple[Array, Array]:
        key = z.tobytes()
        if cache.get("key") != key:
            r, J = prob.linearise(x0 if key == z0 else z / scale)
            cache.update(key=key, r=r, J=J / scale)
        return cache["r"], cache["J"]

    return evaluate


def _solve_opt2(
    prob: _Problem, x0: Array, scale: Array, max_iter: int, xtol: float
) -> tuple[Array, str, int]:
    """Levenberg-Marquardt (MINPACK): the role of the paper's ``lsqnonlin``."""
    evaluate = _cached(prob, scale, x0)
    m = prob.rows * len(prob.data)
    if m < x0.size:
        raise ValueError(
            f"opt2 (Levenberg-Marquardt) needs at least as many residuals ({m}) as parameters "
            f"({x0.size})"
        )
    from scipy import optimize  # OPT1 / OPT2 only: scipy.optimize takes ~0.5 s to import

    res = optimize.least_squares(
        lambda z: evaluate(z)[0], x0 * scale, jac=lambda z: evaluate(z)[1], method="lm",
        xtol=xtol, ftol=1e-15, gtol=1e-15, max_nfev=max_iter,
    )  # fmt: skip
    status = "converged" if res.status > 0 else "max_iterations"
    if not np.all(np.isfinite(res.x)):
        status = "numerical_failure"
    return res.x / scale, status, int(res.nfev)


def _deleted_residuals(prob: _Problem, x: Array) -> Array:
    """``d_k = r_k^T (I - H_kk)^-1 r_k`` per pose (weighted units); 0 for rows of weight 0.

    ``H_kk = U_k U_k^T`` are the diagonal blocks of the hat matrix, ``U`` the left singular
    vectors of the residual Jacobian ``J = U S V^T`` (those above 1e-12 of the largest).
    Streamed: ``U_k = J_k V S^-1`` from the SVD of the small factor (``J^T J = R^T R`` has the
    same ``S`` and ``V``), in a second pass over chunks of poses.
    """
    N, k = len(prob.data), prob.rows
    if not prob.streamed:
        r, J = prob.residuals_and_jacobian(x)
        U, s, _ = np.linalg.svd(J, full_matrices=False)
        U = U[:, s > s[0] * 1e-12]
        return _deleted_block(r.reshape(N, k), U.reshape(N, k, -1))
    _, R = prob.linearise(x)
    _, s, Vt = np.linalg.svd(R, full_matrices=False)
    keep = s > s[0] * 1e-12
    P = R.shape[1]
    # U_k = [J_k r_k] [V S^-1; 0]: the product on the whole contiguous chunk (no copy of J_k)
    W = np.zeros((P + 1, int(keep.sum())))
    W[:P] = Vt[keep].T / s[keep]
    d = np.empty(N)
    if prob.rot_cols is None:
        for a, b, A in prob.row_blocks(x, reuse=True):
            Ub = (A @ W).reshape(b - a, k, -1)
            rb = np.ascontiguousarray(A[:, P].reshape(b - a, k))
            if not _accumulate.deleted_residuals(rb, Ub, Ub, 3, d[a:b]):  # a pose of leverage 1
                d[a:b] = _deleted_block(rb, Ub)
        return d
    # the two blocks of the split rows (:meth:`_Problem._gram`): the rotation rows' product
    # skips the length columns, zero there
    Wr = np.ascontiguousarray(W[np.append(prob.rot_cols, P)])
    c = 3 * min(CHUNK_POSES, N)
    Up, Ur = np.empty((c, W.shape[1])), np.empty((c, W.shape[1]))
    rb = np.empty((c // 3, 6))
    for a, b, Ap, Ar in prob.split_row_blocks(x):
        n, m = b - a, 3 * (b - a)
        up = np.matmul(Ap, W, out=Up[:m]).reshape(n, 3, -1)
        ur = np.matmul(Ar, Wr, out=Ur[:m]).reshape(n, 3, -1)
        rb[:n, :3] = Ap[:, P].reshape(n, 3)
        rb[:n, 3:] = Ar[:, -1].reshape(n, 3)
        if not _accumulate.deleted_residuals(rb[:n], up, ur, 0, d[a:b]):  # leverage 1
            d[a:b] = _deleted_block(rb[:n], np.concatenate([up, ur], axis=1))
    return d


def _deleted_block(rb: Array, Ub: Array) -> Array:
    """``r_k^T (I - U_k U_k^T)^-1 r_k`` of residual blocks ``rb`` (n, k), ``Ub`` (n, k, rank)."""
    k = rb.shape[1]
    A = np.eye(k)[None] - Ub @ np.swapaxes(Ub, 1, 2)  # I - diagonal blocks of the hat matrix
    try:
        x = np.linalg.solve(A, rb[..., None])[..., 0]
    except np.linalg.LinAlgError:  # a pose of leverage 1 (it alone fixes some parameter)
        x = (np.linalg.pinv(A) @ rb[..., None])[..., 0]
    return np.asarray(np.einsum("ki,ki->k", rb, x))


def _gross(prob: _Problem, x: Array, rows: NDArray[np.intp]) -> NDArray[np.bool_]:
    """Which of ``rows`` have a residual beyond :data:`GROSS_FACTOR` times the median one."""
    if not rows.size:  # nothing named: no pass over the residuals
        return np.zeros(0, dtype=bool)
    r = prob.residuals(x).reshape(len(prob.data), prob.rows)
    u = np.sqrt(np.einsum("ki,ki->k", r, r))
    gross: NDArray[np.bool_] = u[rows] > GROSS_FACTOR * float(np.median(u))
    return gross


def _outlier_rows(
    prob: _Problem, x: Array, alpha: float = 0.01, max_fraction: float = OUTLIER_MAX_FRACTION
) -> tuple[NDArray[np.intp], Array]:
    """Rows whose deleted (leave-one-out) residual is far beyond the noise, by elimination.

    For each pose ``k`` the statistic is ``d_k = r_k^T (I - H_kk)^-1 r_k``, the residual a fit
    without pose ``k`` would leave (weighted units), chi-square with ``rows`` degrees of freedom
    under the declared noise. The noise scale is taken robustly,
    ``max(1, median(d) / median(chi2))``, so a wrongly declared sigma does not flag every row.
    The threshold is ``chi2.ppf(1 - alpha / N) * scale``: on clean data the chance that any of
    the N rows is named is about ``alpha`` (1 %). The worst row beyond it is set aside, the rest
    refitted, and so on, so that an outlier does not make good rows look bad (swamping). At
    most ``max_fraction`` of the rows are named; :func:`identify` leaves them out of the fit
    it reports.
    """
    N, k = len(prob.data), prob.rows
    weights = np.ones(N)
    flagged: list[int] = []
    d_all = _deleted_residuals(prob, x)
    xw = x
    for _ in range(int(max_fraction * N)):
        if flagged:
            pw = _Problem(prob.robot, prob.data, 1.0 / prob.w[0], 1.0 / prob.w[-1], weights)
            xw, _, _ = _solve_ols(pw, xw, np.maximum(np.linalg.norm(
                pw.linearise(xw)[1], axis=0), 1e-300), 30, 1e-12)  # fmt: skip
            d = _deleted_residuals(pw, xw)
        else:
            d = d_all
        live = weights > 0
        if live.sum() * k <= x.size:
            break
        # chi-square quantiles by scipy.special (what scipy.stats.chi2's median and isf call,
        # without importing scipy.stats)
        scale = max(1.0, float(np.median(d[live]) / special.chdtri(k, 0.5)))
        threshold = float(special.chdtri(k, alpha / N)) * scale
        worst = int(np.argmax(np.where(live, d, -np.inf)))
        if d[worst] <= threshold:
            break
        flagged.append(worst)
        weights[worst] = 0.0
    return np.array(sorted(flagged), dtype=np.intp), d_all


# ----------------------------------------------------------------------------------------
# the pipeline: check -> start -> solve -> analyse at the solution -> uncertainty -> outliers
#: the message of each status (``rank_deficient`` gets the analysis appended)
STATUS_MESSAGES: dict[str, str] = {
    "converged": "converged",
    "max_iterations": "iteration limit reached ({max_iter}) before convergence",
    "not_converged": "stopped while the cost can still decrease (not converged)",
    "numerical_failure": "NaN or inf in the residuals or Jacobian",
    "rank_deficient": "the Jacobian at the solution is rank deficient: ",
    "too_many_outliers": "the bad rows cannot be told from the good ones (the robust fit "
    "down-weights more than half of them): ",
}

Solver = Callable[[_Problem, Array], tuple[Array, str, int]]


@dataclass(frozen=True)
class _Start:
    """The problem as solved: start model, identifiability at the start, what was dropped."""

    model: Robot
    problem: _Problem
    x: Array
    jacobian: Array
    identifiability: Identifiability
    dropped: tuple[str, ...]


def _check_arguments(
    method: str, sigma_pos: float, sigma_rot: float, max_iter: int, xtol: float
) -> None:
    choice(method, "method", METHODS)
    number(sigma_pos, "sigma_pos", low=0.0, strict=True, unit="m")
    number(sigma_rot, "sigma_rot", low=0.0, strict=True, unit="rad")
    integer(max_iter, "max_iter", low=1)
    number(xtol, "xtol", low=0.0, strict=True)


def _start(
    robot: Robot,
    dataset: Dataset,
    sigma_pos: float,
    sigma_rot: float,
    drop_unidentifiable: bool,
    structure: Robot | None = None,
) -> _Start:
    """Closed-form frames, identifiability at the start, unidentifiable parameters dropped."""
    start = initial_frames(robot, dataset)
    prob = _Problem(start, dataset, sigma_pos, sigma_rot)
    x_start = start.parameters[start.identify_mask]
    _, J0 = prob.linearise(x_start)
    ident = _analysis(J0, prob.names, keep_order(start, structure))
    dropped: tuple[str, ...] = ()
    m_rows = prob.rows * len(dataset)
    if ident.deficient:
        if not drop_unidentifiable:
            counts = (
                f"{len(dataset)} poses give {m_rows} residuals for {x_start.size} parameters; "
                if m_rows <= x_start.size
                else ""
            )
            raise IdentifiabilityError(counts + ident.message(), identifiability=ident)
        dropped = ident.unidentifiable
        start = start.with_identify([n for n in start.identified_names if n not in dropped])
        # a dropped link parameter stays at its nominal value
        start = start.with_parameters(
            {n: robot.parameter(n) for n in dropped if robot.index(n) < 5 * robot.n_joints}
        )
        prob = _Problem(start, dataset, sigma_pos, sigma_rot)
        x_start = start.parameters[start.identify_mask]
        _, J0 = prob.linearise(x_start)
        ident = _analysis(J0, prob.names, keep_order(start, structure))
    m_rows = prob.rows * len(dataset)
    if m_rows <= x_start.size:
        raise IdentifiabilityError(
            f"{len(dataset)} poses give {m_rows} residuals for {x_start.size} parameters: "
            f"{m_rows - x_start.size} degrees of freedom, none left to check the fit "
            f"(at least {x_start.size // prob.rows + 1} poses are needed)",
            identifiability=ident,
        )
    return _Start(start, prob, x_start, J0, ident, dropped)


def _opt1_bounds(
    st: _Start,
    nominal_x: Array,
    bounds: tuple[ArrayLike, ArrayLike] | None,
    span_length: float,
    span_angle: float,
) -> tuple[Array, Array]:
    """OPT1's intervals: given, or nominal +- span (frames started in closed form: wider)."""
    start, x_start = st.model, st.x
    if bounds is not None:
        lo, hi = (np.asarray(b, dtype=np.float64) for b in bounds)
        if lo.shape != x_start.shape or hi.shape != x_start.shape:
            raise InputError(f"expected two arrays of shape {x_start.shape}", key="bounds")
        return lo, hi
    number(span_length, "span_length", low=0.0, strict=True, unit="m")
    number(span_angle, "span_angle", low=0.0, strict=True, unit="rad")
    lo, hi = _default_bounds(start, nominal_x, span_length, span_angle)
    # frames estimated in closed form: their interval is centred on that estimate and wider
    # (the estimate comes from the nominal model, off by the very errors being identified)
    idx = np.nonzero(start.identify_mask)[0]
    frame = (idx >= 5 * start.n_joints) & ~start.is_compliance[idx]
    moved = frame & (x_start != nominal_x)
    is_len = start.is_length[start.identify_mask]
    wide = np.where(is_len, FRAME_SPAN_M, np.deg2rad(FRAME_SPAN_DEG))
    return np.where(moved, x_start - wide, lo), np.where(moved, x_start + wide, hi)


def _solver(
    method: str, scale: Array, bounds: tuple[Array, Array], max_iter: int, xtol: float
) -> Solver:
    """The solve step of ``method`` as ``solve(problem, x_start) -> (x, status, iterations)``."""
    if method == "ols":
        return lambda p, x0: _solve_ols(p, x0, scale, max_iter, xtol)
    if method == "opt1":
        return lambda p, x0: _solve_opt1(p, x0, scale, bounds, max_iter, xtol)
    return lambda p, x0: _solve_opt2(p, x0, scale, max_iter, xtol)


@dataclass(frozen=True)
class _AtSolution:
    """Residuals, Jacobian and rank where the solver stopped, and the status they give."""

    residuals: Array
    jacobian: Array
    cost: float
    status: Status
    at_bound: NDArray[np.bool_]
    identifiability: Identifiability
    dof: int
    variance_factor: float


def _analyse_at_solution(
    prob: _Problem,
    x: Array,
    status: str,
    iterations: int,
    method: str,
    bounds: tuple[Array, Array],
    scale: Array,
    order: NDArray[np.intp],
) -> _AtSolution:
    """First-order optimality, the rank at the solution and the a-posteriori variance factor."""
    # first-order optimality: one more Gauss-Newton step must not lower the cost noticeably
    # (for OPT1, over the parameters not held at a bound)
    f, J = prob.linearise(x)
    r = prob.residuals(x) if prob.streamed else f
    cost = float(r @ r)
    at_bound = np.zeros(x.size, dtype=bool)
    if method == "opt1":
        lo, hi = bounds
        tol = 1e-9 * (hi - lo)
        at_bound = (x <= lo + tol) | (x >= hi - tol)
    if status == "converged" and np.all(np.isfinite(r)) and np.all(np.isfinite(f)):
        free = ~at_bound
        dx = _gn_step(f, J[:, free], scale[free], prob.n_residuals)
        pred = float(np.sum((J[:, free] @ dx) ** 2))
        if pred > 1e-6 * max(cost, 1.0):
            status = "not_converged"
    # the rank is checked again where the solver stopped: a rank deficiency there is never a
    # success, whatever the cost
    ident_end = _analysis(J, prob.names, order)
    if status == "converged" and ident_end.deficient:
        status = "rank_deficient"
    live = int(np.count_nonzero(prob.row_w > 1e-6))
    dof = max(prob.rows * live - x.size, 0)
    var_factor = cost / dof if dof > 0 else float("nan")
    if status == "converged" and iterations <= 1 and dof > 0 and var_factor > 100.0:
        status = "not_converged"
    return _AtSolution(r, J, cost, cast(Status, status), at_bound, ident_end, dof, var_factor)


def _uncertainty(
    J: Array, names: tuple[str, ...], dof: int, var_factor: float
) -> tuple[Array, Array, Array, Array, tuple[tuple[str, str, float], ...]]:
    """Scaled covariance ``s^2 (J^T J)^-1``, its and the formal standard errors, correlations.

    ``J`` is weighted by the declared sigmas, so ``(J^T J)^-1`` is the formal covariance (right
    if the sigmas are); ``s^2``, the a-posteriori variance factor, scales it to the residuals
    actually seen (model errors, wrong sigmas).
    """
    P = J.shape[1]
    try:
        JtJ_inv = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        JtJ_inv = np.full((P, P), np.nan)
    s2 = var_factor if dof > 0 else 1.0
    cov = np.asarray(s2 * JtJ_inv, dtype=np.float64)
    se_formal = np.sqrt(np.clip(np.diag(JtJ_inv), 0.0, None))
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    iu, ju = np.triu_indices(P, 1)  # row by row, as two loops over i < j
    big = np.abs(corr[iu, ju]) > CORRELATION_WARNING
    high = tuple(
        (names[i], names[j], float(corr[i, j]))
        for i, j in zip(iu[big].tolist(), ju[big].tolist(), strict=True)
    )
    return cov, se, se_formal, corr, high


def _warnings(
    names: tuple[str, ...], at: _AtSolution, labels: tuple[str, ...], robust: bool
) -> tuple[str, ...]:
    warn: list[str] = []
    ident = at.identifiability
    if at.at_bound.any():
        names_b = [n for n, b in zip(names, at.at_bound, strict=True) if b]
        warn.append(f"held at an OPT1 bound: {', '.join(names_b)}")
    if ident.poorly_conditioned:
        warn.append(
            f"poorly conditioned: condition number {ident.condition_number:.3g} > "
            f"{CONDITION_WARNING:g}; weakest direction {ident.weakest_direction}"
        )
    if at.dof == 0:
        warn.append("as many residuals as parameters: no residual variance, standard errors "
                    "use the declared sigmas")  # fmt: skip
    if labels:
        warn.append(
            (
                "down-weighted by the robust fit: "
                if robust
                else "outlier rows (named; those beyond 10x the median residual are left out): "
            )
            + "; ".join(labels)
        )
    return tuple(warn)


def identify(
    robot: Robot,
    dataset: Dataset,
    method: str = "ols",
    *,
    sigma_pos: float = SIGMA_POS,
    sigma_rot: float = SIGMA_ROT,
    bounds: tuple[ArrayLike, ArrayLike] | None = None,
    span_length: float = 0.010,
    span_angle: float = float(np.deg2rad(10.0)),
    drop_unidentifiable: bool = False,
    robust: bool = False,
    detect_outliers: bool = True,
    max_iter: int = 100,
    xtol: float = 1e-13,
    structure: Robot | None = None,
) -> CalibrationResult:
    """Identify the parameters in ``robot``'s identify mask from measured poses.

    A pipeline of named stages: check the arguments; start (closed-form base and tool frames,
    identifiability at the start, unidentifiable parameters dropped on request); solve with
    ``method``; optionally refit robustly; analyse at the solution (first-order optimality,
    rank, variance factor); uncertainty; outliers.

    Parameters
    ----------
    robot : Robot
        Nominal model; its values are the starting point and its mask says what is identified.
        With ``base_*`` / ``tool_*`` all in the mask the frames first get a closed-form start
        (:func:`initial_frames`), so data in a frame metres away and rotated converge.
    dataset : Dataset
    method : {"ols", "opt1", "opt2"}
    sigma_pos, sigma_rot : float
        Declared measurement standard deviations [m], [rad]: the weights of the residuals.
    bounds : (lower, upper), optional
        For ``"opt1"``: intervals of the identified parameters [m, rad]; by default nominal
        +- ``span_length`` / ``span_angle``.
    span_length, span_angle : float
        Half-widths of OPT1's default intervals (10 mm, 10 deg) [m], [rad].
    drop_unidentifiable : bool
        Remove structurally unidentifiable parameters from the mask (recorded in ``dropped``)
        instead of raising.
    robust : bool
        Refit with iteratively reweighted least squares (Huber, then Tukey's bisquare on the
        per-pose residual); down-weighted rows are listed in ``outliers``. Used automatically
        when the outlier elimination names :data:`OUTLIER_MAX_FRACTION` of the rows; a robust
        fit that down-weights more than :data:`ROBUST_MAX_FRACTION` of them is refused
        (status ``"too_many_outliers"``, naming the rows).
    detect_outliers : bool
        Name the rows whose deleted residual is far beyond the noise (``outliers``); those
        whose residual also exceeds :data:`GROSS_FACTOR` times the median one (gross errors,
        such as a marker swap) are left out of the reported fit (weight 0, fewer degrees of
        freedom), the others stay in it (the tail of a model error is not an outlier). Off for
        resampling loops (:func:`bootstrap`), where it only costs time.
    max_iter : int
        Gauss-Newton iterations (OLS) or residual evaluations (OPT1, OPT2) at most.
    xtol : float
        Relative step tolerance in column-scaled units.
    structure : Robot, optional
        The nominal model of which ``robot`` is a calibrated copy (a warm start): its default
        mask ranks the parameters kept when some are redundant
        (:func:`kincal.observability.keep_order`). Default ``robot``.

    Returns
    -------
    CalibrationResult
        ``success`` only when the solver converged at a full-rank, first-order optimal point.

    Raises
    ------
    IdentifiabilityError
        A parameter or combination is structurally unidentifiable from these data (message
        names it), unless ``drop_unidentifiable``; or fewer residuals than parameters.
    InputError
        A bad argument, named.
    """
    _check_arguments(method, sigma_pos, sigma_rot, max_iter, xtol)
    if dataset.markers is not None or dataset.bodies is not None:
        cols = (
            "marker columns (m1_x_m ..)" if dataset.bodies is None else "body columns (b2_x_m ..)"
        )
        raise InputError(f"the dataset has {cols}: identify it with "
                         "kincal.markers.identify_markers", key="dataset")  # fmt: skip
    t0 = time.perf_counter()
    st = _start(robot, dataset, sigma_pos, sigma_rot, drop_unidentifiable, structure)
    start, prob = st.model, st.problem
    # column scaling: z = x * scale has unit-norm Jacobian columns (metres vs radians)
    scale = np.maximum(np.linalg.norm(st.jacobian, axis=0), 1e-300)
    nominal_x = robot.parameters[start.identify_mask]
    lo, hi = _opt1_bounds(st, nominal_x, bounds, span_length, span_angle)
    errors_before = prob.errors(robot.parameters[robot.identify_mask]) if not st.dropped else None
    solve = _solver(method, scale, (lo, hi), max_iter, xtol)
    x, status, iterations = solve(prob, st.x)
    row_w = np.ones(len(dataset))
    out_rows: NDArray[np.intp] = np.zeros(0, dtype=np.intp)
    n_rows = len(dataset)
    auto_robust = False
    if not robust and detect_outliers and status == "converged":
        # outliers are named and left out of the reported fit; when the elimination stops at
        # its cap the bad rows are too many to remove one by one: the robust fit takes over
        out_rows = _outlier_rows(prob, x)[0]
        gross = out_rows[_gross(prob, x, out_rows)]
        if out_rows.size and out_rows.size >= int(OUTLIER_MAX_FRACTION * n_rows):
            robust, auto_robust, out_rows = True, True, np.zeros(0, dtype=np.intp)
        elif gross.size:
            row_w[gross] = 0.0
            prob = _Problem(start, dataset, sigma_pos, sigma_rot, row_w)
            x, status, extra_it = solve(prob, x)
            iterations += extra_it
    if robust and status != "numerical_failure":
        x, status, row_w, extra_it = _irls(start, dataset, sigma_pos, sigma_rot, x, solve)
        iterations += extra_it
        prob = _Problem(start, dataset, sigma_pos, sigma_rot, row_w)
        out_rows = np.nonzero(row_w < 0.5)[0]
    at = _analyse_at_solution(
        prob, x, status, iterations, method, (lo, hi), scale, keep_order(start, structure)
    )
    if at.status == "converged" and out_rows.size > ROBUST_MAX_FRACTION * n_rows:
        at = replace(at, status="too_many_outliers")
    cov, se, se_formal, corr, high = _uncertainty(
        at.jacobian, prob.names, at.dof, at.variance_factor
    )
    labels = tuple(dataset.row_label(int(k)) for k in out_rows)
    message = STATUS_MESSAGES[at.status].format(max_iter=max_iter)
    if at.status == "rank_deficient":
        message += at.identifiability.message()
    if at.status == "too_many_outliers":
        message += f"{out_rows.size} of {n_rows} rows: " + "; ".join(labels)
    eb = (
        errors_before
        if errors_before is not None
        else pose_error(dataset.T, forward_kinematics(robot, dataset.q))
    )
    return CalibrationResult(
        method=method, success=at.status == "converged", status=at.status, message=message,
        robot=prob.model(x), nominal=robot, names=prob.names, x=x, x0=nominal_x,
        standard_errors=se, standard_errors_formal=se_formal, covariance=cov, correlation=corr, high_correlations=high,
        errors_before=eb, errors=prob.errors(x),
        cost_before=float(np.sum((eb[:, : prob.rows] * prob.w) ** 2)), cost=at.cost,
        variance_factor=at.variance_factor, dof=at.dof, iterations=iterations,
        identifiability=at.identifiability, dropped=st.dropped,
        outliers=tuple(int(k) for k in out_rows), outlier_labels=labels, row_weights=row_w,
        warnings=_warnings(prob.names, at, labels, robust)
        + (("the outlier test named 30 % of the rows or more: the robust fit was used",)
           if auto_robust else ())
        + ((f"left out of the fit (residual > {GROSS_FACTOR:g} x the median): "
            + "; ".join(dataset.row_label(int(k)) for k in np.nonzero(row_w == 0.0)[0]),)
           if not robust and np.any(row_w == 0.0) else ()),
        sigma_pos=sigma_pos, sigma_rot=sigma_rot, elapsed_s=time.perf_counter() - t0,
        has_orientation=dataset.has_orientation, residuals=at.residuals,
        identifiability_start=st.identifiability,
    )  # fmt: skip


def _irls(
    start: Robot,
    dataset: Dataset,
    sigma_pos: float,
    sigma_rot: float,
    x: Array,
    solve: Solver,
    max_rounds: int = 20,
) -> tuple[Array, str, Array, int]:
    """Iteratively reweighted least squares on per-pose residual norms (Huber, then Tukey)."""
    k = 6 if dataset.has_orientation else 3
    w = np.ones(len(dataset))
    status = "converged"
    total = 0
    for rnd in range(max_rounds):
        prob = _Problem(start, dataset, sigma_pos, sigma_rot)
        e = prob.errors(x)[:, :k] * prob.w
        u = np.sqrt(np.sum(e**2, axis=1) / k)
        s = max(1.0, 1.4826 * float(np.median(np.abs(u))) / 0.6745 * 0.6745)
        z = u / s
        if rnd < 3:
            w_new = np.where(z <= 1.345, 1.0, 1.345 / np.maximum(z, 1e-300))
        else:
            c = 4.685
            w_new = np.where(z < c, (1 - (z / c) ** 2) ** 2, 0.0)
        w_new = np.maximum(w_new, 1e-12)
        changed = np.max(np.abs(w_new - w))
        w = w_new
        prob_w = _Problem(start, dataset, sigma_pos, sigma_rot, w)
        x, status, it = solve(prob_w, x)
        total += it
        if rnd >= 3 and changed < 1e-6:
            break
    return x, status, w, total


# ----------------------------------------------------------------------------------------
# uncertainty by resampling
@dataclass(frozen=True)
class Bootstrap:
    """Spread of the identified parameters over pose resamples (:func:`bootstrap`).

    Attributes
    ----------
    names : tuple of str
    standard_errors : ndarray, shape (P,)
        Sample standard deviation (ddof = 1) of each parameter over the resamples [m, rad].
    samples : ndarray, shape (K_ok, P)
        The identified values of the resamples whose fit converged.
    resamples, failed : int
        Resamples drawn, and those that did not converge (or were not identifiable).
    """

    names: tuple[str, ...]
    standard_errors: Array
    samples: Array
    resamples: int
    failed: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record (SI)."""
        return {
            "resamples": self.resamples,
            "failed": self.failed,
            "standard_errors": dict(zip(self.names, map(float, self.standard_errors), strict=True)),
        }


def bootstrap(
    robot: Robot,
    dataset: Dataset,
    method: str = "ols",
    *,
    resamples: int = 200,
    rng: np.random.Generator | int | None = None,
    **identify_options: Any,
) -> Bootstrap:
    """Pose bootstrap: identify on ``resamples`` draws of the poses with replacement.

    Its spread is the parameter uncertainty the data themselves show, model errors included,
    without trusting the declared sigmas; compare it with the scaled and formal standard errors
    of :func:`identify`. The rows are drawn from those the full fit keeps (gross outliers it
    leaves out stay out). ``identify_options`` go to :func:`identify` (``sigma_pos``, ...).
    """
    integer(resamples, "resamples", low=2)
    gen = np.random.default_rng(rng)
    names = robot.identified_names
    # the rows the fit itself keeps: a gross outlier it leaves out must not be drawn back in
    kept = np.flatnonzero(identify(robot, dataset, method, **identify_options).row_weights > 0)
    n = kept.size
    xs: list[Array] = []
    failed = 0
    for _ in range(resamples):
        rows = kept[gen.integers(0, n, n)]
        try:
            res = identify(
                robot, dataset.subset(rows), method, detect_outliers=False, **identify_options
            )
        except IdentifiabilityError:
            failed += 1
            continue
        if not res.success or res.names != names:
            failed += 1
            continue
        xs.append(res.x)
    samples = np.array(xs).reshape(-1, len(names))
    se = samples.std(axis=0, ddof=1) if len(xs) > 1 else np.full(len(names), np.nan)
    return Bootstrap(names, se, samples, resamples, failed)
