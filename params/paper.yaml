# Paper profile: nuScenes v1.0-trainval (850 scenes) for training and v1.0-test (150) for testing,
# 0.1 m grids, the paper's input sizes and hyperparameters, 30 epochs (Asghar et al., Sec. IV).
# Give the trainval/test archives (signed URLs or paths) under download.archives first.
# Only the keys that differ from params.yaml; the rest comes from there (`allogrid profile`).
dataset:
  source: nuscenes
  version: v1.0-trainval
  root: resources/nuscenes
  test_version: v1.0-test
synth:
  scenes_test: 4
download:
  min_free_gb: 700
sequence:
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
    epochs: null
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
  epochs: 30
  threads: 0
  warmup_frac: 0.0
evaluate:
  baselines: [persistence, cv, extrapolation, ego_persistence]  # the last an oracle (the future ego poses): how much of the allo − ego gap is the ego's own motion
report:
  profile: paper
