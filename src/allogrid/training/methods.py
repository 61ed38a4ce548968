"""How each network is trained (OpenSTL's "method"), separate from the network itself.

A method turns a batch of whole sequences (B, frames_in + frames_out, 3, H, W) into one
optimiser update (two for LMC-Memory) with the network's own loss terms weighted per
channel as in the paper (Eq. 1, Sec. IV-B). ``net`` may be wrapped in DDP: every call goes
through ``net(...)`` so that gradients are synchronised. ``velocity`` is the filter's at the
last input frame of each window, (B, 2, H, W) pixels per frame, for networks whose residual
head starts from the filter's extrapolation (``None`` for the others).
"""

from __future__ import annotations

import torch
from torch import nn

from allogrid.errors import AllogridError
from allogrid.training.losses import channel_weighted, occupancy_mse
from allogrid.training.schedules import reverse_sampling_mask, reverse_sampling_probs

_METHODS: dict[str, type[Method]] = {}


def method_for(name: str):
    def deco(cls):
        _METHODS[name] = cls
        return cls
    return deco


class Method:
    # keys of models.<net> that belong to the method but do not change what it computes
    common_keys = ("input_size", "lr", "batch_size")

    def __init__(self, net: nn.Module, frames_in: int, frames_out: int, total_steps: int,
                 alpha: float, beta: float, dynamic_weight: float = 1.0, **extra):
        self.net, self.frames_in, self.frames_out = net, frames_in, frames_out
        # evaluation bypasses DDP: it runs on rank 0 only and must not wait for the others
        self.module = getattr(net, "module", net)
        # under DDP each rank holds rows rank::world of the global batch; random draws are
        # made for the global batch and sliced, so one process and N give the same updates
        self.rank, self.world = 0, 1
        self.total_steps = max(int(total_steps), 1)
        self.alpha, self.beta = alpha, beta
        self.dynamic_weight = dynamic_weight
        unknown = set(extra) - set(self.common_keys)
        if unknown:
            raise AllogridError(f"unexpected keys {sorted(unknown)} for the {type(self).__name__} method")

    def weighted(self, kind: str, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """The training loss term of Eq. 1 (with the profile's dynamic-channel weight)."""
        return channel_weighted(kind, pred, target, self.alpha, self.beta, self.dynamic_weight)

    def optimize(self, loss: torch.Tensor, optimizer: torch.optim.Optimizer) -> None:
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    def train_step(self, frames: torch.Tensor, step: int, optimizer, generator: torch.Generator,
                   velocity: torch.Tensor | None = None) -> dict[str, float]:
        raise NotImplementedError

    @torch.no_grad()
    def evaluate(self, frames: torch.Tensor, velocity: torch.Tensor | None = None) -> dict[str, float]:
        """Validation on the task itself: predict frames_out from frames_in."""
        target = frames[:, self.frames_in:]
        pred = self.module(frames[:, :self.frames_in], velocity).float().clamp(0, 1)
        last = frames[:, self.frames_in - 1:self.frames_in]
        return {
            "loss": float(channel_weighted("l2", pred, target, self.alpha, self.beta)),
            "mse": float(occupancy_mse(pred, target)),
            "mse_persistence": float(occupancy_mse(last.expand_as(target), target)),
        }


@method_for("predrnn")
class PredRNNMethod(Method):
    def __init__(self, net, frames_in, frames_out, total_steps, alpha, beta, decouple_beta: float = 0.1,
                 rss: bool = True, rss_start: float = 0.3125, rss_end: float = 0.625,
                 rss_exp: float = 0.0625, **extra):
        super().__init__(net, frames_in, frames_out, total_steps, alpha, beta, **extra)
        self.decouple_beta = decouple_beta
        self.rss, self.rss_start, self.rss_end, self.rss_exp = rss, rss_start, rss_end, rss_exp

    def mask(self, batch: int, step: int, generator: torch.Generator) -> torch.Tensor:
        if self.rss:
            r_eta, eta = reverse_sampling_probs(step, self.total_steps, self.rss_start, self.rss_end, self.rss_exp)
        else:
            r_eta, eta = 1.0, 0.0
        return reverse_sampling_mask(batch, self.frames_in, self.frames_out, r_eta, eta, generator)

    def loss(self, frames, step, generator, velocity=None):
        mask = self.mask(frames.shape[0] * self.world, step, generator)[self.rank::self.world].to(frames.device)
        pred, decouple = self.net(frames, velocity, entry="rollout", mask=mask)
        l2 = self.weighted("l2", pred, frames[:, 1:])
        return l2 + self.decouple_beta * decouple, {"l2": float(l2.detach()), "decouple": float(decouple.detach())}

    def train_step(self, frames, step, optimizer, generator, velocity=None):
        loss, logs = self.loss(frames, step, generator, velocity)
        self.optimize(loss, optimizer)
        return {"loss": float(loss.detach()), **logs}


@method_for("prednet")
class PredNetMethod(Method):
    def __init__(self, net, frames_in, frames_out, total_steps, alpha, beta, extrapolate: bool = True,
                 loss: str = "l1", **extra):
        super().__init__(net, frames_in, frames_out, total_steps, alpha, beta, **extra)
        self.extrapolate = extrapolate
        if loss not in ("l1", "l2"):
            raise AllogridError(f"models.prednet.loss must be l1 or l2, got {loss!r}")
        # the paper (and the original) train on the L1 layer-0 error; its optimum is the
        # median, which on a sparse grid is "nothing moved": a residual PredNet trained on L1
        # stays at persistence, on L2 it learns the motion (docs/models.md)
        self.loss_kind = loss

    def train_step(self, frames, step, optimizer, generator, velocity=None):
        # extrapolate: past the inputs the network is fed its own predictions, as in the
        # original's extrapolation fine-tuning (Lotter et al., kitti_extrap_finetune)
        start = self.frames_in if self.extrapolate else frames.shape[1]
        pred = self.net(frames, velocity, entry="rollout", extrap_start=start)
        # layer-0 error only, time weight 0 at t = 0 where nothing can be predicted (Sec. 3)
        loss = self.weighted(self.loss_kind, pred[:, 1:], frames[:, 1:])
        self.optimize(loss, optimizer)
        return {"loss": float(loss.detach())}


@method_for("lmc")
class LMCMethod(Method):
    def __init__(self, net, frames_in, frames_out, total_steps, alpha, beta, long_len: int | None = None,
                 l1_weight: float = 1.0, **extra):
        super().__init__(net, frames_in, frames_out, total_steps, alpha, beta, **extra)
        # paper: L1 + L2. On sparse grids the L1 term pulls every uncertain cell to its median,
        # 0, and on tiny networks it wins (docs/models.md); the default profile weakens it
        self.l1_weight = l1_weight
        self.long_len = long_len or frames_in + frames_out
        if not 3 <= self.long_len <= frames_in + frames_out:
            raise AllogridError(f"models.lmc.long_len must be in [3, {frames_in + frames_out}], got {self.long_len}")

    def _loss(self, pred, target):
        return self.l1_weight * self.weighted("l1", pred, target) + self.weighted("l2", pred, target)

    def train_step(self, frames, step, optimizer, generator, velocity=None):
        total = frames.shape[1]
        short = frames[:, :self.frames_in]
        out_len = self.frames_out
        start = int(torch.randint(0, total - self.long_len + 1, (1,), generator=generator))
        long = frames[:, start:start + self.long_len]
        target = frames[:, self.frames_in:self.frames_in + out_len]
        # phase 1 writes the memory from the long clip; phase 2 learns to recall it from the inputs
        loss1 = self._loss(self.net(short, velocity, entry="predict", context_clip=long, out_len=out_len, phase=1), target)
        self.optimize(loss1, optimizer)
        loss2 = self._loss(self.net(short, velocity, entry="predict", context_clip=short, out_len=out_len, phase=2), target)
        self.optimize(loss2, optimizer)
        return {"loss": float(loss1.detach() + loss2.detach()), "phase1": float(loss1.detach()), "phase2": float(loss2.detach())}


class OutputsMethod(Method):
    """The method of a network that has none of its own: Eq. 1 (L2 terms) on the frames it
    predicts from the inputs, one update a batch. alpha and beta default to PredRNN's and
    LMC-Memory's 0.2 and 0.8."""

    def __init__(self, net, frames_in, frames_out, total_steps, alpha: float = 0.2, beta: float = 0.8, **extra):
        super().__init__(net, frames_in, frames_out, total_steps, alpha, beta, **extra)

    def train_step(self, frames, step, optimizer, generator, velocity=None):
        pred = self.net(frames[:, :self.frames_in], velocity)
        loss = self.weighted("l2", pred, frames[:, self.frames_in:self.frames_in + self.frames_out])
        self.optimize(loss, optimizer)
        return {"loss": float(loss.detach())}


def create_method(name: str, net: nn.Module, frames_in: int, frames_out: int, total_steps: int, **cfg) -> Method:
    """The training method registered for network ``name`` (``@method_for``), else :class:`OutputsMethod`."""
    return _METHODS.get(name, OutputsMethod)(net, frames_in, frames_out, total_steps, **cfg)
