"""``hold_static``: the residual head changes the dynamic and unknown channels only, so a
network's P(static) is its base's at every step, trained or not, in inference and in every
training entry point; the other channels still learn."""

from __future__ import annotations

import pytest
import torch

from allogrid.models import registry
from allogrid.models.base import STATIC_CHANNEL
from allogrid.models.toy import TINY_CONFIGS, moving_boxes
from allogrid.training.methods import create_method

NETS = ("predrnn", "prednet", "lmc")
torch.set_num_threads(1)


def _toy(n: int, seed: int, frames: int = 6, noisy_static: bool = True):
    x, v = moving_boxes(n, frames, 16, box_px=3, max_speed_px=1.0, seed=seed, with_velocity=True)
    x = torch.from_numpy(x).float() / 255
    if noisy_static:
        # static evidence that differs from cell to cell and frame to frame, so that a network
        # that touched the static channel could not match its base by chance
        x[:, :, STATIC_CHANNEL] = torch.rand(x[:, :, STATIC_CHANNEL].shape,
                                             generator=torch.Generator().manual_seed(seed))
    return x, torch.from_numpy(v)


def _scrambled(name: str, base: str, hold: bool = True):
    """A network whose residual change is far from zero everywhere (random weights)."""
    torch.manual_seed(0)
    net = registry.create(name, frames_in=3, frames_out=3, residual=True, residual_base=base, hold_static=hold,
                          **TINY_CONFIGS[name])
    with torch.no_grad():
        for p in net.parameters():
            p.normal_(0.0, 0.3)
    return net


@pytest.mark.parametrize("base", ["fed", "extrapolation"])
@pytest.mark.parametrize("name", NETS)
def test_static_channel_is_the_last_input_s_at_every_output_step(name, base):
    x, v = _toy(2, seed=3)
    with torch.no_grad():
        held = _scrambled(name, base).eval()(x[:, :3], v[:, 2])
        free = _scrambled(name, base, hold=False).eval()(x[:, :3], v[:, 2])
    last_static = x[:, 2, STATIC_CHANNEL].unsqueeze(1).expand(-1, 3, -1, -1)
    # both bases hold P(static): the extrapolation moves the dynamic channel only, and the
    # frame fed at an output step is the previous prediction, whose static channel is held
    torch.testing.assert_close(held[:, :, STATIC_CHANNEL], last_static, atol=1e-6, rtol=0)
    assert (free[:, :, STATIC_CHANNEL] - last_static).abs().max() > 0.1  # without it, it moves
    assert (held[:, :, 1] - x[:, 2:3, 1]).abs().max() > 0.1  # and the dynamic channel still does


@pytest.mark.parametrize("name", NETS)
def test_training_entry_points_hold_the_static_channel(name):
    x, v = _toy(2, seed=5)
    net = _scrambled(name, "extrapolation")
    if name == "predrnn":
        # step t predicts frame t + 1 from the frame fed at t: with the true frames fed, the
        # one-step-ahead predictions of the input steps hold those frames' static channel
        pred, _ = net(x, v[:, 2], entry="rollout", mask=torch.ones(2, 4))
        torch.testing.assert_close(pred[:, :2, STATIC_CHANNEL].detach(), x[:, :2, STATIC_CHANNEL], atol=1e-6, rtol=0)
        out = net(x, v[:, 2], entry="rollout", mask=torch.zeros(2, 4))[0][:, 2:]
    elif name == "prednet":
        out = net(x, v[:, 2], entry="rollout", extrap_start=3)[:, 3:]
    else:
        out = net(x[:, :3], v[:, 2], entry="predict", context_clip=x, out_len=3, phase=1)
    want = x[:, 2, STATIC_CHANNEL].unsqueeze(1).expand(-1, 3, -1, -1)
    torch.testing.assert_close(out[:, :, STATIC_CHANNEL].detach(), want, atol=1e-6, rtol=0)


@pytest.mark.parametrize("name", NETS)
def test_a_held_network_still_learns_the_motion(name):
    """Trained on moving boxes from the frame fed, the dynamic channel's error falls while the
    static channel stays exactly the input's."""
    train, _ = _toy(32, seed=1, noisy_static=False)
    held, _ = _toy(8, seed=2, noisy_static=False)
    torch.manual_seed(0)
    net = registry.create(name, frames_in=3, frames_out=3, residual=True, residual_base="fed", hold_static=True,
                          **TINY_CONFIGS[name])
    keys = {"predrnn": {"rss": False}, "prednet": {"loss": "l2"}, "lmc": {"l1_weight": 0.1}}[name]
    method = create_method(name, net, 3, 3, 60, alpha=0.2, beta=0.8, **keys)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(0)

    def dynamic_mse():
        with torch.no_grad():
            pred = net.eval()(held[:, :3])
        net.train()
        torch.testing.assert_close(pred[:, :, STATIC_CHANNEL],
                                   held[:, 2:3, STATIC_CHANNEL].expand(-1, 3, -1, -1), atol=1e-6, rtol=0)
        return float(((pred[:, :, 1] - held[:, 3:, 1]) ** 2).mean())

    before = dynamic_mse()
    for step in range(60):
        rows = torch.randint(0, len(train), (4,), generator=gen)
        method.train_step(train[rows], step, opt, gen, None)
    after = dynamic_mse()
    assert after < before, (before, after)


def test_hold_static_needs_the_residual_head():
    with pytest.raises(ValueError, match="hold_static: true needs residual: true"):
        registry.create("prednet", frames_in=3, frames_out=3, residual=False, hold_static=True)
