"""Training and inference throughput (sequences/s) and peak memory of every network.

    python benchmarks/bench_models.py                       # default params.yaml, CPU, fp32 + bf16
    python benchmarks/bench_models.py --config paper        # the paper's configurations
    python benchmarks/bench_models.py --device cuda --config both

Each (network, configuration, precision) runs in a fresh subprocess so that the peak
resident memory it reports (CPU) is its own; on CUDA the peak allocated memory is reported.
Medians of --repeats timed steps after one warm-up step. Prints, asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

# the paper's configuration of each network: the `models` blocks of params.yaml with
# params/paper.yaml over them, the one place it is written (Sec. IV-B of the paper, official code where the paper is silent)
PAPER_PROFILE = REPO / "params" / "paper.yaml"


def profile_block(params: dict, net: str, config: str) -> dict:
    """``models.<net>`` with ``models.head`` merged in, of the default or the paper profile."""
    from allogrid.models import registry
    from allogrid.params import load

    source = load([REPO / "params.yaml", PAPER_PROFILE]) if config == "paper" else params
    return registry.block_with_head(source, net)


def one(net: str, config: str, device_name: str, amp: bool, batch: int, repeats: int, threads: int,
        channels_last: bool = False) -> dict:
    import torch
    import yaml

    from allogrid.devices import resolve_device
    from allogrid.models import registry
    from allogrid.training.compute import autocast, to_channels_last
    from allogrid.training.methods import create_method
    from allogrid.training.trainer import TRAINER_KEYS

    if threads:
        torch.set_num_threads(threads)
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    fin, fout = params["sequence"]["frames_in"], params["sequence"]["frames_out"]
    block = profile_block(params, net, config)
    size = block["input_size"]
    # the network of either frame (one head for both, models.head)
    net_cfg, method_cfg = registry.split_config(net, {k: v for k, v in block.items() if k not in TRAINER_KEYS})
    device = resolve_device(device_name, "--device", local_rank=0)
    torch.manual_seed(0)
    model = registry.create(net, frames_in=fin, frames_out=fout, **net_cfg).to(device)
    if channels_last:
        to_channels_last(model)  # as the trainer does with train.channels_last
    method = create_method(net, model, fin, fout, 10**6, **method_cfg)
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    gen = torch.Generator().manual_seed(0)
    frames = torch.rand(batch, fin + fout, 3, size, size, device=device).round()
    # a network on the filter's extrapolation also reads its velocity (pixels per frame)
    velocity = torch.randn(batch, 2, size, size, device=device) if model.needs_velocity else None

    def sync():
        if device.type == "cuda":
            torch.cuda.synchronize()

    def timed(fn) -> float:
        times = []
        for i in range(repeats + 1):
            sync()
            t = time.perf_counter()
            fn()
            sync()
            if i:  # the first call warms up allocators and kernels
                times.append(time.perf_counter() - t)
        return statistics.median(times)

    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats()

    def train():
        with autocast(device, amp):
            method.train_step(frames, 10**5, opt, gen, velocity)  # past every warm-up: the full 25-frame task

    def infer():
        with torch.no_grad(), autocast(device, amp):
            model(frames[:, :fin], velocity)

    t_train = timed(train)
    t_infer = timed(infer)
    peak = (torch.cuda.max_memory_allocated() / 2**20 if device.type == "cuda"
            else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    return {"net": net, "config": config, "size": size, "amp": "bf16" if amp else "fp32", "batch": batch,
            "layout": "NHWC" if channels_last else "NCHW",
            "device": str(device), "threads": torch.get_num_threads(),
            "params_M": sum(p.numel() for p in model.parameters()) / 1e6,
            "train_seq_s": batch / t_train, "infer_seq_s": batch / t_infer,
            "train_s_per_seq": t_train / batch, "peak_MiB": peak}


def flops(net: str, config: str) -> float:
    """FLOPs of one training step per 35-frame sequence, counted on meta tensors (no compute):
    forward x 3 for forward + backward, x 2 for LMC-Memory's two phases."""
    import torch
    import yaml
    from torch.utils.flop_counter import FlopCounterMode

    from allogrid.models import registry
    from allogrid.training.trainer import TRAINER_KEYS

    params = yaml.safe_load((REPO / "params.yaml").read_text())
    fin, fout = params["sequence"]["frames_in"], params["sequence"]["frames_out"]
    block = profile_block(params, net, config)
    net_cfg, _ = registry.split_config(net, {k: v for k, v in block.items() if k not in TRAINER_KEYS})
    # the extrapolation's splat and its spread count no FLOPs worth the name
    net_cfg.update(residual_base="fed", base_spread_px=0.0)
    with torch.device("meta"):
        model = registry.create(net, frames_in=fin, frames_out=fout, **net_cfg)
        x = torch.rand(1, fin + fout, 3, block["input_size"], block["input_size"])
        mask = torch.ones(1, fin + fout - 2)
    counter = FlopCounterMode(display=False)
    with counter:
        if net == "predrnn":
            model(x, entry="rollout", mask=mask)
        elif net == "prednet":
            model(x, entry="rollout", extrap_start=fin)
        else:
            model(x[:, :fin], entry="predict", context_clip=x, out_len=fout, phase=1)
    return counter.get_total_flops() * 3 * (2 if net == "lmc" else 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", choices=["default", "paper", "both"], default="default")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--nets", nargs="+", default=["prednet", "predrnn", "lmc"])
    ap.add_argument("--amp", choices=["fp32", "bf16", "both"], default="both")
    ap.add_argument("--batch", type=int, default=None, help="default: 4, paper: 1 on CPU, 4 on CUDA")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--flops", action="store_true", help="print FLOP counts and the paper-scale total instead")
    ap.add_argument("--layout", choices=["nchw", "nhwc", "both"], default="nchw",
                    help="memory format of the convolution weights (nhwc: torch.channels_last)")
    ap.add_argument("--one", nargs=4, metavar=("NET", "CONFIG", "AMP", "LAYOUT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        net, config, amp, layout = args.one
        batch = args.batch or (4 if config == "default" or args.device == "cuda" else 1)
        print(json.dumps(one(net, config, args.device, amp == "bf16", batch, args.repeats, args.threads,
                             channels_last=layout == "nhwc")))
        return
    configs = ["default", "paper"] if args.config == "both" else [args.config]
    if args.flops:
        sequences, epochs, frames = 4250, 30, 2  # paper: trainval sequences, epochs, ego + allo
        for config in configs:
            total = 0.0
            for net in args.nets:
                f = flops(net, config)
                total += f * sequences * epochs * frames
                print(f"{net:8} {config:8} {f / 1e9:9.1f} GFLOP per training sequence (forward + backward)")
            print(f"{config}: {total:.3g} FLOP for the six models at paper scale "
                  f"({sequences} sequences x {epochs} epochs x {frames} frames); "
                  f"{total / 100e12 / 3600:.1f} h at 100 TFLOP/s sustained")
        return
    amps = ["fp32", "bf16"] if args.amp == "both" else [args.amp]
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} logical CPUs, device {args.device}, "
          f"threads {args.threads or 'default'}, median of {args.repeats}")
    layouts = ["nchw", "nhwc"] if args.layout == "both" else [args.layout]
    print(f"{'net':8} {'config':8} {'px':>4} {'prec':5} {'layout':6} {'batch':>5} {'Mparams':>8} {'train seq/s':>11} "
          f"{'s/seq':>7} {'infer seq/s':>11} {'peak MiB':>9}")
    # the children find this checkout's package first, and whatever the caller's path held
    # (benchmarks/gpu_check.sh puts carried wheels there)
    child_env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (str(REPO / "src"), os.environ.get("PYTHONPATH")) if p)}
    for config in configs:
        for net in args.nets:
            for amp, layout in [(a, lay) for a in amps for lay in layouts]:
                cmd = [sys.executable, __file__, "--one", net, config, amp, layout, "--device", args.device,
                       "--repeats", str(args.repeats), "--threads", str(args.threads)]
                if args.batch:
                    cmd += ["--batch", str(args.batch)]
                res = subprocess.run(cmd, capture_output=True, text=True, env=child_env)
                if res.returncode:
                    print(f"{net:8} {config:8} failed: {res.stderr.strip().splitlines()[-1]}")
                    continue
                r = json.loads(res.stdout.strip().splitlines()[-1])
                print(f"{r['net']:8} {r['config']:8} {r['size']:>4} {r['amp']:5} {r['layout']:6} {r['batch']:>5} {r['params_M']:>8.3f} "
                      f"{r['train_seq_s']:>11.3f} {r['train_s_per_seq']:>7.3f} {r['infer_seq_s']:>11.2f} "
                      f"{r['peak_MiB']:>9.0f}", flush=True)


if __name__ == "__main__":
    main()
