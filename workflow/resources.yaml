# What one job of each rule asks a cluster scheduler for, per params profile (report.profile):
# mem_mb (MB) and runtime (minutes). Snakemake passes them to SLURM (workflow/profiles/slurm);
# on one machine they change nothing.
#
# How they were measured: every rule writes logs/benchmark/<rule>/<job>.tsv (Snakemake's
# `benchmark:`; max_rss is the peak memory in MB, s the wall time). The default's figures are
# the largest job of each rule in the release run (`make reproduce` in a fresh clone, tag
# release-run-2026-12-21b, on an idle 2-core AMD EPYC without AMX). The paper's data and
# grids figures are measured: `python benchmarks/bench_dataroot.py` (allogrid data on tables
# of v1.0-trainval's and v1.0-test's size) and one 20 s scene through `allogrid grids` with
# params/paper.yaml's grids section under /usr/bin/time. Headroom: about 1.5x the memory
# peak (at least 1 GB) and 2x the time (at least 10 minutes). The paper's training and
# evaluation figures are not measured here (they need a GPU and the full dataset): those rows
# say what they come from.
default: &default
  scenes: {mem_mb: 1000, runtime: 10}         # the vars-file check: params.yaml alone, under 2 s
  data: {mem_mb: 1000, runtime: 10}           # 214 MB, 49 s for 16 synthetic scenes on 2 workers
  lpips_weights: {mem_mb: 1000, runtime: 10}  # 313 MB, 4 s
  grids: {mem_mb: 1500, runtime: 10}          # 723 MB, 19 s a 20 s scene at 0.5 m
  grid_accuracy: {mem_mb: 1000, runtime: 10}  # 3 MB, under 1 s
  grids_figure: {mem_mb: 1000, runtime: 10}   # 257 MB, 6 s
  sequences: {mem_mb: 1500, runtime: 10}      # 921 MB, 16 s for the 16 scenes
  train: {mem_mb: 2000, runtime: 15}          # 1,086 MB, 423 s (PredNet, 4 epochs; PredRNN 148 s, LMC-Memory 52 s)
  evaluate: {mem_mb: 1500, runtime: 10}       # 683 MB, 13 s
  evaluate_baseline: {mem_mb: 1000, runtime: 10}  # 659 MB, 7 s
  report: {mem_mb: 1000, runtime: 10}         # 164 MB, 8 s
micro: *default
paper: &paper
  scenes: {mem_mb: 1000, runtime: 10}         # 1,000 scene names from the devkit's split lists
  data: {mem_mb: 12000, runtime: 60}          # 7.43 GB, 136 s idle (730 s at load 12) for 850 + 150 scenes
  lpips_weights: {mem_mb: 1000, runtime: 10}
  grids: {mem_mb: 4500, runtime: 60}          # 2.90 GB, 1,345 s a 20 s scene at 0.1 m with 1e6 particles on one loaded CPU thread
  grid_accuracy: {mem_mb: 2000, runtime: 10}  # reads 150 small records
  grids_figure: {mem_mb: 4000, runtime: 20}   # one 0.1 m grid file (not measured)
  sequences: {mem_mb: 16000, runtime: 240}    # not measured: its train and test arrays (27 GB at 160 and 192 px) are memory-mapped files, written window by window
  train: {mem_mb: 64000, runtime: 1440}       # not measured (no GPU here): on the CPU one PredNet step of batch 4 at 160 px passed 8.5 GB
  evaluate: {mem_mb: 32000, runtime: 120}     # not measured: 750 test windows, the network and LPIPS
  evaluate_baseline: {mem_mb: 32000, runtime: 120}
  report: {mem_mb: 8000, runtime: 60}         # not measured
paper-smoke: *paper
