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
default-resources:
  mem_mb: 4000
  runtime: 60        # minutes
  cpus_per_task: 1
set-resources:
  data:
    cpus_per_task: 4
    mem_mb: 8000
  grids:
    mem_mb: 8000     # paper resolution: 600 x 600 cells, 1e6 particles
    runtime: 30
    gpu: 1           # the filter runs in torch; drop to 0 on CPU-only partitions
  train:
    gpu: 1
    cpus_per_task: 8
    mem_mb: 64000
    runtime: 1440
  evaluate:
    gpu: 1
    cpus_per_task: 4
    mem_mb: 32000
    runtime: 120
  evaluate_baseline:
    cpus_per_task: 4
    mem_mb: 32000
set-threads:
  data: 4
  train: 8
