# Train/test sets per frame kind, resized to every network input size (the package allogrid.sequences).


rule sequences:
    input:
        grids=grid_files,
        code=code("sequences"),
    output:
        directory("resources/sequences/{frame}"),
    log:
        "logs/sequences/{frame}.log",
    benchmark:
        "logs/benchmark/sequences/{frame}.tsv"
    conda:
        "../envs/allogrid.yaml"
    resources:
        mem_mb=mem_mb("sequences"),
        runtime=runtime("sequences"),
    params:
        declared=declared(
            "sequence",
            "input_sizes",
            "dataset.source",
            "dataset.version",
            "dataset.test_version",
            "dataset.max_scenes",
            "dataset.split",
            "dataset.test_locations",
            "synth.scenes_train",
            "synth.scenes_test",
        ),
        file=PARAMS_FILE,
    shell:
        "allogrid sequences --params {params.file:q} --frame {wildcards.frame} --grids-dir resources/grids --out {output:q} > {log:q} 2>&1"
