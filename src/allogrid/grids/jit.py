"""numba for the CPU filter: where its compiled code is cached and how many threads it uses.

Imported before numba itself, so that numba reads these settings when it starts:

- the compiled kernels are cached on disk (``cache=True``) under ``NUMBA_CACHE_DIR``, by
  default ``$XDG_CACHE_HOME/allogrid/numba`` (``~/.cache/...``): a folder any user can write,
  unlike the package's own ``__pycache__`` in a read-only install, so that a grid job after
  the first loads the machine code instead of compiling it (docs/grids.md, "Compile cost");
- numba's threads come from its ``workqueue`` layer (``NUMBA_THREADING_LAYER``): its
  OpenMP layer would load an OpenMP runtime beside torch's, and setting numba's thread
  count there could change torch's. :func:`match_torch_threads` gives numba torch's count.

A user's own ``NUMBA_CACHE_DIR`` or ``NUMBA_THREADING_LAYER`` is kept.
"""

from __future__ import annotations

import os
import threading
import types
from pathlib import Path


def cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "allogrid" / "numba"


os.environ.setdefault("NUMBA_CACHE_DIR", str(cache_dir()))
os.environ.setdefault("NUMBA_THREADING_LAYER", "workqueue")

import numba  # noqa: E402  (after the settings above, which numba reads on import)


def match_torch_threads() -> int:
    """Run numba's parallel loops on as many threads as torch's (``--threads``), capped at
    the threads numba started with; torch's own count is left as it is."""
    import torch

    count = max(1, min(torch.get_num_threads(), numba.config.NUMBA_NUM_THREADS))
    if numba.get_num_threads() != count:
        numba.set_num_threads(count)
    return count


class Parallel:
    """A loop nest over ``numba.prange`` compiled twice: in parallel, and serially for one
    thread. A parallel launch hands the work to a worker thread and waits for it, which on
    a loaded machine can cost a scheduler time slice per call (16 ms a view at 0.5 m
    against under 1 ms of work); with one thread the serial build runs in the caller."""

    def __init__(self, fn):
        options = dict(cache=True, nogil=True, error_model="numpy")
        self.parallel = numba.njit(parallel=True, **options)(fn)
        # a function of its own name, so that the two builds have their own cache entries
        twin = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__ + "_serial", fn.__defaults__, fn.__closure__)
        twin.__qualname__ = fn.__qualname__ + "_serial"
        self.serial = numba.njit(**options)(twin)
        self.__doc__, self.__name__ = fn.__doc__, fn.__name__

    def __call__(self, *args):
        return (self.parallel if numba.get_num_threads() > 1 else self.serial)(*args)


_scratch_arrays = threading.local()


def scratch(name: str, shape: tuple, dtype):
    """A work array of one step, kept for the next step on this thread (its contents
    undefined): an array above the allocator's mapping threshold (32 MiB) would otherwise
    be mapped and faulted in anew every step, which costs more than a pass over it."""
    import numpy as np

    held = vars(_scratch_arrays)
    a = held.get(name)
    if a is None or a.shape != shape or a.dtype != np.dtype(dtype):
        a = held[name] = np.empty(shape, dtype)
    return a
