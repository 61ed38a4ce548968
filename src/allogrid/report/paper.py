"""The published numbers (Table I of Asghar et al.) and the display names of the models."""

from __future__ import annotations

# (net, frame) -> (MSE x 10^-2, SSIM, LPIPS), averages over the 2.5 s horizon on nuScenes.
TABLE_I: dict[tuple[str, str], tuple[float, float, float]] = {
    ("lmc", "allo"): (0.894, 0.895, 0.167),
    ("predrnn", "allo"): (0.882, 0.904, 0.167),
    ("prednet", "allo"): (0.905, 0.888, 0.172),
    ("lmc", "ego"): (1.302, 0.856, 0.217),
    ("predrnn", "ego"): (1.138, 0.845, 0.234),
    ("prednet", "ego"): (1.335, 0.847, 0.225),
}

DISPLAY = {
    "lmc": "LMC-Memory",
    "predrnn": "PredRNN",
    "prednet": "PredNet",
    "persistence": "Persistence",
    "cv": "Constant velocity",
    "extrapolation": "Filter extrapolation",
    "extrapolation_spread": "Filter extrapolation, spread",
    # given the future ego poses, which no predictor has: an oracle, and named so
    "ego_persistence": "Ego-motion persistence (oracle)",
}

FRAME_NAMES = {"allo": "Allo-centric grid", "ego": "Ego-centric grid"}

# Table I's rows: the networks in the paper's order, then any others by name. The report
# follows this order, not the order of `train.nets`, so that reordering that list changes
# no output (and reruns nothing, in either tool).
PAPER_ORDER = ("prednet", "predrnn", "lmc")


def table_order(nets) -> list[str]:
    """``nets`` as Table I's rows: the paper's networks in its order, then the rest sorted."""
    rank = {net: i for i, net in enumerate(PAPER_ORDER)}
    return sorted(set(nets), key=lambda net: (rank.get(net, len(PAPER_ORDER)), net))


# a network's own name for the report (its class's ``display_name``), set by use_network_names
_OWN_NAMES: dict[str, str] = {}


def use_network_names(params: dict) -> None:
    """Name each network of ``train.nets`` as its class names itself (a ``display_name``
    string in its class body, read from the module's file, so that the report imports no
    torch), else as DISPLAY does."""
    from allogrid.models.registry import display_name_in_source
    from allogrid.workflow import network_source

    _OWN_NAMES.clear()
    for net in params["train"]["nets"]:
        label = display_name_in_source(network_source(params, net), net)
        if label:
            _OWN_NAMES[net] = label


def display_name(net: str) -> str:
    return _OWN_NAMES.get(net) or DISPLAY.get(net, net)
