"""How a training computes on the device it was given (allogrid.devices chooses that):
bf16 autocast, channels-last convolution weights, the CPU thread count.
"""

from __future__ import annotations

import contextlib
import logging

import torch

log = logging.getLogger(__name__)


def cpu_has_amx() -> bool:
    """Intel AMX tiles make bf16 convolutions several times faster than fp32 (docs/models.md)."""
    try:
        with open("/proc/cpuinfo") as f:
            return "amx_bf16" in f.read()
    except OSError:
        return False


def amp_enabled(amp: str, device: torch.device) -> bool:
    """amp: "auto" (bf16 on CUDA and on CPUs with AMX), "bf16" (CUDA and CPU), "off"."""
    if amp == "off":
        return False
    if amp == "bf16":
        return device.type in ("cuda", "cpu")
    return device.type == "cuda" or (device.type == "cpu" and cpu_has_amx())


def to_channels_last(model: torch.nn.Module) -> torch.nn.Module:
    """``model`` with its 2-D convolution weights in NHWC (in place). A 2-D convolution
    follows its weight's layout, so the layout carries through every step's activations
    (the 5-D inputs themselves stay contiguous); 3-D convolutions have no channels-last
    form and stay as they are."""
    for module in model.modules():
        if isinstance(module, (torch.nn.Conv2d, torch.nn.ConvTranspose2d)):
            module.weight.data = module.weight.data.to(memory_format=torch.channels_last)
    return model


def autocast(device: torch.device, enabled: bool):
    if not enabled:
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=torch.bfloat16)


def set_threads(threads: int) -> None:
    """0 keeps torch's default (all cores); a fixed count keeps CPU runs reproducible."""
    if threads > 0:
        torch.set_num_threads(threads)
