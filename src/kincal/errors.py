"""Exceptions raised by kincal.

Every kincal exception derives from :class:`KincalError`. Errors caused by bad input
(a file, a YAML key, a CSV cell, an argument) are :class:`InputError`, which also subclasses
``ValueError`` and carries where the problem is: file, line, column or key path. An output that
cannot be written (or may not be replaced) is an :class:`OutputError`, an ``InputError`` that is
also an ``OSError``.
"""

from __future__ import annotations

from typing import Any

__all__ = ["IdentifiabilityError", "InputError", "KincalError", "OutputError"]


class KincalError(Exception):
    """Base class of every exception kincal raises."""


class InputError(KincalError, ValueError):
    """Bad input, with the place it was found.

    Parameters
    ----------
    message : str
        What is wrong, expected and received.
    file, line, column, key : optional
        Where: the file name, the 1-based line, the column name, the key path
        (``links[2].d``). Those given are prefixed to the message.
    problems : list of str, optional
        Every problem found, when there are several (a CSV with many bad cells).
    """

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        line: int | None = None,
        column: str | None = None,
        key: str | None = None,
        problems: list[str] | None = None,
    ) -> None:
        self.file = file
        self.line = line
        self.column = column
        self.key = key
        self.problems = list(problems) if problems else [message]
        where = []
        if file is not None:
            where.append(str(file))
        if line is not None:
            where.append(f"line {line}")
        if column is not None:
            where.append(f"column {column!r}")
        if key is not None:
            where.append(key)
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class OutputError(InputError, OSError):
    """An output could not be written, or its destination may not be replaced.

    Raised by :mod:`kincal._files` for a destination that is not a regular file (a folder, FIFO,
    socket, device, symbolic link), a missing or read-only folder, permission denied, a full
    disk or quota (``ENOSPC``, ``EDQUOT``), and a result folder that is not kincal's to replace.
    When it is raised nothing was written: the previous file or folder, if any, is unchanged and
    no temporary file is left. The message starts with the destination's path (``file``).

    Parameters
    ----------
    message : str
        What went wrong (the reason, without the path).
    file : str
        The destination.
    errno : int, optional
        The operating system's error number, when an ``OSError`` was the cause.
    """

    def __init__(self, message: str, *, file: str, errno: int | None = None) -> None:
        super().__init__(message, file=file)
        self.reason = message
        # only errno: OSError.__str__ would format strerror/filename if they were set
        self.errno = errno


class IdentifiabilityError(KincalError):
    """The identification problem is structurally rank deficient.

    Parameters
    ----------
    message : str
        Names the parameters and the combination that is identifiable.
    identifiability : optional
        The :class:`kincal.observability.Identifiability` analysis behind the message (``None``
        when the problem is deficient by counting alone: fewer residuals than parameters).
    """

    def __init__(self, message: str, *, identifiability: Any = None) -> None:
        super().__init__(message)
        self.identifiability = identifiability
