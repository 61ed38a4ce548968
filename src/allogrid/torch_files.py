"""Read the ``torch.save`` files stages hand each other (models, LPIPS weights), refusing
damaged ones by name.

``torch.load`` reports a file of garbage bytes as ``UnpicklingError``, a truncated one as a
``RuntimeError`` from its zip reader, and a state dict of the wrong network only when it is
loaded into a module; none of them names the file. Weights that load but hold NaN or
infinity would turn every prediction or distance into NaN without a word, so they are
refused here too.
"""

from __future__ import annotations

import pickle
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import torch

from allogrid.errors import AllogridError

# what torch.load raises on a file that is not (or no longer) one it wrote
DAMAGED = (pickle.UnpicklingError, RuntimeError, EOFError, OSError, ValueError, AttributeError, ImportError,
           IndexError, KeyError, TypeError)


def save_atomic(blob: dict[str, Any], path: str | Path) -> None:
    """``torch.save`` into ``path`` atomically, the same bytes for the same contents.

    Given a path, torch names the zip archive inside after the file, here the random name
    of the temporary sibling, so two saves of equal weights would differ in bytes (and DVC
    would see a new output each time); through an open file the archive name is fixed."""
    from allogrid.atomic import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        torch.save(blob, f)


def require_keys(blob: dict[str, Any], keys: Iterable[str], path: str | Path, expected: str) -> None:
    missing = [k for k in keys if k not in blob]
    if missing:
        raise AllogridError(f"{path} lacks {missing}: expected {expected}")


def load_dict(path: str | Path, expected: str, keys: Iterable[str] = ()) -> dict[str, Any]:
    """The mapping saved in ``path`` (tensors and plain Python values only), with ``keys``.

    ``expected`` says what the file should be and which command writes it; it goes into
    every message.
    """
    path = Path(path)
    try:
        # weights_only: the safe unpickler (tensors, numbers, strings, containers); a file
        # that needs anything else is not one of ours
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except DAMAGED as exc:
        # torch's messages run to paragraphs of advice about weights_only: keep the first clause
        detail = (str(exc).strip().splitlines() or [""])[0].split(". ")[0][:200]
        raise AllogridError(
            f"{path} is damaged or not a torch file ({type(exc).__name__}: {detail}); expected {expected}"
        ) from exc
    if not isinstance(blob, dict):
        raise AllogridError(f"{path} holds a {type(blob).__name__}, expected {expected} (a dict)")
    require_keys(blob, keys, path, expected)
    return blob


def check_state_dict(state: Any, path: str | Path, expected: str) -> dict[str, torch.Tensor]:
    """``state`` as a name -> tensor mapping whose floating tensors are all finite."""
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise AllogridError(f"{path}: its state_dict is not a mapping of tensors; expected {expected}")
    bad = [name for name, t in state.items() if t.is_floating_point() and not bool(torch.isfinite(t).all())]
    if bad:
        raise AllogridError(
            f"{path}: weights {bad[:3]}{' ...' if len(bad) > 3 else ''} hold NaN or infinite values; "
            f"expected {expected} with finite weights"
        )
    return state


def load_into(module: torch.nn.Module, state: dict[str, torch.Tensor], path: str | Path, expected: str) -> None:
    """``module.load_state_dict(state)``, naming the file when the two do not fit."""
    try:
        module.load_state_dict(state)
    except RuntimeError as exc:
        # the message lists missing/unexpected keys and size mismatches: keep its first lines
        detail = " ".join(str(exc).split())[:400]
        raise AllogridError(f"{path}: its weights do not fit {expected} ({detail})") from exc
