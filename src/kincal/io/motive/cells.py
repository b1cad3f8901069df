"""CSV cells as read from a file: the rows with their line numbers, and cells to floats.

Shared by the Motive reader and the joints file. Empty cells are missing values (NaN); a cell
that is not a finite number is an :class:`InputError` naming the file, line and column.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from kincal.errors import InputError

__all__ = ["cell", "parse_numbers", "read_rows"]

Array = NDArray[np.float64]


def cell(row: list[str], j: int) -> str:
    """Cell ``j`` of ``row``, stripped; ``""`` past the row's end."""
    return row[j].strip() if j < len(row) else ""


def read_rows(path: Path) -> list[tuple[int, list[str]]]:
    """The rows of a UTF-8 CSV file (a BOM is skipped), each with its line number."""
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            return [(reader.line_num, row) for row in reader]
    except UnicodeDecodeError as exc:
        raise InputError(f"not a UTF-8 text file ({exc.reason})", file=str(path)) from None
    except csv.Error as exc:
        raise InputError(f"not a CSV file ({exc})", file=str(path)) from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", file=str(path)) from None


def parse_numbers(
    path: Path,
    data: list[tuple[int, list[str]]],
    ncols: int,
    use: Sequence[int],
    labels: Sequence[str],
) -> Array:
    """Cells of the columns ``use`` as floats (empty -> NaN), others NaN.

    Raises one InputError naming the first bad cell and listing every bad cell.
    """
    for line, row in data:
        if len(row) < ncols or any(c.strip() for c in row[ncols:]):
            raise InputError(f"expected {ncols} cells, found {len(row)}", file=str(path), line=line)
    cols = list(use)
    cells = np.array([[row[j] for j in cols] for _, row in data], dtype=str)
    cells = np.char.strip(cells.reshape(len(data), len(cols)))
    empty = cells == ""
    try:
        parsed = np.where(empty, "nan", cells).astype(np.float64)
        bad = np.isinf(parsed)
    except ValueError:
        parsed = np.full(cells.shape, np.nan)
        bad = np.zeros(cells.shape, dtype=bool)
        for r, c in zip(*np.nonzero(~empty), strict=True):
            try:
                parsed[r, c] = float(cells[r, c])
            except ValueError:
                bad[r, c] = True
        bad |= np.isinf(parsed)
    if np.any(bad):
        where = np.argwhere(bad)
        problems = [
            f"line {data[r][0]}, column {labels[cols[c]]!r}: {cells[r, c]!r}" for r, c in where
        ]
        r, c = where[0]
        more = f" ({len(problems)} bad cells in all)" if len(problems) > 1 else ""
        raise InputError(
            f"not a finite number: {cells[r, c]!r}{more}",
            file=str(path),
            line=data[r][0],
            column=labels[cols[c]],
            problems=problems,
        )
    values = np.full((len(data), ncols), np.nan)
    values[:, cols] = parsed
    return values
