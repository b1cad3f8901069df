"""Identification methods whose numbers agree: shown once in a table or figure of the report.

OLS, OPT1 and OPT2 often give the same model to many digits. Where the numbers a table or
figure shows for several methods agree to :data:`AGREE_TOL` (in their display units, mm and
deg), the report shows one row, column or line labelled ``"OLS = OPT1 = OPT2 (agree to 1e-5
mm here)"``; where they differ, each method is shown. The grouping is computed from the
numbers each time; ``study.json`` keeps every method's numbers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from kincal.report.labels import COLUMN_LABELS

__all__ = ["AGREE_TOL", "Groups", "group_label", "group_of", "method_groups", "tolerance_text"]

#: largest difference [mm, deg or -] between two methods' numbers shown as one: a fiftieth of the
#: last digit shown for a 0.5 mm error (3 significant digits), and above OPT1's convergence
#: jitter (in the default study, Table 2's workspace P95 differed from OLS's by 1.7e-6 mm at
#: commit 8218091 and by 9e-12 mm at 9a74241, whose kernels and identification passes differ
#: from it at rounding level), so that the grouping does not flip with rounding
AGREE_TOL = 1e-5

Groups = tuple[tuple[str, ...], ...]


def _numbers(v: Any) -> np.ndarray:
    a = np.asarray(np.nan if v is None else v, dtype=object).ravel()
    return np.array([np.nan if x is None else float(x) for x in a], dtype=float)


def _agree(a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    return (
        a.shape == b.shape
        and bool(np.all(np.isfinite(a)))
        and bool(np.all(np.isfinite(b)))
        and bool(np.all(np.abs(a - b) <= tol))
    )


def method_groups(values: Mapping[str, Any], tol: float = AGREE_TOL) -> Groups:
    """Partition the methods (keys, in order) into groups whose numbers agree to ``tol``.

    Two methods agree when every number of one is within ``tol`` of the same number of the
    other (same shape, all finite: a NaN or None never agrees). A method joins the first
    group every member of which it agrees with.

    Parameters
    ----------
    values : mapping of str to array_like
        The numbers the table or figure shows for each method, in display units.
    tol : float
        Largest difference.

    Returns
    -------
    tuple of tuple of str
        The groups, in the order of their first member.
    """
    nums = {k: _numbers(v) for k, v in values.items()}
    groups: list[list[str]] = []
    for k in nums:
        for g in groups:
            if all(_agree(nums[k], nums[m], tol) for m in g):
                g.append(k)
                break
        else:
            groups.append([k])
    return tuple(tuple(g) for g in groups)


def group_of(groups: Groups, method: str) -> tuple[str, ...]:
    """The group holding ``method``."""
    return next(g for g in groups if method in g)


def tolerance_text(units: Sequence[str], tol: float = AGREE_TOL) -> str:
    """``"1e-5 mm"``, ``"1e-5 mm and 1e-5 deg"``, or ``"1e-5"`` for no unit."""
    e = math.log10(tol)
    t = f"1e{round(e)}" if abs(e - round(e)) < 1e-12 else f"{tol:g}"
    return " and ".join(f"{t} {u}" for u in units) if units else t


def group_label(group: Sequence[str], units: Sequence[str] = ("mm",)) -> str:
    """``"OLS"``, or ``"OLS = OPT1 = OPT2 (agree to 1e-5 mm here)"`` for a group of several."""
    names = " = ".join(COLUMN_LABELS.get(m, m.upper()) for m in group)
    if len(group) == 1:
        return names
    return f"{names} (agree to {tolerance_text(units)} here)"
