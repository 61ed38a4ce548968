"""Open the ``.npy`` files one stage hands the next, refusing damaged ones by name.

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
