"""Frames where the clock says: a gap in a scene's sweep chain is never inside a window.

On a copy of a tiny synthetic dataroot whose sweep chains have gaps (``synth.gaps``), the
grids stage drops the windows across a gap and says so (log, grid meta), and the sequences
stage names a scene left without a window."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from allogrid import cli
from allogrid.data import frame_clock
from allogrid.data.synth.gaps import shift_after
from allogrid.grids import storage
from synth_fixtures import make_tiny_dataroot

DT_S = 0.1


def chain_us(n: int, period_us: int = 50_000, t0: int = 1_000_000) -> np.ndarray:
    return t0 + np.arange(n, dtype=np.int64) * period_us


def test_an_unbroken_chain_gives_every_other_sweep_and_jitter_stays_inside():
    times = chain_us(101)
    assert np.array_equal(frame_clock.frame_sweeps(times, DT_S), np.arange(0, 101, 2))
    jittered = times + np.random.default_rng(0).integers(-3000, 3001, times.size)
    jittered[0] = times[0]
    assert np.array_equal(frame_clock.frame_sweeps(jittered, DT_S), np.arange(0, 101, 2))


def test_no_frame_in_a_gap_and_none_for_a_tick_whose_sweep_is_missing():
    times = chain_us(101)
    gap = np.concatenate([times[:33], times[33:] + 1_000_000])  # 1 s gap after sweep 32 (1.6 s)
    chosen = frame_clock.frame_sweeps(gap, DT_S)
    steps = np.diff(gap[chosen]) * 1e-6
    # the frames before and after the gap are on the clock; one step spans the gap, no other is off
    assert np.sum(np.abs(steps - DT_S) > frame_clock.TOLERANCE_S) == 1
    assert np.isclose(steps.max(), 1.1)
    missing = np.delete(times, 40)  # the sweep at tick 20 (2.0 s) is missing
    chosen = frame_clock.frame_sweeps(missing, DT_S)
    ticks = np.round((missing[chosen] - missing[0]) * 1e-6 / DT_S).astype(int)
    assert 20 not in ticks and {19, 21} <= set(ticks.tolist())
    assert np.all(np.abs(missing[chosen] - missing[0] - ticks * 100_000) <= frame_clock.TOLERANCE_S * 1e6)


@pytest.fixture(scope="module")
def gapped(tmp_path_factory):
    """Two 3 s train scenes and one test scene; synth-train-0000 has a 1 s gap at 1.6 s,
    synth-train-0001 two (at 1.0 s and at 2.0 s of its sweeps), which leave no run of frames
    long enough for a window after the warm-up."""
    tmp = tmp_path_factory.mktemp("gaps")
    params = make_tiny_dataroot(tmp, scenes_train=2)
    version_dir = tmp / "synth" / params["dataset"]["version"]
    shift_after(version_dir, "synth-train-0000", 1.6, 1.0)
    shift_after(version_dir, "synth-train-0001", 1.0, 1.0)
    shift_after(version_dir, "synth-train-0001", 3.0, 1.0)
    # 8-frame windows (3 in + 5 out) every 4 frames after 0.5 s; coarse grids: fast
    params["sequence"].update(frames_in=3, frames_out=5, warmup_s=0.5, window_stride=4, per_scene=1)
    params["grids"]["resolution_m"] = 1.0
    params["grids"]["filter"]["particles"] = 20000
    for net in ("prednet", "predrnn", "lmc"):
        params["models"][net]["input_size"] = 32
    path = tmp / "params.yaml"
    path.write_text(yaml.safe_dump(params))
    return tmp, path


def run_grids(tmp, path, scene):
    out = tmp / "grids" / f"{scene}.npz"
    if not out.is_file():
        assert cli.main(["grids", "--params", str(path), "--scene", scene, "--out", str(out), "--device", "cpu"]) == 0
    with storage.GridFile(out) as grid:
        return grid.meta, np.asarray(grid["timestamp_us"]), np.asarray(grid["window_start"])


def test_grids_drop_the_windows_across_a_gap_and_say_so(gapped, capsys):
    tmp, path = gapped
    meta, stamps, starts = run_grids(tmp, path, "synth-train-0000")
    log_text = capsys.readouterr().err
    assert len(meta["frame_gaps"]) == 1 and meta["frame_gaps"][0]["step_s"] == pytest.approx(1.1)
    assert meta["windows_dropped"]["at_gap"] >= 1
    assert "1.100 s apart" in log_text and "1 dropped across 1 gap(s) in the sweep chain" in log_text
    # windows before and after the gap, none across it: every step within the tolerance
    assert len(starts) >= 2
    steps = np.diff(stamps, axis=1) * 1e-6
    assert np.all(np.abs(steps - DT_S) <= frame_clock.TOLERANCE_S)
    gap_after = meta["frame_gaps"][0]["after_frame"]
    assert np.all((starts + 8 - 1 <= gap_after) | (starts > gap_after))
    # after the gap the filter warms up again before a window starts
    assert np.all((starts <= gap_after) | (starts >= gap_after + 1 + 5))


def test_sequences_name_a_scene_left_without_a_window(gapped, capsys):
    tmp, path = gapped
    meta, _, starts = run_grids(tmp, path, "synth-train-0001")
    assert starts.size == 0 and len(meta["frame_gaps"]) == 2
    run_grids(tmp, path, "synth-train-0000")
    run_grids(tmp, path, "synth-test-0000")
    out = tmp / "sequences" / "allo"
    capsys.readouterr()
    assert cli.main(["sequences", "--params", str(path), "--frame", "allo", "--grids-dir", str(tmp / "grids"),
                     "--out", str(out)]) == 0
    log_text = capsys.readouterr().err
    seq_meta = json.loads((out / "meta.json").read_text())
    assert seq_meta["train"]["scenes_without_window"] == ["synth-train-0001"]
    assert seq_meta["train"]["scenes"] == 2 and seq_meta["train"]["paper_count"] == 4250
    assert seq_meta["train"]["grid_windows_dropped"]["at_gap"] >= 1
    assert seq_meta["test"]["scenes_without_window"] == [] and seq_meta["test"]["paper_count"] == 750
    assert "synth-train-0001 has no window" in log_text and "(the paper: 4,250)" in log_text


def test_full_size_tables_can_miss_sweeps(gapped):
    """``sweep_drop_rate`` leaves out non-keyframe sweeps (copied and metadata scenes); the
    chains still read, every keyframe is kept, and no frame lies off the clock."""
    from allogrid.data.synth.full_size import write_version
    from allogrid.data.tables import VersionTables

    tmp, _ = gapped
    counts = {}
    for rate in (0.0, 0.1):
        root = tmp / f"full-{rate}"
        write_version(tmp / "synth", "v1.0-synth", root, "v1.0-trainval", real_scenes=1, scenes=2, copy_from=2,
                      sweep_drop_rate=rate)
        tables = VersionTables(root, "v1.0-trainval")
        records = [tables.record(name) for name in tables.scene_names()]
        counts[rate] = [len(r["sweeps"]["token"]) for r in records]
        for r in records:
            assert len(r["keyframes"]["token"]) == int(r["sweeps"]["is_key_frame"].sum())
            times = r["sweeps"]["timestamp_us"]
            chosen = frame_clock.frame_sweeps(times, DT_S)
            ticks = np.round((times[chosen] - times[0]) * 1e-6 / DT_S)
            assert np.all(np.abs(times[chosen] - times[0] - ticks * 1e5) <= frame_clock.TOLERANCE_S * 1e6)
    for full, dropped in zip(counts[0.0], counts[0.1], strict=True):
        assert 0.8 * full < dropped < full
