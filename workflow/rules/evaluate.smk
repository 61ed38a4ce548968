# Metrics per model on the common-region test set (allogrid.metrics); baselines need no model.


rule evaluate:
    input:
        sequences="resources/sequences/{frame}",
        lpips="resources/lpips/alex_lpips_v0.1.pt",
        model="results/models/{net}_{frame}/model.pt",
        # the network's own file, as for its training: the evaluation builds the network from it
        source=network_source_file,
        code=code("evaluate"),
    output:
        metrics="results/metrics/{net}_{frame}.json",
        per_frame="results/metrics/{net}_{frame}_per_frame.csv",
        predictions="results/predictions/{net}_{frame}.npz",
    log:
        "logs/evaluate/{net}_{frame}.log",
    benchmark:
        "logs/benchmark/evaluate/{net}_{frame}.tsv"
    conda:
        "../envs/allogrid.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb("evaluate"),
        runtime=runtime("evaluate"),
    params:
        # the network's own parameters reach it through model.pt
        declared=declared(
            "evaluate.bootstrap_samples",
            "evaluate.seed",
            "evaluate.batch_size",
            "evaluate.mse_over",
            "evaluate.static_threshold",
            "evaluate.qualitative_sequences",
            "evaluate.lpips_sha256",
            "sequence.frames_in",
            "sequence.frames_out",
            "sequence.dt_s",
        ),
        file=PARAMS_FILE,
    shell:
        "allogrid evaluate --params {params.file:q} --net {wildcards.net} --frame {wildcards.frame} --sequences {input.sequences:q} --model {input.model:q} --lpips {input.lpips:q} --out {output.metrics:q} --per-frame {output.per_frame:q} --predictions {output.predictions:q} > {log:q} 2>&1"


rule evaluate_baseline:
    input:
        sequences="resources/sequences/{frame}",
        lpips="resources/lpips/alex_lpips_v0.1.pt",
        code=code("evaluate_baseline"),
    output:
        metrics="results/metrics/{baseline}_{frame}.json",
        per_frame="results/metrics/{baseline}_{frame}_per_frame.csv",
        predictions="results/predictions/{baseline}_{frame}.npz",
    log:
        "logs/evaluate/{baseline}_{frame}.log",
    benchmark:
        "logs/benchmark/evaluate/{baseline}_{frame}.tsv"
    conda:
        "../envs/allogrid.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb("evaluate_baseline"),
        runtime=runtime("evaluate_baseline"),
    params:
        declared=declared(
            "evaluate.bootstrap_samples",
            "evaluate.seed",
            "evaluate.batch_size",
            "evaluate.mse_over",
            "evaluate.static_threshold",
            "evaluate.qualitative_sequences",
            "evaluate.lpips_sha256",
            "evaluate.baseline_input_size",
            "evaluate.extrapolation_spread_px",
            "sequence.frames_in",
            "sequence.frames_out",
            "sequence.dt_s",
        ),
        file=PARAMS_FILE,
    shell:
        "allogrid evaluate --params {params.file:q} --net {wildcards.baseline} --frame {wildcards.frame} --sequences {input.sequences:q} --lpips {input.lpips:q} --out {output.metrics:q} --per-frame {output.per_frame:q} --predictions {output.predictions:q} > {log:q} 2>&1"
