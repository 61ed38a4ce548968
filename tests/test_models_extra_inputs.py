"""``input_base`` and ``input_velocity``: extra input channels beside the frame fed (the
residual head's base of the step being predicted; the filter's velocity at the last input
frame). Checked on every network: untrained, each is still exactly its base; the channels
reach the output once the head is not zero; and a wrong combination is refused."""

from __future__ import annotations

import pytest
import torch

from allogrid.models import registry
from allogrid.models.baselines import filter_extrapolation
from allogrid.models.toy import TINY_CONFIGS, moving_boxes

NETS = ("predrnn", "prednet", "lmc")
OPTIONS = ({"input_base": True}, {"input_velocity": True}, {"input_base": True, "input_velocity": True})
torch.set_num_threads(1)


def _toy(n: int, seed: int, frames: int = 6):
    x, v = moving_boxes(n, frames, 16, box_px=3, max_speed_px=1.0, seed=seed, with_velocity=True)
    return torch.from_numpy(x).float() / 255, torch.from_numpy(v)


def _net(name: str, **options):
    torch.manual_seed(0)
    return registry.create(name, frames_in=3, frames_out=3, residual=True, residual_base="extrapolation",
                           base_spread_px=0.3, hold_static=True, **TINY_CONFIGS[name], **options)


def _head(net) -> torch.nn.Module:
    """The layer that the residual head starts at zero."""
    return {"predrnn": lambda: net.conv_last, "prednet": lambda: net.ahat[0],
            "lmc": lambda: net.decoder[-1]}[net.registry_name]()


def _outputs(net, x, v):
    """Inference and each training entry point's output steps, as one tensor each."""
    name = net.registry_name
    if name == "predrnn":
        train = net(x, v, entry="rollout", mask=torch.zeros(len(x), 4))[0][:, 2:]
    elif name == "prednet":
        train = net(x, v, entry="rollout", extrap_start=3)[:, 3:]
    else:
        train = net(x[:, :3], v, entry="predict", context_clip=x, out_len=3, phase=1)
    return net(x[:, :3], v), train


@pytest.mark.parametrize("options", OPTIONS, ids=lambda o: "+".join(o))
@pytest.mark.parametrize("name", NETS)
def test_untrained_network_with_extra_inputs_is_still_its_base(name, options):
    x, v = _toy(2, seed=4)
    net = _net(name, **options)
    want = filter_extrapolation(x[:, 2], v[:, 2], 3, spread_px=0.3)
    for got in _outputs(net, x, v[:, 2]):
        torch.testing.assert_close(got.detach(), want, atol=1e-6, rtol=0)
    plain = _net(name)
    assert net.needs_velocity
    # the extra channels widen the first layer that reads the frame, and nothing else
    extra = sum(p.numel() for p in net.parameters()) - sum(p.numel() for p in plain.parameters())
    assert extra > 0


@pytest.mark.parametrize("name", NETS)
def test_base_channels_reach_the_first_change(name):
    """The first output's change (prediction minus base) is computed before the network has fed
    back any output of its own, so without ``input_base`` it cannot depend on the velocity
    that moves the base; with it, it does."""
    x, v = _toy(2, seed=5)
    other = v[:, 2].flip(1)  # the same speeds, other directions
    changes = {}
    for with_base in (False, True):
        net = _net(name, input_base=with_base).eval()
        torch.manual_seed(1)
        torch.nn.init.normal_(_head(net).weight, std=0.3)
        with torch.no_grad():
            first = [net(x[:, :3], vel)[:, 0] - filter_extrapolation(x[:, 2], vel, 3, spread_px=0.3)[:, 0]
                     for vel in (v[:, 2], other)]
        changes[with_base] = (first[0] - first[1]).abs().max().item()
    assert changes[False] < 1e-6 and changes[True] > 1e-5, changes  # LMC-Memory: 3e-4, the others more


@pytest.mark.parametrize("name", NETS)
def test_velocity_channels_reach_the_output_on_any_base(name):
    """``input_velocity`` on a network whose base is the frame fed: the velocity is read (and
    required) although no base needs it."""
    x, v = _toy(2, seed=6)
    torch.manual_seed(0)
    net = registry.create(name, frames_in=3, frames_out=3, residual=True, residual_base="fed",
                          input_velocity=True, **TINY_CONFIGS[name]).eval()
    torch.nn.init.normal_(_head(net).weight, std=0.3)
    assert net.needs_velocity
    with torch.no_grad():
        a, b = net(x[:, :3], v[:, 2]), net(x[:, :3], v[:, 2].flip(1))
    assert (a - b).abs().max() > 1e-3
    with pytest.raises(ValueError, match="velocity"):
        net(x[:, :3])


def test_base_input_needs_the_residual_head():
    with pytest.raises(ValueError, match="input_base: true needs residual: true"):
        registry.create("prednet", frames_in=3, frames_out=3, residual=False, input_base=True,
                        **TINY_CONFIGS["prednet"])


def test_options_resolve_per_frame_kind():
    block = {**TINY_CONFIGS["lmc"], "residual": True, "residual_base": {"allo": "extrapolation", "ego": "fed"},
             "input_base": {"allo": True, "ego": False}, "input_velocity": {"allo": True, "ego": False}}
    allo, _ = registry.split_config("lmc", block, "allo")
    ego, _ = registry.split_config("lmc", block, "ego")
    assert (allo["input_base"], allo["input_velocity"]) == (True, True)
    assert (ego["input_base"], ego["input_velocity"]) == (False, False)
