"""DDP with two CPU processes (gloo) gives the weights of one process on the same global batch."""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp
import yaml

from allogrid.models.toy import tiny_params, write_toy_sequences

REPO = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# every wait of a rank is bounded, and the test's own wait for its two processes too: a
# rendezvous or collective that never completes fails the test instead of hanging the suite
RANK_TIMEOUT_S = 120
TEST_DEADLINE_S = 300


def _worker(rank: int, world: int, port: int, params: dict, data: str, out: str, net: str) -> None:
    os.environ.update(RANK=str(rank), WORLD_SIZE=str(world), LOCAL_RANK=str(rank),
                      MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), ALLOGRID_NO_PROGRESS="1",
                      ALLOGRID_DIST_TIMEOUT_S=str(RANK_TIMEOUT_S))
    if Path("/sys/class/net/lo").exists():
        # gloo otherwise finds its address by resolving the host name, which on some
        # machines names an interface that the two local processes cannot reach each other on
        os.environ["GLOO_SOCKET_IFNAME"] = "lo"
    torch.set_num_threads(1)
    from allogrid.training.trainer import Job, run

    run(Job(net=net, frame="allo", params=params, sequences_dir=Path(data) / "allo", out_dir=Path(out), device="cpu"))


@pytest.mark.parametrize("net", ["predrnn", "lmc"])
def test_two_gloo_processes_match_one(tmp_path, net):
    params = tiny_params(yaml.safe_load((REPO / "params.yaml").read_text()))
    params["models"][net]["batch_size"] = 4
    params["train"]["epochs"] = 1
    write_toy_sequences(tmp_path / "seq" / "allo", 10, 7, 16)

    os.environ.pop("WORLD_SIZE", None)
    _worker_single = tmp_path / "one"
    from allogrid.training.trainer import Job, run

    torch.set_num_threads(1)
    run(Job(net=net, frame="allo", params=params, sequences_dir=tmp_path / "seq" / "allo", out_dir=_worker_single, device="cpu"))
    ctx = mp.start_processes(_worker, args=(2, _free_port(), params, str(tmp_path / "seq"), str(tmp_path / "two"), net),
                             nprocs=2, join=False, start_method="spawn")
    deadline = time.monotonic() + TEST_DEADLINE_S
    while not ctx.join(timeout=2):
        if time.monotonic() > deadline:
            for proc in ctx.processes:
                proc.kill()
            pytest.fail(f"the two gloo processes did not finish within {TEST_DEADLINE_S} s")

    one = torch.load(tmp_path / "one" / "model.pt", weights_only=True)["state_dict"]
    two = torch.load(tmp_path / "two" / "model.pt", weights_only=True)["state_dict"]
    moved = 0.0
    for k in one:
        assert torch.allclose(one[k], two[k], atol=1e-5, rtol=1e-4), k
    # and training did move the weights (so the comparison means something)
    from allogrid.models import registry

    torch.manual_seed(params["train"]["seed"])
    fresh = registry.create(net, frames_in=3, frames_out=4, **registry.split_config(
        net, {k: v for k, v in registry.block_with_head(params, net).items()
              if k not in ("input_size", "lr", "batch_size", "epochs", "keep")})[0]).state_dict()
    moved = max(float((fresh[k] - one[k]).abs().max()) for k in one)
    assert moved > 1e-3


@pytest.mark.parametrize("raw", ["abc", "0", "-5"])
def test_a_bad_collective_timeout_is_refused_by_name(monkeypatch, raw):
    from allogrid.errors import AllogridError
    from allogrid.training import distributed

    monkeypatch.setenv("ALLOGRID_DIST_TIMEOUT_S", raw)
    with pytest.raises(AllogridError, match="ALLOGRID_DIST_TIMEOUT_S"):
        distributed._timeout()
    monkeypatch.setenv("ALLOGRID_DIST_TIMEOUT_S", "90")
    assert distributed._timeout().total_seconds() == 90
