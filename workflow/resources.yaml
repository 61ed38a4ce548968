# What one job of each rule asks a cluster scheduler for, per params profile (report.profile):
# mem_mb (MB) and runtime (minutes). Snakemake passes them to SLURM (workflow/profiles/slurm);
# on one machine they change nothing.
#
# How they were measured: every rule writes logs/benchmark/<rule>/<job>.tsv (Snakemake's
# `benchmark:`; max_rss is the peak memory in MB, s the wall time). The default's figures are
# the largest job of each rule in the release run (`make reproduce` of commit f52875a4ca5e
# on a 2-core AMD EPYC with AVX-512, no AMX, its environment built). The paper's data and
# grids figures are measured: `python benchmarks/bench_dataroot.py` (allogrid data on tables
# of v1.0-trainval's and v1.0-test's size) and one 20 s scene through `allogrid grids` with
# params/paper.yaml's grids section under /usr/bin/time, then `allogrid grids-figure` of that
# file. The paper's stages after the grids come from the rehearsal `python benchmarks/rehearse_paper.py --scenes N` (docs/performance.md,
# "The paper profile at full count, rehearsed": 20, 40 and 250 scenes, the last with the
# paper's 150 test scenes and 750 test windows, on a loaded machine C, CPU seconds; the
# sequences grown to 850 + 150 scenes from the measured cost of a training and a test scene). Headroom: about 1.5x the memory
# peak (at least 1 GB) and 2x the time (at least 10 minutes). No GPU was measured: the
# training's time is an estimate from FLOPs, its memory the CPU's at the paper size.
default: &default
  scenes: {mem_mb: 1000, runtime: 10}         # the vars-file check: params.yaml alone, under 2 s
  data: {mem_mb: 1000, runtime: 10}           # 203 MB, 33 s for 16 synthetic scenes on 2 workers
  lpips_weights: {mem_mb: 1000, runtime: 10}  # 248 MB, 3 s
  grids: {mem_mb: 1500, runtime: 10}          # 615 MB, 8-10 s a 20 s scene at 0.5 m
  grid_accuracy: {mem_mb: 1000, runtime: 10}  # 3 MB, under 1 s
  grids_figure: {mem_mb: 1000, runtime: 10}   # 248 MB, 4 s
  sequences: {mem_mb: 1500, runtime: 10}      # 589 MB, 7 s for the 16 scenes
  train: {mem_mb: 2000, runtime: 20}          # 951 MB, 289 s (PredNet, 6 epochs; PredRNN 70-72 s, LMC-Memory 102-107 s)
  evaluate: {mem_mb: 1500, runtime: 10}       # 556 MB, 8 s
  evaluate_baseline: {mem_mb: 1500, runtime: 10}  # 769 MB, 6 s
  report: {mem_mb: 1000, runtime: 10}         # 180 MB, 11 s
micro: *default
paper: &paper
  scenes: {mem_mb: 1000, runtime: 10}         # 1,000 scene names from the devkit's split lists
  data: {mem_mb: 12000, runtime: 60}          # 7.43 GB, 136 s idle (730 s at load 12) for 850 + 150 scenes
  lpips_weights: {mem_mb: 1000, runtime: 10}  # 0.32 GB, 4 s of CPU
  grids: {mem_mb: 4500, runtime: 60}          # 2.90 GB, 1,345 s a 20 s scene at 0.1 m with 1e6 particles on one loaded CPU thread
  grid_accuracy: {mem_mb: 2000, runtime: 10}  # reads 150 small records
  grids_figure: {mem_mb: 2000, runtime: 10}   # 1.26 GB, 12.8 s CPU (32 s wall at load 5) for one 20 s grid file at 0.1 m (95 MB)
  sequences: {mem_mb: 4000, runtime: 160}     # 2.38-2.66 GB at 20, 40 and 250 scenes (flat); 1,727 s CPU at 100 + 150: 3.9 s a training scene, 8.6 s a test scene, about 4,600 s at 850 + 150
  train: {mem_mb: 28000, runtime: 360}        # CPU at the paper size, one step at batch 4: PredNet 9.92 GB, PredRNN 10.62 GB, LMC-Memory 18.46 GB (the data read per batch: flat in the count); GPU time an estimate: LMC-Memory 1.0e18 FLOP (7.97 TFLOP x 4,250 x 30) at 100 TFLOP/s = 2.8 h
  evaluate: {mem_mb: 6400, runtime: 360}      # PredNet on the CPU over all 675 test windows of a 4 + 150 rehearsal (machine D): 3,791 s CPU (5.6 s a window), 2.06 GB, flat from its 14th minute; PredRNN 13 s a window (15 windows, 2.31 GB), 2.8 h for 750 (a GPU is faster); memory as the baseline's at 750 windows, which reads more
  evaluate_baseline: {mem_mb: 6400, runtime: 70}  # the extrapolation (reads the most) over the paper's 750 windows: 4.24 GB, 2,063 s CPU (2.75 s a window)
  report: {mem_mb: 1000, runtime: 10}         # 0.14 GB, 4.8 s of CPU over the paper's 750 test windows
paper-smoke: *paper
