"""Start-up cost of a job that reads a dataroot: importing the nuScenes devkit.

Every `allogrid data` and `allogrid grids` job (one per scene) is a fresh interpreter that
imports torch and the devkit before its first frame. This times, in fresh interpreters and
interleaved so that both see the same machine load:

- ``devkit, plain``: ``from nuscenes.nuscenes import NuScenes`` (scikit-learn included);
- ``devkit, deferred``: ``allogrid.data.devkit.nuscenes_class()``, what the reader uses;
- ``torch``: ``import torch``, for scale.

    python benchmarks/bench_startup.py [--repeats 7]

It prints the median and the range of the wall time of each, in seconds.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"

CASES = {
    "devkit, plain": "from nuscenes.nuscenes import NuScenes",
    "devkit, deferred": "from allogrid.data.devkit import nuscenes_class; nuscenes_class()",
    "torch": "import torch",
}


def time_once(code: str) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", f"import sys; sys.path.insert(0, {str(SRC)!r}); {code}"], check=True)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    empty = [time_once("pass") for _ in range(3)]
    times: dict[str, list[float]] = {name: [] for name in CASES}
    for _ in range(args.repeats):
        for name, code in CASES.items():
            times[name].append(time_once(code))
    print(f"fresh interpreter, nothing imported: {statistics.median(empty):.2f} s (median of 3)")
    for name, values in times.items():
        print(f"{name:18s} median {statistics.median(values):.2f} s  "
              f"(min {min(values):.2f}, max {max(values):.2f}; {args.repeats} runs, interleaved)")
    plain, deferred = (statistics.median(times[k]) for k in ("devkit, plain", "devkit, deferred"))
    print(f"deferring scikit-learn saves {plain - deferred:.2f} s a job ({plain / deferred:.2f}x)")


if __name__ == "__main__":
    main()
