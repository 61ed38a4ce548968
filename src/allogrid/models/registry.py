"""Name -> network constructor, so that a new network is one file and one params block.

Every registered class maps ``(B, frames_in, 3, H, W)`` floats in [0, 1] to
``(B, frames_out, 3, H, W)``. Constructors take ``frames_in``, ``frames_out`` and their own
keyword arguments; :func:`split_config` separates those from the training keys of a
``models.<net>`` block (lr, batch size, loss weights, schedule constants), which belong to the
method in :mod:`allogrid.training`, not to the network (OpenSTL's split).

A network registers itself with ``@register_model("name")``. Every module of this package is
imported on the first look-up, so a file added here is found without a list; a network
outside the package is named by its block (``models.<name>.module: mypkg.mynet``) and
imported by :func:`import_modules`. A class may carry ``tiny_config``: the smallest keyword
arguments that still exercise all of it, which the registry-parametrised tests build it with.
"""

from __future__ import annotations

import ast
import inspect
from collections.abc import Callable
from typing import Any

from allogrid.errors import AllogridError

_REGISTRY: dict[str, type] = {}
_TRAINABLE: dict[str, bool] = {}


def register_model(name: str, *, trainable: bool = True) -> Callable[[type], type]:
    """Class decorator: ``@register_model("predrnn")``. Baselines pass ``trainable=False``."""

    def deco(cls: type) -> type:
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"network name {name!r} registered twice")
        _REGISTRY[name] = cls
        _TRAINABLE[name] = trainable
        cls.registry_name = name
        return cls

    return deco


_LOADED: list[bool] = []


def _ensure_loaded() -> None:
    """Import every module of this package once, which runs their @register_model decorators."""
    if _LOADED:
        return
    import importlib
    import pkgutil

    import allogrid.models as package

    for info in pkgutil.iter_modules(package.__path__):
        importlib.import_module(f"{package.__name__}.{info.name}")
    _LOADED.append(True)


def import_modules(params: dict[str, Any]) -> None:
    """Import the modules that ``models.<name>.module`` names (networks outside the package),
    from the working directory (the project) or the installed packages, and check that each
    registers its network."""
    import importlib
    import os
    import sys

    _ensure_loaded()
    for name, block in params["models"].items():
        if not isinstance(block, dict) or "module" not in block:
            continue
        if os.getcwd() not in sys.path:
            sys.path.append(os.getcwd())
        try:
            importlib.import_module(block["module"])
        except ImportError as exc:
            raise AllogridError(f"models.{name}.module: cannot import {block['module']!r} ({exc}); expected a "
                                "module under the project folder or an installed one") from exc
        if name not in _REGISTRY:
            raise AllogridError(f"models.{name}.module: {block['module']} registers no network {name!r} "
                                f"(expected @register_model({name!r}) on its class)")


def tiny_config(name: str) -> dict[str, Any]:
    """The network's smallest configuration (its class's ``tiny_config``), for tests."""
    _ensure_loaded()
    _check_name(name)
    return dict(getattr(_REGISTRY[name], "tiny_config", {}))


def network_class(name: str) -> type:
    """The class registered under ``name``."""
    _ensure_loaded()
    _check_name(name)
    return _REGISTRY[name]


def names(trainable: bool | None = None) -> list[str]:
    """Registered names; ``trainable=True`` gives the networks, ``False`` the baselines."""
    _ensure_loaded()
    return sorted(n for n in _REGISTRY if trainable is None or _TRAINABLE[n] == trainable)


def is_trainable(name: str) -> bool:
    _ensure_loaded()
    _check_name(name)
    return _TRAINABLE[name]


def _check_name(name: str) -> None:
    if name not in _REGISTRY:
        raise AllogridError(f"unknown network {name!r}: expected one of {sorted(_REGISTRY)}")


def network_keys(name: str) -> set[str]:
    """Keyword arguments the network's constructor accepts (besides frames_in/out)."""
    _ensure_loaded()
    _check_name(name)
    sig = inspect.signature(_REGISTRY[name].__init__)
    return {p for p in sig.parameters if p not in ("self", "frames_in", "frames_out")}


def display_name_in_source(source: str, name: str) -> str | None:
    """The ``display_name = "..."`` of the class registered as ``name`` in the module file
    ``source``, read from its text (the report names a network in Table I without importing
    torch); ``None`` where the class sets none (the report's own names apply)."""
    from pathlib import Path

    tree = ast.parse(Path(source).read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if not isinstance(node, ast.ClassDef) or not any(_registers(d, name) for d in node.decorator_list):
            continue
        for item in node.body:
            if isinstance(item, (ast.Assign, ast.AnnAssign)) and item.value is not None:
                targets = item.targets if isinstance(item, ast.Assign) else [item.target]
                if any(isinstance(t, ast.Name) and t.id == "display_name" for t in targets):
                    if isinstance(item.value, ast.Constant) and isinstance(item.value.value, str):
                        return item.value.value
                    raise AllogridError(f"{source}: {node.name}.display_name must be a string literal "
                                        "(the report reads it from the file)")
    return None


def _registers(decorator: ast.expr, name: str) -> bool:
    """``@register_model("name", ...)``, by whatever module path it is called."""
    if not isinstance(decorator, ast.Call) or not decorator.args:
        return False
    func = decorator.func
    called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
    first = decorator.args[0]
    return called == "register_model" and isinstance(first, ast.Constant) and first.value == name


# what a residual head may add its change to (allogrid.models.base.Network.set_residual);
# here, with the other names of a models.<net> block, so that the report reads them
# without importing torch
RESIDUAL_BASES = ("fed", "extrapolation")

# the keys of ``models.head``: the output head every network gets, in both frames alike
HEAD_KEYS = ("residual", "residual_base", "hold_static")


def head_config(params: dict[str, Any]) -> dict[str, Any]:
    """``models.head`` as network keys, the same for every network and both frame kinds.

    One head for all, so that a network's allo and ego models differ in the frame they read
    and nothing else (Table I pairs only such models). On the filter's extrapolation (the
    "hybrid" of filter and network) the base is the ``extrapolation_spread`` baseline itself:
    its spread is that baseline's ``evaluate.extrapolation_spread_px``, not a second number.
    """
    head = params["models"].get("head")
    if not isinstance(head, dict):
        raise AllogridError("params: models.head missing (the output head of every network: residual, "
                            "residual_base, hold_static)")
    unknown = set(head) - set(HEAD_KEYS)
    if unknown:
        raise AllogridError(f"models.head: unexpected keys {sorted(unknown)}; expected {list(HEAD_KEYS)}")
    out = {"residual": bool(head.get("residual", False)), "residual_base": head.get("residual_base", "fed"),
           "hold_static": bool(head.get("hold_static", False))}
    if out["residual_base"] not in RESIDUAL_BASES:
        raise AllogridError(f"models.head.residual_base must be one of {list(RESIDUAL_BASES)}, "
                            f"got {out['residual_base']!r}")
    hybrid = out["residual"] and out["residual_base"] == "extrapolation"
    out["base_spread_px"] = float(params["evaluate"]["extrapolation_spread_px"]) if hybrid else 0.0
    return out


def block_with_head(params: dict[str, Any], name: str) -> dict[str, Any]:
    """``models.<name>`` with :func:`head_config` merged in; a head key in the network's own
    block is refused (a second head for one network would differ from the others').

    A network that offers no residual head (its constructor takes none of the head's keys,
    as a new network need not) trains on its original outputs, the same in both frames."""
    if name not in params["models"]:
        raise AllogridError(f"params: models.{name} missing (the block of the network to train)")
    block, head = dict(params["models"][name]), head_config(params)
    clash = sorted(set(block) & set(head))
    if clash:
        raise AllogridError(f"models.{name}: {clash} belong to models.head (one head for every network and "
                            "both frames, so that allo and ego models differ only in their frame)")
    import_modules(params)
    if not network_keys(name) & set(head):
        return block
    return {**block, **head}


def split_config(name: str, block: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """A network's block (:func:`block_with_head`, less the trainer's keys) -> (network kwargs,
    method kwargs)."""
    keys = network_keys(name)
    net = {k: v for k, v in block.items() if k in keys}
    method = {k: v for k, v in block.items() if k not in keys}
    return net, method


def create(name: str, frames_in: int = 10, frames_out: int = 25, **cfg: Any):
    """Build a registered network; unknown keys fail with the network's name."""
    _ensure_loaded()
    _check_name(name)
    extra = set(cfg) - network_keys(name)
    if extra:
        raise AllogridError(
            f"models.{name}: unexpected network keys {sorted(extra)}; "
            f"the constructor accepts {sorted(network_keys(name))}"
        )
    return _REGISTRY[name](frames_in=frames_in, frames_out=frames_out, **cfg)
