"""Predict chosen windows with a trained network, from a grid file or a sequences folder.

Reads a ``model.pt`` of `allogrid train` and either one scene's grid file (``--grids``,
``resources/grids/<scene>.npz`` or a user's own file of that format) or a sequences folder
(``--sequences``, ``resources/sequences/<frame>``; ``--split test`` or ``train``). The
windows are fed as the evaluation feeds its test windows (resized to the model's input
size, blacked out outside the common region; training windows as the training reads
them) and predicted as `allogrid evaluate` predicts them. Writes ``--out`` (npz: inputs,
predictions, truth, common region; docs/file-formats.md) and, with ``--gif``, an animation
per window: truth beside prediction, the common region outlined. A grid of another
resolution, side, period or horizon than the model's is refused by name. Reads the
sections grids, sequence, evaluate (batch_size, seed), report (gif_fps) and models.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

log = logging.getLogger(__name__)


def window_list(text: str) -> list[int]:
    """``--windows 0,3``: distinct whole numbers >= 0, comma-separated."""
    try:
        rows = [int(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of window numbers (e.g. 0,3)") from None
    if any(r < 0 for r in rows) or len(set(rows)) != len(rows):
        raise argparse.ArgumentTypeError(f"{text!r}: expected distinct window numbers >= 0")
    return rows


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", required=True, type=Path,
                        help="a model.pt of `allogrid train`, e.g. results/models/predrnn_allo/model.pt")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--grids", type=Path, help="one scene's grid file, e.g. resources/grids/synth-test-0000.npz")
    source.add_argument("--sequences", type=Path, help="a sequences folder, e.g. resources/sequences/allo")
    parser.add_argument("--split", choices=["test", "train"], default="test",
                        help="which windows of --sequences (default: %(default)s)")
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--windows", type=window_list, help="window numbers in the source, e.g. 0,3")
    which.add_argument("--all", action="store_true", help="every window of the source")
    parser.add_argument("--out", required=True, type=Path, help="predictions npz (docs/file-formats.md)")
    parser.add_argument("--gif", type=Path, default=None,
                        help="animation: this file for one window, <stem>_<window>.gif each for several")
    parser.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda", "mps"],
                        help="where the network runs (default: %(default)s)")


def model_identity(path: Path) -> tuple[str, str]:
    """The network and frame kind a ``model.pt`` says it holds, refused unless both are known."""
    from allogrid import torch_files
    from allogrid.errors import AllogridError
    from allogrid.models import registry
    from allogrid.sequences.windows import FRAME_KINDS

    if not path.is_file():
        raise AllogridError(f"no trained model at {path} (expected a model.pt written by `allogrid train`, "
                            "e.g. results/models/predrnn_allo/model.pt)")
    blob = torch_files.load_dict(path, "a model.pt written by `allogrid train`")
    net, frame = blob.get("net"), blob.get("frame")
    if not isinstance(net, str) or net not in registry.names(trainable=True):
        raise AllogridError(f"{path}: net = {net!r}, expected one of the registered networks "
                            f"{registry.names(trainable=True)} (a model.pt written by `allogrid train`)")
    if frame not in FRAME_KINDS:
        raise AllogridError(f"{path}: frame = {frame!r}, expected one of {FRAME_KINDS} "
                            "(a model.pt written by `allogrid train`)")
    return net, frame


def gif_paths(gif: Path | None, indices) -> list[Path]:
    if gif is None:
        return []
    if len(indices) == 1:
        return [gif]
    return [gif.with_name(f"{gif.stem}_{int(i)}{gif.suffix}") for i in indices]


def predict_windows(predictor, windows, ev: dict, device):
    """The windows' predictions, uint8 (N, frames_out, 3, size, size), computed as
    `allogrid evaluate` computes the ones it keeps (masked to the common region where the
    windows are)."""
    import numpy as np

    from allogrid.commands.evaluate import fix_arithmetic
    from allogrid.errors import AllogridError
    from allogrid.metrics.evaluate import evaluate_sequences

    fix_arithmetic(ev["seed"])

    def predict(x, velocity=None):
        return predictor.predict(x, batch_size=ev["batch_size"], velocity=velocity)

    n = len(windows.indices)
    terms = evaluate_sequences(predict, windows.frames, windows.masks, predictor.frames_in, predictor.frames_out,
                               lpips_net=None, batch_size=ev["batch_size"], device=device, mse_over=ev["mse_over"],
                               static_threshold=ev["static_threshold"], keep=range(n), velocity=windows.velocity)
    # a network whose weights diverged predicts NaN, which uint8 would turn into black frames
    if not np.isfinite(terms.num["ssim"]).all():
        raise AllogridError(f"{predictor.name}: its predictions hold NaN or infinite values (a model whose weights "
                            "diverged?): retrain it")
    return np.stack([terms.kept[i] for i in range(n)])


def write_outputs(args, net: str, frame: str, windows, predictions, dt_s: float, fps: float) -> None:
    """The npz and the GIFs, all in place together or none."""
    from contextlib import ExitStack

    import numpy as np

    from allogrid.atomic import atomic_path
    from allogrid.report.figures import animation

    fin = windows.frames.shape[1] - predictions.shape[1]
    arrays = {
        "indices": windows.indices, "scenes": np.asarray(windows.scenes, dtype=str),
        "start_frame": windows.start_frames,
        "inputs": windows.frames[:, :fin], "predictions": predictions, "targets": windows.frames[:, fin:],
        "input_masks": windows.masks[:, :fin], "masks": windows.masks[:, fin:],
        "masked": np.bool_(windows.masked), "dt_s": np.float64(dt_s), "net": np.asarray(net),
        "frame": np.asarray(frame), "split": np.asarray(args.split if args.sequences else "test"),
        "source": np.asarray(str(args.sequences or args.grids)),
    }
    with ExitStack() as stack:
        for position, path in enumerate(gif_paths(args.gif, windows.indices)):
            tmp = stack.enter_context(atomic_path(path))
            animation(position, arrays, {net: arrays}, tmp, fps,
                      region=windows.masks[position] if windows.masked else None)
        with atomic_path(args.out) as tmp:
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, **arrays)


def run(args: argparse.Namespace) -> int:
    from allogrid import prediction_inputs
    from allogrid.commands.evaluate import evaluation_device
    from allogrid.errors import AllogridError
    from allogrid.models import registry
    from allogrid.models.predict import load_predictor
    from allogrid.params import load
    from allogrid.writable import check_outputs

    params = load(args.params)
    if args.grids is not None and args.split != "test":
        raise AllogridError("--split applies to --sequences only: a grid file's windows are fed as test windows")
    check_outputs(files=[args.out, args.gif])
    ev, seq = params["evaluate"], params["sequence"]
    registry.import_modules(params)
    net, frame = model_identity(args.model)
    device = evaluation_device(args.device, "--device")
    predictor = load_predictor(net, frame, model_path=args.model, device=device,
                               frames_in=seq["frames_in"], frames_out=seq["frames_out"])
    expect = prediction_inputs.expected_geometry(params, predictor.frames_in, predictor.frames_out,
                                                 str(args.params))
    choice = None if args.all else args.windows
    if args.grids is not None:
        windows = prediction_inputs.from_grid_file(args.grids, frame, predictor.input_size, expect, choice,
                                                   predictor.needs_velocity)
    else:
        if not args.sequences.is_dir():
            raise AllogridError(f"no sequences folder at {args.sequences} (written by `allogrid sequences`, "
                                f"e.g. resources/sequences/{frame})")
        windows = prediction_inputs.from_sequences(args.sequences, frame, args.split, predictor.input_size, expect,
                                                   choice, predictor.needs_velocity, str(args.params))
    log.info("%s/%s: %d windows at %d px on %s", net, frame, len(windows.indices), predictor.input_size, device)
    predictions = predict_windows(predictor, windows, ev, device)
    write_outputs(args, net, frame, windows, predictions, seq["dt_s"], params["report"]["gif_fps"])
    log.info("wrote %s%s", args.out, f" and {len(gif_paths(args.gif, windows.indices))} GIF(s)" if args.gif else "")
    return 0
