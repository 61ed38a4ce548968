"""Score one model (network or baseline) on the test sequences of one frame kind.

Reads ``<data>/<frame>/test_<size>.npy``, ``test_mask_<size>.npy`` and ``test_ego_pose.npy``
(the sequences stage; for baselines that move cells along the filter's velocity also
``test_last_input_velocity_<size>.npy`` and ``meta.json``, and for the velocity end-point error
of those ``test_future_velocity_<size>.npy``; the ego poses also feed the oracle of the ego's
own motion, ``ego_persistence``), predicts every test sequence with ``allogrid.models.predict``, and
writes MSE, SSIM, LPIPS and the beyond-paper measures per predicted frame, their averages
over the horizon and 95% bootstrap intervals (``--out``, JSON), the per-frame values
(``--per-frame``, CSV) and the predictions of the qualitative sequences
(``--predictions``, npz) for the report.
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import time
from pathlib import Path

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--net", required=True, help="registered network or baseline name")
    parser.add_argument("--frame", required=True, choices=["allo", "ego"], help="the frame kind the model was trained on")
    parser.add_argument("--data", default="resources/sequences", help="sequences stage output folder")
    parser.add_argument("--sequences", default=None,
                        help="this frame kind's sequences folder (default: <data>/<frame>)")
    parser.add_argument("--models", default="results/models", help="trained models folder")
    parser.add_argument("--model", default=None,
                        help="a network's model.pt (default: <models>/<net>_<frame>/model.pt; baselines: none)")
    parser.add_argument("--lpips", default="resources/lpips/alex_lpips_v0.1.pt", help="converted LPIPS weights")
    parser.add_argument("--out", required=True, help="metrics JSON, e.g. results/metrics/NET_FRAME.json")
    parser.add_argument("--per-frame", required=True,
                        help="per-frame CSV, e.g. results/metrics/NET_FRAME_per_frame.csv")
    parser.add_argument("--predictions", required=True,
                        help="qualitative predictions npz, e.g. results/predictions/NET_FRAME.npz")


def available_sizes(frame_dir: Path) -> list[int]:
    sizes = []
    for p in frame_dir.glob("test_*.npy"):
        m = re.fullmatch(r"test_(\d+)\.npy", p.name)
        if m:
            sizes.append(int(m.group(1)))
    return sorted(sizes)


def load_test_set(frame_dir: Path, size: int):
    import numpy as np

    from allogrid.errors import AllogridError
    from allogrid.npy import NpyRows, open_npy

    frames_path = frame_dir / f"test_{size}.npy"
    mask_path = frame_dir / f"test_mask_{size}.npy"
    for p in (frames_path, mask_path):
        if not p.is_file():
            raise AllogridError(f"missing {p} (the sequences stage writes it for every models.<net>.input_size); "
                                f"found sizes {available_sizes(frame_dir)}")
    # read a batch of rows at a time, not memory-mapped: the evaluation's resident memory then
    # stays flat however many windows there are (allogrid.npy.NpyRows)
    frames = NpyRows(frames_path, f"uint8 (N, T, 3, {size}, {size}), written by `allogrid sequences`")
    masks = NpyRows(mask_path, f"bool (N, T, {size}, {size}), written by `allogrid sequences`")
    if frames.dtype != np.uint8 or frames.ndim != 5 or frames.shape[2] != 3 or frames.shape[3:] != (size, size):
        raise AllogridError(f"{frames_path}: expected uint8 (N, T, 3, {size}, {size}), got {frames.dtype} {frames.shape}")
    if masks.dtype != bool or masks.shape != (frames.shape[:2] + frames.shape[3:]):
        raise AllogridError(f"{mask_path}: expected bool {frames.shape[:2] + frames.shape[3:]}, got {masks.dtype} {masks.shape}")
    # every score is a mean over the common region: with none, each would be empty (null)
    if masks.shape[0] and not any(block.any() for _, block in masks.blocks(64)):
        raise AllogridError(f"{mask_path}: no cell of any test window lies in the common region (all False); "
                            "expected the region both views observed, written by `allogrid sequences`")
    pose_path = frame_dir / "test_ego_pose.npy"
    # the sequences stage writes it with the arrays; without it Fig. 4 would pick its panels
    # without the ego's turn and no one would know
    if not pose_path.is_file():
        raise AllogridError(f"missing {pose_path} (the ego poses of the test windows, written by `allogrid sequences` "
                            "beside the arrays)")
    pose = open_npy(pose_path, "float64 (N, T, 3), written by `allogrid sequences`", mmap=False)
    if pose is not None and pose.shape != frames.shape[:2] + (3,):
        raise AllogridError(f"{pose_path}: expected (N, T, 3) = {frames.shape[:2] + (3,)}, got {pose.shape}")
    if pose is not None and not np.isfinite(pose).all():
        raise AllogridError(f"{pose_path}: ego poses of test sequences {np.flatnonzero(~np.isfinite(pose).all(axis=(1, 2)))[:5].tolist()} "
                            "are not finite (expected x, y [m], yaw [rad] from the grid files)")
    return frames, masks, pose


def json_default(obj):
    import numpy as np

    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def evaluation_device(name: str, key: str = "evaluate.device"):
    """``evaluate.device`` (or the option ``key`` names) as a torch device; on the CPU, one thread."""
    import torch

    from allogrid.devices import resolve_device

    device = resolve_device(name, key)
    if device.type == "cpu":
        # one thread: float32 reductions split across threads round differently, so scores
        # moved in the 7th digit with the core count (Snakemake runs a job with
        # OMP_NUM_THREADS=1, DVC with all cores); single-threaded, both write the same bytes
        torch.set_num_threads(1)
    return device


def fix_arithmetic(seed: int) -> None:
    """Seed torch and keep float32 matmuls and convolutions in full precision, so that a
    prediction does not depend on where it was computed."""
    import torch

    torch.manual_seed(seed)
    # cuDNN's default TF32 convolutions keep 10 mantissa bits; scores must not depend on
    # whether they were computed on a GPU or the CPU
    torch.backends.cudnn.allow_tf32 = False
    torch.backends.cuda.matmul.allow_tf32 = False


def checked_predictor(args, ev: dict, seq: dict, device):
    """The model or baseline to score, refused if it predicts another horizon than the run's."""
    from allogrid.errors import AllogridError
    from allogrid.models.baselines import baseline_config
    from allogrid.models.predict import load_predictor

    frames_in, frames_out = seq["frames_in"], seq["frames_out"]
    # Baselines take no parameters from `models` (only networks have blocks there), so a
    # network's learning rate never reruns a baseline's evaluation.
    predictor = load_predictor(args.net, args.frame, models_dir=args.models, model_path=args.model, device=device,
                               frames_in=frames_in, frames_out=frames_out, config=baseline_config(args.net, ev))
    # a network predicts the horizon it was trained for: scored against another split of
    # the window, its frames would be compared with the wrong targets
    if (predictor.frames_in, predictor.frames_out) != (frames_in, frames_out):
        raise AllogridError(
            f"{args.net}_{args.frame} was trained with frames_in = {predictor.frames_in}, frames_out = "
            f"{predictor.frames_out}, but sequence.frames_in = {frames_in}, sequence.frames_out = {frames_out} "
            f"in {args.params}: retrain it, or evaluate it with the parameters it was trained with")
    return predictor


def checked_test_set(args, frame_dir: Path, seq: dict, size: int):
    """The test frames, masks and ego poses at ``size``, refused unless its folder's
    ``meta.json`` describes them and this run made them."""
    from allogrid.errors import AllogridError
    from allogrid.sequences.files import check_meta_fits_run, read_meta

    frames, masks, pose = load_test_set(frame_dir, size)
    # arrays of one sequences run: a test set copied in from another would be scored under
    # this run's scene list
    meta = read_meta(frame_dir, args.frame)
    check_meta_fits_run(meta, frame_dir, seq, "test", frames.shape[1], args.params)
    listed = meta.get("test", {}).get("count")
    if listed != len(frames):
        raise AllogridError(f"{frame_dir / f'test_{size}.npy'} holds {len(frames)} test sequences but "
                            f"{frame_dir / 'meta.json'} lists {listed}: the folder mixes two runs of `allogrid sequences`")
    return frames, masks, pose


def window_ego_motion(frame_dir: Path, frame: str, pose, frames_in: int, frames_out: int, size: int):
    """For a predictor given the future ego poses: each window's poses after its last input
    frame in that frame's view (``baselines.ego_motion_px``), (N, frames_out, 3). The allo
    view of a window is fixed in the world, so there the view does not move: zeros."""
    import numpy as np

    from allogrid.errors import AllogridError
    from allogrid.models.baselines import ego_motion_px
    from allogrid.sequences.files import read_meta

    if frame == "allo":
        return np.zeros((len(pose), frames_out, 3), np.float32)
    size_m = read_meta(frame_dir, frame).get("size_m")
    if not (isinstance(size_m, int | float) and not isinstance(size_m, bool) and size_m > 0):
        raise AllogridError(f"{frame_dir / 'meta.json'}: size_m is {size_m!r}, expected the view's side in metres "
                            "(written by `allogrid sequences`)")
    return ego_motion_px(pose[:, frames_in - 1:frames_in + frames_out], float(size_m), size)


def velocity_reference(frame_dir: Path, frame: str, predictor, frames, frames_in: int, size: int):
    """For a predictor of a velocity field: (``predict_velocity`` in m/s, the future frames'
    velocity); otherwise, or when the folder keeps the future velocity at another size than
    the predictor's (``evaluate.baseline_input_size`` set below the largest), (None, None): its
    end-point error is then null, with a warning."""
    import torch

    from allogrid.sequences.files import (
        future_velocity_name,
        future_velocity_record,
        open_future_velocity,
        read_meta,
    )

    if not predictor.predicts_velocity:
        return None, None
    meta = read_meta(frame_dir, frame)
    kept = future_velocity_record(meta, frame_dir / "meta.json")
    if kept["size"] != size:
        log.warning("%s/%s: the velocity end-point error is not scored: %s keeps the future velocity at %d px "
                    "(the largest input size), the baseline runs at %d px (evaluate.baseline_input_size)",
                    predictor.name, frame, frame_dir, kept["size"], size)
        return None, None
    from allogrid.npy import NpyRows

    # its record, shape and dtype checked there (a memory map reads only the header); the rows
    # then read a batch at a time, like the frames
    open_future_velocity(frame_dir, size, frames_in, frames.shape, frame=frame)
    reference = NpyRows(frame_dir / future_velocity_name("test", size), "the future velocity checked above")
    mps_per_px = float(meta["size_m"]) / (float(meta["dt_s"]) * size)

    def predict_velocity(x, velocity):
        field, covered = predictor.predict_velocity(x, velocity)
        return field * torch.tensor(mps_per_px, dtype=torch.float32), covered

    return predict_velocity, reference


def write_outputs(args, summary: dict, terms, frames, masks, pose, keep: list[int], size: int) -> None:
    """The per-frame CSV, the qualitative predictions and, last, the metrics JSON."""
    import numpy as np

    from allogrid.atomic import atomic_path, write_text_atomic
    from allogrid.metrics.evaluate import per_frame_table
    from allogrid.report.selection import heading_change_rad

    frames_in, frames_out, dt_s = summary["frames_in"], summary["frames_out"], summary["dt_s"]
    header, rows = per_frame_table(terms, dt_s)
    with atomic_path(Path(args.per_frame)) as tmp:
        np.savetxt(tmp, rows, delimiter=",", header=",".join(header), comments="",
                   fmt=["%d", "%d", "%.6g"] + ["%.8g"] * (len(header) - 3))
    idx = np.asarray(keep, dtype=np.int64)
    kept = (np.stack([terms.kept[i] for i in keep]) if keep
            else np.zeros((0, frames_out, 3, size, size), np.uint8))
    with atomic_path(Path(args.predictions)) as tmp:
        np.savez_compressed(
            tmp, indices=idx, predictions=kept,
            inputs=np.asarray(frames[idx, :frames_in]),
            targets=np.asarray(frames[idx, frames_in:frames_in + frames_out]),
            masks=np.asarray(masks[idx, frames_in:frames_in + frames_out]),
            heading_change_rad=heading_change_rad(pose[idx]) if pose is not None else np.full(len(idx), np.nan),
            dt_s=np.float64(dt_s),
        )
    # JSON last: it is the file the workflow waits for
    write_text_atomic(Path(args.out), json.dumps(summary, indent=1, default=json_default) + "\n")


def run(args: argparse.Namespace) -> int:
    from allogrid.errors import AllogridError
    from allogrid.metrics.evaluate import evaluate_sequences, summarise
    from allogrid.metrics.lpips import load_lpips
    from allogrid.models import registry
    from allogrid.params import load
    from allogrid.report.selection import qualitative_indices
    from allogrid.sequences.files import load_last_input_velocity
    from allogrid.writable import check_outputs

    params = load(args.params)
    check_outputs(files=[args.out, args.per_frame, args.predictions])
    ev, seq = params["evaluate"], params["sequence"]
    frames_in, frames_out, dt_s = seq["frames_in"], seq["frames_out"], seq["dt_s"]
    device = evaluation_device(ev["device"])
    frame_dir = Path(args.sequences) if args.sequences else Path(args.data) / args.frame
    if not frame_dir.is_dir():
        raise AllogridError(f"no sequences for frame {args.frame!r}: {frame_dir} does not exist")
    registry.import_modules(params)
    if args.net not in registry.names():
        raise AllogridError(f"--net {args.net!r} is not registered; known: {registry.names()}")

    predictor = checked_predictor(args, ev, seq, device)
    size = predictor.input_size or ev["baseline_input_size"]
    if size is None:
        sizes = available_sizes(frame_dir)
        if not sizes:
            raise AllogridError(f"no test_<size>.npy in {frame_dir}")
        size = sizes[-1]
    size = int(size)
    frames, masks, pose = checked_test_set(args, frame_dir, seq, size)
    keep = qualitative_indices(len(frames), ev["qualitative_sequences"], pose)
    velocity = (load_last_input_velocity(frame_dir, "test", size, frames_in, frames.shape, frame=args.frame)
                if predictor.needs_velocity else None)
    ego_motion = (window_ego_motion(frame_dir, args.frame, pose, frames_in, frames_out, size)
                  if predictor.needs_poses else None)
    predict_velocity, future_velocity = velocity_reference(frame_dir, args.frame, predictor, frames, frames_in, size)
    lpips_net = load_lpips(args.lpips, device, source_sha256=ev["lpips_sha256"])
    fix_arithmetic(ev["seed"])

    def predict(x, velocity=None, ego_motion=None):
        return predictor.predict(x, batch_size=ev["batch_size"], velocity=velocity, ego_motion=ego_motion)

    log.info("%s/%s: %d test sequences at %d px on %s", args.net, args.frame, len(frames), size, device)
    t0 = time.perf_counter()
    terms = evaluate_sequences(predict, frames, masks, frames_in, frames_out, lpips_net=lpips_net,
                               batch_size=ev["batch_size"], device=device, mse_over=ev["mse_over"],
                               static_threshold=ev["static_threshold"], keep=keep, velocity=velocity,
                               ego_motion=ego_motion, predict_velocity=predict_velocity,
                               future_velocity=future_velocity)
    elapsed = time.perf_counter() - t0
    # timings go to the log, not into the metrics file: they change on every run and would
    # be noise in `dvc metrics diff`
    frames_per_s = len(frames) * frames_out / elapsed if elapsed > 0 else 0.0
    summary = {
        "net": args.net, "frame": args.frame, "baseline": not registry.is_trainable(args.net),
        "net_config": predictor.net_config,
        "input_size": size, "n_sequences": int(len(frames)), "frames_in": frames_in,
        "frames_out": frames_out, "dt_s": dt_s, "device": str(device),
        "mse_over": ev["mse_over"], "static_threshold": ev["static_threshold"],
        "bootstrap_samples": ev["bootstrap_samples"], "seed": ev["seed"],
        "qualitative_sequences": keep,
        "metrics": summarise(terms, dt_s, ev["bootstrap_samples"], ev["seed"]),
    }
    # a network whose weights went non-finite predicts NaN everywhere: refuse its scores
    # here, by name, rather than write NaN into the metrics that Table I reads
    try:
        json.dumps(summary["metrics"], allow_nan=False, default=json_default)
    except ValueError:
        raise AllogridError(f"{args.net}_{args.frame}: its scores hold NaN or infinite values, so its predictions "
                            f"do not (a model whose weights diverged?): retrain it") from None
    write_outputs(args, summary, terms, frames, masks, pose, keep, size)
    m = summary["metrics"]
    log.info("%s/%s: MSE %.4f x1e-2, SSIM %.4f, LPIPS %s (%.1f s, %.1f frames/s)", args.net, args.frame,
             100 * (m["mse"]["mean"] or float("nan")), m["ssim"]["mean"] or float("nan"),
             m["lpips"]["mean"], elapsed, frames_per_s)
    return 0
