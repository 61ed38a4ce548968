# Helpers shared by the rules: the params file, validation, and the lists that expand
# into per-scene and per-model jobs. No rule logic lives here beyond naming files.
import os

from snakemake.utils import validate

from allogrid.dvc_vars import sync_file
from allogrid.scenes import scene_names
from allogrid.workflow import (
    declared_values,
    measured_resources,
    network_source,
    params_files,
    record_in_dvc,
    resolved_params,
    stage_code,
    training_priority,
    whole_dag,
)

# The command line reads the same files Snakemake read (params.yaml, then each --configfile
# merged over it), so both see one set of values. `--config key=value` overrides would not
# reach it, so they are refused, before the schema check (an override of a section replaces
# all of it, which the schema would report first).
PARAMS_FILE = params_files(workflow.overwrite_configfiles)
if workflow.config_settings.config:
    raise ValueError(
        "allogrid takes its parameters from a params file only: put the change in "
        f"{PARAMS_FILE[-1]} (or a profile passed with --configfile) instead of --config"
    )

# A profile that extends another (params/paper-smoke.yaml: `extends: paper`) holds only its
# own keys, and Snakemake's merge knows no `extends`: the workflow's config is the commands'.
config.clear()
config.update(resolved_params(workflow.overwrite_configfiles))

validate(config, "../schemas/params.schema.yaml")

# DVC plans its per-scene and per-training stages from workflow/scenes.yaml: keep it in step
# with params.yaml (the file DVC reads, whatever --configfile this run merges over it)
sync_file("params.yaml")

SCENES = scene_names(config, "all")
# the scene of the Fig. 2 picture: the first test scene
FIGURE_SCENE = scene_names(config, "test")[0]
NETS = config["train"]["nets"]
FRAMES = config["train"]["frames"]
BASELINES = config["evaluate"]["baselines"]


wildcard_constraints:
    scene="|".join(SCENES),
    net="|".join(NETS),
    baseline="|".join(BASELINES) if BASELINES else "^$",
    frame="allo|ego",


# memory and run time a job asks a cluster for, measured per profile (workflow/resources.yaml)
RESOURCES = measured_resources(
    os.path.join(workflow.basedir, "workflow", "resources.yaml"), config
)


def mem_mb(rule):
    return RESOURCES[rule]["mem_mb"]


def runtime(rule):
    return RESOURCES[rule]["runtime"]


def declared(*keys):
    """The params.yaml values a job depends on (Snakemake's params rerun trigger).

    The keys are the dotted names of the stage's `params:` list in dvc.yaml; `{net}` is
    filled from the job's wildcards. allogrid.workflow says which keys no stage declares.
    """
    return lambda w: declared_values(
        config, [key.format(**dict(w.items())) for key in keys]
    )


def grid_files(wildcards):
    return expand("resources/grids/{scene}.npz", scene=SCENES)


def test_accuracy_files(wildcards):
    return expand(
        "resources/grids/{scene}.accuracy.json", scene=scene_names(config, "test")
    )


def metrics_files(wildcards=None):
    return expand(
        "results/metrics/{model}_{frame}.json", model=NETS + BASELINES, frame=FRAMES
    )


def prediction_files(wildcards=None):
    return expand(
        "results/predictions/{model}_{frame}.npz", model=NETS + BASELINES, frame=FRAMES
    )


def code(stage):
    """The files of a stage's code (allogrid.workflow.STAGE_CODE): an edit reruns it, as in DVC."""
    return [
        os.path.relpath(os.path.join(workflow.basedir, f))
        for f in stage_code(stage, workflow.basedir)
    ]


def network_source_file(wildcards):
    return network_source(config, wildcards.net)


def folder_of(name):
    """The folder of a job's named input or output: a command's folder argument, so that
    each path is written once, in the rule's input or output."""

    def folder(wildcards, input, output):
        files = output[name] if name in output.keys() else input[name]
        return os.path.dirname(files[0] if isinstance(files, list) else files)

    return folder


def final_outputs():
    return [
        "results/table.md",
        "results/grid_accuracy.json",
        f"results/grids/fig2_{FIGURE_SCENE}.png",
        "resources/scenes-in-step.txt",
    ]
