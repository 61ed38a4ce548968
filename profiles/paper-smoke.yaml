# Paper-smoke profile: profiles/paper.yaml with only the counts made small, so that the paper's
# configuration (0.1 m grids, 1e6 particles, 2160 azimuth bins, 192/160 px, the paper's widths
# and hyperparameters) runs end to end on two CPU cores: `make reproduce PROFILE=paper-smoke`.
# Not part of `make test`; docs/performance.md gives its wall time.
#
# The only differences from paper.yaml (tests/test_params.py checks that there are no others):
#   dataset.*               synthetic data in place of nuScenes (no account, no download)
#   synth.scenes_train/test 3 / 1 scenes (paper: 850 / 150 nuScenes scenes)
#   synth.duration_s        9.5 s scenes: a count of frames (2 s filter warm-up + 2 windows of 3.5 s);
#                           each frame is computed exactly as in a 20 s scene
#   sequence.per_scene      2 windows per scene (paper: 5)
#   train.epochs            1 (paper: 30)
#   train.max_train_sequences 2 training windows (paper: all); also caps the batch at 2, which keeps
#                           LMC-Memory's 192 px training within a few GB
#   report.profile          the name printed above Table I
synth:
  scenes_train: 3
  scenes_test: 1
  duration_s: 9.5
download:
  min_free_gb: 700
sequence:
  per_scene: 2
  window_stride: 35
grids:
  resolution_m: 0.1
  sensor:
    azimuth_bins: 2160
  filter:
    particles: 1000000
    birth_from_unknown: 0.1
    birth_from_free: 0.9
    silent_noise_scale: 1.0  # off (docs/grids.md, occlusion options): full particle noise everywhere, as Nuss et al.
    confirmed_noise_scale: 1.0
    birth_velocity_share: 0.0  # off: every newborn's velocity drawn from the disc
    streak_holds_unobserved: false  # off: a step without a return ends a particle's run
    motion_min_speed_mps: 0.8
models:
  head: {residual: false}  # the networks' original outputs
  prednet:
    input_size: 160
    channels: [48, 96, 192]
    keep: last
    output: satlu
    loss: l1
    dynamic_weight: 1.0
  predrnn:
    input_size: 192
    layers: 4
    hidden: 64
    lr: 0.0001
    keep: last
    dynamic_weight: 1.0
  lmc:
    input_size: 192
    layers: 4
    hidden: 128
    encoder_width: 64
    motion_width: 64
    lr: 0.0002
    epochs: null
    keep: last
    l1_weight: 1.0
    dynamic_weight: 1.0
train:
  epochs: 1
  threads: 0
  max_train_sequences: 2
  warmup_frac: 0.0
evaluate:
  baselines: [persistence, cv, extrapolation]
report:
  profile: paper-smoke
