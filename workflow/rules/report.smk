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
    params:
        report=section("report"),
        evaluate=section("evaluate"),
    shell:
        "allogrid report --params {PARAMS_FILE} --metrics results/metrics --predictions results/predictions --data resources/sequences --out results > {log} 2>&1"
