# merge: the paper's correction of re-identified and duplicated IDs.


rule merge:
    input:
        tracks="results/{video}/tracks.txt",
        embeddings="results/{video}/tracks.embeddings.npz",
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
        "{SUBSCENE} merge {input.tracks:q} --out {output.mot:q} {params.options:q}"
        " --embeddings {input.embeddings:q} --log {output.log:q} > {log:q} 2>&1"
