# Micro profile: the test suite's end-to-end runs (tests/test_workflow_e2e.py, tests/test_slurm.py).
# Tiny scenes, coarse grids, one epoch of tiny networks: it checks the plumbing, not the science.
# Only the keys that differ from params.yaml; the rest comes from there (`allogrid profile`).
synth:
  scenes_train: 2
  scenes_test: 1
  duration_s: 6.0
  world_size_m: 200.0
  lidar_beams: 16
  lidar_azimuths: 360
sequence:
  per_scene: 1
  warmup_s: 1.0
grids:
  resolution_m: 1.0
  filter:
    particles: 20000
models:
  prednet:
    input_size: 32
    channels: [4, 8, 8]
    epochs: null
  predrnn:
    input_size: 32
    layers: 1
    hidden: 8
    batch_size: 1  # 3 steps per epoch: tests/test_workflow_e2e.py kills a training mid-epoch
  lmc:
    input_size: 32
    layers: 1
    hidden: 8
    encoder_width: 8
    motion_width: 4
    slots: 10
    epochs: null
    dynamic_weight: 50.0
train:
  epochs: 1
  threads: 0
  lr_schedule: cosine
evaluate:
  baselines: [persistence, extrapolation]
  bootstrap_samples: 50
report:
  profile: micro
