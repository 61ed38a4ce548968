# Table I, Fig. 3 horizon plots, Fig. 4 panels and animations (allogrid.report).


rule report:
    input:
        metrics=metrics_files,
        predictions=prediction_files,
        sequences=expand("resources/sequences/{frame}", frame=FRAMES),
        code=code("report"),
    output:
        table=report("results/table.md", category="Table I"),
        findings="results/findings.md",
        csv="results/table.csv",
        tex="results/table.tex",
        summary="results/metrics.json",
        plots=report(
            directory("results/plots"),
            patterns=["{name}.png"],
            category="Fig. 3 and beyond",
        ),
        # Fig. 4's panels and the animations: truth beside every model and baseline of the
        # frame kind, the common region outlined
        figures=report(
            directory("results/figures"),
            # each GIF inside a page of its own: the HTML report shows pages, not GIFs
            patterns=["{name}.png", "{name}.html"],
            category="Fig. 4 and animations",
        ),
    log:
        "logs/report.log",
    benchmark:
        "logs/benchmark/report.tsv"
    conda:
        "../envs/allogrid.yaml"
    resources:
        mem_mb=mem_mb("report"),
        runtime=runtime("report"),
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
        metrics=folder_of("metrics"),
        predictions=folder_of("predictions"),
        sequences=folder_of("sequences"),
        out=folder_of("table"),
    shell:
        "allogrid report --params {params.file:q} --metrics {params.metrics:q} --predictions {params.predictions:q} --data {params.sequences:q} --out {params.out:q} > {log:q} 2>&1"
