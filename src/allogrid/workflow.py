"""What the Snakemake rules need beyond file names: the parameter values a job depends on.

A rule's ``params: declared=...`` is Snakemake's rerun trigger for parameters: a change to
any value in it reruns the job. The keys are the same dotted names as the stage's
``params:`` list in dvc.yaml (tests/test_workflow_agree.py checks it), so both tools rerun a
job for exactly the same edits of params.yaml. Keys that only decide how fast or where a
job runs (threads, device choice) are in no list: see ``RUN_ONLY``.
"""

from __future__ import annotations

import json
from typing import Any, Iterable

# Keys no stage declares because they change no output. Every other leaf key of params.yaml
# is declared by some stage (tests/test_workflow_agree.py checks that none is forgotten).
RUN_ONLY = frozenset({
    "grids.device",            # the same torch code on either; where it runs, not what it gives
    "train.device",
    "train.threads",
    "train.checkpoint_steps",  # resume is exact (tests/test_train_resume.py): only how much a kill loses
    "evaluate.device",
})


def lookup(params: dict[str, Any], dotted: str) -> Any:
    """The value of ``a.b.c`` in ``params``; KeyError names the whole key."""
    node = params
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            raise KeyError(f"params has no key {dotted!r}")
        node = node[part]
    return node


def input_size_keys(params: dict[str, Any]) -> list[str]:
    """``models.<net>.input_size`` of every network block: the sizes the sequences stage writes."""
    return [f"models.{net}.input_size" for net in params["models"]]


def declared_values(params: dict[str, Any], keys: Iterable[str]) -> str:
    """The values of ``keys`` as one JSON string keyed by dotted name (a Snakemake param)."""
    return json.dumps({key: lookup(params, key) for key in keys}, sort_keys=True)


def leaf_keys(params: dict[str, Any], prefix: str = "") -> list[str]:
    """Every dotted key of ``params`` whose value is not a mapping."""
    keys = []
    for name, value in params.items():
        dotted = f"{prefix}{name}"
        if isinstance(value, dict) and value:
            keys += leaf_keys(value, dotted + ".")
        else:
            keys.append(dotted)
    return keys
