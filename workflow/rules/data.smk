# The dataroot: generated (dataset.source: synth) or downloaded nuScenes (source: nuscenes).
# resources/dataset.json is written last, once the dataroot is complete.


# data and lpips_weights may download (nuScenes' archives; the LPIPS weights' sdist), and a
# cluster's compute nodes usually have no internet: under an executor such as SLURM's they
# run where Snakemake runs (docs/running.md, "On a cluster"), as does the second-long scenes
# check, which is not worth a job of its own.
localrules:
    data,
    lpips_weights,
    scenes,


# DVC's first stage (allogrid.dvc_vars), which there every other stage waits for. Here
# workflow/scenes.yaml is already in step (the Snakefile keeps it so), so no rule waits for
# it: its stamp is a final output, made so that DVC finds it after a Snakemake run.
rule scenes:
    input:
        code=code("scenes"),
    output:
        "resources/scenes-in-step.txt",
    log:
        "logs/scenes.log",
    conda:
        "../envs/allogrid.yaml"
    resources:
        mem_mb=mem_mb("scenes"),
        runtime=runtime("scenes"),
    params:
        declared=declared("dataset", "synth", "train.nets", "train.frames", "models"),
    shell:
        "allogrid scenes --params params.yaml --sync workflow/scenes.yaml --out {output:q} > {log:q} 2>&1"


rule data:
    input:
        code=code("data"),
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
    input:
        code=code("lpips_weights"),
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
