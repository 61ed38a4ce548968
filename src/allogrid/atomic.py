"""Outputs that appear complete or not at all.

Every stage writes into a temporary sibling and renames it into place only once the
content is whole, so an interrupted run (Ctrl-C, SIGKILL, a failed job) never leaves a
file or folder that a workflow manager would take for finished.

The rename alone covers a killed process, not a power cut: the file system may commit the
rename before the data, and after a crash a "complete" output is then empty. So the
content is flushed to the disk before the rename (the file, or for a folder every file and
folder in it) and the parent folder after it, so that the rename itself is on the disk
before the command reports success.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from allogrid.errors import AllogridError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _tmp_sibling(path: Path, directory: bool) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    prefix = f".{path.name}.partial-"
    if directory:
        tmp = Path(tempfile.mkdtemp(prefix=prefix, dir=path.parent))
        mode = 0o777
    else:
        fd, name = tempfile.mkstemp(prefix=prefix, dir=path.parent, suffix=path.suffix)
        os.close(fd)
        tmp, mode = Path(name), 0o666
    # mkstemp/mkdtemp create private (0600/0700) entries; outputs get the usual permissions
    os.chmod(tmp, mode & ~_umask())
    return tmp


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def _fsync(path: Path, directory: bool) -> None:
    """Flush ``path``'s content (a file's data, a folder's entries) to the disk."""
    flags = os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0)
    try:
        fd = os.open(path, flags)
    except (IsADirectoryError, PermissionError):
        if directory:  # Windows opens no folder: its renames are not made durable this way
            return
        raise
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def flush_folder(path: str | os.PathLike) -> None:
    """Flush a folder's entries (the renames into it) to the disk."""
    _fsync(Path(path), directory=True)


def flush_tree(root: Path) -> None:
    """Every file and folder under ``root``, then ``root`` itself, deepest first (a folder's
    entries are only worth flushing once the files they name are)."""
    for folder, _dirs, files in os.walk(root, topdown=False):
        for name in files:
            if not os.path.islink(os.path.join(folder, name)):
                _fsync(Path(folder, name), directory=False)
        _fsync(Path(folder), directory=True)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, directory: bool = False) -> Iterator[Path]:
    """Yield a temporary path; on success it replaces ``path``, on any error it is removed.
    What it holds is on the disk before the rename, and the rename before this returns.

    >>> with atomic_path("out.npz") as tmp:
    ...     np.savez(tmp, a=a)
    """
    final = Path(path)
    tmp = _tmp_sibling(final, directory)
    try:
        yield tmp
        if directory:
            flush_tree(tmp)
        else:
            _fsync(tmp, directory=False)
        if final.exists() and directory:
            _remove(final)
        os.replace(tmp, final)
        _fsync(final.parent, directory=True)
    except BaseException as exc:
        _remove(tmp)
        if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT):
            raise AllogridError(f"no space left to write {final}: {free_space_text(final.parent)} "
                                "(nothing was written; free some space and rerun)") from exc
        raise


def existing_folder(path: str | os.PathLike) -> Path:
    """``path``, or its nearest parent that exists (where a new file would land)."""
    path = Path(path).absolute()
    while not path.exists():
        path = path.parent
    return path


def free_bytes(path: str | os.PathLike) -> int:
    """Free bytes on the file system that holds ``path`` (or its nearest existing parent)."""
    return shutil.disk_usage(existing_folder(path)).free


def free_space_text(folder: str | os.PathLike) -> str:
    return f"{free_bytes(folder) / 1e6:.1f} MB free on the file system of {folder}"


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
