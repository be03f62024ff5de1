# metrics: tracking metrics against ground truth, before and after merging.


rule metrics:
    input:
        before="results/{video}/tracks.txt",
        after="results/{video}/merged.txt",
        gt=gt_input,
    output:
        report("results/{video}/tracking_metrics.csv", category="Tracking",
               subcategory="{video}", caption="../report/metrics.rst"),
    params:
        options=stage_args("metrics"),
        gt=lambda wc, input: f"{input.gt[0]}/gt.txt",
        before=lambda wc, input: f"before={input.before}",
        after=lambda wc, input: f"after={input.after}",
    conda:
        CONDA_ENV
    log:
        "logs/metrics/{video}.log",
    benchmark:
        "benchmarks/metrics/{video}.tsv"
    threads: rule_threads("metrics")
    resources:
        **rule_resources("metrics"),
    shell:
        "{SUBSCENE} metrics --gt {params.gt:q} --tracks {params.before:q}"
        " --tracks {params.after:q} --out {output:q} {params.options:q} > {log:q} 2>&1"
