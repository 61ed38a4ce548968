# One filter run per scene renders both views of every window (allogrid.grids).


rule grids:
    input:
        dataset="resources/dataset.json",
        code=code("grids"),
    output:
        grid="resources/grids/{scene}.npz",
        accuracy="resources/grids/{scene}.accuracy.json",
    log:
        "logs/grids/{scene}.log",
    benchmark:
        "logs/benchmark/grids/{scene}.tsv"
    conda:
        "../envs/allogrid.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb("grids"),
        runtime=runtime("grids"),
    params:
        # every grids key but grids.device (where the filter runs, not what it gives)
        declared=declared(
            "dataset",
            "sequence",
            "grids.size_m",
            "grids.resolution_m",
            "grids.allo_behind_m",
            "grids.allo_ahead_m",
            "grids.filter_size_m",
            "grids.seed",
            "grids.backend",
            "grids.ground",
            "grids.sensor",
            "grids.filter",
            "grids.accuracy",
        ),
        file=PARAMS_FILE,
    shell:
        "allogrid grids --params {params.file:q} --dataset {input.dataset:q} --scene {wildcards.scene} --out {output.grid:q} > {log:q} 2>&1"


rule grid_accuracy:
    input:
        accuracy=test_accuracy_files,
        code=code("grid_accuracy"),
    output:
        "results/grid_accuracy.json",
    log:
        "logs/grid_accuracy.log",
    benchmark:
        "logs/benchmark/grid_accuracy.tsv"
    conda:
        "../envs/allogrid.yaml"
    resources:
        mem_mb=mem_mb("grid_accuracy"),
        runtime=runtime("grid_accuracy"),
    params:
        # the test scenes it scores (allogrid.scenes); their grids are its inputs
        declared=declared(
            "dataset.source",
            "dataset.version",
            "dataset.test_version",
            "dataset.max_scenes",
            "dataset.split",
            "dataset.test_locations",
            "synth.scenes_test",
        ),
        file=PARAMS_FILE,
    shell:
        "allogrid grid-accuracy --params {params.file:q} --grids-dir resources/grids --out {output:q} > {log:q} 2>&1"


rule grids_figure:
    input:
        grid="resources/grids/{scene}.npz",
        code=code("grids_figure"),
    output:
        png="results/grids/fig2_{scene}.png",
        gif="results/grids/fig2_{scene}.gif",
    log:
        "logs/grids_figure/{scene}.log",
    benchmark:
        "logs/benchmark/grids_figure/{scene}.tsv"
    conda:
        "../envs/allogrid.yaml"
    resources:
        mem_mb=mem_mb("grids_figure"),
        runtime=runtime("grids_figure"),
    params:
        declared=declared(),
        file=PARAMS_FILE,
    shell:
        "allogrid grids-figure --params {params.file:q} --grids {input.grid:q} --out {output.png:q} --gif {output.gif:q} > {log:q} 2>&1"
