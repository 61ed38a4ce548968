"""How long a job took to reach its first input, and the memory it held by then.

A grid job's start-up (imports, parameters, its scene's records) is paid once per scene: on
nuScenes' 1,000 scenes a slow one multiplies. The job logs it at its first lidar sweep, where
``benchmarks/bench_dataroot.py`` reads it.
"""

from __future__ import annotations

import logging
import resource
import sys
import time
from collections.abc import Iterable, Iterator
from typing import TypeVar

log = logging.getLogger(__name__)
T = TypeVar("T")
STARTUP_MESSAGE = "first sweep after %.2f s, peak memory %.3f GB"


def seconds_since_process_start() -> float:
    import psutil

    return time.time() - psutil.Process().create_time()


def peak_memory_gb() -> float:
    """The process's peak resident memory so far (ru_maxrss: kB on Linux, bytes on macOS)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 1e9 if sys.platform == "darwin" else peak * 1024 / 1e9


def first_frame_logged(frames: Iterable[T], scene: str) -> Iterator[T]:
    """``frames`` unchanged; the start-up is logged when the first one has been read."""
    for i, frame in enumerate(frames):
        if i == 0:
            log.info("scene %s: " + STARTUP_MESSAGE, scene, seconds_since_process_start(), peak_memory_gb())
        yield frame
