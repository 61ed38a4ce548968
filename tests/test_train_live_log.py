"""allogrid's DVCLive logs are the bytes dvclive.Live writes for the same history."""

from __future__ import annotations

import numpy as np
import pytest

from allogrid.training.live_log import CURVES, write_dvclive


def _files(root):
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _with_dvclive(out, history):
    from dvclive import Live

    with Live(dir=str(out), resume=False, save_dvc_exp=False, dvcyaml=None, report=None) as live:
        for row in history:
            for key in CURVES:
                if key in row:
                    live.log_metric(key, row[key])
            live.next_step()


HISTORIES = {
    "one epoch": [{"train/loss": 0.0725, "val/loss": 0.0103, "val/mse": 0.00108, "val/mse_persistence": 0.0017,
                   "lr": 0.0}],
    "three epochs, numpy values": [
        {k: np.float64(v) for k, v in zip(CURVES, (0.5, 0.4, 0.01, 0.02, 1e-3), strict=True)},
        {k: np.float64(v) for k, v in zip(CURVES, (0.3, 0.35, 0.009, 0.02, 1e-3), strict=True)},
        {k: float(v) for k, v in zip(CURVES, (0.2, 0.25, 0.0081234567890123, 0.02, 5e-4), strict=True)},
    ],
    "no validation in the first epoch": [{"train/loss": 1.0, "lr": 0.001},
                                         {"train/loss": 0.5, "val/loss": 0.4, "val/mse": 0.1, "lr": 0.001}],
}


@pytest.mark.parametrize("name", list(HISTORIES))
def test_same_bytes_as_dvclive(tmp_path, name):
    history = HISTORIES[name]
    _with_dvclive(tmp_path / "theirs", history)
    write_dvclive(tmp_path / "ours", history)
    assert _files(tmp_path / "ours") == _files(tmp_path / "theirs")


def test_a_rewrite_drops_the_curves_of_the_previous_history(tmp_path):
    write_dvclive(tmp_path, HISTORIES["three epochs, numpy values"])
    write_dvclive(tmp_path, HISTORIES["one epoch"])
    _with_dvclive(tmp_path / "theirs", HISTORIES["one epoch"])
    ours = {k: v for k, v in _files(tmp_path).items() if not k.startswith("theirs")}
    assert ours == _files(tmp_path / "theirs")


def test_a_rewrite_that_fails_leaves_the_previous_logs_whole(tmp_path, monkeypatch):
    """The folder is replaced whole, as every output is: a rewrite that dies half-way (here
    while writing metrics.json, after the curves) leaves the last epoch's logs and no
    temporary folder beside them."""
    import allogrid.training.live_log as live_log

    logs = tmp_path / "dvclive"
    write_dvclive(logs, HISTORIES["three epochs, numpy values"])
    before = _files(logs)

    def fail(*args, **kwargs):
        raise OSError("disk gone")

    monkeypatch.setattr(live_log.json, "dumps", fail)
    with pytest.raises(OSError, match="disk gone"):
        write_dvclive(logs, HISTORIES["one epoch"])
    monkeypatch.undo()
    assert _files(logs) == before
    assert [p.name for p in tmp_path.iterdir()] == ["dvclive"]
