"""Read the Snakemake and DVC descriptions of the DAG into one comparable shape.

Each job/stage becomes a ``Step(name, cmd, inputs, outputs, params)`` with the
per-instance name (``grids@synth-train-0000``), the command without log redirection,
file paths as strings and the params.yaml keys it declares.
"""

from __future__ import annotations

import json
import re
import subprocess
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Step:
    rule: str
    cmd: str
    inputs: frozenset[str]
    outputs: frozenset[str]
    params: frozenset[str]


def _split_paths(text: str) -> list[str]:
    return [p.strip() for p in text.split(",") if p.strip()]


def snakemake_steps(workdir: Path, snakemake: str = "snakemake") -> list[Step]:
    """Jobs of a forced dry run, plus each rule's declared params (from the rule objects)."""
    out = subprocess.run(
        [snakemake, "-n", "-p", "--forceall", "--cores", "2"],
        cwd=workdir, capture_output=True, text=True, check=True,
    ).stdout
    declared = snakemake_declared(workdir)
    steps = []
    for block in re.split(r"\n(?=\[[^\n]*\]\n(?:local)?rule )", out):
        m = re.search(r"^(?:local)?rule (\w+):", block, re.M)
        if not m or m.group(1) == "all":
            continue
        rule = m.group(1)
        fields = dict(re.findall(r"^    (\w+): (.*)$", block, re.M))
        cmd = re.search(r"^Shell command: (.*)$", block, re.M).group(1)
        cmd = re.sub(r"\s*>\s*\S+\s+2>&1\s*$", "", cmd)
        wildcards = dict(kv.split("=", 1) for kv in _split_paths(fields.get("wildcards", "")))
        steps.append(
            Step(
                rule, cmd,
                frozenset(_split_paths(fields.get("input", ""))),
                frozenset(_split_paths(fields.get("output", ""))),
                frozenset(declared[rule](wildcards)),
            )
        )
    return steps


def snakemake_declared(workdir: Path):
    """rule name -> function(wildcards) -> the dotted params keys its `declared` carries."""
    script = r"""
import json, sys
from pathlib import Path
from snakemake.api import SnakemakeApi
from snakemake.settings.types import OutputSettings, ResourceSettings
combos = json.loads(sys.stdin.read())
result = {}
with SnakemakeApi(OutputSettings(quiet={"all"})) as api:
    wf = api.workflow(resource_settings=ResourceSettings(cores=2), snakefile=Path("Snakefile"), workdir=Path("."))._workflow
    for rule in wf.rules:
        if "declared" not in rule.params.keys():
            continue
        fn = rule.params["declared"]
        result[rule.name] = {key: sorted(json.loads(fn(dict(w)))) for key, w in combos.get(rule.name, {"": {}}).items()}
print(json.dumps(result))
"""
    # every wildcard combination a dry run can produce: nets x frames for the model rules
    params = json.loads(subprocess.run(
        ["python", "-c", "import json,yaml;print(json.dumps(yaml.safe_load(open('params.yaml'))))"],
        cwd=workdir, capture_output=True, text=True, check=True).stdout)
    nets = params["train"]["nets"]
    combos = {r: {n: {"net": n} for n in nets} for r in ("train", "evaluate")}
    raw = subprocess.run(["python", "-c", script], input=json.dumps(combos), cwd=workdir,
                         capture_output=True, text=True, check=True).stdout
    table = json.loads(raw.strip().splitlines()[-1])

    def lookup(rule):
        def keys(wildcards):
            entry = table[rule]
            return entry.get(wildcards.get("net", ""), entry.get(""))
        return keys

    return {rule: lookup(rule) for rule in table}


def dvc_steps(workdir: Path) -> list[Step]:
    from dvc.repo import Repo

    steps = []
    repo = Repo(str(workdir))
    try:
        for stage in repo.index.stages:
            inputs, params = set(), set()
            for dep in stage.deps:
                if getattr(dep, "params", None) is not None:
                    # workflow/scenes.yaml's `nets` is train.nets as a set (allogrid.workflow.ORDER_FREE)
                    from_vars = str(dep.def_path) == "workflow/scenes.yaml"
                    # and `input_sizes` the derived value of allogrid.workflow.DERIVED
                    params.update("train.nets" if from_vars and key == "nets" else key for key in dep.params)
                else:
                    inputs.add(str(dep.def_path))
            steps.append(Step(stage.addressing, stage.cmd, frozenset(inputs),
                              frozenset(str(o.def_path) for o in stage.outs), frozenset(params)))
    finally:
        repo.close()
    return steps
