"""The prediction API the evaluation stage uses, for trained networks and baselines alike.

>>> p = load_predictor("predrnn", "allo")            # reads results/models/predrnn_allo/model.pt
>>> pred = p.predict(inputs)                         # (B, frames_in, 3, H, W) -> (B, frames_out, 3, H, W)

``inputs`` may be a torch tensor or a numpy array, uint8 (x255, as stored by the sequences
stage) or float in [0, 1]; predictions are float32 CPU tensors in [0, 1]. Baselines need no
checkpoint; their ``input_size`` is ``None`` (any size) unless one is passed. A predictor whose
module ``needs_velocity`` (the ``extrapolation`` baseline) also takes ``velocity``: the filter's
velocity at the last input frame, (B, 2, H, W) pixels per frame (v_col, v_row). One whose
module ``needs_poses`` (the ``ego_persistence`` oracle) takes ``ego_motion``: each future ego
pose in the last input frame's view, (B, frames_out, 3) (``baselines.ego_motion_px``).
One whose module ``predicts_velocity`` (the two filter extrapolations) also gives the velocity
field its frames carry: ``predict_velocity(inputs, velocity)``.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import torch

from allogrid import torch_files
from allogrid.errors import AllogridError
from allogrid.models import registry
from allogrid.values import is_count

log = logging.getLogger(__name__)

MODEL_FORMAT = 1  # bump when the layout of model.pt changes
MODEL_KEYS = ("format", "net", "frame", "frames_in", "frames_out", "input_size", "net_config", "state_dict")


class Predictor:
    def __init__(self, name: str, module: torch.nn.Module, input_size: int | None,
                 frames_in: int, frames_out: int, device: torch.device):
        self.name = name
        self.module = module.to(device).eval()
        self.input_size = input_size
        self.frames_in = frames_in
        self.frames_out = frames_out
        self.device = device
        self.net_config: dict[str, Any] = {}
        self.needs_velocity = bool(getattr(module, "needs_velocity", False))
        self.needs_poses = bool(getattr(module, "needs_poses", False))
        self.predicts_velocity = bool(getattr(module, "predicts_velocity", False))

    def _as_float(self, inputs) -> torch.Tensor:
        x = torch.from_numpy(np.ascontiguousarray(inputs)) if isinstance(inputs, np.ndarray) else inputs
        x = x.to(self.device)
        x = x.float() / 255.0 if x.dtype == torch.uint8 else x.float()
        if x.ndim != 5 or x.shape[2] != 3:
            raise AllogridError(f"{self.name}: inputs must be (B, T, 3, H, W), got {tuple(x.shape)}")
        if self.input_size is not None and tuple(x.shape[-2:]) != (self.input_size, self.input_size):
            raise AllogridError(
                f"{self.name}: inputs are {tuple(x.shape[-2:])} px but the model was trained at "
                f"{self.input_size} x {self.input_size} (use test_{self.input_size}.npy)"
            )
        return x[:, -self.frames_in:]

    @torch.inference_mode()
    def predict(self, inputs, batch_size: int = 8, velocity=None, ego_motion=None) -> torch.Tensor:
        x = self._as_float(inputs)
        if x.shape[1] < self.frames_in:
            raise AllogridError(f"{self.name}: needs {self.frames_in} input frames, got {x.shape[1]}")
        extra = self._velocity(velocity, x) + self._ego_motion(ego_motion, x)
        outs = []
        for start in range(0, x.shape[0], batch_size):
            batch = slice(start, start + batch_size)
            with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.device.type == "cuda"):
                y = self.module(x[batch], *(v[batch] for v in extra))
            outs.append(y.float().clamp_(0.0, 1.0).cpu())
        return torch.cat(outs, dim=0)

    @torch.inference_mode()
    def predict_velocity(self, inputs, velocity, batch_size: int = 8) -> tuple[torch.Tensor, torch.Tensor]:
        """The velocity field of the predicted frames, (B, frames_out, 2, H, W) float32 pixels per
        frame on the CPU, and where it has one, (B, frames_out, H, W) bool (the module's
        ``velocity_field``). In float32 throughout: a velocity in bf16 keeps 3 digits."""
        if not self.predicts_velocity:
            raise AllogridError(f"{self.name}: predicts no velocity field")
        x = self._as_float(inputs)
        (v,) = self._velocity(velocity, x)
        fields, covered = [], []
        for start in range(0, x.shape[0], batch_size):
            batch = slice(start, start + batch_size)
            field, has = self.module.velocity_field(x[batch], v[batch])
            fields.append(field.float().cpu())
            covered.append(has.cpu())
        return torch.cat(fields, dim=0), torch.cat(covered, dim=0)

    def _velocity(self, velocity, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """The module's extra input: the velocity as float32 on the device, or nothing."""
        if not self.needs_velocity:
            return ()
        if velocity is None:
            raise AllogridError(f"{self.name}: needs the filter's velocity of the last input frame "
                                "(test_last_input_velocity_<size>.npy of the sequences stage)")
        v = torch.from_numpy(np.ascontiguousarray(velocity)) if isinstance(velocity, np.ndarray) else velocity
        want = (x.shape[0], 2, *x.shape[-2:])
        if tuple(v.shape) != want:
            raise AllogridError(f"{self.name}: velocity must be (B, 2, H, W) = {want}, got {tuple(v.shape)}")
        return (v.to(self.device).float(),)

    def _ego_motion(self, ego_motion, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """The module's extra input: the future ego poses in the last input's view, or nothing."""
        if not self.needs_poses:
            return ()
        if ego_motion is None:
            raise AllogridError(f"{self.name}: needs the future ego poses of each window (test_ego_pose.npy of "
                                "the sequences stage): it is an oracle of the ego's own motion")
        m = torch.from_numpy(np.ascontiguousarray(ego_motion)) if isinstance(ego_motion, np.ndarray) else ego_motion
        want = (x.shape[0], self.frames_out, 3)
        if tuple(m.shape) != want:
            raise AllogridError(f"{self.name}: ego_motion must be (B, frames_out, 3) = {want}, got {tuple(m.shape)}")
        return (m.to(self.device).float(),)


def model_dir(net: str, frame: str, models_dir: str | Path = "results/models") -> Path:
    return Path(models_dir) / f"{net}_{frame}"


def load_predictor(net: str, frame: str, models_dir: str | Path = "results/models",
                   device: str | torch.device = "cpu", *, frames_in: int = 10, frames_out: int = 25,
                   input_size: int | None = None, config: dict[str, Any] | None = None,
                   model_path: str | Path | None = None) -> Predictor:
    """A predictor for a registered network (from its ``model.pt``) or baseline (no file).

    For baselines, ``frames_in``/``frames_out`` (``sequence`` section) and ``config`` (its
    options, :func:`allogrid.models.baselines.baseline_config`) define the model, and the
    predictor's ``net_config`` records ``config``; for networks, ``model.pt`` does.
    """
    device = torch.device(device)
    if not registry.is_trainable(net):
        try:
            module = registry.create(net, frames_in=frames_in, frames_out=frames_out, **(config or {}))
        except ValueError as exc:
            raise AllogridError(f"baseline {net}: {exc}") from exc
        predictor = Predictor(net, module, input_size, frames_in, frames_out, device)
        predictor.net_config = dict(config or {})  # its options, recorded with its scores
        return predictor
    path = Path(model_path) if model_path is not None else model_dir(net, frame, models_dir) / "model.pt"
    if not path.is_file():
        raise AllogridError(f"no trained model at {path}: run `allogrid train --net {net} --frame {frame}` first")
    expected = f"a {net} model of format {MODEL_FORMAT} written by `allogrid train --net {net} --frame {frame}`"
    blob = torch_files.load_dict(path, expected)
    if blob.get("format") != MODEL_FORMAT or blob.get("net") != net:
        raise AllogridError(f"{path}: not a {net} model of format {MODEL_FORMAT} (got net={blob.get('net')!r}, "
                            f"format={blob.get('format')!r}); retrain it")
    torch_files.require_keys(blob, MODEL_KEYS, path, expected)
    # the counts it records are compared with the run's and used as sizes: a float or a
    # string would pass a comparison's message and then break a slice
    for key in ("frames_in", "frames_out", "input_size"):
        value = blob[key]
        if not is_count(value, 1):
            raise AllogridError(f"{path}: {key} = {value!r}, expected a positive integer ({expected})")
    if not isinstance(blob["net_config"], dict):
        raise AllogridError(f"{path}: net_config is a {type(blob['net_config']).__name__}, expected a mapping "
                            f"({expected})")
    # a model trained on the other frame kind, copied into this folder, would be scored
    # on grids it never saw
    if blob["frame"] != frame:
        raise AllogridError(f"{path}: the model was trained on {blob['frame']!r} frames, expected {frame!r} "
                            f"(it sits in {path.parent})")
    state = torch_files.check_state_dict(blob["state_dict"], path, expected)
    try:
        module = registry.create(net, frames_in=blob["frames_in"], frames_out=blob["frames_out"], **blob["net_config"])
    except (TypeError, ValueError, AllogridError) as exc:
        raise AllogridError(f"{path}: its net_config {blob['net_config']!r} does not build a {net} ({exc})") from exc
    if blob["input_size"] % module.size_multiple:
        raise AllogridError(f"{path}: input_size = {blob['input_size']} is not a multiple of {module.size_multiple}, "
                            f"which this {net} needs ({module.size_multiple_reason})")
    torch_files.load_into(module, state, path, expected)
    log.info("loaded %s (%s frame, %d px) from %s", net, frame, blob["input_size"], path)
    predictor = Predictor(net, module, blob["input_size"], blob["frames_in"], blob["frames_out"], device)
    # what the network is (its constructor's keys, the residual head among them), for the report
    predictor.net_config = dict(blob["net_config"])
    return predictor
