"""Ground floor: the one atomic file writer.

Every file kincal writes goes through here: a temporary file in the destination's folder,
written, flushed and ``fsync``'d, given the mode an ordinary ``open()`` would give it under the
process umask, then moved into place with ``os.replace``. A reader never sees a half-written
file, and a killed process leaves either the old file or the new one.

:func:`write_files` writes several files as a set (all new, or after an exception all as they
were).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

__all__ = ["umask", "write_bytes", "write_files", "write_text", "write_via"]

PathLike = str | os.PathLike[str]


def umask() -> int:
    """The process umask (read without changing it for longer than the call)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _folder(path: Path) -> Path:
    return path.parent if str(path.parent) else Path(".")


def _temporary(path: Path, data: bytes | None, render: Callable[[str], None] | None) -> str:
    """Write a synced temporary file beside ``path``; return its name."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=_folder(path))
    try:
        os.fchmod(fd, 0o666 & ~umask())  # as an ordinary open() would create it
        if data is not None:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
        else:
            os.close(fd)
            assert render is not None
            render(tmp)
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return tmp


def _encode(content: str | bytes) -> bytes:
    return content.encode("utf-8") if isinstance(content, str) else content


def write_bytes(path: PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    write_files([(path, data)])


def write_text(path: PathLike, text: str) -> None:
    """Write ``text`` (UTF-8, line endings exactly as given) to ``path`` atomically."""
    write_files([(path, text)])


def write_via(path: PathLike, render: Callable[[str], None]) -> None:
    """Atomically write what ``render(tmp_path)`` writes to a temporary path (e.g. ``savefig``)."""
    p = Path(path)
    tmp = _temporary(p, None, render)
    try:
        os.replace(tmp, p)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_files(items: Sequence[tuple[PathLike, str | bytes]]) -> None:
    """Write several files as a set: all new, or (after an exception) all as they were.

    Every temporary file is written and synced first; then they are moved into place in the
    order given. If a move fails (or is interrupted by an exception), the files already moved
    are rolled back from hard-link backups of their previous versions. Each file on its own is
    always either complete old or complete new, even if the process is killed.
    """
    temps: list[tuple[str, Path]] = []
    backups: list[tuple[Path, str | None]] = []
    try:
        for path, content in items:
            p = Path(path)
            temps.append((_temporary(p, _encode(content), None), p))
        for _tmp, p in temps:
            bak = None
            if p.exists():
                fd, bak = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".old", dir=_folder(p))
                os.close(fd)
                os.unlink(bak)
                os.link(p, bak)
            backups.append((p, bak))
        moved: list[int] = []
        try:
            for i, (tmp, p) in enumerate(temps):
                os.replace(tmp, p)
                moved.append(i)
        except BaseException:
            for i in reversed(moved):
                p, bak = backups[i]
                if bak is not None:
                    os.replace(bak, p)
                elif p.exists():
                    p.unlink()
            raise
    finally:
        for tmp, _ in temps:
            if os.path.exists(tmp):
                os.unlink(tmp)
        for _, bak in backups:
            if bak is not None and os.path.exists(bak):
                os.unlink(bak)
