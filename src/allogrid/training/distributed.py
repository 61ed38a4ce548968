"""Multi-process data parallelism through torchrun (``torchrun --nproc-per-node N ...``).

torchrun sets RANK, WORLD_SIZE and LOCAL_RANK; without them training is single-process.
gloo serves CPUs (and the tests), nccl GPUs. ALLOGRID_DIST_TIMEOUT_S bounds how long a rank
waits for the others in the rendezvous and in each collective (torch's default otherwise:
30 minutes for gloo, 10 for nccl), so that a lost peer ends the job with an error.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from datetime import timedelta

import torch
import torch.distributed as dist

from allogrid.errors import AllogridError


@dataclass(frozen=True)
class World:
    rank: int = 0
    size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def init_from_env(device_type: str) -> World:
    size = int(os.environ.get("WORLD_SIZE", "1"))
    if size <= 1:
        return World()
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device_type == "cuda" else "gloo", timeout=_timeout())
    return World(rank=dist.get_rank(), size=dist.get_world_size(), local_rank=int(os.environ.get("LOCAL_RANK", "0")))


def _timeout() -> timedelta | None:
    raw = os.environ.get("ALLOGRID_DIST_TIMEOUT_S")
    if raw is None:
        return None
    try:
        seconds = float(raw)
    except ValueError:
        seconds = -1.0
    if not seconds > 0:
        raise AllogridError(f"ALLOGRID_DIST_TIMEOUT_S must be a positive number of seconds, got {raw!r}")
    return timedelta(seconds=seconds)


def wrap(model: torch.nn.Module, world: World, device: torch.device) -> torch.nn.Module:
    if world.size <= 1:
        return model
    ids = [device.index] if device.type == "cuda" else None
    # LMC-Memory's two phases each leave one motion encoder unused
    return torch.nn.parallel.DistributedDataParallel(model, device_ids=ids, find_unused_parameters=True)


def barrier(world: World) -> None:
    if world.size > 1:
        dist.barrier()


def shutdown(world: World) -> None:
    if world.size > 1 and dist.is_initialized():
        dist.destroy_process_group()
