# Train/test sets per frame kind, resized to every network input size (allogrid.sequences).


rule sequences:
    input:
        grid_files,
    output:
        directory("resources/sequences/{frame}"),
    log:
        "logs/sequences/{frame}.log",
    params:
        sequence=section("sequence"),
        models=section("models"),
    shell:
        "allogrid sequences --params {PARAMS_FILE} --frame {wildcards.frame} --grids-dir resources/grids --out {output} > {log} 2>&1"
