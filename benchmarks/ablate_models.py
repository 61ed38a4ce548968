"""Ablation of the training levers on the default data: every variant, net and frame, on held-out test windows.

    python benchmarks/ablate_models.py --variant today='{"models.head.residual": false}' \\
        --variant residual='{}' --nets predrnn lmc --frames allo

A variant is a name and a JSON object of dotted ``params.yaml`` keys to override
(``models.*.key`` sets the key in every network's block, not in ``models.head``). Each (variant, net, frame) trains
in its own process on one thread (as the workflow's train rule does, two at a time with
``--jobs 2``), from the sequences the pipeline wrote (``resources/sequences``), then is scored on
the test windows of that frame beside persistence, constant velocity and the filter's extrapolation: MSE (G, B, common
region) relative to persistence's with a paired bootstrap 95 % interval over test sequences,
SSIM, and static IoU. LPIPS is left out (it does not move the ranking and costs a minute a
model). Prints a table and writes every figure to ``--out``; asserts nothing.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def override(params: dict, changes: dict) -> dict:
    out = copy.deepcopy(params)
    for dotted, value in changes.items():
        keys = dotted.split(".")
        targets = [out]
        for k in keys[:-1]:
            targets = [t[n] for t in targets for n in (t if k == "*" else [k]) if not (k == "*" and n == "head")]
        for t in targets:
            t[keys[-1]] = value
    return out


def score(predictor, frame_dir: Path, size: int, fin, fout):
    import numpy as np

    from allogrid.metrics.evaluate import evaluate_sequences
    from allogrid.sequences import load_last_input_velocity

    frames = np.load(frame_dir / f"test_{size}.npy", mmap_mode="r")
    masks = np.load(frame_dir / f"test_mask_{size}.npy", mmap_mode="r")
    velocity = (load_last_input_velocity(frame_dir, "test", size, fin, frames.shape, frame=frame_dir.name)
                if predictor.needs_velocity else None)

    def pred_fn(x, velocity=None):
        return predictor.predict(x, velocity=velocity)

    terms = evaluate_sequences(pred_fn, frames, masks, fin, fout, lpips_net=None, batch_size=8, velocity=velocity)
    return {m: (terms.num[m].sum(1), terms.den[m].sum(1)) for m in ("mse", "ssim", "static_iou")}


def child(args) -> None:
    """Train one (variant, net, frame) and write its per-sequence terms."""
    import numpy as np
    import torch

    from allogrid.models.predict import load_predictor
    from allogrid.params import load
    from allogrid.training.trainer import Job, run

    torch.set_num_threads(1)
    params = override(load(args.params), json.loads(args.changes))
    params["train"]["threads"] = 1
    out_dir = Path(args.work) / args.tag
    t0 = time.perf_counter()
    summary = run(Job(args.net, args.frame, params, Path(args.data) / args.frame, out_dir / f"{args.net}_{args.frame}", device="cpu"))
    train_s = time.perf_counter() - t0
    seq = params["sequence"]
    predictor = load_predictor(args.net, args.frame, models_dir=out_dir, device="cpu")
    terms = score(predictor, Path(args.data) / args.frame, predictor.input_size, seq["frames_in"], seq["frames_out"])
    np.savez(out_dir / f"{args.net}_{args.frame}.terms.npz",
             **{f"{m}_{k}": v[i] for m, v in terms.items() for i, k in enumerate(("num", "den"))},
             train_s=train_s, steps=summary["steps"])


def baselines(data: Path, frame: str, size: int, fin: int, fout: int):
    from allogrid.models.predict import load_predictor

    out = {}
    for name in ("persistence", "cv", "extrapolation"):
        predictor = load_predictor(name, frame, frames_in=fin, frames_out=fout)
        out[name] = score(predictor, data / frame, size, fin, fout)
    return out


def paired_ratio_ci(num_a, den_a, num_b, den_b, samples=1000, seed=0):
    """Ratio of pooled means (a / b) with a paired bootstrap over sequences (the report's own)."""
    from allogrid.metrics.bootstrap import paired_ratio

    return paired_ratio(num_a, den_a, num_b, den_b, samples, seed)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", default=str(REPO / "params.yaml"))
    ap.add_argument("--data", default=str(REPO / "resources/sequences"))
    ap.add_argument("--work", default="/tmp/allogrid-ablation")
    ap.add_argument("--variant", action="append", default=[], help='name=JSON of dotted overrides')
    ap.add_argument("--nets", nargs="+", default=["prednet", "predrnn", "lmc"])
    ap.add_argument("--frames", nargs="+", default=["allo", "ego"])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--report-only", action="store_true",
                    help="train nothing: tabulate the (variant, net, frame) already in --work")
    ap.add_argument("--out", default=None, help="JSON of every figure (default: <work>/ablation.json)")
    ap.add_argument("--child", nargs=4, metavar=("TAG", "NET", "FRAME", "CHANGES"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        args.tag, args.net, args.frame, args.changes = args.child
        child(args)
        return

    import numpy as np

    from allogrid.params import load

    variants = dict(v.split("=", 1) for v in args.variant) or {"default": "{}"}
    for changes in variants.values():
        json.loads(changes)  # fail before any training on a malformed variant
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    jobs = [(tag, net, frame) for tag in variants for net in args.nets for frame in args.frames]
    env = {**os.environ, "ALLOGRID_NO_PROGRESS": "1", "OMP_NUM_THREADS": "1"}

    def launch(job):
        tag, net, frame = job
        cmd = [sys.executable, __file__, "--params", args.params, "--data", args.data, "--work", args.work,
               "--child", tag, net, frame, variants[tag]]
        r = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if r.returncode:
            print(f"{tag} {net} {frame} failed:\n{r.stderr[-3000:]}", file=sys.stderr)
        return job, r.returncode

    t0 = time.perf_counter()
    if args.report_only:
        results = [(j, 0 if (work / j[0] / f"{j[1]}_{j[2]}.terms.npz").is_file() else 1) for j in jobs]
    else:
        with ThreadPoolExecutor(args.jobs) as pool:
            results = list(pool.map(launch, jobs))
    wall = time.perf_counter() - t0

    base_params = load(args.params)
    fin, fout = base_params["sequence"]["frames_in"], base_params["sequence"]["frames_out"]
    base_cache: dict = {}
    rows = []
    for (tag, net, frame), rc in results:
        if rc:
            continue
        params = override(base_params, json.loads(variants[tag]))
        size = params["models"][net]["input_size"]
        if (frame, size) not in base_cache:
            base_cache[frame, size] = baselines(Path(args.data), frame, size, fin, fout)
        base = base_cache[frame, size]
        t = np.load(work / tag / f"{net}_{frame}.terms.npz")
        p = base["persistence"]
        rel, lo, hi = paired_ratio_ci(t["mse_num"], t["mse_den"], *p["mse"])
        cv_rel = paired_ratio_ci(*base["cv"]["mse"], *p["mse"])[0]
        extrap_rel = paired_ratio_ci(*base["extrapolation"]["mse"], *p["mse"])[0]
        rows.append({
            "variant": tag, "net": net, "frame": frame, "steps": int(t["steps"]), "train_s": float(t["train_s"]),
            "mse_rel_persistence": rel, "ci95": [lo, hi], "cv_rel_persistence": cv_rel,
            "extrapolation_rel_persistence": extrap_rel,
            "mse": float(t["mse_num"].sum() / t["mse_den"].sum()),
            "ssim": float(t["ssim_num"].sum() / t["ssim_den"].sum()),
            "static_iou": float(t["static_iou_num"].sum() / max(t["static_iou_den"].sum(), 1)),
            "persistence_static_iou": float(p["static_iou"][0].sum() / max(p["static_iou"][1].sum(), 1)),
        })
    out = Path(args.out) if args.out else work / ("ablation_partial.json" if args.report_only else "ablation.json")
    out.write_text(json.dumps({"variants": variants, "rows": rows, "wall_s": wall}, indent=1) + "\n")
    print(f"{len(jobs)} trainings in {wall:.0f} s ({args.jobs} at a time, 1 thread each); figures in {out}")
    print("| variant | net | frame | steps | train s | MSE / persistence [95% CI] | cv / pers. | extrap. / pers. | SSIM | static IoU (pers.) |")
    print("|---|---|---|---:|---:|---|---:|---:|---:|---|")
    for r in rows:
        print(f"| {r['variant']} | {r['net']} | {r['frame']} | {r['steps']} | {r['train_s']:.0f} | "
              f"{r['mse_rel_persistence']:.3f} [{r['ci95'][0]:.3f}, {r['ci95'][1]:.3f}] | {r['cv_rel_persistence']:.3f} | {r['extrapolation_rel_persistence']:.3f} | "
              f"{r['ssim']:.3f} | {r['static_iou']:.2f} ({r['persistence_static_iou']:.2f}) |")


if __name__ == "__main__":
    main()
