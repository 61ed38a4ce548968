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
      - src/allogrid/dvc_vars.py
      - src/allogrid/scenes.py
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
      - src/allogrid/data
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
      - src/allogrid/metrics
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
        - src/allogrid/grids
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
      - src/allogrid/grids
    outs:
      - results/grids/fig2_${figure_scene}.png:
          cache: false
      - results/grids/fig2_${figure_scene}.gif:
          cache: false

  grid_accuracy:
    cmd: allogrid grid-accuracy --params params.yaml --grids-dir resources/grids --out results/grid_accuracy.json
    deps:
      - resources/grids
      - src/allogrid/grids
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
        - src/allogrid/sequences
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
        # what every network shares: its base class, the residual head's extrapolation, the
        # registry, the ConvLSTM cell, the training methods and loop
        - src/allogrid/models/base.py
        - src/allogrid/models/baselines.py
        - src/allogrid/models/convlstm.py
        - src/allogrid/models/predict.py
        - src/allogrid/models/registry.py
        - src/allogrid/training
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
    matrix:
      net: ${train.nets}
      frame: ${train.frames}
    cmd: allogrid evaluate --params params.yaml --net ${item.net} --frame ${item.frame} --sequences resources/sequences/${item.frame} --model results/models/${item.net}_${item.frame}/model.pt --lpips resources/lpips/alex_lpips_v0.1.pt --out results/metrics/${item.net}_${item.frame}.json --per-frame results/metrics/${item.net}_${item.frame}_per_frame.csv --predictions results/predictions/${item.net}_${item.frame}.npz
    deps:
      - resources/sequences/${item.frame}
      - resources/lpips/alex_lpips_v0.1.pt
      - results/models/${item.net}_${item.frame}/model.pt
      - src/allogrid/metrics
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
      - src/allogrid/metrics
      # the baselines' own code and the predictor that feeds them
      - src/allogrid/models/baselines.py
      - src/allogrid/models/predict.py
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
      - src/allogrid/report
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
