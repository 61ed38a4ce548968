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

from allogrid.atomic import write_text_atomic
from allogrid.devices import resolve_device
from allogrid.errors import AllogridError
from allogrid.models import registry
from allogrid.models.predict import MODEL_FORMAT
from allogrid.npy import NpyRows
from allogrid.params import model_epochs
from allogrid.progress import progress
from allogrid.torch_files import save_atomic
from allogrid.training import distributed
from allogrid.training.compute import (
    amp_enabled,
    autocast,
    set_threads,
    to_channels_last,
)
from allogrid.training.live_log import write_dvclive
from allogrid.training.methods import create_method

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = 1
# keys of models.<net> that the trainer consumes; the rest go to the network or its method
# `module`: where a network outside the package is registered (allogrid.models.registry)
TRAINER_KEYS = ("input_size", "lr", "batch_size", "epochs", "keep", "module")
KEEP_CHOICES = ("last", "best_val")


@dataclass
class Job:
    net: str
    frame: str
    params: dict[str, Any]
    sequences_dir: Path  # this frame's sequences folder (resources/sequences/<frame>)
    out_dir: Path
    device: str | None = None  # None: train.device

    @property
    def train(self) -> dict[str, Any]:
        return self.params["train"]


def load_windows(path: Path, frames: int, size: int) -> NpyRows:
    """The (N, T, 3, size, size) uint8 windows of ``path``, checked against the parameters, as
    an ``allogrid.npy.NpyRows``: a batch's rows are read with plain reads. Through a memory
    map every row an epoch had read stayed mapped, so the training's resident memory (and a
    job's memory limit) grew towards the whole file: 16 GB at the paper's 4,250 windows."""
    arr = NpyRows(path, f"the sequences stage's train_<size>.npy, uint8 (N, T, 3, {size}, {size}), "
                        "written by `allogrid sequences`")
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


def _batch(arr: NpyRows, rows: np.ndarray, frames: int, device: torch.device) -> torch.Tensor:
    order = np.argsort(rows)  # read in file order, then back to the sampled order
    x = arr[rows[order], :frames][np.argsort(order)]
    return torch.from_numpy(x).to(device).float().div_(255.0)


def _velocity_batch(velocity: np.ndarray | None, rows: np.ndarray, device: torch.device) -> torch.Tensor | None:
    """The filter's velocity at the last input frame of the batch's windows (networks that need it)."""
    return None if velocity is None else torch.from_numpy(velocity[rows]).to(device)


@dataclass
class Session:
    """Everything one training run holds: data, network, optimiser, schedule, method, place."""

    job: Job
    arr: NpyRows
    train_rows: np.ndarray
    val_rows: np.ndarray
    global_batch: int
    steps_per_epoch: int
    epochs: int
    frames: int
    model: torch.nn.Module
    wrapped: torch.nn.Module
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LRScheduler
    method: Any
    generator: torch.Generator
    device: torch.device
    world: Any
    use_amp: bool
    config: dict[str, Any]
    net_cfg: dict[str, Any]
    seed: int
    keep: str = "last"
    # the weights of the epoch with the lowest validation MSE so far (keep: best_val), on the CPU
    best_weights: dict[str, torch.Tensor] | None = None
    # (N, 2, S, S) pixels per frame at each window's last input frame, for a network whose
    # residual head starts from the filter's extrapolation; None for the others
    velocity: np.ndarray | None = None
    channels_last: bool = False

    @property
    def ckpt_path(self) -> Path:
        return self.job.out_dir / "checkpoint.pt"

    @property
    def total_steps(self) -> int:
        return self.epochs * self.steps_per_epoch


def fresh_state() -> dict[str, Any]:
    return {"epoch": 0, "step_in_epoch": 0, "step": 0, "history": [], "elapsed_s": 0.0, "loss_sum": 0.0,
            "best_epoch": None, "best_val_mse": None}


def network_block(job: Job) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """models.<net> split three ways: trainer keys, network constructor keys, method keys."""
    params = job.params
    registry.import_modules(params)
    if not registry.is_trainable(job.net):
        raise AllogridError(f"{job.net} is a baseline: it needs no training (evaluate it directly)")
    block = registry.block_with_head(params, job.net)
    trainer = {"input_size": block["input_size"], "lr": block["lr"], "batch_size": block["batch_size"],
               "epochs": model_epochs(params, job.net), "keep": block.get("keep", "last")}
    if trainer["keep"] not in KEEP_CHOICES:
        raise AllogridError(f"models.{job.net}.keep must be one of {list(KEEP_CHOICES)}, got {trainer['keep']!r}")
    rest = {k: v for k, v in block.items() if k not in TRAINER_KEYS}
    net_cfg, method_cfg = registry.split_config(job.net, rest)
    return trainer, net_cfg, method_cfg


def place(job: Job, batch_size: int) -> tuple[torch.device, Any, bool]:
    """The run's device, its processes (DDP) and whether it trains in bf16."""
    train = job.train
    set_threads(train.get("threads", 0))
    torch.use_deterministic_algorithms(True, warn_only=True)
    device_name = job.device or train["device"]
    device = resolve_device(device_name, "train.device (or --device)", local_rank=0)
    world = distributed.init_from_env(device.type)
    if world.size > 1:
        device = resolve_device(device_name, "train.device (or --device)", local_rank=world.local_rank)
    if batch_size % world.size:
        raise AllogridError(f"models.{job.net}.batch_size = {batch_size} must be divisible by the {world.size} processes")
    return device, world, amp_enabled(train.get("amp", "auto"), device)


def training_windows(job: Job, size: int) -> tuple[Path, NpyRows]:
    """``train_<size>.npy`` of the job's sequences folder, refused unless its record says it
    is this frame kind, made for this run's horizon."""
    seq = job.params["sequence"]
    data_path = job.sequences_dir / f"train_{size}.npy"
    arr = load_windows(data_path, seq["frames_in"] + seq["frames_out"], size)
    # the windows' record says which frame kind they are: an ego model trained on allo
    # grids (a folder passed by mistake) would otherwise be trained and scored silently
    # (training reads no sequence.dt_s: the velocities are converted with the folder's own)
    from allogrid.sequences.files import check_meta_fits_run, read_meta

    meta = read_meta(job.sequences_dir, job.frame)
    check_meta_fits_run(meta, job.sequences_dir, seq, "train", arr.shape[1], "the params file", check_dt=False)
    return data_path, arr


def build_network(job: Job, net_cfg: dict[str, Any], size: int, device: torch.device) -> tuple[torch.nn.Module, bool]:
    """The network of ``models.<net>`` on ``device`` (torch's seed set first), and whether its
    convolution weights are channels-last."""
    seq = job.params["sequence"]
    torch.manual_seed(job.train["seed"])
    try:
        model = registry.create(job.net, frames_in=seq["frames_in"], frames_out=seq["frames_out"], **net_cfg).to(device)
    except ValueError as exc:  # a combination of network keys the constructor refuses
        raise AllogridError(f"models.{job.net} ({job.frame} frame): {exc}") from exc
    if size % model.size_multiple:
        raise AllogridError(f"models.{job.net}.input_size = {size} is not a multiple of {model.size_multiple}, "
                            f"which this network needs ({model.size_multiple_reason})")
    # train.channels_last: NHWC 2-D convolution weights, the activations following their
    # layout; the weights agree with an NCHW run's to float rounding only. Off in every
    # profile: on the CPUs measured its gain was within the noise between runs, and
    # LMC-Memory lost (docs/models.md, "Channels-last")
    channels_last = bool(job.train.get("channels_last", False))
    if channels_last:
        to_channels_last(model)
    return model, channels_last


def set_up(job: Job) -> Session:
    """Data, device, processes, network, optimiser, schedule and method of one run."""
    train, seq = job.train, job.params["sequence"]
    fin, fout = seq["frames_in"], seq["frames_out"]
    keys, net_cfg, method_cfg = network_block(job)
    size, batch_size = keys["input_size"], keys["batch_size"]

    device, world, use_amp = place(job, batch_size)
    data_path, arr = training_windows(job, size)
    train_rows, val_rows = split_rows(arr.shape[0], train.get("val_fraction", 0.1), train.get("max_train_sequences", 0))
    global_batch = min(batch_size, len(train_rows))
    global_batch -= global_batch % world.size
    if global_batch < 1:
        raise AllogridError(f"{len(train_rows)} training windows cannot be shared by {world.size} processes")
    steps_per_epoch = len(train_rows) // global_batch
    total_steps = keys["epochs"] * steps_per_epoch
    seed = train["seed"]

    model, channels_last = build_network(job, net_cfg, size, device)
    wrapped = distributed.wrap(model, world, device)
    optimizer = torch.optim.Adam(model.parameters(), lr=keys["lr"])
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lr_lambda(train.get("lr_schedule", "constant"), total_steps, train.get("warmup_frac", 0.0)))
    method = create_method(job.net, wrapped, fin, fout, total_steps, **method_cfg)
    method.rank, method.world = world.rank, world.size
    velocity, velocity_sha = None, None
    if model.needs_velocity:
        from allogrid.sequences.files import load_last_input_velocity, velocity_name

        velocity = load_last_input_velocity(job.sequences_dir, "train", size, fin, arr.shape, frame=job.frame)
        velocity_sha = file_sha256(job.sequences_dir / velocity_name("train", size))
    config = {
        "net": job.net, "frame": job.frame, "frames_in": fin, "frames_out": fout, "input_size": size,
        "lr": keys["lr"], "batch_size": global_batch, "epochs": keys["epochs"], "keep": keys["keep"],
        "net_config": net_cfg,
        "method_config": method_cfg,
        "train": {k: train.get(k) for k in ("seed", "amp", "lr_schedule", "warmup_frac", "val_fraction",
                                            "max_train_sequences")},
        "amp": use_amp, "data_shape": list(arr.shape), "n_train": len(train_rows), "n_val": len(val_rows),
        # new grids of the same shape must not resume an old run's checkpoint
        "data_sha256": file_sha256(data_path),
    }
    if velocity_sha is not None:
        config["velocity_sha256"] = velocity_sha
    return Session(job=job, arr=arr, train_rows=train_rows, val_rows=val_rows, global_batch=global_batch,
                   steps_per_epoch=steps_per_epoch, epochs=keys["epochs"], frames=fin + fout, model=model,
                   wrapped=wrapped, optimizer=optimizer, scheduler=scheduler, method=method,
                   generator=torch.Generator().manual_seed(seed + 1), device=device, world=world,
                   use_amp=use_amp, config=config, net_cfg=net_cfg, seed=seed, keep=keys["keep"],
                   velocity=velocity, channels_last=channels_last)


def resume(run_: Session) -> dict[str, Any]:
    """The state of an interrupted run of this very configuration, loaded into ``run_``; else a fresh one."""
    path, tag = run_.ckpt_path, fingerprint(run_.config)
    if not path.is_file():
        return fresh_state()
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - any damage: the checkpoint only saves time
        # a checkpoint is only a resume aid (the model is written separately, atomically), so
        # a damaged one costs the steps it held, not the run
        log.warning("%s is unreadable (%s: %s); starting afresh", path, type(exc).__name__, exc)
        return fresh_state()
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT or ckpt.get("fingerprint") != tag:
        log.warning("%s belongs to another configuration; starting afresh", path)
        return fresh_state()
    run_.model.load_state_dict(ckpt["model"])
    run_.optimizer.load_state_dict(ckpt["optimizer"])
    run_.scheduler.load_state_dict(ckpt["scheduler"])
    run_.generator.set_state(ckpt["generator"])
    torch.set_rng_state(ckpt["torch_rng"])
    run_.best_weights = ckpt.get("best_weights")
    state = ckpt["state"]
    log.info("resuming %s_%s from %s (epoch %d, step %d)", run_.job.net, run_.job.frame, path,
             state["epoch"], state["step"])
    return state


def save_checkpoint(run_: Session, state: dict[str, Any]) -> None:
    if not run_.world.is_main:
        return
    blob = {"format": CHECKPOINT_FORMAT, "fingerprint": fingerprint(run_.config), "model": run_.model.state_dict(),
            "optimizer": run_.optimizer.state_dict(), "scheduler": run_.scheduler.state_dict(),
            "generator": run_.generator.get_state(), "torch_rng": torch.get_rng_state(), "state": state,
            "best_weights": run_.best_weights}
    save_atomic(blob, run_.ckpt_path)


def epoch_order(run_: Session, epoch: int) -> np.ndarray:
    """The epoch's permutation of the training windows: a function of the seed and the epoch only."""
    gen = torch.Generator().manual_seed(run_.seed * 100_003 + epoch)
    return run_.train_rows[torch.randperm(len(run_.train_rows), generator=gen).numpy()]


def train_epoch(run_: Session, state: dict[str, Any], bar, started: float) -> None:
    """The rest of the current epoch's steps, from ``state['step_in_epoch']`` on."""
    job, world, gb = run_.job, run_.world, run_.global_batch
    perm = epoch_order(run_, state["epoch"])
    ckpt_every = job.train.get("checkpoint_steps", 0)
    run_.wrapped.train()
    for s in range(state["step_in_epoch"], run_.steps_per_epoch):
        rows = perm[s * gb:(s + 1) * gb][world.rank::world.size]
        frames = _batch(run_.arr, rows, run_.frames, run_.device)
        velocity = _velocity_batch(run_.velocity, rows, run_.device)
        with autocast(run_.device, run_.use_amp):
            logs = run_.method.train_step(frames, state["step"], run_.optimizer, run_.generator, velocity)
        run_.scheduler.step()
        if not math.isfinite(logs["loss"]):
            raise AllogridError(f"{job.net}_{job.frame}: loss became {logs['loss']} at step {state['step']}; "
                                f"lower models.{job.net}.lr")
        state["loss_sum"] += logs["loss"]
        state["step"] += 1
        state["step_in_epoch"] = s + 1
        state["elapsed_s"] = time.perf_counter() - started
        bar.update(1)
        bar.set_postfix(loss=f"{logs['loss']:.4f}")
        if ckpt_every and state["step"] % ckpt_every == 0 and s + 1 < run_.steps_per_epoch:
            save_checkpoint(run_, state)


def validate(run_: Session) -> dict[str, float]:
    """Loss, MSE and persistence's MSE on the held-out windows (the task itself: 10 in, 25 out)."""
    run_.wrapped.eval()
    vals = []
    for start in range(0, len(run_.val_rows), run_.global_batch):
        rows = run_.val_rows[start:start + run_.global_batch]
        with autocast(run_.device, run_.use_amp):
            frames = _batch(run_.arr, rows, run_.frames, run_.device)
            vals.append((run_.method.evaluate(frames, _velocity_batch(run_.velocity, rows, run_.device)), len(rows)))
    return {f"val/{key}": sum(v[key] * n for v, n in vals) / len(run_.val_rows)
            for key in ("loss", "mse", "mse_persistence")}


def remember_if_best(run_: Session, state: dict[str, Any], row: dict[str, float]) -> None:
    """keep: best_val: hold a copy of this epoch's weights if its validation MSE is the lowest yet.

    Model selection on the held-out windows, as the original PredNet (Keras ModelCheckpoint,
    save_best_only) and OpenSTL (its best checkpoint) do. The copy travels in the checkpoint,
    so a resumed run selects among the same epochs.
    """
    if run_.keep != "best_val" or "val/mse" not in row:
        return
    if state["best_val_mse"] is None or row["val/mse"] < state["best_val_mse"]:
        state.update(best_epoch=row["epoch"], best_val_mse=row["val/mse"])
        run_.best_weights = {k: v.detach().float().cpu().clone(memory_format=torch.contiguous_format)
                             for k, v in run_.model.state_dict().items()}


def save_model(run_: Session, state: dict[str, Any]) -> dict[str, Any]:
    """model.pt, train.json and the DVCLive logs; the checkpoint goes (a finished run is not resumed)."""
    job = run_.job
    # no times in train.json: both tools hash it as an output, so a training that gives the
    # same weights must give the same file, or Snakemake and DVC would rerun everything
    # downstream of an unchanged model (the time is in the log and in logs/benchmark/)
    history = [{k: v for k, v in row.items() if k != "elapsed_s"} for row in state["history"]]
    summary = {"config": run_.config, "device": str(run_.device), "processes": run_.world.size,
               "threads": torch.get_num_threads(), "channels_last": run_.channels_last, "torch": torch.__version__,
               "steps": state["step"], "history": history,
               "kept_epoch": (state.get("best_epoch") if run_.keep == "best_val" and run_.best_weights is not None
                              else len(history)),
               "final": history[-1] if history else {}}
    if not run_.world.is_main:
        return summary
    cfg = run_.config
    weights = run_.best_weights if run_.keep == "best_val" and run_.best_weights is not None else {
        k: v.detach().float().cpu().contiguous() for k, v in run_.model.state_dict().items()}
    blob = {"format": MODEL_FORMAT, "net": job.net, "frame": job.frame, "frames_in": cfg["frames_in"],
            "frames_out": cfg["frames_out"], "input_size": cfg["input_size"], "net_config": run_.net_cfg,
            "state_dict": weights}
    save_atomic(blob, job.out_dir / "model.pt")
    write_text_atomic(job.out_dir / "train.json", json.dumps(summary, indent=2) + "\n")
    # also when a finished run is resumed from its last checkpoint and trains no epoch
    write_dvclive(job.out_dir / "dvclive", state["history"])
    run_.ckpt_path.unlink(missing_ok=True)
    log.info("wrote %s (%.1f s)", job.out_dir / "model.pt", state["elapsed_s"])
    return summary


def run(job: Job) -> dict[str, Any]:
    """Train one network on one frame kind, resuming an interrupted run of the same configuration."""
    run_ = set_up(job)
    state = resume(run_)
    world = run_.world
    job.out_dir.mkdir(parents=True, exist_ok=True)
    log.info("training %s on %s frames: %d train / %d val windows of %d px, %d epochs x %d steps, batch %d, "
             "device %s%s%s, %d process(es)", job.net, job.frame, len(run_.train_rows), len(run_.val_rows),
             run_.config["input_size"], run_.epochs, run_.steps_per_epoch, run_.global_batch, run_.device,
             " bf16" if run_.use_amp else "", " channels-last" if run_.channels_last else "", world.size)
    bar = progress(total=run_.total_steps, initial=state["step"], desc=f"{job.net}_{job.frame}", unit="step",
                   disable=not world.is_main)
    started = time.perf_counter() - state["elapsed_s"]
    while state["epoch"] < run_.epochs:
        epoch = state["epoch"]
        train_epoch(run_, state, bar, started)
        row = {"epoch": epoch + 1, "step": state["step"], "train/loss": state["loss_sum"] / run_.steps_per_epoch,
               "lr": run_.scheduler.get_last_lr()[0]}
        if world.is_main and len(run_.val_rows):
            row.update(validate(run_))
            remember_if_best(run_, state, row)
        state["elapsed_s"] = time.perf_counter() - started
        row["elapsed_s"] = state["elapsed_s"]
        state["history"].append(row)
        state.update(epoch=epoch + 1, step_in_epoch=0, loss_sum=0.0)
        save_checkpoint(run_, state)
        if world.is_main:
            log.info("%s_%s epoch %d/%d: %s", job.net, job.frame, epoch + 1, run_.epochs,
                     ", ".join(f"{k}={v:.5g}" for k, v in row.items() if "/" in k))
            write_dvclive(job.out_dir / "dvclive", state["history"])
    bar.close()
    summary = save_model(run_, state)
    distributed.barrier(world)
    distributed.shutdown(world)
    return summary
