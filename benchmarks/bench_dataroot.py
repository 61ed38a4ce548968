"""The metadata path at nuScenes' full size: `allogrid data` and a grid job's start-up.

Makes (once; reused after) a dataroot of v1.0-trainval's size and shape next to a v1.0-test
without annotations (``allogrid.data.synth.full_size``: 850 + 150 scenes, the camera and
radar records included; real lidar sweeps for the first scenes of each version, copied from
a small generated synthetic dataroot), then measures, each in a fresh process:

- ``data``: ``allogrid data`` with the paper profile's dataset section on it (the dataroot is
  validated as an extracted one, and every scene's record is written);
- ``grid job start-up``: ``allogrid grids --dataset resources/.../dataset.json`` on a scene with
  lidar, up to the first sweep (the job logs the moment and its peak memory; it is stopped
  there);
- with ``--devkit``, the same start-up through nuscenes-devkit (``allogrid.data.reader``), which
  loads every table: what each grid job paid before the per-scene records.

Wall time, and peak resident memory from ``/usr/bin/time``. It prints, last:

    data: <seconds> s, <GB> GB peak
    grid job start-up: <seconds> s, <GB> GB peak

    python benchmarks/bench_dataroot.py [--root /tmp/allogrid-full] [--devkit]
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from allogrid.startup import STARTUP_MESSAGE  # noqa: E402

SYNTH_VERSION = "v1.0-synth"
STARTUP_RE = re.compile(STARTUP_MESSAGE.replace("%.2f", r"([0-9.]+)").replace("%.3f", r"([0-9.]+)"))


def _allogrid() -> str:
    return str(Path(sys.executable).with_name("allogrid"))


def make_dataroot(root: Path, real_scenes: int, sweep_drop_rate: float = 0.0) -> Path:
    """The full-size dataroot under ``root/nuscenes`` (made once; ``sweep_drop_rate``: the
    share of non-keyframe lidar sweeps left out, ``full_size.write_version``)."""
    from allogrid.data.synth.dataroot import generate_dataroot
    from allogrid.data.synth.full_size import write_version
    from allogrid.params import load, validate

    out = root / "nuscenes"
    if (out / "v1.0-test" / "scene.json").is_file():
        print(f"reusing {out}", flush=True)
        return out
    params = load(ROOT / "params.yaml")
    params["dataset"].update(source="synth", version=SYNTH_VERSION, root=str(root / "synth"))
    params["synth"].update(scenes_train=real_scenes, scenes_test=real_scenes)
    if not (root / "synth" / SYNTH_VERSION / ".complete").is_file():
        t0 = time.perf_counter()
        generate_dataroot(validate(params), jobs=2)
        print(f"synthetic dataroot of {2 * real_scenes} scenes: {time.perf_counter() - t0:.0f} s", flush=True)
    t0 = time.perf_counter()
    write_version(root / "synth", SYNTH_VERSION, out, "v1.0-trainval", real_scenes=real_scenes,
                  sweep_drop_rate=sweep_drop_rate)
    write_version(root / "synth", SYNTH_VERSION, out, "v1.0-test", real_scenes=real_scenes, copy_from=real_scenes,
                  sweep_drop_rate=sweep_drop_rate)
    size = sum(p.stat().st_size for p in (out / "v1.0-trainval").glob("*.json"))
    print(f"full-size tables: {time.perf_counter() - t0:.0f} s, trainval tables {size / 1e9:.2f} GB", flush=True)
    return out


def paper_params(dataroot: Path, work: Path) -> Path:
    from allogrid.params import load

    params = load([ROOT / "params.yaml", ROOT / "params" / "paper.yaml"])  # the profile is an overlay
    params["dataset"].update(source="nuscenes", root=str(dataroot), version="v1.0-trainval", test_version="v1.0-test")
    params["download"]["archives"] = []
    path = work / "params.yaml"
    path.write_text(yaml.safe_dump(params))
    return path


def timed(argv: list[str], stop_at: re.Pattern | None = None) -> tuple[float, float, float, str]:
    """Wall seconds, CPU seconds, peak GB and the output of ``argv``; stopped once
    ``stop_at`` is printed. On a loaded machine the CPU time is the steadier figure."""
    cmd = ["/usr/bin/time", "-f", "PEAK_KB %M CPU_S %U %S", *argv]
    env = {**os.environ, "ALLOGRID_NO_PROGRESS": "1"}
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if stop_at is not None and stop_at.search(line):
            # the job itself, not /usr/bin/time, which then reports the job's peak
            subprocess.run(["pkill", "-TERM", "-P", str(proc.pid)], check=False)
    proc.wait()
    wall = time.perf_counter() - t0
    out = "".join(lines)
    found = re.findall(r"PEAK_KB (\d+) CPU_S ([0-9.]+) ([0-9.]+)", out)
    if not found:
        return wall, float("nan"), float("nan"), out
    peak_kb, user_s, sys_s = found[-1]
    return wall, float(user_s) + float(sys_s), int(peak_kb) * 1024 / 1e9, out


def devkit_startup(params: Path, scene: str) -> list[str]:
    """A fresh interpreter that reads the scene's first sweep through nuscenes-devkit."""
    code = "\n".join([
        f"import sys, yaml; sys.path.insert(0, {str(ROOT / 'src')!r})",
        "from allogrid.startup import seconds_since_process_start, peak_memory_gb, STARTUP_MESSAGE",
        "from allogrid.data.reader import SceneReader",
        f"ds = yaml.safe_load(open({str(params)!r}))['dataset']",
        "reader = SceneReader(ds['root'], ds['version'], ds['test_version'])",
        f"next(iter(reader.frames({scene!r})))",
        "print('devkit: ' + STARTUP_MESSAGE % (seconds_since_process_start(), peak_memory_gb()), flush=True)",
    ])
    return [sys.executable, "-c", code]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, default=Path(tempfile.gettempdir()) / "allogrid-full")
    parser.add_argument("--real-scenes", type=int, default=1, help="scenes with lidar sweeps in each version")
    parser.add_argument("--sweep-drop-rate", type=float, default=0.0,
                        help="share of non-keyframe lidar sweeps left out of the tables (default 0: none)")
    parser.add_argument("--devkit", action="store_true", help="also the start-up through nuscenes-devkit (> 8 GB)")
    args = parser.parse_args()
    args.root.mkdir(parents=True, exist_ok=True)
    dataroot = make_dataroot(args.root, args.real_scenes, args.sweep_drop_rate)
    work = Path(tempfile.mkdtemp(dir=args.root))
    params = paper_params(dataroot, work)
    manifest = work / "dataset.json"
    scene = "scene-0001"  # the first official trainval scene, a copied one with sweeps

    wall, cpu, peak, out = timed([_allogrid(), "data", "--params", str(params), "--out", str(manifest)])
    if not manifest.is_file():
        sys.exit(f"allogrid data failed:\n{out[-3000:]}")
    data = (wall, cpu, peak)
    grid = work / "grid.npz"
    _, _, peak, out = timed([_allogrid(), "grids", "--params", str(params), "--dataset", str(manifest),
                             "--scene", scene, "--out", str(grid)], stop_at=STARTUP_RE)
    found = STARTUP_RE.search(out)
    if found is None:
        sys.exit(f"the grid job did not reach its first sweep:\n{out[-3000:]}")
    startup = (float(found.group(1)), peak)
    if args.devkit:
        _, _, peak, out = timed(devkit_startup(params, scene))
        found = STARTUP_RE.search(out)
        if found is None:
            sys.exit(f"the devkit reader failed:\n{out[-3000:]}")
        print(f"grid job start-up through the devkit: {float(found.group(1)):.1f} s, {peak:.2f} GB peak")
    print(f"machine: {os.cpu_count()} cores, {_cpu_name()}, load average {os.getloadavg()[0]:.1f}")
    print(f"data: {data[1]:.1f} s of CPU")
    print(f"data: {data[0]:.1f} s, {data[2]:.2f} GB peak")
    print(f"grid job start-up: {startup[0]:.2f} s, {startup[1]:.2f} GB peak")


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                flags = Path("/proc/cpuinfo").read_text()
                return line.split(":", 1)[1].strip() + (" (AMX)" if "amx_tile" in flags else " (no AMX)")
    except OSError:
        pass
    return "unknown CPU"


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.default_int_handler)
    main()
