"""Start-up costs of the jobs: what each fresh interpreter pays before its first frame.

Every job of the workflow (one per scene, per model, per evaluation) is a fresh interpreter.
This times, in fresh interpreters and interleaved so that all see the same machine load:

- ``devkit, plain``: ``from nuscenes.nuscenes import NuScenes`` (scikit-learn included);
- ``devkit, deferred``: ``allogrid.data.devkit.nuscenes_class()``, what the reader uses;
- ``torch``: ``import torch``, for scale;
- ``torch + Adam``: a training job's first optimiser: PyTorch's optimisers import Dynamo on
  their first call (``torch._disable_dynamo``), which no setting avoids;
- ``dvclive``: ``import dvclive``, what writing the training curves cost before
  ``allogrid.training.live_log`` wrote the same bytes itself;
- ``params, PyYAML`` and ``params, libyaml``: reading params.yaml and the schema with
  ``yaml.safe_load`` and with libyaml's parser (``allogrid.params``), ten times each;
- ``report modules`` and ``grid-accuracy modules``: what those jobs import, which no longer
  includes torch (before 2026-12-17 both paid its import; compare with ``torch``).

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

ROOT = SRC.parent
_READ_PARAMS = (f"import yaml; texts = [open({str(ROOT / 'params.yaml')!r}).read(), "
                f"open({str(SRC / 'allogrid' / 'params.schema.yaml')!r}).read()]; ")
CASES = {
    "devkit, plain": "from nuscenes.nuscenes import NuScenes",
    "devkit, deferred": "from allogrid.data.devkit import nuscenes_class; nuscenes_class()",
    "torch": "import torch",
    "torch + Adam": "import torch; torch.optim.Adam(torch.nn.Linear(2, 2).parameters())",
    "dvclive": "import dvclive",
    "params, PyYAML": _READ_PARAMS + "[yaml.safe_load(t) for _ in range(10) for t in texts]",
    "params, libyaml": _READ_PARAMS + "[yaml.load(t, Loader=yaml.CSafeLoader) for _ in range(10) for t in texts]",
    "report modules": "import allogrid.commands.report, allogrid.report.table, allogrid.report.dvc_outputs, "
                      "allogrid.report.plots, allogrid.report.figures, allogrid.report.paired",
    "grid-accuracy modules": "import allogrid.commands.grid_accuracy, allogrid.grids.accuracy",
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
        print(f"{name:21s} median {statistics.median(values):.2f} s  "
              f"(min {min(values):.2f}, max {max(values):.2f}; {args.repeats} runs, interleaved)")
    plain, deferred = (statistics.median(times[k]) for k in ("devkit, plain", "devkit, deferred"))
    print(f"deferring scikit-learn saves {plain - deferred:.2f} s a job ({plain / deferred:.2f}x)")
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"a training job's first Adam call (Dynamo): {med['torch + Adam'] - med['torch']:.2f} s after torch")
    print(f"dvclive's import: {med['dvclive'] - statistics.median(empty):.2f} s")
    base = med["params, PyYAML"], med["params, libyaml"]
    print(f"reading params.yaml and the schema once: PyYAML {(base[0] - statistics.median(empty)) / 10 * 1000:.0f} ms, "
          f"libyaml {(base[1] - statistics.median(empty)) / 10 * 1000:.0f} ms (a tenth of the import of yaml included)")
    print(f"a report job's imports {med['report modules']:.2f} s, a grid-accuracy job's {med['grid-accuracy modules']:.2f} s "
          f"(torch alone {med['torch']:.2f} s)")


if __name__ == "__main__":
    main()
