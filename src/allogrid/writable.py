"""Check, before a command does any work, that it will be able to write its outputs.

Outputs are written atomically at the end (``allogrid.atomic``), so a folder that cannot be
written, or an ``--out`` whose parent is a file, would otherwise surface only after minutes
or hours of computation. Every command that writes calls ``check_outputs`` first, with
every file and folder it is going to create. The check creates nothing that stays: it
probes the nearest folder that already exists (where the atomic writer will create the
missing folders and its temporary sibling) with a file it removes at once.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

from allogrid.errors import AllogridError


def _nearest_existing(path: Path) -> Path:
    """The closest ancestor of ``path`` that exists (a dangling symlink counts as existing:
    mkdir would fail on it just the same)."""
    parent = path.parent
    while not os.path.lexists(parent) and parent != parent.parent:
        parent = parent.parent
    return parent


def _probe(folder: Path, output: Path) -> None:
    try:
        fd, name = tempfile.mkstemp(prefix=".allogrid-write-probe-", dir=folder)
    except OSError as exc:
        raise AllogridError(
            f"cannot write {output}: the folder {folder} is not writable ({exc.strerror}); "
            "choose another output path or fix the folder's permissions"
        ) from exc
    os.close(fd)
    os.unlink(name)


def _check(path: Path, folder_expected: bool) -> None:
    kind = "folder" if folder_expected else "file"
    if os.path.lexists(path):
        if path.is_dir() != folder_expected:
            found = "a folder" if path.is_dir() else "a file"
            raise AllogridError(f"cannot write {path}: it exists and is {found}, expected a {kind} there")
    anchor = _nearest_existing(path)
    if not anchor.is_dir():
        what = "a file" if anchor.exists() else "a dangling symlink"
        raise AllogridError(
            f"cannot write {path}: {anchor} is {what}, not a folder (expected the {kind}'s parent "
            "folder, or a place where it can be created)"
        )
    _probe(anchor, path)
    if folder_expected and path.is_dir():
        # some folders are written into (a model's folder), others replaced beside
        # themselves (a sequences folder): either way both places must take new files
        _probe(path, path)


def check_outputs(files: Iterable[str | os.PathLike | None] = (),
                  folders: Iterable[str | os.PathLike | None] = ()) -> None:
    """Raise AllogridError naming the first output that could not be written.

    ``files`` are files the command will create or replace; ``folders`` are folders it will
    create or replace (atomically, beside themselves) or write into. ``None`` entries
    (optional outputs not asked for) are skipped.
    """
    for path in files:
        if path is not None:
            _check(Path(path), folder_expected=False)
    for path in folders:
        if path is not None:
            _check(Path(path), folder_expected=True)
