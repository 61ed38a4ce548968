"""Open the ``.npy`` files one stage hands the next, refusing damaged ones by name, and read
or write the large ones a block of rows at a time (``NpyRows``, ``NpyRowWriter``).

numpy reports a truncated or foreign ``.npy`` as a bare ``ValueError`` (``mmap length is
greater than file size``), ``EOFError`` or ``OSError`` that says neither which file nor
what it should have been. Stages open their ``.npy`` inputs here instead, so a damaged one
becomes an ``AllogridError`` that names both.
"""

from __future__ import annotations

import zipfile
import zlib
from pathlib import Path

import numpy as np

from allogrid.errors import AllogridError

DAMAGED = (OSError, ValueError, EOFError)
# and for an .npz: a truncated one has no zip directory, a flipped byte fails a member's CRC
# or its inflation (read lazily, so these surface when an array is read)
NPZ_DAMAGED = (*DAMAGED, zipfile.BadZipFile, zlib.error)


def open_npy(path: str | Path, expected: str, mmap: bool = True) -> np.ndarray:
    """The array in ``path`` (memory-mapped read-only when ``mmap``).

    ``expected`` describes the array and who writes it, e.g. "uint8 (N, T, 3, 64, 64), written
    by `allogrid sequences`"; it goes into the message when the file is missing or damaged.
    """
    path = Path(path)
    if not path.is_file():
        raise AllogridError(f"{path} is missing (expected {expected})")
    try:
        # pickles are never data here: refusing them also refuses code hidden in a file
        return np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)
    except DAMAGED as exc:
        raise AllogridError(
            f"{path} is truncated or not a .npy array file ({type(exc).__name__}: {exc}); "
            f"expected {expected}: rerun the stage that writes it"
        ) from exc


def load_npz(path: str | Path, expected: str) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` in ``path``, read at once; ``expected`` as for ``open_npy``."""
    path = Path(path)
    if not path.is_file():
        raise AllogridError(f"{path} is missing (expected {expected})")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (*NPZ_DAMAGED, AttributeError) as exc:  # AttributeError: a plain .npy has no .files
        raise AllogridError(
            f"{path} is truncated or not a .npz file ({type(exc).__name__}: {exc}); "
            f"expected {expected}: rerun the stage that writes it"
        ) from exc


class NpyRows:
    """A C-ordered ``.npy`` read a block of rows at a time with plain reads.

    A memory map of a large array keeps every page it has read mapped into the process, so
    a pass over the paper's 750 test windows (2.9 GB of frames at 192 px, a gigabyte of
    masks) would count them all in its resident memory and in a job's memory limit. Rows
    read here go through the page cache without being mapped: the resident memory stays at
    one block. Indexing takes rows first (an int, a slice or a list of rows), then any
    further axes: ``rows[3:8]``, ``rows[[0, 5], :10]``; each returns a new array.
    """

    def __init__(self, path: str | Path, expected: str):
        self.path = Path(path)
        if not self.path.is_file():
            raise AllogridError(f"{self.path} is missing (expected {expected})")
        self._file = open(self.path, "rb")  # noqa: SIM115 - closed by close() or the collector
        try:
            version = np.lib.format.read_magic(self._file)
            read_header = {(1, 0): np.lib.format.read_array_header_1_0,
                           (2, 0): np.lib.format.read_array_header_2_0}.get(version)
            if read_header is None:
                raise ValueError(f".npy format version {version}")
            shape, fortran, dtype = read_header(self._file)
        except DAMAGED as exc:
            self._file.close()
            raise AllogridError(f"{self.path} is not a .npy array file ({type(exc).__name__}: {exc}); "
                                f"expected {expected}: rerun the stage that writes it") from exc
        if fortran or dtype.hasobject or not shape:
            self._file.close()
            raise AllogridError(f"{self.path}: a {'Fortran-ordered' if fortran else 'object or 0-d'} array; "
                                f"expected {expected}")
        self.shape, self.dtype, self.offset = tuple(shape), dtype, self._file.tell()
        self.row_bytes = int(np.prod(shape[1:], dtype=np.int64)) * dtype.itemsize
        size = self.path.stat().st_size
        if size < self.offset + self.row_bytes * shape[0]:
            self._file.close()
            raise AllogridError(f"{self.path} is truncated ({size} bytes, its header says "
                                f"{self.offset + self.row_bytes * shape[0]}); expected {expected}: rerun the stage "
                                "that writes it")

    @property
    def ndim(self) -> int:
        return len(self.shape)

    def __len__(self) -> int:
        return self.shape[0]

    def read(self, start: int, stop: int) -> np.ndarray:
        """Rows ``start`` to ``stop`` (within the array), as a new writable array."""
        out = np.empty((max(stop - start, 0), *self.shape[1:]), self.dtype)
        if out.size:
            self._file.seek(self.offset + start * self.row_bytes)
            if self._file.readinto(memoryview(out).cast("B")) != out.nbytes:
                raise AllogridError(f"{self.path}: rows {start}-{stop} could not be read (the file shrank?)")
        return out

    def __getitem__(self, key) -> np.ndarray:
        rows, rest = (key[0], key[1:]) if isinstance(key, tuple) else (key, ())
        n = self.shape[0]
        if isinstance(rows, slice) and rows.indices(n)[2] > 0:
            start, stop, step = rows.indices(n)
            block = self.read(start, max(stop, start))[::step]
        elif isinstance(rows, (int, np.integer)):
            i = int(rows) + (n if rows < 0 else 0)
            if not 0 <= i < n:
                raise IndexError(f"row {int(rows)} of {self.path}, which has {n}")
            return self.read(i, i + 1)[(0, *rest)]
        else:
            # a few chosen rows (the windows the figures keep): one read each
            idx = np.arange(n)[rows] if isinstance(rows, slice) else np.asarray(rows, dtype=np.int64).reshape(-1)
            if idx.size and (idx.min() < -n or idx.max() >= n):
                raise IndexError(f"rows {idx.tolist()} of {self.path}, which has {n}")
            block = np.stack([self.read(i, i + 1)[0] for i in idx % n]) if idx.size else self.read(0, 0)
        return block[(slice(None), *rest)] if rest else block

    def blocks(self, rows: int):
        """Yield (start, array) over the whole array, ``rows`` rows at a time."""
        for start in range(0, self.shape[0], rows):
            yield start, self.read(start, min(start + rows, self.shape[0]))

    def close(self) -> None:
        self._file.close()


class NpyRowWriter:
    """Write a C-ordered ``.npy`` of ``shape`` and ``dtype`` to ``path``, rows in order, with
    plain writes: the writing side of ``NpyRows``.

    Every page written through a memory map (``np.lib.format.open_memmap``) stays mapped, and
    so counted in the process's resident memory and in a job's memory limit, until the map
    closes: the sequences stage's peak grew by about 0.9x the bytes it wrote. Plain writes go
    through the page cache unmapped; the bytes on disk are the same (header, rows in C order).

    ``write(block)`` appends ``block`` (its first axis: rows of the array); ``close()``
    checks that every row was written. Use as a context manager; an exception inside leaves
    a short file, which the caller's atomic folder discards.
    """

    def __init__(self, path: str | Path, dtype, shape: tuple[int, ...]):
        self.path = Path(path)
        self.dtype = np.dtype(dtype)
        self.shape = tuple(int(s) for s in shape)
        self.rows = 0
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed by close()
        header = {"descr": np.lib.format.dtype_to_descr(self.dtype), "fortran_order": False, "shape": self.shape}
        np.lib.format.write_array_header_1_0(self._file, header)

    def write(self, block: np.ndarray) -> None:
        block = np.asarray(block)
        if block.shape[1:] != self.shape[1:]:
            raise AllogridError(f"{self.path}: a block of rows of shape {block.shape[1:]} for an array of rows "
                                f"{self.shape[1:]}")
        if self.rows + block.shape[0] > self.shape[0]:
            raise AllogridError(f"{self.path}: {self.rows + block.shape[0]} rows written to an array of "
                                f"{self.shape[0]}")
        # astype(copy=False) and ascontiguousarray: no copy when the block already fits
        self._file.write(np.ascontiguousarray(block.astype(self.dtype, copy=False)).data)
        self.rows += block.shape[0]

    def close(self) -> None:
        if self._file.closed:
            return
        self._file.close()
        if self.rows != self.shape[0]:
            raise AllogridError(f"{self.path}: {self.rows} of its {self.shape[0]} rows were written")

    def __enter__(self) -> NpyRowWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self._file.close()
