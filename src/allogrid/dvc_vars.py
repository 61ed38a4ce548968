"""workflow/scenes.yaml: the lists DVC plans its stages from, kept in step with params.yaml.

DVC expands ``foreach`` stages from a vars file before it runs anything, and cannot compute
a list (the scene names, the trainings with each network's file, the set of input sizes)
from params.yaml itself. So the lists live in ``workflow/scenes.yaml``, rendered from
params.yaml here. Two things keep it in step without a manual step:

- the Snakefile rewrites it whenever it parses (:func:`sync`), so a Snakemake run leaves it
  current, and DVC's next ``dvc status`` sees the same plan;
- DVC's first stage, ``scenes`` (``allogrid scenes --sync``), declares every key the lists
  come from. When an edit of params.yaml changes the lists, that stage runs before any
  other, rewrites the file and stops the run, naming what changed: DVC planned this run from
  the old lists, and the same command run again plans from the new ones.
"""

from __future__ import annotations

from pathlib import Path

import yaml

VARS_FILE = "workflow/scenes.yaml"

# which params.yaml keys decide each list of the vars file (for the message of a stale file)
SOURCE_KEYS = {
    "scenes": "dataset.*, synth.scenes_train, synth.scenes_test",
    "figure_scene": "dataset.*, synth.scenes_test",
    "nets": "train.nets",
    "trainings": "train.nets, train.frames, models.<net>.module",
    "input_sizes": "models.<net>.input_size",
}


def render(params: dict) -> str:
    """The vars file's text for ``params``."""
    from allogrid.scenes import scene_names
    from allogrid.workflow import declared_value, network_source

    nets = declared_value(params, "train.nets")
    sources = {net: network_source(params, net) for net in nets}
    sizes = declared_value(params, "input_sizes")
    lines = ["# Generated from params.yaml by allogrid.dvc_vars (the Snakefile and DVC's `scenes` stage keep it in step).",
             f"figure_scene: {scene_names(params, 'test')[0]}  # the scene of the grids' Fig. 2 picture",
             "# the set of train.nets, sorted: the report stage's parameter (DVC compares lists",
             "# in order, and the order of train.nets changes no output)",
             "nets:"]
    lines += [f"  - {net}" for net in nets]
    lines += ["# the input sizes the sequences stage writes: its parameter (allogrid.workflow.DERIVED)",
              f"input_sizes: [{', '.join(str(s) for s in sizes)}]"]
    lines += ["# one training per network and frame kind, with the file of the network's module",
              "# (allogrid.workflow.network_source), a dependency of its trainings and evaluations only",
              "trainings:"]
    for net in nets:
        for frame in params["train"]["frames"]:
            lines += [f"  {net}-{frame}:", f"    net: {net}", f"    frame: {frame}", f"    source: {sources[net]}"]
    lines += ["scenes:"] + [f"  - {name}" for name in scene_names(params, "all")]
    return "\n".join(lines) + "\n"


def changes(old_text: str, new_text: str) -> list[str]:
    """What differs between two renderings, one phrase per list, naming the keys behind it."""
    try:
        old = yaml.safe_load(old_text) or {}
    except yaml.YAMLError:
        old = {}
    new = yaml.safe_load(new_text)
    if not isinstance(old, dict):
        old = {}
    said = []
    for name, keys in SOURCE_KEYS.items():
        before, after = old.get(name), new.get(name)
        if before == after:
            continue
        if name == "scenes" and isinstance(before, list):
            added, removed = sorted(set(after) - set(before)), sorted(set(before) - set(after))
            detail = ", ".join(filter(None, [f"{len(added)} added" if added else "", f"{len(removed)} removed" if removed else ""]))
            said.append(f"scenes ({detail or 'reordered'}; from {keys})")
        else:
            said.append(f"{name} ({before!r} -> {after!r}; from {keys})")
    return said or ["its text (not written by this version of allogrid)"]


def sync(params: dict, path: str | Path = VARS_FILE) -> list[str]:
    """Rewrite the vars file at ``path`` if it is not ``render(params)``; return what changed
    (empty when it was current). The write is atomic, and skipped when nothing changed, so
    that a file in step keeps its time stamp."""
    from allogrid.atomic import write_text_atomic

    path = Path(path)
    text = render(params)
    current = path.read_text() if path.is_file() else ""
    if current == text:
        return []
    said = changes(current, text) if current else ["the file was missing"]
    write_text_atomic(path, text)
    return said


def sync_file(params_path: str | Path = "params.yaml", path: str | Path = VARS_FILE) -> list[str]:
    """:func:`sync` from the params file at ``params_path`` (the Snakefile's call), saying on
    stderr when it rewrote the vars file."""
    import sys

    from allogrid import params as P

    said = sync(P.load([str(params_path)]), path)
    if said:
        print(f"allogrid: rewrote {path} for DVC ({'; '.join(said)})", file=sys.stderr)
    return said
