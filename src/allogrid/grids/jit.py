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
