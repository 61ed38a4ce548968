# Metrics per model on the common-region test set (allogrid.metrics); baselines need no model.


rule evaluate:
    input:
        "resources/sequences/{frame}",
        "resources/lpips/alex_lpips_v0.1.pt",
        "results/models/{net}_{frame}/model.pt",
    output:
        metrics="results/metrics/{net}_{frame}.json",
        per_frame="results/metrics/{net}_{frame}_per_frame.csv",
        predictions="results/predictions/{net}_{frame}.npz",
    log:
        "logs/evaluate/{net}_{frame}.log",
    conda:
        "../envs/allogrid.yaml"
    threads: 1
    params:
        declared=declared("evaluate", "sequence", "models.{net}"),
        file=PARAMS_FILE,
    shell:
        "allogrid evaluate --params {params.file} --net {wildcards.net} --frame {wildcards.frame} --data resources/sequences --models results/models --lpips resources/lpips/alex_lpips_v0.1.pt --out {output.metrics} > {log} 2>&1"


rule evaluate_baseline:
    input:
        "resources/sequences/{frame}",
        "resources/lpips/alex_lpips_v0.1.pt",
    output:
        metrics="results/metrics/{baseline}_{frame}.json",
        per_frame="results/metrics/{baseline}_{frame}_per_frame.csv",
        predictions="results/predictions/{baseline}_{frame}.npz",
    log:
        "logs/evaluate/{baseline}_{frame}.log",
    conda:
        "../envs/allogrid.yaml"
    threads: 1
    params:
        declared=declared("evaluate", "sequence"),
        file=PARAMS_FILE,
    shell:
        "allogrid evaluate --params {params.file} --net {wildcards.baseline} --frame {wildcards.frame} --data resources/sequences --models results/models --lpips resources/lpips/alex_lpips_v0.1.pt --out {output.metrics} > {log} 2>&1"
