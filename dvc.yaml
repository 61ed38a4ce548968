# The same DAG as the Snakefile (tests/test_workflow_agree.py checks it), for `dvc repro`.
# Every stage calls the `allogrid` command line and declares the params.yaml keys it reads
# and its code (allogrid.workflow.STAGE_CODE: Snakemake lists the same files). Per-scene
# stages iterate over workflow/scenes.yaml, and the report reads the set of networks there:
# the `scenes` stage, before every other, keeps that file in step with params.yaml
# (allogrid.dvc_vars).
vars:
  - workflow/scenes.yaml

stages:
  scenes:
    # every key the vars file's lists come from; when they no longer match the file, the
    # stage rewrites it and stops the run, which the same command run again plans anew
    cmd: allogrid scenes --params params.yaml --sync workflow/scenes.yaml --out resources/scenes-in-step.txt
    deps:
      - src/allogrid/commands/scenes.py
      - src/allogrid/dvc_vars.py
      - src/allogrid/scenes.py
      - src/allogrid/data/devkit.py
      - src/allogrid/data/frame_clock.py
      - src/allogrid/data/invariants.py
      - src/allogrid/data/points.py
      - src/allogrid/data/quaternions.py
      - src/allogrid/data/scene_record.py
      - src/allogrid/data/tables.py
    params:
      - dataset
      - synth
      - train.nets
      - train.frames
      - models
    outs:
      - resources/scenes-in-step.txt:
          cache: false

  data:
    cmd: allogrid data --params params.yaml --jobs 2 --out resources/dataset.json
    deps:
      - resources/scenes-in-step.txt
      - src/allogrid/commands/data.py
      - src/allogrid/data
      - src/allogrid/scenes.py
    params:
      - dataset
      - synth
      - download
    outs:
      - resources/dataset.json:
          cache: false
      - resources/scenes:
          cache: false

  lpips_weights:
    cmd: allogrid lpips-weights --params params.yaml --out resources/lpips/alex_lpips_v0.1.pt
    deps:
      - resources/scenes-in-step.txt
      - src/allogrid/commands/lpips_weights.py
      - src/allogrid/metrics
      - src/allogrid/data/download.py
      - src/allogrid/torch_files.py
    params:
      - evaluate.lpips_url
      - evaluate.lpips_sha256
    outs:
      - resources/lpips/alex_lpips_v0.1.pt

  grids:
    foreach: ${scenes}
    do:
      cmd: allogrid grids --params params.yaml --dataset resources/dataset.json --scene ${item} --out resources/grids/${item}.npz
      deps:
        - resources/dataset.json
        - src/allogrid/commands/grids.py
        - src/allogrid/grids
        - src/allogrid/scenes.py
        - src/allogrid/data/devkit.py
        - src/allogrid/data/frame_clock.py
        - src/allogrid/data/invariants.py
        - src/allogrid/data/points.py
        - src/allogrid/data/quaternions.py
        - src/allogrid/data/scene_record.py
        - src/allogrid/data/tables.py
        - src/allogrid/data/records.py
        - src/allogrid/data/splits.py
        - src/allogrid/data/synth/truth.py
        - src/allogrid/npy.py
      params:
        - dataset
        - sequence
        # every grids key but grids.device (where the filter runs, not what it gives)
        - grids.size_m
        - grids.resolution_m
        - grids.allo_behind_m
        - grids.allo_ahead_m
        - grids.filter_size_m
        - grids.seed
        - grids.backend
        - grids.ground
        - grids.sensor
        - grids.filter
        - grids.accuracy
      outs:
        - resources/grids/${item}.npz
        - resources/grids/${item}.accuracy.json:
            cache: false

  grids_figure:
    cmd: allogrid grids-figure --params params.yaml --grids resources/grids/${figure_scene}.npz --out results/grids/fig2_${figure_scene}.png --gif results/grids/fig2_${figure_scene}.gif
    deps:
      - resources/grids/${figure_scene}.npz
      - src/allogrid/commands/grids_figure.py
      - src/allogrid/grids
      - src/allogrid/npy.py
    outs:
      - results/grids/fig2_${figure_scene}.png:
          cache: false
      - results/grids/fig2_${figure_scene}.gif:
          cache: false

  grid_accuracy:
    cmd: allogrid grid-accuracy --params params.yaml --grids-dir resources/grids --out results/grid_accuracy.json
    deps:
      - resources/grids
      - src/allogrid/commands/grid_accuracy.py
      - src/allogrid/commands/grids.py
      - src/allogrid/grids
      - src/allogrid/scenes.py
      - src/allogrid/data/devkit.py
      - src/allogrid/data/frame_clock.py
      - src/allogrid/data/invariants.py
      - src/allogrid/data/points.py
      - src/allogrid/data/quaternions.py
      - src/allogrid/data/scene_record.py
      - src/allogrid/data/tables.py
      - src/allogrid/data/records.py
      - src/allogrid/data/splits.py
      - src/allogrid/data/synth/truth.py
      - src/allogrid/npy.py
      - src/allogrid/sequences/windows.py
    params:
      # the test scenes it scores (allogrid.scenes); their grids are its inputs
      - dataset.source
      - dataset.version
      - dataset.test_version
      - dataset.max_scenes
      - dataset.split
      - dataset.test_locations
      - synth.scenes_test
    metrics:
      - results/grid_accuracy.json

  sequences:
    foreach: ${train.frames}
    do:
      cmd: allogrid sequences --params params.yaml --frame ${item} --grids-dir resources/grids --out resources/sequences/${item}
      deps:
        - resources/grids
        - src/allogrid/commands/sequences.py
        - src/allogrid/sequences
        - src/allogrid/grids/storage.py
        - src/allogrid/scenes.py
        - src/allogrid/data/devkit.py
        - src/allogrid/data/frame_clock.py
        - src/allogrid/data/invariants.py
        - src/allogrid/data/points.py
        - src/allogrid/data/quaternions.py
        - src/allogrid/data/scene_record.py
        - src/allogrid/data/tables.py
        - src/allogrid/npy.py
      params:
        - sequence
        # the set of every models.<net>.input_size (allogrid.workflow.DERIVED)
        - workflow/scenes.yaml:
            - input_sizes
        # which scenes are train and which test (allogrid.scenes)
        - dataset.source
        - dataset.version
        - dataset.test_version
        - dataset.max_scenes
        - dataset.split
        - dataset.test_locations
        - synth.scenes_train
        - synth.scenes_test
      outs:
        - resources/sequences/${item}

  train:
    # one stage per entry of workflow/scenes.yaml's `trainings` (train@<net>-<frame>): each
    # depends on its own network's file, so that editing it retrains that network only
    foreach: ${trainings}
    do:
      cmd: allogrid train --params params.yaml --net ${item.net} --frame ${item.frame} --sequences resources/sequences/${item.frame} --out results/models/${item.net}_${item.frame}
      deps:
        - resources/sequences/${item.frame}
        - ${item.source}
        # the code every training runs (allogrid.workflow.STAGE_CODE["train"])
        - src/allogrid/commands/train.py
        - src/allogrid/models/base.py
        - src/allogrid/models/baselines.py
        - src/allogrid/models/convlstm.py
        - src/allogrid/models/predict.py
        - src/allogrid/models/registry.py
        - src/allogrid/training
        - src/allogrid/metrics/masking.py
        - src/allogrid/npy.py
        - src/allogrid/sequences/files.py
        - src/allogrid/torch_files.py
      params:
        # not train.threads, train.device, train.checkpoint_steps: see allogrid.workflow
        - models.${item.net}
        - models.head
        - evaluate.extrapolation_spread_px  # the base of a hybrid head (allogrid.models.registry.head_config)
        - train.epochs
        - train.seed
        - train.amp
        - train.max_train_sequences
        - train.val_fraction
        - train.lr_schedule
        - train.warmup_frac
        - sequence.frames_in
        - sequence.frames_out
      outs:
        - results/models/${item.net}_${item.frame}/model.pt
        - results/models/${item.net}_${item.frame}/train.json:
            cache: false
      metrics:
        - results/models/${item.net}_${item.frame}/dvclive/metrics.json
      plots:
        - results/models/${item.net}_${item.frame}/dvclive/plots

  evaluate:
    # one stage per training (evaluate@<net>-<frame>, as its training), each depending on its
    # network's own file like the training: the evaluation builds the network from it
    foreach: ${trainings}
    do:
      cmd: allogrid evaluate --params params.yaml --net ${item.net} --frame ${item.frame} --sequences resources/sequences/${item.frame} --model results/models/${item.net}_${item.frame}/model.pt --lpips resources/lpips/alex_lpips_v0.1.pt --out results/metrics/${item.net}_${item.frame}.json --per-frame results/metrics/${item.net}_${item.frame}_per_frame.csv --predictions results/predictions/${item.net}_${item.frame}.npz
      deps:
        - resources/sequences/${item.frame}
        - resources/lpips/alex_lpips_v0.1.pt
        - results/models/${item.net}_${item.frame}/model.pt
        - ${item.source}
        - src/allogrid/commands/evaluate.py
        - src/allogrid/metrics
        - src/allogrid/models/base.py
        - src/allogrid/models/baselines.py
        - src/allogrid/models/convlstm.py
        - src/allogrid/models/predict.py
        - src/allogrid/models/registry.py
        - src/allogrid/npy.py
        - src/allogrid/sequences/files.py
        - src/allogrid/report/selection.py
        - src/allogrid/torch_files.py
      params:
        # the network's own parameters reach it through model.pt
        - evaluate.bootstrap_samples
        - evaluate.seed
        - evaluate.batch_size
        - evaluate.mse_over
        - evaluate.static_threshold
        - evaluate.qualitative_sequences
        - evaluate.lpips_sha256  # the weights must be converted from this archive
        - sequence.frames_in
        - sequence.frames_out
        - sequence.dt_s
      outs:
        - results/metrics/${item.net}_${item.frame}_per_frame.csv:
            cache: false
        - results/predictions/${item.net}_${item.frame}.npz
      metrics:
        - results/metrics/${item.net}_${item.frame}.json

  evaluate_baseline:
    matrix:
      baseline: ${evaluate.baselines}
      frame: ${train.frames}
    cmd: allogrid evaluate --params params.yaml --net ${item.baseline} --frame ${item.frame} --sequences resources/sequences/${item.frame} --lpips resources/lpips/alex_lpips_v0.1.pt --out results/metrics/${item.baseline}_${item.frame}.json --per-frame results/metrics/${item.baseline}_${item.frame}_per_frame.csv --predictions results/predictions/${item.baseline}_${item.frame}.npz
    deps:
      - resources/sequences/${item.frame}
      - resources/lpips/alex_lpips_v0.1.pt
      - src/allogrid/commands/evaluate.py
      - src/allogrid/metrics
      - src/allogrid/models/baselines.py
      - src/allogrid/models/predict.py
      - src/allogrid/models/registry.py
      - src/allogrid/npy.py
      - src/allogrid/sequences/files.py
      - src/allogrid/report/selection.py
      - src/allogrid/torch_files.py
    params:
      - evaluate.bootstrap_samples
      - evaluate.seed
      - evaluate.batch_size
      - evaluate.mse_over
      - evaluate.static_threshold
      - evaluate.qualitative_sequences
      - evaluate.lpips_sha256  # the weights must be converted from this archive
      - evaluate.baseline_input_size
      - evaluate.extrapolation_spread_px
      - sequence.frames_in
      - sequence.frames_out
      - sequence.dt_s
    outs:
      - results/metrics/${item.baseline}_${item.frame}_per_frame.csv:
          cache: false
      - results/predictions/${item.baseline}_${item.frame}.npz
    metrics:
      - results/metrics/${item.baseline}_${item.frame}.json

  report:
    cmd: allogrid report --params params.yaml --metrics results/metrics --predictions results/predictions --data resources/sequences --out results
    deps:
      - results/metrics
      - results/predictions
      - resources/sequences
      - src/allogrid/commands/report.py
      - src/allogrid/report
      - src/allogrid/metrics/bootstrap.py
      - src/allogrid/metrics/names.py
      - src/allogrid/models/registry.py
      - src/allogrid/npy.py
      - src/allogrid/sequences/files.py
    params:
      - report
      - dataset.source
      - dataset.version
      - train.frames
      - evaluate.baselines
      # train.nets as a set (its order changes no row: the table follows Table I's order)
      - workflow/scenes.yaml:
          - nets
    outs:
      - results/table.md:
          cache: false
      - results/findings.md:
          cache: false
      - results/table.csv:
          cache: false
      - results/table.tex:
          cache: false
      - results/plots
      - results/figures
    metrics:
      - results/metrics.json

# `dvc plots show` / `dvc plots diff`: the Fig. 3 curves (MSE per horizon, one file per model);
# the training curves are the train stages' dvclive plots.
plots:
  - results/plots/horizon:
      x: horizon_s
      y: mse
