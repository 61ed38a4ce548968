"""The checks every registered network passes, for one network by name.

``allogrid check-network NAME`` runs them on any registered network, inside the package or
outside it, so that a new network is known to build, predict the right shapes and train
before a workflow job finds out in its log; ``tests/test_models_networks.py`` runs them over
the whole registry. Each check is small (a 16 px toy sequence of moving boxes, the class's
``tiny_config``), so all of them take seconds on a CPU.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable

from allogrid.errors import AllogridError

# the toy windows' frames: few, and frames_in != frames_out so that a network that mixes
# them up is caught
FRAMES_IN, FRAMES_OUT = 3, 4


class NetworkCheckFailed(AllogridError):
    """A registered network failed one of :func:`run_checks`'s checks."""


def _fail(name: str, check: str, detail: str) -> NetworkCheckFailed:
    return NetworkCheckFailed(f"network {name!r} fails the check '{check}': {detail}")


def _toy_frames(n: int, t: int, size: int):
    import torch

    from allogrid.models.toy import moving_boxes

    return torch.from_numpy(moving_boxes(n, t, size, box_px=3, seed=0)).float() / 255


def _velocity(net, n: int, size: int):
    """The extra inputs a network reads after its frames: the filter's velocity at the last
    input frame (``needs_velocity``), or the ego's motion to each predicted frame
    (``needs_poses``: a small turn and drive, in the pixels and radians the evaluation gives)."""
    import torch

    if getattr(net, "needs_velocity", False):
        return (torch.full((n, 2, size, size), 0.5),)
    if getattr(net, "needs_poses", False):
        steps = torch.arange(1, net.frames_out + 1, dtype=torch.float32)[None, :, None]
        return (steps * torch.tensor([0.5, 0.25, 0.01]).expand(n, 1, 3),)
    return ()


def check_constructor(name: str, cls: type) -> str:
    """The registry builds every network as ``cls(frames_in=..., frames_out=..., **block)``."""
    params = inspect.signature(cls.__init__).parameters
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    missing = [k for k in ("frames_in", "frames_out") if k not in params and not takes_any]
    if missing:
        raise _fail(name, "constructor", f"{cls.__qualname__}.__init__ takes no {' or '.join(missing)}: every "
                    "network's constructor must accept the keyword arguments frames_in and frames_out (the "
                    "registry passes sequence.frames_in and sequence.frames_out), "
                    f"it is {cls.__qualname__}{inspect.signature(cls.__init__)}")
    return "its constructor takes frames_in and frames_out"


def _build(name: str):
    from allogrid.models import registry
    from allogrid.models.base import Network

    config = registry.tiny_config(name)
    try:
        net = registry.create(name, frames_in=FRAMES_IN, frames_out=FRAMES_OUT, **config)
    except AllogridError:
        raise
    except Exception as exc:
        raise _fail(name, "build", f"registry.create({name!r}, frames_in={FRAMES_IN}, frames_out={FRAMES_OUT}, "
                    f"**{config}) raised {type(exc).__name__}: {exc}") from exc
    if registry.is_trainable(name) and not isinstance(net, Network):
        raise _fail(name, "build", f"{type(net).__qualname__} is not a subclass of allogrid.models.base.Network "
                    "(its forward(inputs, velocity, entry=...) is how the trainer and DDP reach it)")
    return net


def _shape(name: str, check: str, net, inputs, extra) -> None:
    import torch

    try:
        out = net(inputs, *extra)
    except Exception as exc:
        raise _fail(name, check, f"forward of {tuple(inputs.shape)} raised {type(exc).__name__}: {exc}") from exc
    expected = (inputs.shape[0], FRAMES_OUT, *inputs.shape[2:])
    if not isinstance(out, torch.Tensor) or tuple(out.shape) != expected:
        got = tuple(out.shape) if isinstance(out, torch.Tensor) else type(out).__name__
        raise _fail(name, check, f"inputs {tuple(inputs.shape)} (B, T, 3, H, W) gave {got}, expected {expected} "
                    "(B, frames_out, 3, H, W)")
    if not torch.isfinite(out).all():
        raise _fail(name, check, "the prediction holds NaN or infinite values")


def _train_step(name: str, net, size: int) -> None:
    import numpy as np
    import torch

    from allogrid.training.methods import create_method

    method = create_method(name, net, FRAMES_IN, FRAMES_OUT, 10, alpha=0.2, beta=0.8)
    before = [p.detach().clone() for p in net.parameters()]
    if not before:
        raise _fail(name, "training step", "the network has no parameters to train")
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    try:
        loss = method.train_step(_toy_frames(2, FRAMES_IN + FRAMES_OUT, size), 0, opt,
                                 torch.Generator().manual_seed(0))["loss"]
    except Exception as exc:
        raise _fail(name, "training step", f"{type(method).__name__}.train_step raised "
                    f"{type(exc).__name__}: {exc}") from exc
    if not np.isfinite(loss):
        raise _fail(name, "training step", f"the loss is {loss}")
    if all(torch.equal(a, b) for a, b in zip(before, net.parameters(), strict=True)):
        raise _fail(name, "training step", "one step changed no weight (no gradient reached the parameters)")


def run_checks(name: str, report: Callable[[str], None] = lambda _line: None) -> list[str]:
    """Every check on the registered network ``name``, in order; each one passed is handed to
    ``report`` as it passes and returned. The first failure raises :class:`NetworkCheckFailed`
    naming the check and what was expected."""
    import torch

    from allogrid.models import registry

    passed: list[str] = []

    def ok(line: str) -> None:
        passed.append(line)
        report(line)

    ok(check_constructor(name, registry.network_class(name)))  # an unknown name: the registered ones
    net = _build(name)
    ok(f"builds from its tiny_config {registry.tiny_config(name)}")
    size = math.lcm(16, int(getattr(net, "size_multiple", 1) or 1))
    x = _toy_frames(2, FRAMES_IN, size)
    _shape(name, "forward shapes", net, x, _velocity(net, 2, size))
    ok(f"maps (2, {FRAMES_IN}, 3, {size}, {size}) to (2, {FRAMES_OUT}, 3, {size}, {size}), finite")
    if not registry.is_trainable(name):
        return passed
    _shape(name, "more input frames than frames_in", net, _toy_frames(1, FRAMES_IN + 2, size),
           _velocity(net, 1, size))
    ok(f"given {FRAMES_IN + 2} input frames, predicts from the last {FRAMES_IN}")
    with torch.enable_grad():
        _train_step(name, net, size)
    ok("one training step of its method: a finite loss, and the weights change")
    return passed
