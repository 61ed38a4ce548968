# The dataroot: generated (dataset.source: synth) or downloaded nuScenes (source: nuscenes).
# resources/dataset.json is written last, once the dataroot is complete.


# Both rules may download (nuScenes' archives; the LPIPS weights' sdist), and a cluster's
# compute nodes usually have no internet: under an executor such as SLURM's they run where
# Snakemake runs (docs/running.md, "On a cluster").
localrules:
    data,
    lpips_weights,


rule data:
    output:
        manifest="resources/dataset.json",
        records=directory("resources/scenes"),
    log:
        "logs/data.log",
    benchmark:
        "logs/benchmark/data.tsv"
    conda:
        "../envs/allogrid.yaml"
    threads: 2
    resources:
        mem_mb=mem_mb("data"),
        runtime=runtime("data"),
    params:
        declared=declared("dataset", "synth", "download"),
        file=PARAMS_FILE,
    shell:
        "allogrid data --params {params.file:q} --jobs {threads} --out {output.manifest:q} > {log:q} 2>&1"


rule lpips_weights:
    output:
        "resources/lpips/alex_lpips_v0.1.pt",
    log:
        "logs/lpips_weights.log",
    benchmark:
        "logs/benchmark/lpips_weights.tsv"
    conda:
        "../envs/allogrid.yaml"
    resources:
        mem_mb=mem_mb("lpips_weights"),
        runtime=runtime("lpips_weights"),
    params:
        declared=declared("evaluate.lpips_url", "evaluate.lpips_sha256"),
        file=PARAMS_FILE,
    shell:
        "allogrid lpips-weights --params {params.file:q} --out {output:q} > {log:q} 2>&1"
