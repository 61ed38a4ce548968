"""Writing a grid file: the codec choices of ``allogrid.grids.storage`` side by side.

    python benchmarks/bench_grid_storage.py --grids resources/grids/synth-test-0000.npz [--repeats 1]

Reads the arrays of one grid file written by ``allogrid grids`` (a 0.1 m one is the case
that matters: 3 GB of arrays), then writes them again, interleaved within each repeat, as

- ``savez_compressed``: numpy's own writer (zlib level 6), what the stage used before;
- ``zlib N``: ``storage.save_npz`` at level N (the same zip of ``.npy`` members);
- ``savez``: numpy's uncompressed writer (for the size it saves nothing);

and prints for each the median wall time, the file size and the time ``np.load`` takes to
read every array back. Every variant is checked to read back equal to the input.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from allogrid.grids import storage


def read_all(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", required=True, help="a grid file written by `allogrid grids`")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--levels", type=int, nargs="+", default=[1, 3])
    ap.add_argument("--uncompressed", action="store_true", help="also time np.savez (no compression)")
    args = ap.parse_args()
    arrays = read_all(Path(args.grids))
    raw = sum(a.nbytes for a in arrays.values())
    print(f"{args.grids}: {len(arrays)} arrays, {raw / 1e6:.0f} MB uncompressed")

    variants = {"savez_compressed (zlib 6)": lambda p: np.savez_compressed(p, **arrays)}
    for level in args.levels:
        variants[f"storage.save_npz zlib {level}"] = lambda p, level=level: storage.save_npz(p, arrays, level)
    if args.uncompressed:
        variants["savez (stored)"] = lambda p: np.savez(p, **arrays)
    times: dict[str, list[float]] = {name: [] for name in variants}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeats):
            for k, (name, write) in enumerate(variants.items()):
                path = Path(tmp) / f"v{k}.npz"
                t0 = time.perf_counter()
                write(path)
                times[name].append(time.perf_counter() - t0)
        for k, name in enumerate(variants):
            path = Path(tmp) / f"v{k}.npz"
            t0 = time.perf_counter()
            back = read_all(path)
            t_read = time.perf_counter() - t0
            assert back.keys() == arrays.keys() and all(np.array_equal(back[a], arrays[a]) for a in arrays)
            print(f"{name:28s} write {statistics.median(times[name]):6.1f} s, {path.stat().st_size / 1e6:7.1f} MB, "
                  f"read back {t_read:5.1f} s")


if __name__ == "__main__":
    main()
