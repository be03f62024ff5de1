# merge: the paper's correction of re-identified and duplicated IDs.


rule merge:
    input:
        "results/{video}/tracks.txt",
    output:
        mot="results/{video}/merged.txt",
        log="results/{video}/merges.csv",
    params:
        options=stage_args("merge"),
    conda:
        CONDA_ENV
    log:
        "logs/merge/{video}.log",
    benchmark:
        "benchmarks/merge/{video}.tsv"
    threads: rule_threads("merge")
    resources:
        **rule_resources("merge"),
    shell:
        "{SUBSCENE} merge {input:q} --out {output.mot:q} {params.options:q}"
        " --log {output.log:q} > {log:q} 2>&1"
