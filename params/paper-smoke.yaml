# Paper-smoke profile: params/paper.yaml with only the counts made small, so that the paper's
# configuration (0.1 m grids, 1e6 particles, 2160 azimuth bins, 192/160 px, the paper's widths
# and hyperparameters) runs end to end on two CPU cores: `make reproduce PROFILE=paper-smoke`.
# Not part of `make test`; docs/performance.md gives its wall time.
#
# `extends: paper`: paper.yaml's keys first, these over them (allogrid.params.EXTENDS; both
# `allogrid profile paper-smoke` and `snakemake --configfile params/paper-smoke.yaml` resolve
# it). The keys below are the only differences (tests/test_params.py checks that there are
# no others):
#   dataset.*               synthetic data in place of nuScenes (no account, no download)
#   synth.scenes_train/test 3 / 1 scenes (paper: 850 / 150 nuScenes scenes)
#   synth.duration_s        9.5 s scenes: a count of frames (2 s filter warm-up + 2 windows of 3.5 s);
#                           each frame is computed exactly as in a 20 s scene
#   sequence.per_scene      2 windows per scene (paper: 5)
#   train.epochs            1 (paper: 30)
#   train.max_train_sequences 2 training windows (paper: all); also caps the batch at 2, which keeps
#                           LMC-Memory's 192 px training within a few GB
#   report.profile          the name printed above Table I
extends: paper
dataset:
  source: synth
  version: v1.0-synth
  root: resources/synth
  test_version: null
synth:
  scenes_train: 3
  scenes_test: 1
  duration_s: 9.5
sequence:
  per_scene: 2
train:
  epochs: 1
  max_train_sequences: 2
report:
  profile: paper-smoke
