# The dataroot: generated (dataset.source: synth) or downloaded nuScenes (source: nuscenes).
# resources/dataset.json is written last, once the dataroot is complete.


rule data:
    output:
        "resources/dataset.json",
    log:
        "logs/data.log",
    params:
        dataset=section("dataset"),
        synth=section("synth"),
        download=section("download"),
    threads: 2
    shell:
        "allogrid data --params {PARAMS_FILE} --jobs {threads} --out {output} > {log} 2>&1"


rule lpips_weights:
    output:
        "resources/lpips/alex_lpips_v0.1.pt",
    log:
        "logs/lpips_weights.log",
    params:
        evaluate=section("evaluate"),
    shell:
        "allogrid lpips-weights --params {PARAMS_FILE} --out {output} > {log} 2>&1"
