"""One device resolver for every stage: `auto` is CUDA, then MPS, then the CPU, where the stage runs on each."""

import pytest

from allogrid import devices
from allogrid.errors import AllogridError


@pytest.fixture
def sees(monkeypatch):
    """Pretend torch sees exactly the given device kinds (the CPU always)."""
    def set_kinds(*kinds):
        monkeypatch.setattr(devices, "available", lambda kind: kind == "cpu" or kind in kinds)
    return set_kinds


@pytest.mark.parametrize(("seen", "expected"), [((), "cpu"), (("mps",), "mps"), (("cuda", "mps"), "cuda")])
def test_auto_takes_cuda_then_mps_then_the_cpu(sees, seen, expected):
    sees(*seen)
    assert devices.resolve_device("auto", "train.device").type == expected


def test_auto_skips_a_device_the_stage_cannot_use(sees):
    sees("mps")
    assert devices.resolve_device("auto", "grids.device", supports=("cuda", "cpu")).type == "cpu"


def test_a_device_torch_does_not_see_is_named(sees):
    sees()
    with pytest.raises(AllogridError, match="evaluate.device is 'cuda' but torch sees no CUDA"):
        devices.resolve_device("cuda", "evaluate.device")


def test_a_device_the_stage_cannot_use_is_named(sees):
    sees("mps")
    with pytest.raises(AllogridError, match="grids.device is 'mps': expected auto or one of cuda, cpu"):
        devices.resolve_device("mps", "grids.device", supports=("cuda", "cpu"))


def test_cuda_takes_the_local_rank_where_one_is_given(sees):
    sees("cuda")
    assert str(devices.resolve_device("auto", "train.device", local_rank=1)) == "cuda:1"
    assert str(devices.resolve_device("auto", "evaluate.device")) == "cuda"
