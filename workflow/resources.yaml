# What one job of each rule asks a cluster scheduler for, per params profile (report.profile):
# mem_mb (MB) and runtime (minutes). Snakemake passes them to SLURM (workflow/profiles/slurm);
# on one machine they change nothing.
#
# How they were measured: every rule writes logs/benchmark/<rule>/<job>.tsv (Snakemake's
# `benchmark:`; max_rss is the peak memory in MB, s the wall time). The default's figures come
# from `snakemake --cores 2` of the default profile with 4 scenes and 1 epoch on the 2-core
# AMD EPYC machine (no AMX) while other jobs loaded it (load average 11 to 20), so the times
# are upper bounds; the stages whose memory or time grows with the scenes, windows or epochs
# were scaled to the default's 16 scenes and 9 epochs. The paper's data and grids figures are
# measured: `python benchmarks/bench_dataroot.py` (allogrid data on tables of v1.0-trainval's
# and v1.0-test's size) and one 20 s scene through `allogrid grids` with profiles/paper.yaml's
# grids section under /usr/bin/time. Headroom: about 1.5x the memory peak, 2x the time.
# The paper's training and evaluation figures are not measured here (they need a GPU and the
# full dataset): those rows say what they come from.
default: &default
  data: {mem_mb: 2000, runtime: 30}           # 180 MB, 147 s for 4 synthetic scenes on 2 workers
  lpips_weights: {mem_mb: 1000, runtime: 10}  # 258 MB, 45 s
  grids: {mem_mb: 1500, runtime: 20}          # 640 MB, 183 s a 20 s scene at 0.5 m
  grid_accuracy: {mem_mb: 1000, runtime: 10}  # 55 MB, 4 s
  grids_figure: {mem_mb: 1000, runtime: 10}   # 257 MB, 50 s
  sequences: {mem_mb: 3000, runtime: 30}      # 600 MB, 77 s for 4 scenes (x4 scenes)
  train: {mem_mb: 4000, runtime: 300}         # 1,017 MB, 408 s an epoch of PredNet on 2 training scenes (x4 scenes, x9 epochs)
  evaluate: {mem_mb: 2000, runtime: 30}       # 460 MB, 68 s for 2 test scenes (x4)
  evaluate_baseline: {mem_mb: 2000, runtime: 30}  # 374 MB, 53 s
  report: {mem_mb: 1000, runtime: 30}         # 147 MB, 103 s
micro: *default
paper: &paper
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
