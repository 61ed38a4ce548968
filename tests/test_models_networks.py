"""Every registered model: shapes, learning, and the pieces of each network's method."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from allogrid.models import registry
from allogrid.models.toy import TINY_CONFIGS, moving_boxes
from allogrid.training.methods import create_method

torch.set_num_threads(1)


def _frames(n=2, t=7, size=16, seed=0) -> torch.Tensor:
    return torch.from_numpy(moving_boxes(n, t, size, box_px=3, seed=seed)).float() / 255


@pytest.mark.parametrize("name", registry.names())
def test_output_shape(name):
    net = registry.create(name, frames_in=3, frames_out=4, **TINY_CONFIGS.get(name, {}))
    x = _frames(n=2, t=3, size=16)
    # baselines that read the filter's velocity take it as a second input, pixels per frame
    extra = (torch.full((2, 2, 16, 16), 0.5),) if getattr(net, "needs_velocity", False) else ()
    # the oracle of the ego's motion takes each future ego pose in the last input's view
    extra += (torch.full((2, 4, 3), 0.5),) if getattr(net, "needs_poses", False) else ()
    y = net(x, *extra)
    assert y.shape == (2, 4, 3, 16, 16)
    assert torch.isfinite(y).all()


@pytest.mark.parametrize("name", registry.names())
def test_every_registered_network_passes_allogrid_check_network(name):
    """The checks `allogrid check-network NAME` runs on a network outside the package."""
    from allogrid.models.checks import run_checks

    assert len(run_checks(name)) == (5 if registry.is_trainable(name) else 3)


@pytest.mark.parametrize("name", registry.names(trainable=True))
def test_output_shape_non_square_frames_in(name):
    # more input frames than frames_in: the network uses the last frames_in
    net = registry.create(name, frames_in=4, frames_out=2, **TINY_CONFIGS[name])
    assert net(_frames(n=1, t=6, size=32)).shape == (1, 2, 3, 32, 32)


@pytest.mark.parametrize("name", registry.names(trainable=True))
def test_every_trainable_network_builds_from_its_tiny_config_and_has_a_method(name):
    net = registry.create(name, frames_in=3, frames_out=3, **TINY_CONFIGS[name])
    method = create_method(name, net, 3, 3, 10, alpha=0.2, beta=0.8)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    assert np.isfinite(method.train_step(_frames(n=2, t=6), 0, opt, torch.Generator().manual_seed(0))["loss"])


def _offers(name, key):
    if key not in registry.network_keys(name):
        pytest.skip(f"{name} offers no {key}")


def test_a_network_without_a_method_of_its_own_trains_on_eq_1_of_its_outputs():
    from allogrid.training.methods import OutputsMethod

    net = registry.create("predrnn", frames_in=3, frames_out=3, **TINY_CONFIGS["predrnn"])
    method = create_method("a-network-without-a-method", net, 3, 3, 10)
    assert isinstance(method, OutputsMethod) and (method.alpha, method.beta) == (0.2, 0.8)
    from allogrid.training.losses import channel_weighted

    x = _frames(n=2, t=6)
    with torch.no_grad():
        expected = float(channel_weighted("l2", net(x[:, :3]), x[:, 3:], 0.2, 0.8))
    before = [p.detach().clone() for p in net.parameters()]
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    # the step's loss is Eq. 1 (L2 terms) on the outputs, and the step updates the network
    assert method.train_step(x, 0, opt, torch.Generator().manual_seed(0))["loss"] == pytest.approx(expected, rel=1e-5)
    assert any(not torch.equal(a, b) for a, b in zip(before, net.parameters(), strict=True))


# (network, input size, steps, learning rate, method keys): sizes where the network has room
# to localise the boxes; LMC-Memory with the default profile's weak L1 term (docs/models.md).
# LMC-Memory at 16 px ends at 0.19 of its first loss and 0.37 of persistence's MSE (at 32 px,
# 0.24 and 0.78, close to the bound, and 1.4x the time); PredNet at 16 px only reaches 0.32
# of its first loss in 200 steps, at 32 px 0.13 (measured 2026-12-18, this test's steps and
# seeds at each size)
# A network without an entry is tried at 16 px, 200 steps, 3e-3.
OVERFIT = {"predrnn": (16, 150, 1e-2, {}), "prednet": (32, 200, 3e-3, {}), "lmc": (16, 200, 1e-3, {"l1_weight": 0.1})}


@pytest.mark.parametrize("name", registry.names(trainable=True))
def test_overfits_a_tiny_set(name):
    size, steps, lr, keys = OVERFIT.get(name, (16, 200, 3e-3, {}))
    torch.manual_seed(0)
    x = _frames(n=2, t=6, size=size, seed=3)
    net = registry.create(name, frames_in=3, frames_out=3, **TINY_CONFIGS[name])
    method = create_method(name, net, 3, 3, steps, alpha=0.2, beta=0.8, **keys)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(0)
    losses = [method.train_step(x, s, opt, gen)["loss"] for s in range(steps)]
    assert min(losses[-5:]) < losses[0] / 4, losses[::10]
    # and it memorises the boxes themselves, not only the unknown region: its occupancy
    # error ends below copying the last input
    ev = method.evaluate(x)
    assert ev["mse"] < ev["mse_persistence"], ev


def test_decoupling_loss_is_in_the_graph():
    torch.manual_seed(0)
    net = registry.create("predrnn", frames_in=3, frames_out=3, **TINY_CONFIGS["predrnn"])
    x = _frames(n=2, t=6)
    _, decouple = net(x, entry="rollout", mask=torch.ones(2, 4))
    assert decouple.requires_grad and decouple.item() > 0
    decouple.backward()
    # the decoupling loss reaches the shared adapter and the cells' memory convolutions
    assert net.adapter.weight.grad.abs().sum() > 0
    assert net.cells[0].conv_m[0].weight.grad.abs().sum() > 0


def test_predrnn_mask_selects_truth_or_prediction():
    torch.manual_seed(0)
    net = registry.create("predrnn", frames_in=3, frames_out=3, **TINY_CONFIGS["predrnn"]).eval()
    x = _frames(n=1, t=6)
    noisy = x.clone()
    noisy[:, 3:] = torch.rand_like(noisy[:, 3:])
    with torch.no_grad():
        own = torch.tensor([[1.0, 1.0, 0.0, 0.0]])
        a, _ = net(x, entry="rollout", mask=own)
        b, _ = net(noisy, entry="rollout", mask=own)
        c, _ = net(noisy, entry="rollout", mask=torch.ones(1, 4))
    # mask 0 after the inputs: the true future frames are never looked at
    assert torch.equal(a, b)
    assert not torch.equal(a, c)
    # and the inference path is exactly the masked rollout's last frames
    assert torch.allclose(net(x[:, :3]), a[:, 2:])


def test_prednet_extrapolation_ignores_future_frames():
    torch.manual_seed(0)
    net = registry.create("prednet", frames_in=3, frames_out=3, **TINY_CONFIGS["prednet"]).eval()
    x = _frames(n=1, t=6)
    with torch.no_grad():
        a = net(x, entry="rollout", extrap_start=3)
        b = net(torch.cat([x[:, :3], torch.rand_like(x[:, 3:])], 1), entry="rollout", extrap_start=3)
    assert torch.equal(a, b)
    assert torch.allclose(net(x[:, :3]), a[:, 3:])


def test_lmc_phase_two_does_not_train_the_memory():
    torch.manual_seed(0)
    net = registry.create("lmc", frames_in=3, frames_out=3, **TINY_CONFIGS["lmc"])
    x = _frames(n=2, t=6)
    net(x[:, :3], entry="predict", context_clip=x[:, :3], out_len=3, phase=2).mean().backward()
    assert net.memory.memory.grad is None
    assert net.memory.context_encoder[0].weight.grad is None
    assert net.memory.matching_encoder[0].weight.grad.abs().sum() > 0
    net.zero_grad(set_to_none=True)
    net(x[:, :3], entry="predict", context_clip=x, out_len=3, phase=1).mean().backward()
    assert net.memory.memory.grad.abs().sum() > 0
    assert net.memory.matching_encoder[0].weight.grad is None


def test_unknown_network_key_is_rejected():
    from allogrid.errors import AllogridError

    with pytest.raises(AllogridError, match="models.predrnn: unexpected network keys"):
        registry.create("predrnn", hiden=3)


@pytest.mark.parametrize("name", registry.names(trainable=True))
def test_residual_head_starts_as_persistence(name):
    # difference learning: the untrained change is zero, so the first prediction is exactly
    # the last input and every later one the frame fed back, i.e. persistence
    _offers(name, "residual")
    torch.manual_seed(0)
    net = registry.create(name, frames_in=3, frames_out=4, residual=True, **TINY_CONFIGS[name])
    x = _frames(n=2, t=3, size=32, seed=1)
    y = net(x)
    assert torch.allclose(y, x[:, -1:].expand_as(y), atol=1e-6)
    # and without it, the same network is not persistence (the test can fail)
    plain = registry.create(name, frames_in=3, frames_out=4, residual=False, **TINY_CONFIGS[name])
    assert not torch.allclose(plain(x), x[:, -1:].expand_as(y), atol=1e-3)


@pytest.mark.parametrize("name", registry.names(trainable=True))
def test_residual_head_learns(name):
    # the zero-initialised head still receives gradients, so the change it predicts moves
    _offers(name, "residual")
    torch.manual_seed(0)
    net = registry.create(name, frames_in=3, frames_out=3, residual=True, **TINY_CONFIGS[name])
    method = create_method(name, net, 3, 3, 20, alpha=0.2, beta=0.8)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    x = _frames(n=2, t=6, size=32, seed=3)
    gen = torch.Generator().manual_seed(0)
    for s in range(20):
        method.train_step(x, s, opt, gen)
    assert not torch.allclose(net(x[:, :3]), x[:, 2:3].expand(-1, 3, -1, -1, -1), atol=1e-4)


def test_dynamic_weight_scales_only_the_g_term():
    from allogrid.training.losses import channel_weighted

    pred = torch.zeros(1, 2, 3, 4, 4)
    target = torch.zeros(1, 2, 3, 4, 4)
    target[:, :, 1] = 1.0  # error in G only
    assert channel_weighted("l2", pred, target, 0.2, 0.8, dynamic_weight=5.0) == pytest.approx(4.0)
    target[:, :, 1] = 0.0
    target[:, :, 2] = 1.0  # error in B only: unchanged
    assert channel_weighted("l2", pred, target, 0.2, 0.8, dynamic_weight=5.0) == pytest.approx(0.8)


def test_predrnn_fused_gates_equal_the_separate_convolutions():
    torch.manual_seed(0)
    net = registry.create("predrnn", frames_in=3, frames_out=3, layers=2, hidden=8, patch=4)
    x = _frames(n=2, t=6, size=32, seed=2)
    mask = torch.tensor([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 1.0, 0.0]])
    fused, d_fused = net.rollout(x, mask)
    grads_fused = torch.autograd.grad(fused.square().sum() + d_fused, list(net.parameters()))
    for cell in net.cells:
        cell.fused = False
    plain, d_plain = net.rollout(x, mask)
    grads_plain = torch.autograd.grad(plain.square().sum() + d_plain, list(net.parameters()))
    assert torch.allclose(fused, plain, atol=1e-6)
    assert torch.allclose(d_fused, d_plain, atol=1e-6)
    for a, b in zip(grads_fused, grads_plain, strict=True):
        assert torch.allclose(a, b, atol=1e-5, rtol=1e-4)
