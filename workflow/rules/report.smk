# Table I, Fig. 3 horizon plots, Fig. 4 panels and animations (allogrid.report).


rule report:
    input:
        metrics_files,
        prediction_files,
        expand("resources/sequences/{frame}", frame=FRAMES),
    output:
        table=report("results/table.md", category="Table I"),
        csv="results/table.csv",
        tex="results/table.tex",
        summary="results/metrics.json",
        plots=report(
            directory("results/plots"),
            patterns=["{name}.png"],
            category="Fig. 3 and beyond",
        ),
        figures=report(
            directory("results/figures"),
            patterns=["{name}.png"],
            category="Fig. 4",
        ),
    log:
        "logs/report.log",
    conda:
        "../envs/allogrid.yaml"
    params:
        declared=declared(
            "report",
            "dataset.source",
            "dataset.version",
            "train.nets",
            "train.frames",
            "evaluate.baselines",
        ),
        file=PARAMS_FILE,
    shell:
        "allogrid report --params {params.file} --metrics results/metrics --predictions results/predictions --data resources/sequences --out results > {log} 2>&1"
