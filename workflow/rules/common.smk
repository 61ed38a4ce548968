# Helpers shared by the rules: the params file, validation, and the lists that expand
# into per-scene and per-model jobs. No rule logic lives here beyond naming files.
import json

from snakemake.utils import validate

from allogrid.scenes import scene_names


validate(config, "../schemas/params.schema.yaml")

# The command line reads the same file Snakemake read, so both see one set of values.
# `--config key=value` overrides would not reach it, so they are refused.
PARAMS_FILE = (
    workflow.overwrite_configfiles[-1] if workflow.overwrite_configfiles else "params.yaml"
)
if workflow.config_settings.config:
    raise ValueError(
        "allogrid takes its parameters from a params file only: put the change in "
        f"{PARAMS_FILE} (or a copy passed with --configfile) instead of --config"
    )

SCENES = scene_names(config, "all")
NETS = config["train"]["nets"]
FRAMES = config["train"]["frames"]
BASELINES = config["evaluate"]["baselines"]


wildcard_constraints:
    scene="|".join(SCENES),
    net="|".join(NETS),
    baseline="|".join(BASELINES) if BASELINES else "^$",
    frame="allo|ego",


def section(name):
    """A params section as Snakemake `params:` (a change reruns the rule's jobs)."""
    return json.dumps(config[name], sort_keys=True)


def model_params(wildcards):
    return json.dumps(config["models"][wildcards.net], sort_keys=True)


def grid_files(wildcards):
    return expand("resources/grids/{scene}.npz", scene=SCENES)


def test_grid_files(wildcards):
    return expand("resources/grids/{scene}.npz", scene=scene_names(config, "test"))


def metrics_files(wildcards=None):
    return expand(
        "results/metrics/{model}_{frame}.json", model=NETS + BASELINES, frame=FRAMES
    )


def final_outputs():
    return [
        "results/table.md",
        "results/grid_accuracy.json",
    ]
