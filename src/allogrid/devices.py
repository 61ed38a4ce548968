"""The one choice of a torch device, for every stage (grids, training, evaluation).

``auto`` means the same everywhere: the first of CUDA, Apple MPS and the CPU that torch
sees and that the stage can run on. The grid filter cannot run on MPS (its particle
draws and pixel geometry are float64, which MPS lacks), so for it ``auto`` goes from CUDA
to the CPU; the schema offers it no ``mps``.
"""

from __future__ import annotations

from collections.abc import Sequence

from allogrid.errors import AllogridError

ORDER = ("cuda", "mps", "cpu")


def available(kind: str) -> bool:
    import torch

    if kind == "cuda":
        return torch.cuda.is_available()
    if kind == "mps":
        mps = getattr(torch.backends, "mps", None)
        return mps is not None and mps.is_available()
    return kind == "cpu"


def resolve_device(name: str, key: str, supports: Sequence[str] = ORDER, local_rank: int | None = None):
    """The torch device for ``name`` (``auto``, ``cpu``, ``cuda`` or ``mps``), as the
    parameter ``key`` asked for it; CUDA takes the process's ``local_rank`` where one is
    given (training, DDP), else the current device. A device the stage cannot use, or that
    torch does not see, is refused naming ``key``."""
    import torch

    if name == "auto":
        name = next(kind for kind in ORDER if kind in supports and available(kind))
    elif name not in supports:
        raise AllogridError(f"{key} is {name!r}: expected auto or one of {', '.join(supports)}")
    elif not available(name):
        raise AllogridError(f"{key} is {name!r} but torch sees no {name.upper()} device (auto picks what it sees)")
    return torch.device("cuda", local_rank) if name == "cuda" and local_rank is not None else torch.device(name)
