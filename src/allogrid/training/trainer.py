"""The training loop: data, optimiser, schedule, checkpoints, resume, logs, final model.

Resume is exact: a checkpoint holds the weights, Adam's moments, the LR schedule, the
method's random generator and the position in the epoch's permutation (which is itself a
function of the seed and the epoch), so a run killed at any point and rerun ends with the
same weights as a run never interrupted.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from allogrid.atomic import atomic_path, write_text_atomic
from allogrid.errors import AllogridError
from allogrid.models import registry
from allogrid.models.predict import MODEL_FORMAT
from allogrid.progress import progress
from allogrid.training import distributed
from allogrid.training.devices import amp_enabled, autocast, resolve_device, set_threads
from allogrid.training.methods import create_method

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = 1
# keys of models.<net> that the trainer consumes; the rest go to the network or its method
TRAINER_KEYS = ("input_size", "lr", "batch_size", "epochs")


@dataclass
class Job:
    net: str
    frame: str
    params: dict[str, Any]
    data_dir: Path
    out_dir: Path
    device: str | None = None  # None: train.device

    @property
    def train(self) -> dict[str, Any]:
        return self.params["train"]


def load_windows(path: Path, frames: int, size: int) -> np.ndarray:
    """mmap a (N, T, 3, size, size) uint8 array and check it against the parameters."""
    if not path.is_file():
        raise AllogridError(f"training data not found: {path} (expected the sequences stage's "
                            f"train_<size>.npy, uint8 (N, T, 3, {size}, {size}))")
    arr = np.load(path, mmap_mode="r")
    if arr.dtype != np.uint8 or arr.ndim != 5 or arr.shape[2] != 3 or arr.shape[3:] != (size, size):
        raise AllogridError(f"{path}: expected uint8 (N, T, 3, {size}, {size}), got {arr.dtype} {arr.shape}")
    if arr.shape[1] < frames:
        raise AllogridError(f"{path}: windows have {arr.shape[1]} frames, sequence.frames_in + frames_out = {frames}")
    if arr.shape[0] < 1:
        raise AllogridError(f"{path}: no training windows")
    return arr


def split_rows(n: int, val_fraction: float, max_train: int) -> tuple[np.ndarray, np.ndarray]:
    """Validation = the last windows (the last scenes: neighbouring windows of one scene are
    correlated, so a random split would leak); training = the first, capped at max_train."""
    n_val = min(max(1, round(n * val_fraction)), n - 1) if (val_fraction > 0 and n >= 2) else 0
    train = np.arange(n - n_val)
    if max_train > 0:
        train = train[:max_train]
    return train, np.arange(n - n_val, n)


def lr_lambda(schedule: str, total: int, warmup: float):
    warm = int(round(warmup * total))

    def f(step: int) -> float:
        if step < warm:
            return (step + 1) / warm
        if schedule == "constant":
            return 1.0
        progress_ = (step - warm) / max(total - warm, 1)
        return 0.5 * (1.0 + math.cos(math.pi * min(progress_, 1.0)))

    return f


def fingerprint(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def file_sha256(path: Path, chunk: int = 1 << 24) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def _batch(arr: np.ndarray, rows: np.ndarray, frames: int, device: torch.device) -> torch.Tensor:
    order = np.argsort(rows)  # mmap reads in file order, then back to the sampled order
    x = np.asarray(arr[rows[order], :frames])[np.argsort(order)]
    return torch.from_numpy(x).to(device).float().div_(255.0)


def write_dvclive(dvclive_dir: Path, history: list[dict[str, float]]) -> None:
    """Rewrite the DVCLive logs from the whole history, so a resumed run logs each epoch once."""
    from dvclive import Live

    with Live(dir=str(dvclive_dir), resume=False, save_dvc_exp=False, dvcyaml=None, report=None) as live:
        for row in history:
            for key in ("train/loss", "val/loss", "val/mse", "val/mse_persistence", "lr"):
                if key in row:
                    live.log_metric(key, row[key])
            live.next_step()


def run(job: Job) -> dict[str, Any]:
    params, train = job.params, job.train
    seq = params["sequence"]
    fin, fout = seq["frames_in"], seq["frames_out"]
    if not registry.is_trainable(job.net):
        raise AllogridError(f"{job.net} is a baseline: it needs no training (evaluate it directly)")
    if job.net not in params["models"]:
        raise AllogridError(f"params: models.{job.net} missing (the block of the network to train)")
    block = dict(params["models"][job.net])
    size, lr, batch_size = block["input_size"], block["lr"], block["batch_size"]
    epochs = block.get("epochs", train["epochs"])
    rest = {k: v for k, v in block.items() if k not in TRAINER_KEYS}
    net_cfg, method_cfg = registry.split_config(job.net, rest)

    set_threads(train.get("threads", 0))
    torch.use_deterministic_algorithms(True, warn_only=True)
    device_name = job.device or train["device"]
    device = resolve_device(device_name)
    world = distributed.init_from_env(device.type)
    if world.size > 1:
        device = resolve_device(device_name, world.local_rank)
    if batch_size % world.size:
        raise AllogridError(f"models.{job.net}.batch_size = {batch_size} must be divisible by the {world.size} processes")
    use_amp = amp_enabled(train.get("amp", "auto"), device)

    arr = load_windows(job.data_dir / job.frame / f"train_{size}.npy", fin + fout, size)
    train_rows, val_rows = split_rows(arr.shape[0], train.get("val_fraction", 0.1), train.get("max_train_sequences", 0))
    global_batch = min(batch_size, len(train_rows))
    global_batch -= global_batch % world.size
    if global_batch < 1:
        raise AllogridError(f"{len(train_rows)} training windows cannot be shared by {world.size} processes")
    steps_per_epoch = len(train_rows) // global_batch
    total_steps = epochs * steps_per_epoch
    seed = train["seed"]

    torch.manual_seed(seed)
    model = registry.create(job.net, frames_in=fin, frames_out=fout, **net_cfg).to(device)
    wrapped = distributed.wrap(model, world, device)
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lr_lambda(train.get("lr_schedule", "constant"), total_steps, train.get("warmup_frac", 0.0)))
    method = create_method(job.net, wrapped, fin, fout, total_steps, **method_cfg)
    method.rank, method.world = world.rank, world.size
    generator = torch.Generator().manual_seed(seed + 1)

    config = {
        "net": job.net, "frame": job.frame, "frames_in": fin, "frames_out": fout, "input_size": size,
        "lr": lr, "batch_size": global_batch, "epochs": epochs, "net_config": net_cfg, "method_config": method_cfg,
        "train": {k: train.get(k) for k in ("seed", "amp", "lr_schedule", "warmup_frac", "val_fraction",
                                            "max_train_sequences")},
        "amp": use_amp, "data_shape": list(arr.shape), "n_train": len(train_rows), "n_val": len(val_rows),
        # new grids of the same shape must not resume an old run's checkpoint
        "data_sha256": file_sha256(job.data_dir / job.frame / f"train_{size}.npy"),
    }
    tag = fingerprint(config)
    ckpt_path = job.out_dir / "checkpoint.pt"
    state = {"epoch": 0, "step_in_epoch": 0, "step": 0, "history": [], "elapsed_s": 0.0, "loss_sum": 0.0}
    if ckpt_path.is_file():
        ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        if ckpt.get("format") == CHECKPOINT_FORMAT and ckpt.get("fingerprint") == tag:
            model.load_state_dict(ckpt["model"])
            optimizer.load_state_dict(ckpt["optimizer"])
            scheduler.load_state_dict(ckpt["scheduler"])
            generator.set_state(ckpt["generator"])
            torch.set_rng_state(ckpt["torch_rng"])
            state = ckpt["state"]
            log.info("resuming %s_%s from %s (epoch %d, step %d)", job.net, job.frame, ckpt_path,
                     state["epoch"], state["step"])
        else:
            log.warning("%s belongs to another configuration; starting afresh", ckpt_path)

    def save_checkpoint() -> None:
        if not world.is_main:
            return
        blob = {"format": CHECKPOINT_FORMAT, "fingerprint": tag, "model": model.state_dict(),
                "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(),
                "generator": generator.get_state(), "torch_rng": torch.get_rng_state(), "state": state}
        with atomic_path(ckpt_path) as tmp:
            torch.save(blob, tmp)

    job.out_dir.mkdir(parents=True, exist_ok=True)
    ckpt_every = train.get("checkpoint_steps", 0)
    log.info("training %s on %s frames: %d train / %d val windows of %d px, %d epochs x %d steps, batch %d, "
             "device %s%s, %d process(es)", job.net, job.frame, len(train_rows), len(val_rows), size, epochs,
             steps_per_epoch, global_batch, device, " bf16" if use_amp else "", world.size)
    bar = progress(total=total_steps, initial=state["step"], desc=f"{job.net}_{job.frame}", unit="step",
                   disable=None if world.is_main else True)
    started = time.perf_counter() - state["elapsed_s"]
    while state["epoch"] < epochs:
        epoch = state["epoch"]
        perm = train_rows[torch.randperm(len(train_rows), generator=torch.Generator().manual_seed(seed * 100_003 + epoch)).numpy()]
        wrapped.train()
        for s in range(state["step_in_epoch"], steps_per_epoch):
            rows = perm[s * global_batch:(s + 1) * global_batch][world.rank::world.size]
            frames = _batch(arr, rows, fin + fout, device)
            with autocast(device, use_amp):
                logs = method.train_step(frames, state["step"], optimizer, generator)
            scheduler.step()
            if not math.isfinite(logs["loss"]):
                raise AllogridError(f"{job.net}_{job.frame}: loss became {logs['loss']} at step {state['step']}; "
                                    f"lower models.{job.net}.lr")
            state["loss_sum"] += logs["loss"]
            state["step"] += 1
            state["step_in_epoch"] = s + 1
            state["elapsed_s"] = time.perf_counter() - started
            bar.update(1)
            bar.set_postfix(loss=f"{logs['loss']:.4f}")
            if ckpt_every and state["step"] % ckpt_every == 0 and s + 1 < steps_per_epoch:
                save_checkpoint()
        row = {"epoch": epoch + 1, "step": state["step"], "train/loss": state["loss_sum"] / steps_per_epoch,
               "lr": scheduler.get_last_lr()[0]}
        if world.is_main and len(val_rows):
            wrapped.eval()
            vals = []
            for start in range(0, len(val_rows), global_batch):
                with autocast(device, use_amp):
                    vals.append((method.evaluate(_batch(arr, val_rows[start:start + global_batch], fin + fout, device)),
                                 len(val_rows[start:start + global_batch])))
            for key in ("loss", "mse", "mse_persistence"):
                row[f"val/{key}"] = sum(v[key] * n for v, n in vals) / len(val_rows)
        state["elapsed_s"] = time.perf_counter() - started
        row["elapsed_s"] = state["elapsed_s"]
        state["history"].append(row)
        state.update(epoch=epoch + 1, step_in_epoch=0, loss_sum=0.0)
        save_checkpoint()
        if world.is_main:
            log.info("%s_%s epoch %d/%d: %s", job.net, job.frame, epoch + 1, epochs,
                     ", ".join(f"{k}={v:.5g}" for k, v in row.items() if "/" in k))
            write_dvclive(job.out_dir / "dvclive", state["history"])
    bar.close()

    summary = {"config": config, "device": str(device), "processes": world.size,
               "threads": torch.get_num_threads(), "torch": torch.__version__,
               "wall_time_s": state["elapsed_s"], "steps": state["step"], "history": state["history"],
               "final": state["history"][-1] if state["history"] else {}}
    if world.is_main:
        blob = {"format": MODEL_FORMAT, "net": job.net, "frame": job.frame, "frames_in": fin, "frames_out": fout,
                "input_size": size, "net_config": net_cfg,
                "state_dict": {k: v.detach().float().cpu() for k, v in model.state_dict().items()}}
        with atomic_path(job.out_dir / "model.pt") as tmp:
            torch.save(blob, tmp)
        write_text_atomic(job.out_dir / "train.json", json.dumps(summary, indent=2) + "\n")
        # also when a finished run is resumed from its last checkpoint and trains no epoch
        write_dvclive(job.out_dir / "dvclive", state["history"])
        # the checkpoint only serves an interrupted run; a finished one must not be resumed
        ckpt_path.unlink(missing_ok=True)
        log.info("wrote %s (%.1f s)", job.out_dir / "model.pt", state["elapsed_s"])
    distributed.barrier(world)
    distributed.shutdown(world)
    return summary
