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
        gt=lambda wc, input: f"--gt {input.gt[0]}/gt.txt" if input.gt else "",
    conda:
        CONDA_ENV
    log:
        "logs/gantt/{video}.log",
    benchmark:
        "benchmarks/gantt/{video}.tsv"
    shell:
        "subscene gantt --before {input.before} --after {input.after} --out {output.png}"
        " --table {output.table} {params.gt} > {log} 2>&1"
