"""Atomic unpacking of a (compressed) tar archive into a dataroot.

The archive is unpacked into a hidden temporary folder inside the dataroot (same file
system, so the final moves are renames), read to its very end so that the gzip/bz2/xz
checksum is verified, and only then merged into the dataroot. A truncated or corrupt archive
therefore changes nothing in the dataroot; an interruption during the merge leaves the
dataroot without its ``.complete`` marker, and unpacking the same archive again repairs it.
"""

from __future__ import annotations

import bz2
import errno
import gzip
import io
import logging
import lzma
import os
import shutil
import tarfile
import tempfile
import zlib
from pathlib import Path

from allogrid.atomic import flush_folder, flush_tree
from allogrid.errors import AllogridError
from allogrid.progress import progress

log = logging.getLogger(__name__)

TMP_PREFIX = ".unpack-"
# entries a nuScenes dataroot holds at its top level: an archive that wraps them in one
# extra folder (a repacked mini, say) is unwrapped
DATAROOT_ENTRIES = {"maps", "samples", "sweeps", "LICENSE", "lidarseg", "panoptic"}
_MAGIC = [(b"\x1f\x8b", gzip.GzipFile), (b"BZh", bz2.BZ2File), (b"\xfd7zXZ\x00", lzma.LZMAFile)]
_CORRUPT = (tarfile.TarError, EOFError, zlib.error, gzip.BadGzipFile, lzma.LZMAError)


class _Counting(io.RawIOBase):
    """A raw reader that moves the progress bar by the compressed bytes consumed."""

    def __init__(self, raw, bar):
        super().__init__()
        self.raw, self.bar = raw, bar

    def readable(self):
        return True

    def readinto(self, buffer):
        n = self.raw.readinto(buffer)
        self.bar.update(n or 0)
        return n


def _decompressed(raw):
    head = raw.peek(6)[:6]
    for magic, opener in _MAGIC:
        if head.startswith(magic):
            return opener(fileobj=raw, mode="rb") if opener is gzip.GzipFile else opener(raw)
    return raw


def _is_dataroot_entry(name: str) -> bool:
    return name in DATAROOT_ENTRIES or name.startswith("v1.0-")


def _content_root(tmp: Path) -> Path:
    entries = list(tmp.iterdir())
    if len(entries) == 1 and entries[0].is_dir() and not _is_dataroot_entry(entries[0].name):
        inner = {p.name for p in entries[0].iterdir()}
        if any(_is_dataroot_entry(n) for n in inner):
            log.info("archive wraps the dataroot in %s/; unwrapping", entries[0].name)
            return entries[0]
    return tmp


def _unpack_into(archive: Path, tmp: Path) -> int:
    members = 0
    with open(archive, "rb") as fh, progress(
        total=archive.stat().st_size, unit="B", unit_scale=True, unit_divisor=1024,
        desc=f"unpack {archive.name}",
    ) as bar:
        stream = _decompressed(io.BufferedReader(_Counting(fh, bar), buffer_size=1 << 20))
        with tarfile.open(fileobj=stream, mode="r|") as tar:
            for member in tar:
                # "data" refuses absolute paths, "..", links leaving the folder and devices
                tar.extract(member, tmp, filter="data")
                members += 1
        # tar stops at its end-of-archive blocks; the compressor's checksum sits after them
        while stream.read(1 << 20):
            pass
    return members


def merge_tree(src: Path, dst: Path) -> None:
    """Move everything under ``src`` into ``dst``; a folder that exists on both sides is merged.
    Each folder's renames are flushed to the disk before this returns."""
    dst.mkdir(parents=True, exist_ok=True)
    for entry in src.iterdir():
        target = dst / entry.name
        if entry.is_dir() and not entry.is_symlink() and target.is_dir():
            merge_tree(entry, target)
        else:
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            os.replace(entry, target)
    flush_folder(dst)


def flush_unpacked(folder: Path) -> None:
    """Everything unpacked under ``folder`` on the disk, before the renames that publish it:
    one ``sync`` of the file systems where there is one (nuScenes' trainval is millions of
    files, each fsync a wait of its own), every file and folder's own fsync elsewhere."""
    if hasattr(os, "sync"):
        os.sync()
    else:
        flush_tree(folder)


def remove_stale(root: Path) -> None:
    """Drop temporary folders left by an unpack that was killed (SIGKILL skips cleanup)."""
    if root.is_dir():
        for stale in root.glob(TMP_PREFIX + "*"):
            log.info("removing %s left by an interrupted unpack", stale)
            shutil.rmtree(stale, ignore_errors=True)


def unpack(archive: str | os.PathLike, root: str | os.PathLike) -> int:
    """Unpack ``archive`` into ``root`` atomically; return the number of tar members.

    Raises AllogridError naming the archive when it is truncated, corrupt, empty, holds
    unsafe paths, or the disk fills up.
    """
    archive, root = Path(archive), Path(root)
    if not hasattr(tarfile, "data_filter"):
        raise AllogridError("unpacking archives safely needs Python >= 3.11.4 (tarfile's data filter)")
    if not archive.is_file():
        raise AllogridError(f"archive not found: {archive}")
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f"{TMP_PREFIX}{archive.name}-", dir=root))
    try:
        try:
            members = _unpack_into(archive, tmp)
        except _CORRUPT as exc:
            raise AllogridError(
                f"archive {archive} is truncated or corrupt ({type(exc).__name__}: {exc});"
                " delete it and download it again"
            ) from exc
        except OSError as exc:
            if exc.errno == errno.ENOSPC:
                raise AllogridError(f"disk full while unpacking {archive} into {root}") from exc
            raise
        if members == 0:
            raise AllogridError(f"archive {archive} holds no files (expected a tar archive)")
        content = _content_root(tmp)
        flush_unpacked(content)
        merge_tree(content, root)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    log.info("unpacked %s into %s (%d members)", archive, root, members)
    return members
