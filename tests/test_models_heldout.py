"""Every network learns something that carries over: trained briefly on moving-box windows, it
predicts other moving-box windows (another seed, never seen) better than persistence.

The overfit test in test_models_networks.py scores a network on its own training windows;
this one is the held-out check, with the default profile's levers (residual head, L2 for
PredNet, no reverse scheduled sampling in so short a run).
"""

from __future__ import annotations

import pytest
import torch

from allogrid.models import registry
from allogrid.models.toy import TINY_CONFIGS, moving_boxes
from allogrid.training.methods import create_method

torch.set_num_threads(1)

STEPS = 150
# (network, method keys, bound on held-out MSE / persistence's MSE)
CASES = [
    ("predrnn", {"rss": False}, 0.9),
    ("prednet", {"loss": "l2"}, 0.9),
    ("lmc", {"l1_weight": 0.1}, 0.95),
]


def _windows(n: int, seed: int) -> torch.Tensor:
    return torch.from_numpy(moving_boxes(n, 6, 16, box_px=3, max_speed_px=1.0, seed=seed)).float() / 255


@pytest.mark.parametrize(("name", "keys", "bound"), CASES)
def test_beats_persistence_on_held_out_windows(name, keys, bound):
    torch.manual_seed(0)
    train, held_out = _windows(32, seed=1), _windows(8, seed=2)
    net = registry.create(name, frames_in=3, frames_out=3, residual=True, **TINY_CONFIGS[name])
    method = create_method(name, net, 3, 3, STEPS, alpha=0.2, beta=0.8, **keys)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(0)
    for step in range(STEPS):
        method.train_step(train[torch.randint(0, len(train), (4,), generator=gen)], step, opt, gen)
    ev = method.evaluate(held_out)
    assert ev["mse"] / ev["mse_persistence"] < bound, ev
