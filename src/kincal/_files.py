"""Ground floor: the one atomic file writer, safe output paths, folder-as-a-unit writes.

Every file kincal writes goes through here: a temporary file in the destination's folder,
written, flushed and ``fsync``'d, given the mode an ordinary ``open()`` would give it under the
process umask, then moved into place with ``os.replace``. A reader never sees a half-written
file, and a killed process leaves either the old file or the new one.

Only a new path or an existing regular file is ever replaced: a destination that is a folder,
a FIFO, a socket, a character or block device or a symbolic link (``/proc/self/fd/1`` is one)
is refused before anything is written (:func:`check_output_file`). Every failure to write (a
missing or read-only folder, permission denied, a full disk or quota) is an
:class:`~kincal.errors.OutputError` naming the destination, raised after the temporary files are
removed: nothing is half written.

:func:`write_files` writes several files as a set (all new, or after an exception all as they
were). :func:`staged_folder` (and :func:`write_folder` on top of it) writes a multi-file result
as a unit: into a temporary sibling folder, which replaces the previous result only when it is
complete. A complete result carries the marker file :data:`MARKER` (written last) naming the
command; a folder without it is never replaced, so ``--out .`` cannot delete a working folder.
"""

from __future__ import annotations

import errno as _errno
import os
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from kincal.errors import OutputError

__all__ = [
    "MARKER",
    "check_output_file",
    "check_output_folder",
    "staged_folder",
    "umask",
    "write_bytes",
    "write_files",
    "write_folder",
    "write_text",
    "write_via",
]

PathLike = str | os.PathLike[str]

MARKER = "kincal-complete"
"""Name of the completion marker of a result folder; its first line is ``command: <name>``."""

_REASONS = {
    _errno.EACCES: "permission denied",
    _errno.EPERM: "operation not permitted",
    _errno.EROFS: "read-only file system",
    _errno.ENOSPC: "no space left on device",
    _errno.EDQUOT: "disk quota exceeded",
    _errno.ENOTDIR: "a component of the path is not a folder",
}


def umask() -> int:
    """The process umask (read without changing it for longer than the call)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _folder(path: Path) -> Path:
    return path.parent if str(path.parent) else Path(".")


def _kind(path: Path, mode: int) -> str | None:
    """What a non-regular file is (``None`` for a regular file)."""
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISLNK(mode):
        try:
            return f"a symbolic link (to {os.readlink(path)!r})"
        except OSError:
            return "a symbolic link"
    kinds = (
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
    )
    for test, name in kinds:
        if test(mode):
            return name
    return "not a regular file"


def _reason(exc: OSError) -> str:
    if exc.errno == _errno.ENOENT:
        return "no such file or folder"
    if exc.errno in _REASONS:
        return _REASONS[exc.errno]
    return exc.strerror or str(exc) or type(exc).__name__


def _output_error(path: Path, exc: OSError, tail: str = "nothing was written") -> OutputError:
    """``exc`` while writing ``path`` as an :class:`OutputError` naming ``path``."""
    if isinstance(exc, OutputError):
        return exc
    if exc.errno == _errno.ENOENT and not _folder(path).is_dir():
        reason = f"folder {str(_folder(path))!r} does not exist"
    else:
        reason = _reason(exc)
    return OutputError(f"cannot write: {reason}; {tail}", file=str(path), errno=exc.errno)


def _lstat(path: Path) -> os.stat_result | None:
    try:
        return os.lstat(path)
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise _output_error(path, exc) from exc


def check_output_file(path: PathLike) -> Path:
    """Refuse a file destination kincal may not write; returns it as a :class:`Path`.

    Allowed: a new name in an existing folder, or an existing regular file (replaced
    atomically). Raises :class:`~kincal.errors.OutputError`, naming the path and what it is,
    for anything else (folder, FIFO, socket, device, symbolic link) and for a missing folder.
    Nothing is written.
    """
    p = Path(path)
    st = _lstat(p)
    if st is not None:
        kind = _kind(p, st.st_mode)
        if kind is not None:
            raise OutputError(
                f"exists and is {kind}, not a regular file; kincal replaces only regular files",
                file=str(p),
            )
        return p
    folder = _folder(p)
    if not folder.is_dir():
        what = "is not a folder" if folder.exists() else "does not exist"
        raise OutputError(f"cannot write: folder {str(folder)!r} {what}", file=str(p))
    return p


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _temporary(path: Path, data: bytes | None, render: Callable[[str], None] | None) -> str:
    """Write a synced temporary file beside ``path``; return its name (removed on failure)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=_folder(path))
    try:
        try:
            os.fchmod(fd, 0o666 & ~umask())  # as an ordinary open() would create it
            if data is not None:
                _write_all(fd, data)
                os.fsync(fd)
        finally:
            os.close(fd)
        if render is not None:
            render(tmp)
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
    except BaseException:
        if os.path.lexists(tmp):
            os.unlink(tmp)
        raise
    return tmp


def _fsync_folder(folder: Path) -> None:
    """Make a rename in ``folder`` durable (best effort: not every file system allows it)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _encode(content: str | bytes) -> bytes:
    return content.encode("utf-8") if isinstance(content, str) else content


def write_bytes(path: PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`write_files` for the errors)."""
    write_files([(path, data)])


def write_text(path: PathLike, text: str) -> None:
    """Write ``text`` (UTF-8, line endings exactly as given) to ``path`` atomically."""
    write_files([(path, text)])


def write_via(path: PathLike, render: Callable[[str], None]) -> None:
    """Atomically write what ``render(tmp_path)`` writes to a temporary path (e.g. ``savefig``).

    Errors as :func:`write_files`; an exception of ``render`` other than ``OSError`` is raised
    as it is, after the temporary file is removed.
    """
    p = check_output_file(path)
    tmp = None
    try:
        tmp = _temporary(p, None, render)
        check_output_file(p)  # still a regular file or absent just before the move
        os.replace(tmp, p)
    except OSError as exc:
        raise _output_error(p, exc) from exc
    finally:
        if tmp is not None and os.path.lexists(tmp):
            os.unlink(tmp)
    _fsync_folder(_folder(p))


def write_files(items: Sequence[tuple[PathLike, str | bytes]]) -> None:
    """Write several files as a set: all new, or (after an exception) all as they were.

    Every destination is checked first (:func:`check_output_file`). Every temporary file is
    written and synced; then they are moved into place in the order given. If a move fails (or
    is interrupted by an exception), the files already moved are rolled back from hard-link
    backups of their previous versions. Each file on its own is always either complete old or
    complete new, even if the process is killed.

    Raises
    ------
    OutputError
        A destination that is not a regular file or a new path, a missing or read-only folder,
        permission denied, a full disk: the message names the destination; no file was changed
        and no temporary file is left.
    """
    paths = [check_output_file(path) for path, _ in items]
    where: list[Path] = paths[:1]
    temps: list[tuple[str, Path]] = []
    backups: list[tuple[Path, str | None]] = []
    try:
        for p, (_, content) in zip(paths, items, strict=True):
            where[:] = [p]
            temps.append((_temporary(p, _encode(content), None), p))
        for _tmp, p in temps:
            where[:] = [p]
            bak = None
            if os.path.lexists(p):
                fd, bak = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".old", dir=_folder(p))
                os.close(fd)
                os.unlink(bak)
                os.link(p, bak)
            backups.append((p, bak))
        moved: list[int] = []
        try:
            for i, (tmp, p) in enumerate(temps):
                where[:] = [p]
                check_output_file(p)  # still a regular file or absent just before the move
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
    except OSError as exc:
        raise _output_error(where[0], exc) from exc
    finally:
        for tmp, _ in temps:
            if os.path.lexists(tmp):
                os.unlink(tmp)
        for _, bak in backups:
            if bak is not None and os.path.lexists(bak):
                os.unlink(bak)
    for folder in {_folder(p) for p in paths}:
        _fsync_folder(folder)


# -- result folders ---------------------------------------------------------------------------
def _marker_command(folder: Path) -> str | None:
    """The command named by ``folder``'s completion marker (``None``: no readable marker)."""
    marker = folder / MARKER
    st = _lstat(marker)
    if st is None or not stat.S_ISREG(st.st_mode):
        return None
    try:
        with open(marker, "rb") as f:
            first = f.read(200).decode("utf-8", "replace").splitlines()[:1]
    except OSError:
        return None
    if not first or not first[0].startswith("command: "):
        return None
    return first[0][len("command: ") :].strip()


def check_output_folder(out_dir: PathLike, command: str) -> Path:
    """Refuse a result folder kincal may not replace; returns its absolute path.

    Allowed: a new path (missing parent folders are created when the result is written), an
    empty folder, or a previous complete result of the same ``command`` (its :data:`MARKER`
    file says so). A symbolic link to a folder stands for that folder. Raises
    :class:`~kincal.errors.OutputError` for anything else: a file, a non-empty folder without
    the marker (``--out .``, ``--out ~``), the result of another command, a mount point, the
    root, or a folder holding the current working folder. Nothing is written.
    """
    p = Path(os.path.abspath(out_dir))
    st = _lstat(p)
    if st is not None and stat.S_ISLNK(st.st_mode):
        target = Path(os.path.realpath(p))
        tst = _lstat(target)
        if tst is None or not stat.S_ISDIR(tst.st_mode):
            kind = _kind(p, st.st_mode)
            raise OutputError(f"exists and is {kind}, not a folder", file=str(p))
        p, st = target, tst
    if p.parent == p:
        raise OutputError("is the root folder; choose a new folder for the result", file=str(p))
    if st is None:
        return p
    kind = _kind(p, st.st_mode)
    if kind != "a folder":
        raise OutputError(
            f"exists and is {kind or 'a regular file'}, not a folder for the result", file=str(p)
        )
    cwd = Path(os.path.abspath(os.getcwd()))
    if cwd == p or p in cwd.parents:
        raise OutputError(
            "holds the current working folder; choose a new folder for the result", file=str(p)
        )
    if os.path.ismount(p):
        raise OutputError(
            "is a mount point and cannot be replaced; choose a new folder inside it", file=str(p)
        )
    try:
        empty = not os.listdir(p)
    except OSError as exc:
        raise _output_error(p, exc) from exc
    if empty:
        return p
    previous = _marker_command(p)
    if previous == command:
        return p
    if previous is not None:
        raise OutputError(
            f"holds a kincal {previous} result, not a {command} result; choose another folder",
            file=str(p),
        )
    raise OutputError(
        f"exists, is not empty and is not a previous kincal {command} result (it has no "
        f"{MARKER} file); kincal replaces only its own complete results: choose a new or "
        "empty folder",
        file=str(p),
    )


def _make_parents(folder: Path) -> list[Path]:
    """Create ``folder`` and its missing parents; returns those created, deepest last."""
    missing: list[Path] = []
    f = folder
    while not os.path.lexists(f) and f.parent != f:
        missing.append(f)
        f = f.parent
    created: list[Path] = []
    try:
        for m in reversed(missing):
            os.mkdir(m)
            created.append(m)
    except OSError:
        _remove_created(created)
        raise
    return created


def _remove_created(created: list[Path]) -> None:
    for m in reversed(created):
        try:
            os.rmdir(m)
        except OSError:
            pass


def _commit(tmp: Path, out: Path, command: str) -> None:
    """Move the complete ``tmp`` to ``out``, the previous result aside and then away."""
    _fsync_folder(tmp)
    parent = out.parent
    aside: Path | None = None
    if os.path.lexists(out):
        check_output_folder(out, command)  # unchanged since the run started
        aside = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=parent))
        try:
            os.replace(out, aside)  # onto the empty folder mkdtemp made
        except BaseException:
            os.rmdir(aside)
            raise
    try:
        os.replace(tmp, out)
    except BaseException:
        if aside is not None:
            os.replace(aside, out)
        raise
    _fsync_folder(parent)
    if aside is not None:
        shutil.rmtree(aside, ignore_errors=True)


@contextmanager
def staged_folder(out_dir: PathLike, command: str) -> Iterator[Path]:
    """Write a result folder as a unit: yields a temporary sibling folder to write into.

    On leaving the block normally, the :data:`MARKER` file (``command: <command>``) is written
    last into the temporary folder, the previous result (if any) is moved aside, the new one
    renamed to ``out_dir`` and the previous one removed. On any exception (``KeyboardInterrupt``
    included) the temporary folder and any parent folders made for it are removed and the
    previous result is left whole. ``out_dir`` is checked first with
    :func:`check_output_folder`. A process killed during the two renames can leave ``out_dir``
    missing, the previous result in a hidden ``.<name>.*.old`` sibling and the new one in a
    hidden ``.<name>.*.partial`` sibling; never a folder that looks complete and is not.

    Raises
    ------
    OutputError
        The destination may not be replaced, or a file could not be written (the message names
        ``out_dir``; ``OSError`` raised inside the block becomes one too).
    """
    out = check_output_folder(out_dir, command)
    tail = "the previous result, if any, is unchanged"
    created: list[Path] = []
    try:
        created = _make_parents(out.parent)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    except OSError as exc:
        _remove_created(created)
        raise _output_error(out, exc, tail) from exc
    try:
        try:
            os.chmod(tmp, 0o777 & ~umask())  # as an ordinary mkdir would create it
            yield tmp
            text = f"command: {command}\nA complete kincal {command} result, replaced as a whole.\n"
            write_text(tmp / MARKER, text)
        except OutputError as exc:  # a file inside: name the result folder and the file
            inner = exc.file or ""
            rel = os.path.relpath(inner, tmp) if inner.startswith(str(tmp)) else inner
            cause = exc.__cause__
            why = _reason(cause) if isinstance(cause, OSError) else exc.reason
            raise OutputError(
                f"cannot write {rel}: {why}; {tail}", file=str(out), errno=exc.errno
            ) from exc
        except OSError as exc:
            raise _output_error(out, exc, tail) from exc
        try:
            _commit(tmp, out, command)
        except OSError as exc:
            raise _output_error(out, exc, tail) from exc
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        _remove_created(created)
        raise


def write_folder(out_dir: PathLike, files: Sequence[tuple[str, str | bytes]], command: str) -> None:
    """Write ``files`` (relative name, content) as the result folder ``out_dir`` of ``command``.

    A few lines on top of :func:`staged_folder`: the folder is replaced as a unit, with the
    :data:`MARKER` file written last; errors as :func:`staged_folder`.
    """
    for rel, _ in files:
        parts = Path(rel).parts
        if not parts or Path(rel).is_absolute() or ".." in parts or parts == (MARKER,):
            raise ValueError(f"write_folder: expected a relative file name, got {rel!r}")
    with staged_folder(out_dir, command) as tmp:
        for rel, content in files:
            dst = tmp / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            write_bytes(dst, _encode(content))
