"""PredRNN-V2 training step: ours against OpenSTL's PredRNNv2, same configuration, one process, interleaved.

    python benchmarks/bench_predrnn_openstl.py OPENSTL_DIR --size 128 --layers 4 --hidden 32 --batch 4

OPENSTL_DIR is a folder holding OpenSTL's two files ``openstl/modules/predrnnv2_modules.py`` and
``openstl/models/predrnnv2_model.py`` (Apache-2.0). They are loaded from there with importlib,
without OpenSTL's package ``__init__`` (which pulls in timm and lightning); nothing of them is
part of this project. A step is forward + backward + Adam on one batch of 35-frame sequences,
with the reverse-scheduled-sampling mask of the first phase (both models mix true frames and
their own predictions), fp32. Also timed: our cell's separate-convolution reference path
(``STLSTMCell.fused = False``, the same weights), which isolates what the regrouped gate
convolutions gain. The three are timed in alternation (ours, theirs, reference, ours, ...) so
that the machine's drift hits all alike; the medians and their ratios are printed. Asserts nothing.

``--channels-last`` adds two more: ours and OpenSTL's with every convolution weight in
``torch.channels_last`` (the trainer's ``train.channels_last``; the activations follow the
weights' layout), so that the gain of the layout is shown for both implementations.

``--compile`` adds another: a copy of ours whose ST-LSTM cells went through ``torch.compile``
(inductor's generated C++ on the CPU), with the compile time of its first step printed apart.

``--profile`` also runs our step under ``torch.profiler`` and prints where its time goes: the
share spent in convolutions (forward and backward) and the rate those convolutions reach
(their FLOPs counted by ``FlopCounterMode``), which says whether a step is bound by
arithmetic or by the operations around it.
"""

from __future__ import annotations

import argparse
import importlib.util
import platform
import statistics
import sys
import time
import types
from pathlib import Path

import torch


def load_openstl(folder: Path):
    """OpenSTL's PredRNNv2_Model class, from its two files only."""
    cell_file = folder / "openstl" / "modules" / "predrnnv2_modules.py"
    model_file = folder / "openstl" / "models" / "predrnnv2_model.py"
    for f in (cell_file, model_file):
        if not f.is_file():
            sys.exit(f"{f} not found: pass the folder that holds openstl/modules and openstl/models")

    def load(name: str, path: Path):
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    cells = load("_openstl_predrnnv2_modules", cell_file)
    # the model file imports the cell as `from openstl.modules import ...`: give it that name only
    pkg = types.ModuleType("openstl")
    pkg.modules = types.ModuleType("openstl.modules")
    pkg.modules.SpatioTemporalLSTMCellv2 = cells.SpatioTemporalLSTMCellv2
    saved = {k: sys.modules.get(k) for k in ("openstl", "openstl.modules")}
    sys.modules["openstl"], sys.modules["openstl.modules"] = pkg, pkg.modules
    try:
        model = load("_openstl_predrnnv2_model", model_file)
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v
    return model.PredRNNv2_Model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("openstl_dir", type=Path)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--patch", type=int, default=4)
    ap.add_argument("--layers", type=int, default=2)
    ap.add_argument("--hidden", type=int, default=16)
    ap.add_argument("--kernel", type=int, default=5)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--compile", action="store_true", help="also time torch.compile'd ST-LSTM cells")
    ap.add_argument("--channels-last", action="store_true",
                    help="also time ours and OpenSTL's with channels-last convolution weights")
    ap.add_argument("--profile", action="store_true", help="also print where our step's time goes")
    args = ap.parse_args()

    from allogrid.models import registry
    from allogrid.training.methods import create_method

    torch.set_num_threads(args.threads)
    fin, fout = 10, 25
    total = fin + fout
    theirs_cls = load_openstl(args.openstl_dir)
    cfg = types.SimpleNamespace(in_shape=(total, 3, args.size, args.size), patch_size=args.patch,
                                filter_size=args.kernel, stride=1, layer_norm=False, total_length=total,
                                reverse_scheduled_sampling=1, pre_seq_length=fin, decouple_beta=0.1)
    torch.manual_seed(0)
    theirs = theirs_cls(args.layers, [args.hidden] * args.layers, cfg)
    ours = registry.create("predrnn", frames_in=fin, frames_out=fout, layers=args.layers, hidden=args.hidden,
                           patch=args.patch, kernel=args.kernel)
    n_ours = sum(p.numel() for p in ours.parameters())
    n_theirs = sum(p.numel() for p in theirs.parameters())
    # alpha = beta = 1 and rss at its first phase: both compute MSE + 0.1 decoupling on mixed inputs
    method = create_method("predrnn", ours, fin, fout, total_steps=10_000, alpha=1.0, beta=1.0)
    opt_ours = torch.optim.Adam(ours.parameters(), lr=1e-4)
    opt_theirs = torch.optim.Adam(theirs.parameters(), lr=1e-4)
    frames = torch.rand(args.batch, total, 3, args.size, args.size)
    gen = torch.Generator().manual_seed(0)
    p = args.patch
    hp = args.size // p

    def openstl_step(model, opt):
        def step():
            # OpenSTL's method reshapes to (B, T, H/p, W/p, C p^2) and builds a mask of that shape
            x = frames.reshape(args.batch, total, 3, hp, p, hp, p).permute(0, 1, 3, 5, 4, 6, 2)
            x = x.reshape(args.batch, total, hp, hp, p * p * 3)
            mask = method.mask(args.batch, 0, gen)[:, :, None, None, None].expand(-1, -1, hp, hp, p * p * 3)
            _, loss = model(x, mask)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        return step

    step_theirs = openstl_step(theirs, opt_theirs)

    def step_ours():
        for cell in ours.cells:
            cell.fused = True
        method.train_step(frames, 0, opt_ours, gen)

    def step_reference():
        for cell in ours.cells:
            cell.fused = False
        method.train_step(frames, 0, opt_ours, gen)

    steps = [("ours", step_ours), ("openstl", step_theirs), ("ours, separate convolutions", step_reference)]
    if args.channels_last:
        import copy

        from allogrid.training.compute import to_channels_last

        ours_cl = to_channels_last(copy.deepcopy(ours))
        theirs_cl = to_channels_last(copy.deepcopy(theirs))
        method_cl = create_method("predrnn", ours_cl, fin, fout, total_steps=10_000, alpha=1.0, beta=1.0)
        opt_ours_cl = torch.optim.Adam(ours_cl.parameters(), lr=1e-4)

        def step_ours_cl():
            method_cl.train_step(frames, 0, opt_ours_cl, gen)

        steps += [("ours, channels-last", step_ours_cl),
                  ("openstl, channels-last", openstl_step(theirs_cl, torch.optim.Adam(theirs_cl.parameters(), lr=1e-4)))]
    compile_s = None
    if args.compile:
        import copy

        compiled = copy.deepcopy(ours)
        compiled.cells = torch.nn.ModuleList(torch.compile(cell, dynamic=False) for cell in compiled.cells)
        method_c = create_method("predrnn", compiled, fin, fout, total_steps=10_000, alpha=1.0, beta=1.0)
        opt_c = torch.optim.Adam(compiled.parameters(), lr=1e-4)

        def step_compiled():
            method_c.train_step(frames, 0, opt_c, gen)

        t0 = time.perf_counter()
        step_compiled()  # traces and compiles (forward and backward)
        compile_s = time.perf_counter() - t0
        steps.append(("ours, torch.compile'd cells", step_compiled))
    timings: dict[str, list[float]] = {name: [] for name, _ in steps}
    for _, fn in steps:
        fn()  # warm-up
    for _ in range(args.repeats):
        for name, fn in steps:
            t0 = time.perf_counter()
            fn()
            timings[name].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in timings.items()}
    print(f"machine: {platform.machine()}, {torch.get_num_threads()} threads, torch {torch.__version__}")
    print(f"config: {args.size} px, patch {args.patch}, {args.layers} x {args.hidden}, kernel {args.kernel}, "
          f"batch {args.batch}, 35 frames, fp32; parameters ours {n_ours:,}, OpenSTL {n_theirs:,}")
    for k in timings:
        v = sorted(timings[k])
        print(f"{k:28s} median {med[k] * 1e3:8.1f} ms/step  (min {v[0] * 1e3:.1f}, max {v[-1] * 1e3:.1f}, n={len(v)})")
    print(f"speed-up (OpenSTL / ours): {med['openstl'] / med['ours']:.2f}x")
    print(f"regrouped gate convolutions (separate / regrouped): {med['ours, separate convolutions'] / med['ours']:.2f}x")
    if args.channels_last:
        print(f"channels-last: ours {med['ours'] / med['ours, channels-last']:.2f}x, OpenSTL "
              f"{med['openstl'] / med['openstl, channels-last']:.2f}x its own NCHW step; OpenSTL (NCHW) / ours "
              f"(channels-last): {med['openstl'] / med['ours, channels-last']:.2f}x, both channels-last: "
              f"{med['openstl, channels-last'] / med['ours, channels-last']:.2f}x")
    if compile_s is not None:
        print(f"torch.compile'd cells (eager / compiled): {med['ours'] / med[steps[-1][0]]:.2f}x, "
              f"first step with compilation {compile_s:.1f} s")
    if args.profile:
        profile_step(step_ours, repeats=3)


def profile_step(step, repeats: int) -> None:
    """Share of the step's time in convolutions, and the rate they run at."""
    from torch.profiler import ProfilerActivity, profile
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with counter:
        step()
    conv_flops = sum(v for op, v in counter.get_flop_counts()["Global"].items() if "convolution" in str(op))
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(repeats):
            step()
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events)
    conv = sum(e.self_cpu_time_total for e in events if "conv" in e.key)
    conv_s = conv / 1e6 / repeats
    print(f"profile of our step: {total / 1e3 / repeats:.0f} ms a step, {100 * conv / total:.0f} % of it in "
          f"convolutions ({conv_s * 1e3:.0f} ms), {conv_flops / 1e9:.1f} GFLOP of convolution a step: "
          f"{conv_flops / conv_s / 1e9:.0f} GFLOP/s on {torch.get_num_threads()} thread(s)")
    for e in sorted(events, key=lambda e: -e.self_cpu_time_total)[:6]:
        print(f"  {e.key:40s} {e.self_cpu_time_total / 1e3 / repeats:7.1f} ms a step, {e.count // repeats} calls")


if __name__ == "__main__":
    main()
