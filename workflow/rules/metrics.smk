# metrics: tracking metrics against ground truth, before and after merging.


rule metrics:
    input:
        before="results/{video}/tracks.txt",
        after="results/{video}/merged.txt",
        gt=gt_input,
    output:
        report("results/{video}/tracking_metrics.csv", category="Tracking",
               subcategory="{video}", caption="../report/metrics.rst"),
    conda:
        CONDA_ENV
    log:
        "logs/metrics/{video}.log",
    benchmark:
        "benchmarks/metrics/{video}.tsv"
    shell:
        "subscene metrics --gt {input.gt[0]}/gt.txt --tracks before={input.before}"
        " --tracks after={input.after} --out {output} > {log} 2>&1"
