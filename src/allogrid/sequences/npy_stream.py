"""A ``.npy`` file written block of rows by block of rows with plain writes.

The sequences stage used to fill its arrays through ``np.lib.format.open_memmap``. Every
page written through a memory map stays mapped, and so counted in the process's resident
memory (and in a SLURM job's memory limit), until the map closes: the stage's peak grew by
about 0.9x the bytes it wrote (3.4 GB at 0.8 GB written, 5.5 GB at 3.1 GB), which at the
paper's 73 GB a frame kind would be the whole node. Plain writes go through the page cache
without being mapped into the process, so its resident memory stays at one scene's arrays.
The bytes on disk are those ``open_memmap`` writes: the same header, the rows in C order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from allogrid.errors import AllogridError


class NpyRowWriter:
    """Write a C-ordered ``.npy`` of ``shape`` and ``dtype`` to ``path``, rows in order.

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
