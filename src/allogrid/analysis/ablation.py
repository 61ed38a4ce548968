"""Ablation of the training levers: every variant, network and frame kind, trained on the
run's own sequences and scored on its held-out test windows.

A variant is a name and a mapping of dotted params keys to override (``models.*.key`` sets
the key in every network's block, not in ``models.head``). Each (variant, net, frame) trains in its own process on
one thread (as the workflow's train rule does), into ``<work>/<variant>/<net>_<frame>/``,
then is scored beside persistence, constant velocity and the filter's extrapolation: MSE
relative to persistence's with a paired bootstrap 95 % interval over test windows, SSIM and
static IoU (LPIPS is left out: it does not move the ranking and costs a minute a model).
"""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from allogrid.analysis.run_files import SequencesFolder, baseline, paired_ratio_ci, predictor_terms
from allogrid.atomic import atomic_path
from allogrid.errors import AllogridError

METRICS = ("mse", "ssim", "static_iou")


def override(params: dict, changes: dict) -> dict:
    out = copy.deepcopy(params)
    for dotted, value in changes.items():
        keys = dotted.split(".")
        targets = [out]
        for k in keys[:-1]:
            try:
                # `models.*` is every network's block, not the shared head
                targets = [t[n] for t in targets for n in (t if k == "*" else [k]) if not (k == "*" and n == "head")]
            except (KeyError, TypeError):
                raise AllogridError(f"variant key {dotted!r}: the params have no {k!r} there") from None
        for t in targets:
            t[keys[-1]] = value
    return out


def train_and_score(params: dict, sequences_dir: Path, work: Path, tag: str, net: str, frame: str) -> None:
    """One (variant, net, frame): train it, write its per-window terms beside its model."""
    import numpy as np
    import torch

    from allogrid.models.predict import load_predictor
    from allogrid.training.trainer import Job, run

    torch.set_num_threads(1)
    params["train"]["threads"] = 1
    out_dir = work / tag
    t0 = time.perf_counter()
    summary = run(Job(net, frame, params, sequences_dir / frame, out_dir / f"{net}_{frame}", device="cpu"))
    train_s = time.perf_counter() - t0
    folder = SequencesFolder.open(sequences_dir, frame)
    predictor = load_predictor(net, frame, models_dir=out_dir, device="cpu",
                               frames_in=folder.frames_in, frames_out=folder.frames_out)
    terms = predictor_terms(predictor, folder, "test", predictor.input_size, metrics=METRICS)
    # atomic: --report-only takes any terms file present for a finished job
    with atomic_path(out_dir / f"{net}_{frame}.terms.npz") as tmp, open(tmp, "wb") as f:
        np.savez(f, **{f"{m}_{k}": v[i] for m, v in terms.items() for i, k in enumerate(("num", "den"))},
                 train_s=train_s, steps=summary["steps"])


def launch_all(jobs, params_argv: list[str], sequences_dir: Path, work: Path, variants: dict, parallel: int):
    """Each job in a child `allogrid ablate --child` on one thread; their return codes."""
    env = {**os.environ, "ALLOGRID_NO_PROGRESS": "1", "OMP_NUM_THREADS": "1"}

    def launch(job):
        tag, net, frame = job
        cmd = [sys.executable, "-m", "allogrid.cli", "ablate", *params_argv, "--sequences", str(sequences_dir),
               "--work", str(work), "--child", tag, net, frame, json.dumps(variants[tag])]
        r = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if r.returncode:
            print(f"{tag} {net} {frame} failed:\n{r.stderr[-3000:]}", file=sys.stderr)
        return job, r.returncode

    with ThreadPoolExecutor(parallel) as pool:
        return list(pool.map(launch, jobs))


def row(params: dict, variants: dict, job, sequences_dir: Path, work: Path, cache: dict) -> dict:
    import numpy as np

    tag, net, frame = job
    size = override(params, variants[tag])["models"][net]["input_size"]
    folder = SequencesFolder.open(sequences_dir, frame)
    if (frame, size) not in cache:
        cache[frame, size] = {name: predictor_terms(baseline(name, folder), folder, "test", size, metrics=METRICS)
                              for name in ("persistence", "cv", "extrapolation")}
    base, t = cache[frame, size], np.load(work / tag / f"{net}_{frame}.terms.npz")
    p = base["persistence"]
    rel, lo, hi = paired_ratio_ci(t["mse_num"], t["mse_den"], *p["mse"])
    return {
        "variant": tag, "net": net, "frame": frame, "steps": int(t["steps"]), "train_s": float(t["train_s"]),
        "mse_rel_persistence": rel, "ci95": [lo, hi],
        "cv_rel_persistence": paired_ratio_ci(*base["cv"]["mse"], *p["mse"])[0],
        "extrapolation_rel_persistence": paired_ratio_ci(*base["extrapolation"]["mse"], *p["mse"])[0],
        "mse": float(t["mse_num"].sum() / t["mse_den"].sum()),
        "ssim": float(t["ssim_num"].sum() / t["ssim_den"].sum()),
        "static_iou": float(t["static_iou_num"].sum() / max(t["static_iou_den"].sum(), 1)),
        "persistence_static_iou": float(p["static_iou"][0].sum() / max(p["static_iou"][1].sum(), 1)),
    }


def table(rows: list[dict]) -> list[str]:
    lines = ["| variant | net | frame | steps | train s | MSE / persistence [95% CI] | cv / pers. | extrap. / pers. "
             "| SSIM | static IoU (pers.) |", "|---|---|---|---:|---:|---|---:|---:|---:|---|"]
    for r in rows:
        lines.append(f"| {r['variant']} | {r['net']} | {r['frame']} | {r['steps']} | {r['train_s']:.0f} | "
                     f"{r['mse_rel_persistence']:.3f} [{r['ci95'][0]:.3f}, {r['ci95'][1]:.3f}] | "
                     f"{r['cv_rel_persistence']:.3f} | {r['extrapolation_rel_persistence']:.3f} | "
                     f"{r['ssim']:.3f} | {r['static_iou']:.2f} ({r['persistence_static_iou']:.2f}) |")
    return lines
