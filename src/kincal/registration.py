"""Point-set registration: the rigid (or similarity) transform between matched point sets.

Given matched points ``P_from`` and ``P_to`` (both ``(N, 3)`` [m]) this finds the rotation
``R``, translation ``t`` and, optionally, scale ``s`` minimising

.. math:: \\sum_i w_i \\lVert p^{to}_i - (s R p^{from}_i + t) \\rVert^2

in closed form (Kabsch 1976; Umeyama 1991, IEEE TPAMI 13(4), eq. 40-42): the SVD of the
weighted cross-covariance, with the sign of the last singular direction flipped when the
unconstrained optimum would be a reflection, so that ``det(R) = +1`` always.

It is used to synchronise the motion-capture frame with the robot base from markers of known
layout (paper, sec. 5.1, Fig. 9) and to build a rigid-body pose from marker positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal._checks import float_array
from kincal.errors import InputError

__all__ = ["Registration", "register_batch", "register_points", "transform_from_registration"]

Array = NDArray[np.float64]

#: Relative size of the second principal extent of a point set, below which the set is
#: treated as collinear (the rotation about the line is then undetermined).
COLLINEAR_RTOL = 1e-9


@dataclass(frozen=True, eq=False)
class Registration:
    """Result of :func:`register_points`: ``P_to ≈ scale * R @ P_from + t``.

    Attributes
    ----------
    R : ndarray, shape (3, 3)
        Proper rotation (``det(R) = +1``) from the ``from`` frame to the ``to`` frame.
    t : ndarray, shape (3,)
        Translation [m], expressed in the ``to`` frame.
    scale : float
        Scale factor; exactly 1.0 unless ``with_scale=True`` was asked for.
    residuals : ndarray, shape (N,)
        Distance of each transformed ``from`` point to its ``to`` point [m].
    rms : float
        Weighted root mean square of ``residuals`` [m].
    """

    R: Array
    t: Array
    scale: float
    residuals: Array
    rms: float


def _umeyama(
    P_from: Array, P_to: Array, w: Array, with_scale: bool
) -> tuple[Array, Array, Array, Array, Array]:
    """Batched weighted Kabsch/Umeyama.

    Parameters
    ----------
    P_from, P_to : ndarray, shape (B, N, 3)
        Matched points; entries with zero weight may hold any finite value.
    w : ndarray, shape (B, N)
        Non-negative weights; each batch must have a positive sum.
    with_scale : bool
        Estimate a similarity instead of a rigid transform.

    Returns
    -------
    R : ndarray, shape (B, 3, 3)
    t : ndarray, shape (B, 3)
    scale : ndarray, shape (B,)
    extent_from, extent_to : ndarray, shape (B, 3)
        Singular values of the weighted, centred point sets (principal extents), descending.
    """
    wsum = w.sum(axis=1)
    wn = w / wsum[:, None]
    mu_from = np.einsum("bn,bni->bi", wn, P_from)
    mu_to = np.einsum("bn,bni->bi", wn, P_to)
    X = P_from - mu_from[:, None, :]
    Y = P_to - mu_to[:, None, :]
    # Cross-covariance Sigma = sum_i w_i y_i x_i^T (Umeyama eq. 38).
    Sigma = np.einsum("bn,bni,bnj->bij", wn, Y, X)
    U, D, Vt = np.linalg.svd(Sigma)
    d = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    d = np.where(d == 0.0, 1.0, d)
    S = np.ones_like(D)
    S[:, 2] = d
    R = np.einsum("bij,bj,bjk->bik", U, S, Vt)
    sw = np.sqrt(wn)[:, :, None]
    extent_from = np.linalg.svd(sw * X, compute_uv=False)
    extent_to = np.linalg.svd(sw * Y, compute_uv=False)
    if with_scale:
        var_from = np.einsum("bn,bni,bni->b", wn, X, X)
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.einsum("bi,bi->b", D, S) / var_from
    else:
        scale = np.ones(P_from.shape[0])
    t = mu_to - scale[:, None] * np.einsum("bij,bj->bi", R, mu_from)
    return R, t, scale, extent_from, extent_to


def _degenerate(extent: Array, rtol: float = COLLINEAR_RTOL) -> NDArray[np.bool_]:
    """True where a point set is coincident or collinear (second extent negligible)."""
    return ~(extent[:, 1] > rtol * extent[:, 0])


def register_points(
    P_from: ArrayLike,
    P_to: ArrayLike,
    *,
    weights: ArrayLike | None = None,
    with_scale: bool = False,
) -> Registration:
    """Rigid (or similarity) transform best mapping ``P_from`` onto ``P_to``.

    Solves ``min sum_i w_i |P_to[i] - (s R P_from[i] + t)|^2`` over proper rotations ``R``,
    translations ``t`` and, if ``with_scale``, a scale ``s > 0`` (Kabsch/Umeyama SVD with the
    reflection fix).

    Parameters
    ----------
    P_from : array_like, shape (N, 3)
        Points in the source frame [m], e.g. marker positions from the design.
    P_to : array_like, shape (N, 3)
        The same points, in the same order, in the target frame [m], e.g. as measured.
    weights : array_like, shape (N,), optional
        Non-negative weights (e.g. inverse variances). Points with zero weight are ignored
        for the fit but still get a residual. Default: all ones.
    with_scale : bool, default False
        Also estimate a uniform scale.

    Returns
    -------
    Registration
        ``R``, ``t``, ``scale``, per-point residual distances [m] and their weighted rms [m].

    Raises
    ------
    InputError
        If shapes differ or are not ``(N, 3)``, values are not finite, weights are negative
        or not finite, fewer than 3 points have positive weight, or either point set is
        coincident or collinear (the rotation is then not determined).

    Examples
    --------
    >>> import numpy as np
    >>> P = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> reg = register_points(P, P + [0.1, 0.2, 0.3])
    >>> np.round(reg.t, 12).tolist(), float(reg.rms) < 1e-12
    ([0.1, 0.2, 0.3], True)
    """
    A = float_array(P_from, "P_from", (None, 3))
    B = float_array(P_to, "P_to", (None, 3))
    if A.shape != B.shape:
        raise InputError(
            f"P_from and P_to must have the same shape; received {A.shape} and {B.shape}",
            key="P_to",
        )
    n = A.shape[0]
    if weights is None:
        w = np.ones(n)
    else:
        w = float_array(weights, "weights", (n,), finite="any")
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise InputError("must be finite and non-negative", key="weights")
    n_used = int(np.count_nonzero(w > 0))
    if n_used < 3:
        raise InputError(
            f"need at least 3 points with positive weight to fix a rotation, received {n_used}",
            key="P_from",
        )
    R, t, s, ext_from, ext_to = _umeyama(A[None], B[None], w[None], with_scale)
    for name, ext in (("P_from", ext_from), ("P_to", ext_to)):
        if _degenerate(ext)[0]:
            raise InputError(
                "points are coincident or collinear (principal extents "
                f"{np.array2string(ext[0], precision=3)} m); the rotation about their line "
                "is undetermined, need at least 3 non-collinear points",
                key=name,
            )
    if with_scale and not s[0] > 0:
        raise InputError("the fitted scale is not positive; points do not match", key="P_to")
    residuals = np.linalg.norm(B - (s[0] * A @ R[0].T + t[0]), axis=1)
    rms = float(np.sqrt(np.sum(w * residuals**2) / np.sum(w)))
    return Registration(R=R[0], t=t[0], scale=float(s[0]), residuals=residuals, rms=rms)


def transform_from_registration(registration: Registration) -> Array:
    """Homogeneous transform ``T_to_from`` of a registration.

    Parameters
    ----------
    registration : Registration
        Result of :func:`register_points`.

    Returns
    -------
    ndarray, shape (4, 4)
        ``[[s R, t], [0, 0, 0, 1]]``; a rigid transform when ``scale == 1``, so that
        ``(T @ [p, 1])[:3] == s R p + t`` [m].
    """
    T = np.eye(4)
    T[:3, :3] = registration.scale * registration.R
    T[:3, 3] = registration.t
    return T


def register_batch(
    P_from: ArrayLike, P_to: ArrayLike, valid: ArrayLike
) -> tuple[Array, Array, Array]:
    """Rigid registrations of one point set onto many, each with its own visible points.

    For every batch ``b`` the rigid transform (``scale = 1``) best mapping the points
    ``P_from[valid[b]]`` onto ``P_to[b, valid[b]]``, as :func:`register_points` would give it
    (unit weights), computed for all batches at once: the poses of a rigid body over the frames
    of a take, from its marker layout and the markers visible in each frame.

    Parameters
    ----------
    P_from : array_like, shape (N, 3)
        Common source points [m] (a marker layout); finite.
    P_to : array_like, shape (B, N, 3)
        Target points per batch [m]; entries not ``valid`` may hold anything, NaN included
        (occlusions). Valid entries must be finite.
    valid : array_like of bool, shape (B, N)
        Which points take part in each batch.

    Returns
    -------
    R : ndarray, shape (B, 3, 3)
        Proper rotations; NaN for batches with fewer than 3 valid points, or whose valid
        points are coincident or collinear in either set (relative extent
        :data:`COLLINEAR_RTOL`).
    t : ndarray, shape (B, 3)
        Translations [m]; NaN where ``R`` is.
    residuals : ndarray, shape (B, N)
        Distance of each transformed ``P_from`` point to its ``P_to`` point [m]; NaN for
        invalid points and failed batches.

    Raises
    ------
    InputError
        Wrong shapes, a non-finite ``P_from``, non-boolean ``valid``, or a valid point that is
        not finite.
    """
    A0 = float_array(P_from, "P_from", (None, 3))
    n = A0.shape[0]
    P = float_array(P_to, "P_to", (None, n, 3), finite="any", letters="BN")
    mask = np.asarray(valid)
    if mask.dtype != np.bool_:
        raise InputError(f"must be boolean, received dtype {mask.dtype}", key="valid")
    if mask.shape != P.shape[:2]:
        raise InputError(f"expected shape {P.shape[:2]}, received {mask.shape}", key="valid")
    if not np.all(np.isfinite(P[mask])):
        raise InputError("valid points must be finite", key="P_to")
    nb = P.shape[0]
    w = mask.astype(np.float64)
    ok = mask.sum(axis=1) >= 3
    w[~ok] = 1.0  # placeholder weights for failed batches, overwritten with NaN below
    A = np.broadcast_to(A0, P.shape)
    B = np.where(mask[:, :, None], P, 0.0)
    B = np.where(ok[:, None, None], B, A)
    R, t, _, ext_from, ext_to = _umeyama(A, B, w, with_scale=False)
    ok &= ~_degenerate(ext_from) & ~_degenerate(ext_to)
    R[~ok] = np.nan
    t[~ok] = np.nan
    pred = np.einsum("bij,nj->bni", R, A0) + t[:, None, :]
    residuals = np.linalg.norm(P - pred, axis=2)
    residuals[~mask] = np.nan
    return R.reshape(nb, 3, 3), t, residuals
