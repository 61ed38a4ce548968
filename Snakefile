# allogrid: from lidar to Table I. `snakemake --cores 2` runs the whole study on params.yaml;
# `snakemake --configfile params/paper.yaml ...` merges a profile over it. Every rule calls
# the `allogrid` command line; the logic lives in src/allogrid/.
from snakemake.utils import min_version

from allogrid.workflow import check_params_files

min_version("9.0")


# params.yaml read and validated by allogrid first: the `configfile:` line below would report
# a YAML error without the file or the line. Profiles given with --configfile, which Snakemake
# merges over params.yaml, are merged the same way and the result gets the same check.
check_params_files(["params.yaml", *workflow.overwrite_configfiles])


configfile: "params.yaml"


include: "workflow/rules/common.smk"
include: "workflow/rules/data.smk"
include: "workflow/rules/grids.smk"
include: "workflow/rules/sequences.smk"
include: "workflow/rules/train.smk"
include: "workflow/rules/evaluate.smk"
include: "workflow/rules/report.smk"


report: "workflow/report/workflow.rst"


# A complete run of the whole DAG on params.yaml is recorded in dvc.lock, so that DVC sees
# the same state (allogrid.workflow.record_in_dvc).
onsuccess:
    if whole_dag(workflow.dag_settings, PARAMS_FILE):
        record_in_dvc()


rule all:
    default_target: True
    input:
        final_outputs(),
