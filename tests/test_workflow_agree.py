"""Snakemake and DVC describe one DAG: same stages, commands, files and parameters."""

from __future__ import annotations

import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

from workflow_introspect import dvc_steps, snakemake_steps

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def steps():
    return snakemake_steps(ROOT), dvc_steps(ROOT)


def _covers(dvc_inputs, path):
    return any(path == d or path.startswith(d.rstrip("/") + "/") for d in dvc_inputs)


def test_same_stages_commands_outputs(steps):
    smk, dvc = steps
    by_output = {s.outputs: s for s in dvc}
    assert len(smk) == len(dvc), (sorted(s.rule for s in smk), sorted(s.rule for s in dvc))
    for job in smk:
        stage = by_output.get(job.outputs)
        assert stage is not None, f"no DVC stage outputs {sorted(job.outputs)} (rule {job.rule})"
        assert stage.rule.split("@")[0] == job.rule
        assert stage.cmd == job.cmd, f"{stage.rule}: commands differ"


def test_same_inputs(steps):
    smk, dvc = steps
    by_output = {s.outputs: s for s in dvc}
    for job in smk:
        stage = by_output[job.outputs]
        data_deps = {d for d in stage.inputs if not d.startswith("src/")}
        # DVC may name a folder (resources/grids) where Snakemake lists its files
        for path in job.inputs:
            if not path.startswith("src/"):
                assert _covers(data_deps, path), f"{stage.rule}: input {path} is not a DVC dep"
        for dep in data_deps - {IN_STEP}:
            assert any(_covers({dep}, p) for p in job.inputs), f"{stage.rule}: DVC dep {dep} is not a Snakemake input"


# the `scenes` stage's stamp: in DVC every stage waits for it (the first stages depend on
# it), because the vars file it checks is what DVC planned from; Snakemake plans from
# params.yaml and rewrites that file as it parses, so its rule is a final output that no rule
# waits for (and waiting for it, even as `ancient`, kept Snakemake from rerunning jobs whose
# parameters changed in the same edit)
IN_STEP = "resources/scenes-in-step.txt"


def test_only_dvc_waits_for_the_scenes_stage(steps):
    smk, dvc = steps
    assert sorted(s.rule for s in dvc if IN_STEP in s.inputs) == ["data", "lpips_weights"]
    assert [j.rule for j in smk if IN_STEP in j.inputs] == []


def test_same_code(steps):
    """Each stage's code is declared in both tools, the same files: DVC names folders and
    files (allogrid.workflow.STAGE_CODE, and a network's own file for its trainings and evaluations),
    Snakemake the files under them, so that an edit reruns the same stages in both."""
    from allogrid.workflow import STAGE_CODE, code_files

    smk, dvc = steps
    by_output = {s.outputs: s for s in dvc}
    for job in smk:
        stage = by_output[job.outputs]
        dvc_code = sorted(d for d in stage.inputs if d.startswith("src/"))
        own = [d for d in dvc_code if d.startswith("src/allogrid/models/") and job.rule in ("train", "evaluate")
               and d not in STAGE_CODE[job.rule]]
        assert sorted(set(dvc_code) - set(own)) == sorted(STAGE_CODE[job.rule]), f"{stage.rule}: DVC code deps {dvc_code}"
        assert sorted(p for p in job.inputs if p.startswith("src/")) == sorted(code_files(dvc_code, str(ROOT))), \
            f"{stage.rule}: Snakemake's code inputs are not the files of DVC's code deps"


def test_same_params(steps):
    smk, dvc = steps
    by_output = {s.outputs: s for s in dvc}
    for job in smk:
        stage = by_output[job.outputs]
        assert stage.params == job.params, f"{stage.rule}: DVC {sorted(stage.params)} != Snakemake {sorted(job.params)}"


def test_scene_list_for_dvc_is_current():
    subprocess.run(["allogrid", "scenes", "--check", "workflow/scenes.yaml"], cwd=ROOT, check=True)


@pytest.mark.skipif(shutil.which("snakefmt") is None, reason="snakefmt not installed")
def test_snakefmt_and_lint():
    subprocess.run(["snakefmt", "--check", "Snakefile", "workflow/rules"], cwd=ROOT, check=True, capture_output=True)
    lint = subprocess.run(["snakemake", "--lint"], cwd=ROOT, capture_output=True, text=True)
    assert lint.returncode == 0, lint.stdout + lint.stderr


def test_every_key_is_declared_or_run_only(steps):
    """A key no stage declares would change results without rerunning anything; a key in
    RUN_ONLY must change none, so no stage declares it (tests/test_workflow_e2e.py checks
    the table of run-only edits end to end)."""
    import yaml

    from allogrid.workflow import RUN_ONLY, leaf_keys

    _, dvc = steps
    declared = set().union(*(s.params for s in dvc))

    def covered(key):
        return any(key == d or key.startswith(d + ".") for d in declared)

    leaves = leaf_keys(yaml.safe_load((ROOT / "params.yaml").read_text()))
    assert [k for k in leaves if not covered(k) and k not in RUN_ONLY] == []
    assert sorted(k for k in RUN_ONLY if covered(k)) == []
    assert RUN_ONLY <= set(leaves)


def test_plain_snakemake_reads_the_default_workflow_profile():
    """`rerun-incomplete` must reach a plain `snakemake` (docs/running.md: after an interruption)."""
    out = subprocess.run(["snakemake", "-n", "--cores", "1", "results/grid_accuracy.json"], cwd=ROOT,
                         capture_output=True, text=True, check=True)
    assert "Using workflow specific profile profiles/default" in out.stdout + out.stderr
    profile = (ROOT / "profiles/default/config.yaml").read_text()
    assert "rerun-incomplete: true" in profile


def test_longest_trainings_are_scheduled_first():
    """Snakemake starts the trainings in order of expected length, so the last one does not
    run alone at the end: the default's PredNet (6 epochs, 551-567 s a model in the release
    run), then LMC-Memory (4 epochs, 175-176 s), then PredRNN (4 epochs, 142-144 s)."""
    import re

    import yaml

    from allogrid.workflow import training_priority

    params = yaml.safe_load((ROOT / "params.yaml").read_text())
    assert training_priority(params, "prednet") > training_priority(params, "lmc") > training_priority(params, "predrnn")
    assert training_priority(params, "a_new_net") >= training_priority(params, "prednet")
    out = subprocess.run(["snakemake", "-n", "--forceall", "--cores", "2"], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout
    jobs = re.findall(r"rule train:\n(?:    .*\n)*?    wildcards: net=(\w+), frame=\w+\n    priority: ([\d.]+)", out)
    assert {net for net, _ in jobs} == set(params["train"]["nets"])
    for net, priority in jobs:
        assert float(priority) == training_priority(params, net)


def test_a_params_file_whose_path_has_a_space_reaches_every_command_whole(tmp_path):
    """Every path a rule passes is shell-quoted: `--configfile "my params.yaml"` would
    otherwise reach `allogrid` as two arguments, and every job would fail."""
    folder = tmp_path / "a folder"
    folder.mkdir()
    params = folder / "my params.yaml"
    shutil.copy(ROOT / "params.yaml", params)
    out = subprocess.run(["snakemake", "-n", "-p", "--forceall", "--cores", "1", "--configfile", str(params)],
                         cwd=ROOT, capture_output=True, text=True, check=True)
    commands = [line for line in (out.stdout + out.stderr).splitlines() if "allogrid " in line and "--params" in line]
    # but the `scenes` stage's: it checks the DVC vars file against params.yaml, DVC's file
    commands = [c for c in commands if "allogrid scenes " not in c]
    assert len(commands) > 10
    assert all(f"--params {shlex.quote(str(params))} " in c for c in commands), commands[:3]


def test_snakemake_resolves_a_profile_that_extends_another():
    """`--configfile params/paper-smoke.yaml` (`extends: paper`) gives the workflow's config
    paper.yaml's keys too, as the commands read them, not Snakemake's merge of the file alone."""
    import json

    script = (
        "import json\n"
        "from pathlib import Path\n"
        "from snakemake.api import SnakemakeApi\n"
        "from snakemake.settings.types import ConfigSettings, OutputSettings, ResourceSettings\n"
        "with SnakemakeApi(OutputSettings(quiet={'all'})) as api:\n"
        "    wf = api.workflow(resource_settings=ResourceSettings(cores=1), snakefile=Path('Snakefile'), workdir=Path('.'),\n"
        "                      config_settings=ConfigSettings(configfiles=[Path('params/paper-smoke.yaml')]))._workflow\n"
        "    print(json.dumps(wf.config))\n"
    )
    out = subprocess.run(["python", "-c", script], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    config = json.loads(out.strip().splitlines()[-1])
    from allogrid.params import load

    assert config == load([ROOT / "params.yaml", ROOT / "params" / "paper-smoke.yaml"])
    assert config["grids"]["resolution_m"] == 0.1 and "extends" not in config  # paper's, resolved
