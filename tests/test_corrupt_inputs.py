"""Corrupt or inconsistent inputs, tried as a user meets them: the plain `allogrid` command
line on a run made by the project's own generator, with one file damaged at a time.

Each must end with a message that names the file (or parameter) and what was expected,
exit status 2, and no output file, not even a half-written one.
The run is built once per module: a tiny synthetic dataroot, its two scenes' grids, the
allo sequences, a tiny PredRNN and LPIPS weights.
"""

from __future__ import annotations

import ctypes
import json
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from allogrid import cli
from allogrid.data.reader import SceneReader
from allogrid.errors import AllogridError
from allogrid.grids import storage
from allogrid.metrics.lpips import LPIPS, LPIPS_FORMAT
from allogrid.models.toy import tiny_params as tiny_models
from synth_fixtures import make_tiny_dataroot, save_lpips, trained_allo_run  # noqa: F401 (save_lpips: for the other files)

REPO = Path(__file__).resolve().parents[1]
ALLOGRID = Path(sys.executable).with_name("allogrid")  # the console script a user types
TRAIN, TEST = "synth-train-0000", "synth-test-0000"
SIZE = 32


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("corrupt")
    params = make_tiny_dataroot(root)
    # coarse, short and small: 3 in + 4 out frames, 1 m cells, a 32 px PredRNN
    params = tiny_models(params, size=SIZE)
    params["sequence"].update(warmup_s=0.5, window_stride=8)
    params["grids"]["resolution_m"] = 1.0
    params["grids"]["filter"]["particles"] = 5000
    params["train"]["nets"] = ["predrnn"]
    params["evaluate"].update(device="cpu", bootstrap_samples=20)
    trained_allo_run(root, params, (TRAIN, TEST))
    return root


def allogrid(*args, drop_dac: bool = False) -> subprocess.CompletedProcess:
    env = {**os.environ, "ALLOGRID_NO_PROGRESS": "1", "OMP_NUM_THREADS": "1"}
    try:
        return subprocess.run([str(ALLOGRID), *map(str, args)], capture_output=True, text=True, env=env,
                              preexec_fn=_drop_dac_override if drop_dac else None)
    except subprocess.SubprocessError as exc:  # only the preexec_fn can raise this
        pytest.skip(f"root here cannot give up CAP_DAC_OVERRIDE, so no folder is read-only to it ({exc})")


def _drop_dac_override() -> None:
    """In the child, before exec: root keeps its uid but loses the capabilities that let it
    write where the permission bits say no, so a read-only folder is read-only to it too."""
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (1, 2, 3):  # CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH, CAP_FOWNER
        if libc.prctl(24, cap, 0, 0, 0) != 0:  # PR_CAPBSET_DROP
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP) failed")


def refused(proc: subprocess.CompletedProcess, *fragments: str) -> str:
    """The command's one-line error, after checking exit status 2 and no traceback."""
    assert proc.returncode == 2, f"exit {proc.returncode}:\n{proc.stderr[-3000:]}"
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    message = next(line for line in proc.stderr.splitlines() if ": error: " in line)
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    return message


def nothing_written(*paths: Path) -> None:
    for path in paths:
        assert not path.exists(), f"{path} was written"
        siblings = [p.name for p in path.parent.glob(f".{path.name}.partial-*")] if path.parent.is_dir() else []
        assert not siblings, f"half-written {siblings} beside {path}"


def cut_in_half(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    data = src.read_bytes()
    dst.write_bytes(data[: len(data) // 2])


def params_with(run: Path, name: str, **dataset) -> Path:
    params = yaml.safe_load((run / "params.yaml").read_text())
    params["dataset"].update(dataset)
    path = run / name
    path.write_text(yaml.safe_dump(params))
    return path


def dataroot_copy(run: Path, tmp_path: Path) -> tuple[Path, Path]:
    """A hard-linked copy of the dataroot (cheap) and a params file pointing at it. Break
    files with `_replace` only, so the shared original stays intact."""
    src = Path(yaml.safe_load((run / "params.yaml").read_text())["dataset"]["root"])
    dst = tmp_path / "synth"
    shutil.copytree(src, dst, copy_function=os.link)
    params = yaml.safe_load((run / "params.yaml").read_text())
    params["dataset"]["root"] = str(dst)
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    return dst / params["dataset"]["version"], tmp_path / "params.yaml"


def _replace(path: Path, data: bytes) -> None:
    path.unlink()  # break the hard link first
    path.write_bytes(data)


def _edit_table(path: Path, edit) -> None:
    records = json.loads(path.read_text())
    edit(records)
    _replace(path, json.dumps(records).encode())


# ---- section 4: the cases that ended in a traceback ------------------------------------


def test_grid_file_cut_in_half_is_named_by_sequences(run, tmp_path):
    grids = tmp_path / "grids"
    grids.mkdir()
    shutil.copy(run / "grids" / f"{TRAIN}.npz", grids / f"{TRAIN}.npz")
    cut_in_half(run / "grids" / f"{TEST}.npz", grids / f"{TEST}.npz")
    out = tmp_path / "seq" / "allo"
    proc = allogrid("sequences", "--params", run / "params.yaml", "--frame", "allo", "--grids-dir", grids, "--out", out)
    refused(proc, str(grids / f"{TEST}.npz"), "not a readable .npz grid file", "`allogrid grids`")
    nothing_written(out)


def test_grid_file_with_a_damaged_member_is_named(run, tmp_path):
    """The zip directory intact, one array's bytes flipped: found when that array is read."""
    from allogrid.sequences.build import build_sequences

    grids = tmp_path / "grids"
    grids.mkdir()
    shutil.copy(run / "grids" / f"{TRAIN}.npz", grids / f"{TRAIN}.npz")
    data = bytearray((run / "grids" / f"{TEST}.npz").read_bytes())
    start = data.find(b"allo.npy") + 200  # inside the compressed allo array
    data[start:start + 64] = bytes(64)
    (grids / f"{TEST}.npz").write_bytes(bytes(data))
    with pytest.raises(AllogridError, match=f"{TEST}.npz: array 'allo' is damaged"):
        build_sequences([grids / f"{TRAIN}.npz"], [grids / f"{TEST}.npz"], "allo", [SIZE], 7, 1, tmp_path / "seq")
    nothing_written(tmp_path / "seq")


def test_sequences_array_cut_in_half_is_named_by_train(run, tmp_path):
    data = tmp_path / "seq"
    shutil.copytree(run / "seq", data)
    cut_in_half(run / "seq" / "allo" / f"train_{SIZE}.npy", data / "allo" / f"train_{SIZE}.npy")
    out = tmp_path / "model"
    proc = allogrid("train", "--params", run / "params.yaml", "--net", "predrnn", "--frame", "allo",
                    "--data", data, "--out", out, "--device", "cpu")
    refused(proc, f"train_{SIZE}.npy is truncated", f"uint8 (N, T, 3, {SIZE}, {SIZE})")
    nothing_written(out)


def _evaluate(run: Path, tmp_path: Path, models: Path, lpips: Path, data: Path | None = None):
    outs = (tmp_path / "m.json", tmp_path / "m_per_frame.csv", tmp_path / "p" / "m.npz")
    proc = allogrid("evaluate", "--params", run / "params.yaml", "--net", "predrnn", "--frame", "allo",
                    "--data", data or run / "seq", "--models", models, "--lpips", lpips, "--out", outs[0],
                    "--per-frame", outs[1], "--predictions", outs[2])
    return proc, outs


def test_model_of_garbage_bytes_is_named_by_evaluate(run, tmp_path):
    models = tmp_path / "models"
    (models / "predrnn_allo").mkdir(parents=True)
    (models / "predrnn_allo" / "model.pt").write_bytes(np.random.default_rng(0).bytes(5000))
    proc, outs = _evaluate(run, tmp_path, models, run / "lpips.pt")
    refused(proc, "model.pt is damaged or not a torch file", "a predrnn model", "allogrid train")
    nothing_written(*outs)


def test_lpips_weights_of_garbage_bytes_are_named_by_evaluate(run, tmp_path):
    lpips = tmp_path / "lpips.pt"
    lpips.write_bytes(np.random.default_rng(1).bytes(5000))
    proc, outs = _evaluate(run, tmp_path, run / "models", lpips)
    refused(proc, f"{lpips} is damaged or not a torch file", "LPIPS AlexNet weights", "allogrid lpips-weights")
    nothing_written(*outs)


def test_sequences_record_whose_windows_disagree_with_its_count_is_named_by_evaluate(run, tmp_path):
    """meta.json lists the rows of the arrays (the evaluation counts them, the report pairs
    the frames' windows by them): a count that its window list does not match is refused."""
    data = tmp_path / "seq"
    shutil.copytree(run / "seq", data)
    meta = json.loads((data / "allo" / "meta.json").read_text())
    meta["test"]["windows"] = meta["test"]["windows"][:-1]
    (data / "allo" / "meta.json").write_text(json.dumps(meta))
    proc, outs = _evaluate(run, tmp_path, run / "models", run / "lpips.pt", data)
    refused(proc, str(data / "allo" / "meta.json"), "`test` must hold a `count` and as many `windows`")
    nothing_written(*outs)


def test_first_sample_token_pointing_nowhere_is_named(run, tmp_path):
    version_dir, params = dataroot_copy(run, tmp_path)

    def dangle(scenes):
        next(s for s in scenes if s["name"] == TEST)["first_sample_token"] = "nowhere"

    _edit_table(version_dir / "scene.json", dangle)
    out = tmp_path / "g.npz"
    proc = allogrid("grids", "--params", params, "--scene", TEST, "--out", out, "--device", "cpu")
    refused(proc, str(version_dir / "scene.json"), f"scene {TEST!r} (first_sample_token)", "'nowhere'",
            "sample.json does not hold")
    nothing_written(out, tmp_path / "g.accuracy.json")


def test_out_whose_parent_is_a_file_is_refused_before_the_work(run, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    out = blocker / "g.npz"
    proc = allogrid("grids", "--params", run / "params.yaml", "--scene", TEST, "--out", out, "--device", "cpu")
    refused(proc, f"cannot write {out}", f"{blocker} is a file, not a folder")
    # before the work: the filter never started
    assert "filter" not in proc.stderr


@pytest.mark.parametrize("command", ["sequences", "evaluate", "report"])
def test_every_writing_command_checks_its_outputs_first(run, tmp_path, command):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    out = blocker / "out"
    p = run / "params.yaml"
    argv = {
        "sequences": ["--frame", "allo", "--grids-dir", run / "grids", "--out", out],
        "evaluate": ["--net", "predrnn", "--frame", "allo", "--data", run / "seq", "--models", run / "models",
                     "--lpips", run / "lpips.pt", "--out", out / "m.json", "--per-frame", tmp_path / "m.csv",
                     "--predictions", tmp_path / "m.npz"],
        "report": ["--metrics", tmp_path, "--predictions", tmp_path, "--data", run / "seq", "--out", out],
    }[command]
    proc = allogrid(command, "--params", p, *argv)
    refused(proc, "cannot write", f"{blocker} is a file, not a folder")
    nothing_written(tmp_path / "m.csv", tmp_path / "m.npz")


def test_unwritable_output_folder_is_refused_before_the_work(run, tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        out = locked / "predrnn_allo"
        proc = allogrid("train", "--params", run / "params.yaml", "--net", "predrnn", "--frame", "allo",
                        "--data", run / "seq", "--out", out, "--device", "cpu", drop_dac=os.geteuid() == 0)
        refused(proc, f"cannot write {out}", f"the folder {locked} is not writable")
        assert "training predrnn" not in proc.stderr  # refused before the first step
        assert list(locked.iterdir()) == []
        # a model folder that exists but takes no new files
        models = tmp_path / "models"
        (models / "predrnn_allo").mkdir(parents=True)
        (models / "predrnn_allo").chmod(0o555)
        proc = allogrid("train", "--params", run / "params.yaml", "--net", "predrnn", "--frame", "allo",
                        "--data", run / "seq", "--out", models / "predrnn_allo", "--device", "cpu",
                        drop_dac=os.geteuid() == 0)
        refused(proc, f"the folder {models / 'predrnn_allo'} is not writable")
    finally:
        locked.chmod(0o755)
        if (tmp_path / "models" / "predrnn_allo").exists():
            (tmp_path / "models" / "predrnn_allo").chmod(0o755)


def test_unknown_scene_is_reported_as_unknown(run, tmp_path):
    out = tmp_path / "g.npz"
    proc = allogrid("grids", "--params", run / "params.yaml", "--scene", "no-such-scene", "--out", out)
    message = refused(proc, "scene 'no-such-scene' not found")
    assert "ground truth" not in message
    nothing_written(out)


def test_wrong_dataset_version_names_the_parameter(run, tmp_path):
    params = params_with(run, "mini.yaml", version="v1.0-mini")
    out = tmp_path / "g.npz"
    proc = allogrid("grids", "--params", params, "--scene", TEST, "--out", out, "--device", "cpu")
    refused(proc, "dataset.version is 'v1.0-mini'", "v1.0-synth", "v1.0-mini")
    nothing_written(out)


@pytest.mark.parametrize("override", ["foo=1", "train={'epochs': 1}"])
def test_snakemake_config_override_is_refused_by_our_message(tmp_path, override):
    shutil.copy(REPO / "params.yaml", tmp_path / "params.yaml")
    snakemake = Path(sys.executable).with_name("snakemake")
    proc = subprocess.run([str(snakemake), "-s", str(REPO / "Snakefile"), "-d", str(tmp_path), "-n",
                           "--config", override], capture_output=True, text=True)
    assert proc.returncode != 0
    assert "allogrid takes its parameters from a params file only" in proc.stderr + proc.stdout
    assert "--config" in proc.stderr + proc.stdout


@pytest.mark.parametrize("edit, fragments", [
    (lambda text: text + "dataset: [\n", ["params file params.yaml is not valid YAML", 'in "params.yaml", line']),
    (lambda text: text.replace("  extrapolation_spread_px: 0.06", "  extrapolation_spread_px: -3"),
     ["invalid parameters in params.yaml", "evaluate.extrapolation_spread_px: -3 is less than the minimum of 0"]),
], ids=["yaml-syntax", "schema"])
def test_plain_snakemake_names_a_broken_params_file(tmp_path, edit, fragments):
    """`snakemake` on a params.yaml that does not parse, or holds a wrong value, is refused
    with the file and the line or key, as the commands refuse it (Snakemake's own parser
    names neither), and plans nothing."""
    (tmp_path / "params.yaml").write_text(edit((REPO / "params.yaml").read_text()))
    snakemake = Path(sys.executable).with_name("snakemake")
    proc = subprocess.run([str(snakemake), "-s", str(REPO / "Snakefile"), "-d", str(tmp_path), "-n"],
                          capture_output=True, text=True)
    out = proc.stderr + proc.stdout
    assert proc.returncode != 0 and "Job stats" not in out
    for fragment in fragments:
        assert fragment in out, out[-3000:]


def test_truncated_sweep_quotes_the_size_of_the_file(run, tmp_path):
    version_dir, params = dataroot_copy(run, tmp_path)
    records = json.loads((version_dir / "sample_data.json").read_text())
    victim = version_dir.parent / next(r["filename"] for r in records if TEST in r["filename"])
    data = victim.read_bytes()
    _replace(victim, data[:-1])
    out = tmp_path / "g.npz"
    proc = allogrid("grids", "--params", params, "--scene", TEST, "--out", out, "--device", "cpu")
    refused(proc, victim.name, f"{len(data) - 1} bytes is not a whole number")
    nothing_written(out)


# ---- beyond: the invariants each stage relies on ----------------------------------------


def _scene_records(version_dir: Path, scene: str) -> tuple[list[dict], list[str]]:
    """The scene's LIDAR_TOP sample_data records in file order and their ego pose tokens."""
    records = [r for r in json.loads((version_dir / "sample_data.json").read_text()) if scene in r["filename"]]
    return records, [r["ego_pose_token"] for r in records]


def _break_pose(field, value):
    def edit(version_dir):
        _, tokens = _scene_records(version_dir, TEST)

        def apply(poses):
            next(p for p in poses if p["token"] == tokens[5])[field] = value

        _edit_table(version_dir / "ego_pose.json", apply)
    return edit


def _break_calibration(version_dir):
    def apply(calibs):
        for c in calibs:
            c["translation"] = [0.9, 0.0, 1.8e4]

    _edit_table(version_dir / "calibrated_sensor.json", apply)


def _swap_timestamps(version_dir):
    records, _ = _scene_records(version_dir, TEST)
    a, b = records[3]["token"], records[4]["token"]

    def apply(rows):
        ra, rb = (next(r for r in rows if r["token"] == t) for t in (a, b))
        ra["timestamp"], rb["timestamp"] = rb["timestamp"], ra["timestamp"]

    _edit_table(version_dir / "sample_data.json", apply)


def _duplicate_pose_token(version_dir):
    def apply(poses):
        poses.append(dict(poses[0], translation=[1.0, 2.0, 0.0]))

    _edit_table(version_dir / "ego_pose.json", apply)


def _teleport(version_dir):
    _, tokens = _scene_records(version_dir, TEST)

    def apply(poses):
        pose = next(p for p in poses if p["token"] == tokens[7])
        pose["translation"] = [pose["translation"][0] + 500.0, *pose["translation"][1:]]

    _edit_table(version_dir / "ego_pose.json", apply)


def _dangling_pose(version_dir):
    records, _ = _scene_records(version_dir, TEST)

    def apply(rows):
        next(r for r in rows if r["token"] == records[2]["token"])["ego_pose_token"] = "lost"

    _edit_table(version_dir / "sample_data.json", apply)


def _negative_box(version_dir):
    scene = next(s for s in json.loads((version_dir / "scene.json").read_text()) if s["name"] == TEST)
    samples = {r["token"] for r in json.loads((version_dir / "sample.json").read_text())
               if r["scene_token"] == scene["token"]}

    def apply(anns):
        next(a for a in anns if a["sample_token"] in samples)["size"] = [-1.0, 4.0, 1.5]

    _edit_table(version_dir / "sample_annotation.json", apply)


def _duplicate_scene_name(version_dir):
    def apply(scenes):
        next(s for s in scenes if s["name"] == TRAIN)["name"] = TEST

    _edit_table(version_dir / "scene.json", apply)


@pytest.mark.parametrize("breakage, fragments", [
    (_break_pose("translation", [float("nan"), 0.0, 0.0]), ["ego_pose.json", "non-finite ego translation"]),
    (_break_pose("rotation", [0.0, 0.0, 0.0, 0.0]), ["ego_pose.json", "not a unit quaternion"]),
    (_teleport, ["ego_pose.json", "m/s"]),
    (_break_calibration, ["calibrated_sensor.json", "implausible sensor translation"]),
    (_swap_timestamps, ["sample_data.json", "timestamps must increase"]),
    (_duplicate_pose_token, ["ego_pose.json", "appear more than once"]),
    (_dangling_pose, ["sample_data.json", "ego_pose token 'lost'", "ego_pose.json does not hold"]),
    (_negative_box, ["sample_annotation.json", "box size"]),
    (_duplicate_scene_name, ["scene.json", f"scene name(s) appear more than once, e.g. {TEST!r}"]),
], ids=["nan-pose", "zero-quaternion", "teleport", "calibration", "timestamps", "duplicate-token",
        "dangling-pose", "negative-box", "duplicate-scene"])
def test_dataroot_invariants_are_refused_by_record(run, tmp_path, breakage, fragments):
    version_dir, _ = dataroot_copy(run, tmp_path)
    breakage(version_dir)
    with pytest.raises(AllogridError) as err:
        SceneReader(version_dir.parent, version_dir.name).check_scene(TEST)
    for fragment in fragments:
        assert fragment in str(err.value), str(err.value)


def test_the_untouched_dataroot_passes_every_check(run):
    params = yaml.safe_load((run / "params.yaml").read_text())
    reader = SceneReader(params["dataset"]["root"], params["dataset"]["version"])
    for scene in (TRAIN, TEST):
        reader.check_scene(scene)


def test_a_sweep_without_points_is_refused(run, tmp_path):
    version_dir, params = dataroot_copy(run, tmp_path)
    records, _ = _scene_records(version_dir, TEST)
    victim = version_dir.parent / records[0]["filename"]
    _replace(victim, b"")
    out = tmp_path / "g.npz"
    proc = allogrid("grids", "--params", params, "--scene", TEST, "--out", out, "--device", "cpu")
    refused(proc, victim.name, "holds no points")
    nothing_written(out)


def _regrid(src: Path, dst: Path, **meta_changes) -> None:
    arrays, meta = storage.read(src)
    dst.parent.mkdir(parents=True, exist_ok=True)
    storage.write(dst, arrays, {k: v for k, v in {**meta, **meta_changes}.items() if k != "format_version"})


def test_grid_files_of_different_parameters_are_not_combined(run, tmp_path):
    grids = tmp_path / "grids"
    shutil.copytree(run / "grids", grids)
    _regrid(run / "grids" / f"{TEST}.npz", grids / f"{TEST}.npz", resolution_m=0.5)
    out = tmp_path / "seq" / "allo"
    proc = allogrid("sequences", "--params", run / "params.yaml", "--frame", "allo", "--grids-dir", grids, "--out", out)
    refused(proc, "made with different parameters", "resolution_m", f"{TEST}.npz", f"{TRAIN}.npz")
    nothing_written(out)


def test_grid_files_must_match_the_run_and_their_names(run, tmp_path):
    from allogrid.sequences.build import build_sequences

    params = yaml.safe_load((run / "params.yaml").read_text())
    seq = params["sequence"]
    window = seq["frames_in"] + seq["frames_out"]
    expect = {key: (f"sequence.{key}", seq[key]) for key in ("frames_in", "frames_out", "dt_s")}
    grids = tmp_path / "grids"
    shutil.copytree(run / "grids", grids)
    train, test = grids / f"{TRAIN}.npz", grids / f"{TEST}.npz"

    def build():
        build_sequences([train], [test], "allo", [SIZE], window, 1, tmp_path / "seq", expect=expect)

    _regrid(run / "grids" / f"{TEST}.npz", test, dt_s=0.2)
    _regrid(run / "grids" / f"{TRAIN}.npz", train, dt_s=0.2)
    with pytest.raises(AllogridError, match=r"made with dt_s = 0.2, but sequence.dt_s is 0.1"):
        build()
    _regrid(run / "grids" / f"{TRAIN}.npz", train, frames_out=seq["frames_out"] + 1)
    with pytest.raises(AllogridError, match=rf"frames_in \+ frames_out = {window + 1} frames, expected {window}"):
        build()
    _regrid(run / "grids" / f"{TRAIN}.npz", train, scene=TEST)
    with pytest.raises(AllogridError, match=f"holds the grids of scene {TEST!r}, expected {TRAIN!r}"):
        build()
    arrays, meta = storage.read(run / "grids" / f"{TRAIN}.npz")
    arrays["ego_pose"][0, 2, 1] = np.nan
    storage.write(train, arrays, {k: v for k, v in meta.items() if k != "format_version"})
    shutil.copy(run / "grids" / f"{TEST}.npz", test)
    with pytest.raises(AllogridError, match=r"array 'ego_pose' holds NaN or infinite values in windows \[0\]"):
        build()
    nothing_written(tmp_path / "seq")


def _evaluate_in_process(run: Path, tmp_path: Path, models: Path, capsys):
    """`allogrid evaluate` of the run's PredRNN through `cli.main` (where a test patches
    something in this process): exit status, stderr, the outputs it would write."""
    outs = (tmp_path / "m.json", tmp_path / "m.csv", tmp_path / "m.npz")
    rc = cli.main(["evaluate", "--params", str(run / "params.yaml"), "--net", "predrnn", "--frame", "allo",
                   "--data", str(run / "seq"), "--models", str(models), "--lpips", str(run / "lpips.pt"),
                   "--out", str(outs[0]), "--per-frame", str(outs[1]), "--predictions", str(outs[2])])
    return rc, capsys.readouterr().err, outs


def _model_blob(run: Path) -> dict:
    return torch.load(run / "models" / "predrnn_allo" / "model.pt", map_location="cpu", weights_only=True)


@pytest.mark.parametrize("change, fragments", [
    (lambda b: b.update(frames_out=b["frames_out"] + 2), ["sequence.frames_out", "retrain"]),
    (lambda b: b.update(frame="ego"), ["trained on 'ego' frames, expected 'allo'"]),
    (lambda b: next(iter(b["state_dict"].values())).fill_(float("nan")), ["NaN or infinite"]),
    (lambda b: b["state_dict"].pop(next(iter(b["state_dict"]))), ["weights do not fit"]),
    # the counts it records are sizes: a float or a string must not reach a slice or a message
    (lambda b: b.update(frames_in=float(b["frames_in"])), ["frames_in = 3.0, expected a positive integer"]),
    (lambda b: b.update(frames_in=str(b["frames_in"])), ["frames_in = '3', expected a positive integer"]),
    (lambda b: b.update(input_size=str(b["input_size"])), ["input_size = '32', expected a positive integer"]),
    (lambda b: b.update(input_size=31), ["input_size = 31 is not a multiple of", "patch"]),
    # another network's keys: the file is named, not a params block
    (lambda b: b["net_config"].update(output="linear"), ["model.pt: its net_config", "does not build a predrnn"]),
], ids=["horizon", "frame-kind", "nan-weights", "missing-weight", "float-count", "string-count", "string-size",
        "size-not-a-multiple-of-the-patch", "keys-of-another-network"])
def test_a_model_that_does_not_fit_the_run_is_refused(run, tmp_path, capsys, change, fragments):
    blob = _model_blob(run)
    change(blob)
    (tmp_path / "models" / "predrnn_allo").mkdir(parents=True)
    torch.save(blob, tmp_path / "models" / "predrnn_allo" / "model.pt")
    rc, err, outs = _evaluate_in_process(run, tmp_path, tmp_path / "models", capsys)
    assert rc == 2, err
    for fragment in fragments:
        assert fragment in err, err
    nothing_written(*outs)


def test_lpips_weights_with_nan_are_refused(run, tmp_path):
    from allogrid.metrics.lpips import load_lpips

    state = LPIPS().state_dict()
    state["lins.0.weight"][:] = float("nan")
    save_lpips(state, tmp_path / "nan.pt", "any")
    with pytest.raises(AllogridError, match=r"nan.pt: weights \['lins.0.weight'\] hold NaN"):
        load_lpips(tmp_path / "nan.pt")


def test_lpips_weights_of_another_origin_are_refused(run, tmp_path):
    """Weights of the right shapes that `allogrid lpips-weights` did not convert from the
    published archive (a bare state dict, or another archive) would give LPIPS figures that
    are not the paper's metric."""
    bare = tmp_path / "bare.pt"
    torch.save({"state_dict": LPIPS().state_dict()}, bare)
    proc, outs = _evaluate(run, tmp_path, run / "models", bare)
    refused(proc, "bare.pt: format None", LPIPS_FORMAT)
    nothing_written(*outs)
    other = tmp_path / "other.pt"
    save_lpips(LPIPS().state_dict(), other, "0" * 64)
    proc, outs = _evaluate(run, tmp_path, run / "models", other)
    refused(proc, "other.pt: converted from an archive of sha256 '000", "evaluate.lpips_sha256")
    nothing_written(*outs)


def test_a_float_where_a_count_belongs_is_refused_by_the_schema(run, tmp_path):
    """YAML's `25.0` is a float, which JSON Schema would let pass as an integer."""
    params = yaml.safe_load((run / "params.yaml").read_text())
    params["sequence"]["frames_out"] = float(params["sequence"]["frames_out"])
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(params))
    out = tmp_path / "models" / "predrnn_allo"
    proc = allogrid("train", "--params", path, "--net", "predrnn", "--frame", "allo", "--data", run / "seq",
                    "--out", out, "--device", "cpu")
    refused(proc, "invalid parameters in", str(path))
    assert "sequence.frames_out: 4.0 is not of type 'integer'" in proc.stderr
    assert not out.exists()


def test_an_input_size_the_network_cannot_take_is_refused_before_training(run, tmp_path):
    params = yaml.safe_load((run / "params.yaml").read_text())
    params["models"]["predrnn"]["patch"] = 5  # 32 px are not whole 5 x 5 patches
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(params))
    out = tmp_path / "models" / "predrnn_allo"
    proc = allogrid("train", "--params", path, "--net", "predrnn", "--frame", "allo", "--data", run / "seq",
                    "--out", out, "--device", "cpu")
    refused(proc, "models.predrnn.input_size = 32 is not a multiple of 5", "patch x patch")
    assert not out.exists()


def test_a_test_set_of_another_run_is_refused(run, tmp_path):
    data = tmp_path / "seq"
    shutil.copytree(run / "seq", data)
    meta = json.loads((data / "allo" / "meta.json").read_text())
    # a record consistent in itself (as many windows as its count), of a run with more windows
    meta["test"]["count"] += 3
    meta["test"]["windows"] += meta["test"]["windows"][-1:] * 3
    (data / "allo" / "meta.json").write_text(json.dumps(meta))
    proc, outs = _evaluate(run, tmp_path, run / "models", run / "lpips.pt", data=data)
    refused(proc, "meta.json lists", "mixes two runs")
    nothing_written(*outs)
    meta["frame"] = "ego"
    (data / "allo" / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(AllogridError, match="describes 'ego' sequences, expected 'allo'"):
        from allogrid.sequences.files import read_meta

        read_meta(data / "allo", "allo")


def test_scores_of_a_network_that_predicts_nan_are_refused(run, tmp_path, capsys, monkeypatch):
    """Finite weights can still diverge to NaN predictions (an overflow in training): the
    evaluation names the model rather than write NaN scores for Table I."""
    from allogrid.models.predict import Predictor

    real = Predictor.predict

    def diverged(self, *args, **kwargs):
        return real(self, *args, **kwargs) * float("nan")

    monkeypatch.setattr(Predictor, "predict", diverged)
    rc, err, outs = _evaluate_in_process(run, tmp_path, run / "models", capsys)
    assert rc == 2, err
    assert "predrnn_allo: its scores hold NaN or infinite values" in err
    nothing_written(*outs)


def test_training_on_sequences_of_the_other_frame_kind_is_refused(run, tmp_path):
    """`--sequences` pointing at the allo folder for an ego model: the folder's record says
    which frame kind its windows are."""
    out = tmp_path / "models" / "predrnn_ego"
    proc = allogrid("train", "--params", run / "params.yaml", "--net", "predrnn", "--frame", "ego",
                    "--sequences", run / "seq" / "allo", "--out", out, "--device", "cpu")
    refused(proc, "meta.json describes 'allo' sequences, expected 'ego'")
    assert not out.exists()


def _sequences_with(run: Path, tmp_path: Path, edit) -> Path:
    data = tmp_path / "seq"
    shutil.copytree(run / "seq", data)
    path = data / "allo" / "meta.json"
    meta = json.loads(path.read_text())
    edit(meta, data / "allo")
    path.write_text(json.dumps(meta))
    return data


def _longer_test_windows(meta: dict, folder: Path) -> None:
    frames = np.load(folder / f"test_{SIZE}.npy")
    masks = np.load(folder / f"test_mask_{SIZE}.npy")
    np.save(folder / f"test_{SIZE}.npy", np.concatenate([frames, frames[:, :2]], axis=1))
    np.save(folder / f"test_mask_{SIZE}.npy", np.concatenate([masks, masks[:, :2]], axis=1))
    pose = folder / "test_ego_pose.npy"
    if pose.is_file():
        p = np.load(pose)
        np.save(pose, np.concatenate([p, p[:, :2]], axis=1))


@pytest.mark.parametrize("edit, fragments", [
    (lambda m, f: m.update(dt_s=2 * m["dt_s"]), ["the sequences were made at dt_s", "sequence.dt_s"]),
    (lambda m, f: m["grids"].update(frames_out=m["grids"]["frames_out"] + 1),
     ["the sequences were made with frames_out", "sequence.frames_out"]),
    (_longer_test_windows, ["lists windows of 7 frames, but the test arrays beside it hold 9", "mixes two runs"]),
    (lambda m, f: np.save(f / f"test_mask_{SIZE}.npy", np.zeros_like(np.load(f / f"test_mask_{SIZE}.npy"))),
     ["no cell of any test window lies in the common region"]),
    (lambda m, f: (f / "test_ego_pose.npy").unlink(), ["missing", "test_ego_pose.npy", "allogrid sequences"]),
], ids=["period", "horizon", "window-length", "empty-mask", "no-ego-poses"])
def test_sequences_made_for_another_run_are_refused_by_evaluate(run, tmp_path, edit, fragments):
    """Scores labelled with this run's horizons must come from windows of this run's period
    and length; a mask with no cell at all would give every score empty."""
    data = _sequences_with(run, tmp_path, edit)
    proc, outs = _evaluate(run, tmp_path, run / "models", run / "lpips.pt", data=data)
    refused(proc, *fragments)
    nothing_written(*outs)


@pytest.mark.parametrize("command, option", [("grids", "--threads"), ("data", "--jobs"), ("synth", "--jobs")])
def test_a_count_of_threads_or_jobs_below_one_is_refused(run, tmp_path, command, option):
    """`--threads -1` ran on one thread without a word; `--jobs 0` is no number of processes."""
    extra = {"grids": ["--scene", TEST, "--out", tmp_path / "g.npz"], "data": ["--out", tmp_path / "d.json"],
             "synth": []}[command]
    proc = allogrid(command, "--params", run / "params.yaml", option, "0", *extra)
    refused(proc, f"argument {option}: 0 is not at least 1")


# ---- a params file that is not text, a scene that disagrees with its chain, a full disk ----


def test_a_params_file_that_is_not_text_is_refused(run, tmp_path):
    bad = tmp_path / "params.yaml"
    bad.write_bytes((run / "params.yaml").read_bytes().replace(b"dataset:", b"dataset:\xff\xfe", 1))
    proc = allogrid("grids", "--params", bad, "--scene", TEST, "--out", tmp_path / "g.npz")
    refused(proc, str(bad), "is not UTF-8 text")
    nothing_written(tmp_path / "g.npz")


def test_a_scene_whose_last_sample_disagrees_with_its_chain_is_refused(run, tmp_path):
    version_dir, params = dataroot_copy(run, tmp_path)

    def early_end(scenes):
        scene = next(s for s in scenes if s["name"] == TEST)
        scene["last_sample_token"] = scene["first_sample_token"]

    _edit_table(version_dir / "scene.json", early_end)
    out = tmp_path / "g.npz"
    proc = allogrid("grids", "--params", params, "--scene", TEST, "--out", out, "--device", "cpu")
    refused(proc, str(version_dir / "scene.json"), f"scene {TEST!r} has last_sample_token",
            "but its chain of samples ends at")
    nothing_written(out, tmp_path / "g.accuracy.json")


def _on_a_small_disk(size_kb: int, folder: Path, *argv) -> subprocess.CompletedProcess:
    """``allogrid argv`` with ``folder`` a file system of ``size_kb`` (a tmpfs in a mount
    namespace of its own: a real full disk, for this command only)."""
    folder.mkdir(parents=True, exist_ok=True)
    if subprocess.run(["unshare", "-rm", "true"], capture_output=True).returncode != 0:
        pytest.fail("unshare -rm (a user and mount namespace) is not permitted here: no small disk to fill")
    command = " ".join(shlex.quote(str(a)) for a in (ALLOGRID, *argv))
    env = {**os.environ, "ALLOGRID_NO_PROGRESS": "1", "OMP_NUM_THREADS": "1"}
    return subprocess.run(["unshare", "-rm", "sh", "-c", f"mount -t tmpfs -o size={size_kb}k tmpfs "
                           f"{shlex.quote(str(folder))} && exec {command}"], capture_output=True, text=True, env=env)


def test_a_disk_without_room_for_the_grid_file_is_refused_before_the_filter(run, tmp_path):
    disk = tmp_path / "small"
    out = disk / "g.npz"
    proc = _on_a_small_disk(64, disk, "grids", "--params", run / "params.yaml", "--scene", TEST,
                            "--out", out, "--device", "cpu")
    refused(proc, f"not enough space to write {out}", "MB needed", "MB free on the file system of")
    assert "filter" not in proc.stderr  # refused before the work


def test_a_disk_that_fills_while_writing_is_named(run, tmp_path):
    disk = tmp_path / "small"
    out = disk / "dataset.json"
    params = yaml.safe_load((run / "params.yaml").read_text())
    params["dataset"]["root"] = str(tmp_path / "synth")  # the dataroot off the small disk
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    proc = _on_a_small_disk(16, disk, "data", "--params", tmp_path / "params.yaml", "--out", out)
    refused(proc, "no space left to write", "MB free on the file system of", "nothing was written")
    assert "Traceback" not in proc.stderr
