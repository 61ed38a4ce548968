# Snakemake's SLURM executor plugin (snakemake-executor-plugin-slurm):
#   snakemake --workflow-profile workflow/profiles/slurm
# Every job becomes one sbatch job: scenes run as separate grid jobs, each model trains on
# its own GPU. Adapt the partition/account to your cluster, e.g.
#   --default-resources slurm_partition=gpu slurm_account=myproject
executor: slurm
jobs: 64
latency-wait: 60
retries: 1
rerun-incomplete: true
# squeue is enough where sacct has no database (tests/test_slurm.py's one-node cluster)
slurm-status-command: squeue
# Memory (mem_mb) and run time (runtime, minutes) come from each rule, per params profile:
# workflow/resources.yaml holds the measured peaks and says how they were measured.
default-resources:
  cpus_per_task: 1
# data and lpips_weights are local rules (workflow/rules/data.smk: they may download, and
# compute nodes usually have no internet), so they take nothing from here: they run where
# snakemake runs, on the rule's 2 threads.
set-resources:
  grids:
    gpu: 1           # the filter runs in torch; drop to 0 on CPU-only partitions
  train:
    gpu: 1
    cpus_per_task: 8
  evaluate:
    gpu: 1
    cpus_per_task: 4
  evaluate_baseline:
    cpus_per_task: 4
set-threads:
  train: 8
