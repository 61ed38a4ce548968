"""How long a job took to reach its first input, and the memory it held by then.

A grid job's start-up (imports, parameters, its scene's records) is paid once per scene: on
nuScenes' 1,000 scenes a slow one multiplies. The job logs it once its first lidar sweep is
read (before torch is imported), where ``benchmarks/bench_dataroot.py`` reads it.
"""

from __future__ import annotations

import resource
import sys
import time

STARTUP_MESSAGE = "first sweep after %.2f s, peak memory %.3f GB"


def seconds_since_process_start() -> float:
    import psutil

    return time.time() - psutil.Process().create_time()


def peak_memory_gb() -> float:
    """The process's peak resident memory so far (ru_maxrss: kB on Linux, bytes on macOS)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 1e9 if sys.platform == "darwin" else peak * 1024 / 1e9
