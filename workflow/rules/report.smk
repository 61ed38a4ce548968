# Table I, Fig. 3 horizon plots, Fig. 4 panels and animations (allogrid.report).


rule report:
    input:
        metrics_files,
        expand("resources/sequences/{frame}", frame=FRAMES),
    output:
        table=report("results/table.md", category="Table I"),
        summary="results/metrics.json",
    log:
        "logs/report.log",
    conda:
        "../envs/allogrid.yaml"
    params:
        declared=declared("report", "evaluate"),
        file=PARAMS_FILE,
    shell:
        "allogrid report --params {params.file} --metrics results/metrics --predictions results/predictions --data resources/sequences --out results > {log} 2>&1"
