# One filter run per scene renders both views of every window (allogrid.grids).


rule grids:
    input:
        "resources/dataset.json",
    output:
        "resources/grids/{scene}.npz",
    log:
        "logs/grids/{scene}.log",
    params:
        dataset=section("dataset"),
        grids=section("grids"),
        sequence=section("sequence"),
    threads: 1
    resources:
        mem_mb=4000,
    shell:
        "allogrid grids --params {PARAMS_FILE} --scene {wildcards.scene} --out {output} > {log} 2>&1"


rule grid_accuracy:
    input:
        test_grid_files,
    output:
        "results/grid_accuracy.json",
    log:
        "logs/grid_accuracy.log",
    params:
        dataset=section("dataset"),
        grids=section("grids"),
    shell:
        "allogrid grid-accuracy --params {PARAMS_FILE} --grids-dir resources/grids --out {output} > {log} 2>&1"
