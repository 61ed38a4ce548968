"""Grid files, sequences records, dataroot timestamps and download manifests that are wrong
in content or type, tried as a user meets them (the plain `allogrid` command line, where
practical): each is refused with a message naming the file and what was expected, exit
status 2, no traceback and no output (README, docs/architecture.md).

The grid files are damaged as a user's tools would leave them: rewritten member by member
with `allogrid.grids.storage.save_npz`, so that only the damage differs from the original.
The run (a tiny dataroot, its grids and sequences) is the fixture of test_corrupt_inputs.
"""

from __future__ import annotations

import json
import shutil
from argparse import Namespace
from pathlib import Path

import numpy as np
import pytest
import yaml

import test_corrupt_inputs
from allogrid.data.reader import SceneReader
from allogrid.errors import AllogridError
from allogrid.grids import storage
from test_corrupt_inputs import (
    SIZE,
    TEST,
    TRAIN,
    _edit_table,
    allogrid,
    dataroot_copy,
    nothing_written,
    refused,
)

# the module-scoped run of test_corrupt_inputs (built once for this module too)
run = test_corrupt_inputs.run


def _members(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def _damaged_grids(run: Path, tmp_path: Path, scenes, arrays=None, meta=None) -> Path:
    """A copy of the run's grid folder with ``arrays(members)`` and ``meta(dict)`` applied to
    the files of ``scenes``."""
    grids = tmp_path / "grids"
    shutil.copytree(run / "grids", grids)
    for scene in scenes:
        path = grids / f"{scene}.npz"
        members = _members(path)
        if meta is not None:
            record = json.loads(str(members["meta"]))
            meta(record)
            members["meta"] = np.array(json.dumps(record))
        if arrays is not None:
            arrays(members)
        storage.save_npz(path, members)
    return grids


def _sequences(run: Path, grids: Path, tmp_path: Path):
    out = tmp_path / "seq" / "allo"
    proc = allogrid("sequences", "--params", run / "params.yaml", "--frame", "allo", "--grids-dir", grids,
                    "--out", out)
    return proc, out


def _figure(run: Path, grid_file: Path, tmp_path: Path):
    outs = (tmp_path / "f.png", tmp_path / "f.gif")
    proc = allogrid("grids-figure", "--params", run / "params.yaml", "--grids", grid_file, "--out", outs[0],
                    "--gif", outs[1])
    return proc, outs


def _evaluate_extrapolation(run: Path, tmp_path: Path, sequences: Path):
    outs = (tmp_path / "m.json", tmp_path / "m.csv", tmp_path / "p" / "m.npz")
    proc = allogrid("evaluate", "--params", run / "params.yaml", "--net", "extrapolation", "--frame", "allo",
                    "--sequences", sequences, "--lpips", run / "lpips.pt", "--out", outs[0],
                    "--per-frame", outs[1], "--predictions", outs[2])
    return proc, outs


# ---- gap 5: meta fields of the wrong type ----------------------------------------------


def test_grid_meta_field_of_the_wrong_type_is_named_by_sequences(run, tmp_path):
    grids = _damaged_grids(run, tmp_path, [TEST], meta=lambda m: m.update(frames_in=str(m["frames_in"])))
    proc, out = _sequences(run, grids, tmp_path)
    refused(proc, f"{TEST}.npz", "meta frames_in is '", "expected a whole number > 0")
    nothing_written(out)


# ---- gap 6: grids-figure checks the file's contract, the same check as sequences ------------


@pytest.mark.parametrize("damage, fragments", [
    (dict(meta=lambda m: m.pop("size_m")), ["its meta lacks ['size_m']"]),
    (dict(meta=lambda m: m.pop("resolution_m")), ["its meta lacks ['resolution_m']"]),
    (dict(meta=lambda m: m.update(dt_s="0.1")), ["meta dt_s is '0.1'", "a finite number > 0"]),
    (dict(meta=lambda m: m.pop("allo_ahead_m")), ["its meta lacks ['allo_ahead_m']"]),
    (dict(arrays=lambda z: z.update(allo=np.concatenate([z["allo"], z["allo"][:, :, :1]], axis=2))),
     ["array 'allo' has shape", "expected (S, T, 3, H, W)"]),
], ids=["no-size_m", "no-resolution_m", "dt_s-string", "no-allo_ahead_m", "allo-4-channels"])
def test_grids_figure_refuses_a_file_that_breaks_the_contract(run, tmp_path, damage, fragments):
    grids = _damaged_grids(run, tmp_path, [TEST], **damage)
    proc, outs = _figure(run, grids / f"{TEST}.npz", tmp_path)
    refused(proc, str(grids / f"{TEST}.npz"), *fragments)
    nothing_written(*outs)


def test_one_contract_for_both_readers(run, tmp_path):
    """A float allo array (probabilities in [0, 1]) is refused by grids-figure in the words
    sequences uses: both call allogrid.grids.storage's check of the file."""
    grids = _damaged_grids(run, tmp_path, [TRAIN], arrays=lambda z: z.update(allo=z["allo"].astype(np.float32) / 255))
    proc, outs = _figure(run, grids / f"{TRAIN}.npz", tmp_path)
    figure_message = refused(proc, f"{TRAIN}.npz", "array 'allo' is float32, expected uint8")
    nothing_written(*outs)
    proc, out = _sequences(run, grids, tmp_path)
    sequences_message = refused(proc, f"{TRAIN}.npz")
    nothing_written(out)
    assert figure_message.split(": error: ")[1] == sequences_message.split(": error: ")[1]


def test_grids_figure_still_draws_the_run_s_own_file(run, tmp_path):
    proc, (png, gif) = _figure(run, run / "grids" / f"{TEST}.npz", tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert png.is_file() and gif.is_file()


# ---- gaps 7 and 22: dataroot timestamps that are not whole microseconds ------------------------


def _sweep_records(version_dir: Path) -> list[dict]:
    return [r for r in json.loads((version_dir / "sample_data.json").read_text()) if TEST in r["filename"]]


def _set_sweep_timestamp(value):
    def edit(version_dir: Path) -> str:
        token = _sweep_records(version_dir)[3]["token"]
        _edit_table(version_dir / "sample_data.json",
                    lambda rows: next(r for r in rows if r["token"] == token).update(timestamp=value))
        return token
    return edit


def _sample_timestamps_as_strings(version_dir: Path) -> str:
    _edit_table(version_dir / "sample.json", lambda rows: [r.update(timestamp=str(r["timestamp"])) for r in rows])
    scene = next(s for s in json.loads((version_dir / "scene.json").read_text()) if s["name"] == TEST)
    return scene["last_sample_token"]


def test_a_sweep_timestamp_that_is_not_a_number_is_named_by_grids(run, tmp_path):
    version_dir, params = dataroot_copy(run, tmp_path)
    token = _set_sweep_timestamp("abc")(version_dir)
    out = tmp_path / "g.npz"
    proc = allogrid("grids", "--params", params, "--scene", TEST, "--out", out, "--device", "cpu")
    refused(proc, str(version_dir / "sample_data.json"), f"record {token!r} has timestamp 'abc'",
            "whole number of microseconds")
    nothing_written(out, tmp_path / "g.accuracy.json")


@pytest.mark.parametrize("breakage, table, shown", [
    (_set_sweep_timestamp("1.5e9"), "sample_data.json", "'1.5e9'"),
    (_set_sweep_timestamp(None), "sample_data.json", "None"),
    (_set_sweep_timestamp(float("nan")), "sample_data.json", "nan"),
    (_set_sweep_timestamp(1.5e15), "sample_data.json", "1500000000000000.0"),
    (_set_sweep_timestamp(True), "sample_data.json", "True"),
    (_sample_timestamps_as_strings, "sample.json", "'"),
], ids=["float-string", "null", "nan", "float", "bool", "sample-strings"])
def test_timestamps_that_are_not_whole_microseconds_are_refused_by_record(run, tmp_path, breakage, table, shown):
    version_dir, _ = dataroot_copy(run, tmp_path)
    token = breakage(version_dir)
    with pytest.raises(AllogridError) as err:
        SceneReader(version_dir.parent, version_dir.name).check_scene(TEST)
    message = str(err.value)
    for fragment in (str(version_dir / table), f"record {token!r} has timestamp {shown}", "microseconds"):
        assert fragment in message, message
    assert "ego_pose.json" not in message  # a NaN time is not blamed on the poses


def test_the_micro_run_timestamps_pass(run):
    params = yaml.safe_load((run / "params.yaml").read_text())
    reader = SceneReader(params["dataset"]["root"], params["dataset"]["version"])
    for scene in (TRAIN, TEST):
        reader.check_scene(scene)


# ---- gap 9: a download manifest of another structure -------------------------------------------


def _download_params(run: Path, tmp_path: Path) -> tuple[Path, Path]:
    root = tmp_path / "nuscenes"
    root.mkdir()
    params = yaml.safe_load((run / "params.yaml").read_text())
    params["dataset"].update(source="nuscenes", version="v1.0-mini", root=str(root), test_version=None)
    params["download"].update(mini_url=str(tmp_path / "v1.0-mini.tgz"), mini_sha256=None, archives=[])
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    return root, tmp_path / "params.yaml"


@pytest.mark.parametrize("manifest, fragment", [
    ([1, 2], "holds a JSON list"),
    ({"archives": 5}, "its `archives` is a int"),
    ({"archives": ["x"]}, "archives[0] is 'x'"),
    ({"archives": [{"name": "v1.0-mini.tgz", "unpacked_utc": "x", "sha256": 5}]}, "archives[0].sha256 is 5"),
    ({"archives": [], "versions": []}, "its `versions` is a list"),
], ids=["list", "archives-int", "archive-string", "sha256-int", "versions-list"])
def test_download_refuses_a_manifest_of_another_structure(run, tmp_path, manifest, fragment):
    root, params = _download_params(run, tmp_path)
    (root / "manifest.json").write_text(json.dumps(manifest))
    out = tmp_path / "summary.json"
    proc = allogrid("download", "--params", params, "--out", out)
    refused(proc, str(root / "manifest.json"), fragment, "delete the file")
    nothing_written(out)


@pytest.mark.parametrize("text, fragment", [
    ("[1, 2]", "holds a JSON list"),
    ('{"archives": [', "not a readable JSON manifest"),
], ids=["list", "truncated"])
def test_data_stage_refuses_a_manifest_it_cannot_record(run, tmp_path, monkeypatch, text, fragment):
    """`allogrid data` copies the download manifest into resources/dataset.json; one of
    another structure is refused by name, not copied (or a traceback)."""
    from allogrid import cli
    from allogrid.commands import data

    version_dir, params = dataroot_copy(run, tmp_path)
    manifest = version_dir.parent / "manifest.json"
    manifest.write_text(text)
    monkeypatch.setattr(cli, "main", lambda argv: 0)  # the dataroot is there: no synth run
    out = tmp_path / "dataset.json"
    with pytest.raises(AllogridError, match="manifest.json") as err:
        data.run(Namespace(params=params, jobs=1, out=out))
    assert str(manifest) in str(err.value) and fragment in str(err.value)
    nothing_written(out)


# ---- gap 12: geometry that is not a finite positive number --------------------------------------


@pytest.mark.parametrize("value, shown", [(-60.0, "-60.0"), (float("nan"), "nan"), (True, "True")],
                         ids=["negative", "nan", "bool"])
def test_grid_size_m_that_is_not_positive_is_refused_by_sequences(run, tmp_path, value, shown):
    grids = _damaged_grids(run, tmp_path, [TRAIN, TEST], meta=lambda m: m.update(size_m=value))
    proc, out = _sequences(run, grids, tmp_path)
    message = refused(proc, ".npz: meta size_m is " + shown, "expected a finite number > 0")
    assert "different parameters" not in message
    nothing_written(out)


def test_sequences_record_of_negative_size_is_refused_by_evaluate(run, tmp_path):
    """A negative side would flip the sign of every velocity the extrapolation reads."""
    data = tmp_path / "seq"
    shutil.copytree(run / "seq", data)
    meta = json.loads((data / "allo" / "meta.json").read_text())
    meta["size_m"] = -meta["size_m"]
    (data / "allo" / "meta.json").write_text(json.dumps(meta))
    proc, outs = _evaluate_extrapolation(run, tmp_path, data / "allo")
    refused(proc, str(data / "allo" / "meta.json"), f"size_m is {meta['size_m']!r}", "a finite number > 0")
    nothing_written(*outs)


@pytest.mark.parametrize("key, value", [("dt_s", 0), ("dt_s", float("nan")), ("size_m", "60"), ("size_m", False)],
                         ids=["zero-dt", "nan-dt", "string-size", "bool-size"])
def test_sequences_record_geometry_is_checked_by_its_reader(run, tmp_path, key, value):
    from allogrid.sequences.files import read_meta

    folder = tmp_path / "allo"
    shutil.copytree(run / "seq" / "allo", folder)
    meta = json.loads((folder / "meta.json").read_text())
    meta[key] = value
    (folder / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(AllogridError) as err:
        read_meta(folder, "allo")
    for fragment in (str(folder / "meta.json"), f"{key} is {value!r}", "a finite number > 0"):
        assert fragment in str(err.value), str(err.value)


# ---- gap 17: grid-file content sequences took without a word -----------------------------------


def _cut(z):
    h = z["allo"].shape[-1] // 2
    z.update(allo=z["allo"][..., :h, :h], allo_velocity=z["allo_velocity"][..., :h, :h],
             common_allo=z["common_allo"][..., :h, :h])


def _nan_mask(z):
    mask = z["common_allo"].astype(np.float64)
    mask[0, 0, 0, 0] = np.nan
    z["common_allo"] = mask


@pytest.mark.parametrize("scene, damage, fragments", [
    (TRAIN, _cut, ["array 'allo' is", "size_m / resolution_m", "resized or cut"]),
    (TEST, _nan_mask, ["array 'common_allo' is float64, expected bool"]),
    (TRAIN, lambda z: z.update(window_start=z["window_start"] + 0.5),
     ["array 'window_start' is float64, expected int32"]),
    (TRAIN, lambda z: z.update(allo_velocity=np.full(z["allo_velocity"].shape, 1e6)),
     ["array 'allo_velocity' is float64, expected float16"]),
    (TRAIN, lambda z: z.update(allo_velocity=np.full_like(z["allo_velocity"], np.inf)),
     ["array 'allo_velocity' holds NaN or infinite values"]),
    (TRAIN, lambda z: z.update(allo=np.full_like(z["allo"], 255)),
     ["sum to 765 / 255", "expected at most 255"]),
], ids=["shape-not-of-meta", "float-mask", "float-window-start", "float64-velocity", "inf-velocity",
        "probabilities-sum-to-3"])
def test_grid_file_content_is_checked_by_sequences(run, tmp_path, scene, damage, fragments):
    grids = _damaged_grids(run, tmp_path, [scene], arrays=damage)
    proc, out = _sequences(run, grids, tmp_path)
    refused(proc, str(grids / f"{scene}.npz"), *fragments)
    nothing_written(out)


def test_rounding_of_the_channels_is_allowed(run, tmp_path):
    """round(255 p) of three probabilities summing to 1 may add up to 256 or 257."""
    def round_up(z):
        allo = z["allo"].astype(np.int64)
        allo[:, :, 0] = np.clip(255 + 2 - allo[:, :, 1] - allo[:, :, 2], 0, 255)
        z["allo"] = allo.astype(np.uint8)

    arrays = _members(run / "grids" / f"{TEST}.npz")
    assert (arrays["allo"].astype(int).sum(axis=2) <= 255 + 3).all()  # the run's own files pass
    grids = _damaged_grids(run, tmp_path, [TRAIN, TEST], arrays=round_up)
    assert _members(grids / f"{TEST}.npz")["allo"].astype(int).sum(axis=2).max() == 257
    proc, out = _sequences(run, grids, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (out / "meta.json").is_file()


# ---- gap 20: a sequences folder of any name ----------------------------------------------------


def test_velocity_is_read_from_a_sequences_folder_of_any_name(run, tmp_path):
    folder = tmp_path / "allo_v2"
    shutil.copytree(run / "seq" / "allo", folder)
    proc, outs = _evaluate_extrapolation(run, tmp_path, folder)
    assert proc.returncode == 0, proc.stderr[-3000:]
    # and its velocity end-point error against the filter's own future velocity: scored over the
    # truth's dynamic cells with an estimate, of which this tiny run's test window has none
    # (tests/test_report.py scores an agent), so null, not 0
    frames, future = np.load(folder / f"test_{SIZE}.npy"), np.load(folder / f"test_future_velocity_{SIZE}.npy")
    scored = (frames[:, -future.shape[1]:, 1] >= 128) & (future != 0).any(axis=2)
    metrics = json.loads(outs[0].read_text())["metrics"]
    assert not scored.any() and metrics["epe"]["mean"] is None and metrics["epe_coverage"]["mean"] is None


@pytest.mark.parametrize("older", ["no-file", "no-record"])
def test_a_sequences_folder_without_the_future_velocity_is_named_by_evaluate(run, tmp_path, older):
    """A folder of an older `allogrid sequences` kept no velocity of the future frames."""
    folder = tmp_path / "allo_old"
    shutil.copytree(run / "seq" / "allo", folder)
    if older == "no-file":
        (folder / f"test_future_velocity_{SIZE}.npy").unlink()
    else:
        meta = json.loads((folder / "meta.json").read_text())
        del meta["future_velocity"]
        (folder / "meta.json").write_text(json.dumps(meta))
    proc, outs = _evaluate_extrapolation(run, tmp_path, folder)
    refused(proc, "future", "velocity end-point error", "rerun `allogrid sequences`")
    nothing_written(*outs)


def test_the_frame_kind_is_still_checked_for_the_velocity(run, tmp_path):
    from allogrid.sequences.files import load_last_input_velocity

    folder = tmp_path / "allo_v2"
    shutil.copytree(run / "seq" / "allo", folder)
    shape = np.load(folder / f"test_{SIZE}.npy", mmap_mode="r").shape
    frames_in = yaml.safe_load((run / "params.yaml").read_text())["sequence"]["frames_in"]
    velocity = load_last_input_velocity(folder, "test", SIZE, frames_in, shape, frame="allo")
    assert velocity.shape == (shape[0], 2, SIZE, SIZE)
    with pytest.raises(AllogridError, match="describes 'allo' sequences, expected 'ego'"):
        load_last_input_velocity(folder, "test", SIZE, frames_in, shape, frame="ego")


# ---- gap 24b: an empty window axis ------------------------------------------------------------


def test_an_empty_window_axis_is_named(run, tmp_path):
    grids = _damaged_grids(run, tmp_path, [TEST],
                           arrays=lambda z: z.update({k: v[:0] for k, v in z.items() if k != "meta" and v.ndim}))
    proc, out = _sequences(run, grids, tmp_path)
    refused(proc, "no test windows found", str(grids / f"{TEST}.npz"), "holds no window")
    nothing_written(out)
