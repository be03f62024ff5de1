# gantt: track lifetimes before/after merging (Figure 10) and the ID table (Table 9).


rule gantt:
    input:
        before="results/{video}/tracks.txt",
        after="results/{video}/merged.txt",
        gt=gt_input,
    output:
        png=report("results/{video}/gantt.png", category="Tracking", subcategory="{video}",
                   caption="../report/gantt.rst"),
        table="results/{video}/ids.csv",
    params:
        options=stage_args("gantt"),
        gt=lambda wc, input: ["--gt", f"{input.gt[0]}/gt.txt"] if input.gt else [],
    conda:
        CONDA_ENV
    log:
        "logs/gantt/{video}.log",
    benchmark:
        "benchmarks/gantt/{video}.tsv"
    threads: rule_threads("gantt")
    resources:
        **rule_resources("gantt"),
    shell:
        "{SUBSCENE} gantt --before {input.before:q} --after {input.after:q} --out {output.png:q}"
        " --table {output.table:q} {params.gt:q} {params.options:q} > {log:q} 2>&1"
