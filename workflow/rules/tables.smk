# tables: the paper's tables and figures over every record.


rule tables:
    input:
        records=all_records,
        recons=all_reconstructions,
        ids=expand("results/{video}/ids.csv", video=VIDEOS),
    output:
        csv=report("results/tables/reconstruction.csv", category="Reconstruction",
                   caption="../report/reconstruction.rst"),
        summary=report("results/tables/summary.md", category="Reconstruction",
                       caption="../report/summary.rst"),
        figures=report(directory("results/figures"), patterns=["{name}.png"],
                       category="Figures", caption="../report/figures.rst"),
    params:
        options=stage_args("tables"),
        ids=lambda wc, input: [arg for f in input.ids for arg in ("--id-table", f)],
        tables=lambda wc, output: str(Path(output.csv).parent),
    conda:
        CONDA_ENV
    log:
        "logs/tables.log",
    benchmark:
        "benchmarks/tables.tsv"
    threads: rule_threads("tables")
    resources:
        **rule_resources("tables"),
    shell:
        "{SUBSCENE} tables {input.records:q} --out-tables {params.tables:q}"
        " --out-figures {output.figures:q} {params.ids:q} {params.options:q} > {log:q} 2>&1"
