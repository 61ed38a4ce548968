# One network on one frame kind. GPU jobs on a cluster: see workflow/profiles/slurm/.


rule train:
    input:
        sequences="resources/sequences/{frame}",
        # the network's own file: editing it retrains this network only
        source=network_source_file,
        code=code("train"),
    output:
        model="results/models/{net}_{frame}/model.pt",
        log="results/models/{net}_{frame}/train.json",
        live_metrics="results/models/{net}_{frame}/dvclive/metrics.json",
        live_plots=directory("results/models/{net}_{frame}/dvclive/plots"),
    log:
        "logs/train/{net}_{frame}.log",
    benchmark:
        "logs/benchmark/train/{net}_{frame}.tsv"
    # the longest trainings first (allogrid.workflow.training_priority)
    priority: lambda w: training_priority(config, w.net)
    conda:
        "../envs/allogrid.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb("train"),
        runtime=runtime("train"),
        gpu=0,
    params:
        # not train.threads, train.device, train.checkpoint_steps: see allogrid.workflow
        declared=declared(
            "models.{net}",
            "models.head",
            "evaluate.extrapolation_spread_px",
            "train.epochs",
            "train.seed",
            "train.amp",
            "train.max_train_sequences",
            "train.val_fraction",
            "train.lr_schedule",
            "train.warmup_frac",
            "sequence.frames_in",
            "sequence.frames_out",
        ),
        file=PARAMS_FILE,
        out=folder_of("model"),
    shell:
        "allogrid train --params {params.file:q} --net {wildcards.net} --frame {wildcards.frame} --sequences {input.sequences:q} --out {params.out:q} > {log:q} 2>&1"
