"""Fetching files by URL or local path, verified by size and sha256, resumable.

``fetch`` is the one way the project brings an external file in (nuScenes archives, the
LPIPS weights sdist). The bytes go to ``<dest>.part``; only once the whole file is there and
its size and sha256 match is it renamed to ``dest``, so a file at ``dest`` is always whole.
A dropped connection is resumed with an HTTP ``Range`` request from the bytes already on
disk, so a 30 GB archive is not fetched again from the start.
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import time
import urllib.error
import urllib.parse
import urllib.request
from dataclasses import dataclass
from http.client import HTTPException
from pathlib import Path

from allogrid.errors import AllogridError
from allogrid.progress import progress

log = logging.getLogger(__name__)

CHUNK_BYTES = 1 << 20
# 5xx and 408/429 are the server's or the network's trouble, worth another try; any other
# 4xx (403 for an expired signed URL, 404) will not get better by asking again.
RETRY_STATUS = {408, 429, 500, 502, 503, 504}
_CONTENT_RANGE = re.compile(r"bytes\s+(\d+)-(\d+)/(\d+|\*)")


def is_url(source: str | os.PathLike) -> bool:
    return urllib.parse.urlsplit(str(source)).scheme in ("http", "https", "file")


def redact(source: str | os.PathLike) -> str:
    """A URL without its query string: signed nuScenes URLs carry their credentials there."""
    text = str(source)
    parts = urllib.parse.urlsplit(text)
    if parts.scheme in ("http", "https") and parts.query:
        return urllib.parse.urlunsplit(parts._replace(query="<redacted>", fragment=""))
    return text


def _local_path(source: str | os.PathLike) -> Path:
    text = str(source)
    if text.startswith("file:"):
        return Path(urllib.request.url2pathname(urllib.parse.urlsplit(text).path))
    return Path(text)


def _check_size(path: Path, got: int, size: int | None, source: str) -> None:
    if size is not None and got != size:
        what = "truncated" if got < size else "longer than expected"
        raise AllogridError(f"{source}: file is {what}: expected {size} bytes, got {got} ({path})")


def _check_sha256(digest: str, sha256: str | None, source: str) -> None:
    if sha256 is not None and digest != sha256.lower():
        raise AllogridError(f"{source}: sha256 mismatch: expected {sha256.lower()}, got {digest}")


def sha256_file(path: str | os.PathLike, desc: str | None = None) -> str:
    """sha256 of a file, read in chunks with a progress bar."""
    path = Path(path)
    hasher = hashlib.sha256()
    with open(path, "rb") as fh, progress(
        total=path.stat().st_size, unit="B", unit_scale=True, unit_divisor=1024,
        desc=desc or f"sha256 {path.name}", leave=False,
    ) as bar:
        while chunk := fh.read(CHUNK_BYTES):
            hasher.update(chunk)
            bar.update(len(chunk))
    return hasher.hexdigest()


def verify_file(path: str | os.PathLike, sha256: str | None = None, size: int | None = None,
                source: str | None = None) -> str:
    """Check a file in place; return its measured sha256. Raises AllogridError naming it."""
    path = Path(path)
    source = source or str(path)
    if not path.is_file():
        raise AllogridError(f"{source}: file not found ({path})")
    _check_size(path, path.stat().st_size, size, source)
    digest = sha256_file(path)
    _check_sha256(digest, sha256, source)
    return digest


@dataclass
class _Partial:
    """The ``.part`` file and the running hash of the bytes it already holds."""

    path: Path
    hasher: object
    nbytes: int

    @classmethod
    def open(cls, path: Path) -> _Partial:
        hasher = hashlib.sha256()
        nbytes = 0
        if path.exists():
            # a previous run was cut off: hash what it left, then ask only for the rest
            with open(path, "rb") as fh:
                while chunk := fh.read(CHUNK_BYTES):
                    hasher.update(chunk)
                    nbytes += len(chunk)
            log.info("resuming %s from byte %d", path.name, nbytes)
        return cls(path, hasher, nbytes)

    def restart(self) -> None:
        self.path.unlink(missing_ok=True)
        self.hasher = hashlib.sha256()
        self.nbytes = 0


def _total_from_headers(response, offset: int) -> int | None:
    """Full file size announced by a 200 (Content-Length) or a 206 (Content-Range)."""
    if response.status == 206:
        m = _CONTENT_RANGE.match(response.headers.get("Content-Range", ""))
        if m is None or int(m.group(1)) != offset:
            return None
        return None if m.group(3) == "*" else int(m.group(3))
    length = response.headers.get("Content-Length")
    return int(length) if length is not None else None


def _http_attempt(url: str, part: _Partial, size: int | None, timeout_s: float,
                  desc: str) -> tuple[bool, int | None]:
    """One GET from ``part.nbytes`` on. Returns (complete, announced total size)."""
    headers = {"User-Agent": "allogrid-download/1"}
    if part.nbytes:
        headers["Range"] = f"bytes={part.nbytes}-"
    request = urllib.request.Request(url, headers=headers)
    try:
        response = urllib.request.urlopen(request, timeout=timeout_s)
    except urllib.error.HTTPError as exc:
        if exc.code == 416:
            exc.close()
            m = re.match(r"bytes\s+\*/(\d+)", exc.headers.get("Content-Range", ""))
            total = int(m.group(1)) if m else size
            if total is not None and part.nbytes == total:
                return True, total  # a run killed before its rename left every byte
            log.warning("%s: server refused the resume range; starting over", desc)
            part.restart()
            return False, None
        raise
    with response:
        if part.nbytes and response.status != 206:
            log.warning("%s: server does not support resume (HTTP %d); starting over",
                        desc, response.status)
            part.restart()
        total = _total_from_headers(response, part.nbytes)
        if response.status == 206 and total is None:
            # a range we did not ask for: trusting it would splice wrong bytes in
            part.restart()
            return False, None
        expected = total if total is not None else size
        with open(part.path, "ab") as fh, progress(
            total=expected, initial=part.nbytes, unit="B", unit_scale=True,
            unit_divisor=1024, desc=desc,
        ) as bar:
            # read1: whatever has arrived, so a stall loses nothing already received
            _stream(response.read1, fh, part, bar)
    if expected is not None and part.nbytes < expected:
        # the server closed the connection early: http.client reports that as end of data
        raise ConnectionError(f"connection closed after {part.nbytes} of {expected} bytes")
    return True, total


def _stream(read, out, part: _Partial, bar) -> None:
    """Copy chunks from ``read`` to ``out`` until it returns nothing, hashing and counting
    them into ``part`` (so an interrupted copy knows where to resume)."""
    while chunk := read(CHUNK_BYTES):
        out.write(chunk)
        part.hasher.update(chunk)
        part.nbytes += len(chunk)
        bar.update(len(chunk))


def _fetch_http(url: str, part: _Partial, size: int | None, retries: int, timeout_s: float,
                backoff_s: float, desc: str) -> int | None:
    shown = redact(url)
    announced: int | None = None
    for attempt in range(retries + 1):
        try:
            complete, total = _http_attempt(url, part, size, timeout_s, desc)
            announced = total if total is not None else announced
            if complete:
                return announced
        except urllib.error.HTTPError as exc:
            if exc.code not in RETRY_STATUS or attempt == retries:
                raise AllogridError(
                    f"URL unreachable: {shown}: HTTP {exc.code} {exc.reason}"
                    + (" (a signed nuScenes URL may have expired: get a fresh one)"
                       if exc.code in (401, 403) else "")
                ) from exc
            log.warning("%s: HTTP %d, retrying (%d/%d)", desc, exc.code, attempt + 1, retries)
        except (urllib.error.URLError, HTTPException, OSError) as exc:
            reason = getattr(exc, "reason", exc)
            if attempt == retries:
                raise AllogridError(
                    f"URL unreachable: {shown}: {reason} (after {retries + 1} attempts;"
                    f" {part.nbytes} bytes kept in {part.path} for the next run)"
                ) from exc
            log.warning("%s: %s; resuming from byte %d (%d/%d)", desc, reason, part.nbytes,
                        attempt + 1, retries)
        time.sleep(backoff_s * 2**attempt)
    return announced


def _copy_local(src: Path, part: _Partial, desc: str) -> None:
    if not src.is_file():
        raise AllogridError(f"{src}: file not found (expected a local archive)")
    part.restart()
    with open(src, "rb") as fin, open(part.path, "wb") as fout, progress(
        total=src.stat().st_size, unit="B", unit_scale=True, unit_divisor=1024, desc=desc,
    ) as bar:
        _stream(fin.read, fout, part, bar)


def fetch(url_or_path: str | os.PathLike, dest: str | os.PathLike, sha256: str | None = None,
          size: int | None = None, *, retries: int = 5, timeout_s: float = 60.0,
          backoff_s: float = 1.0) -> str:
    """Bring ``url_or_path`` to ``dest``, verified; return its measured sha256 (hex).

    HTTP(S) downloads resume after a dropped connection (``retries`` further attempts,
    exponential back-off from ``backoff_s``); local paths and ``file:`` URLs are copied.
    ``size`` (bytes) and ``sha256`` are checked when given, and the size the server announces
    always is. If ``dest`` already exists it is verified instead of fetched again (and
    fetched again if it fails).
    On a mismatch the ``.part`` file is removed (its bytes are wrong, resuming cannot help)
    and AllogridError names the source, the expected and the measured value.
    """
    dest = Path(dest)
    source = str(url_or_path)
    shown = redact(source)
    if dest.is_file():
        log.info("%s exists; verifying instead of fetching", dest)
        same_file = not is_url(source) or source.startswith("file:")
        same_file = same_file and _local_path(source).absolute() == dest.absolute()
        try:
            return verify_file(dest, sha256, size, source=shown)
        except AllogridError as exc:
            if same_file:
                raise  # the source itself is bad: never delete a user's file
            log.warning("%s; fetching it again", exc)
            dest.unlink()
    dest.parent.mkdir(parents=True, exist_ok=True)
    part = _Partial.open(dest.with_name(dest.name + ".part"))
    desc = dest.name
    announced = None
    if urllib.parse.urlsplit(source).scheme in ("http", "https"):
        announced = _fetch_http(source, part, size, retries, timeout_s, backoff_s, desc)
    else:
        _copy_local(_local_path(source), part, desc)
    digest = part.hasher.hexdigest()
    try:
        _check_size(part.path, part.nbytes, announced, shown)
        _check_size(part.path, part.nbytes, size, shown)
        _check_sha256(digest, sha256, shown)
    except AllogridError:
        part.path.unlink(missing_ok=True)
        raise
    os.replace(part.path, dest)
    log.info("fetched %s -> %s (%d bytes, sha256 %s)", shown, dest, part.nbytes, digest)
    return digest


def disk_free_bytes(path: str | os.PathLike) -> int:
    """Free bytes on the file system that holds ``path`` (or its nearest existing parent)."""
    from allogrid.atomic import free_bytes

    return free_bytes(path)
