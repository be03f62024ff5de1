# objects (checkpoint): which merged IDs become subscenes is known only after merging.


checkpoint objects:
    input:
        merged="results/{video}/merged.txt",
        gt=gt_input,
    output:
        "results/{video}/objects.csv",
    params:
        options=stage_args("objects"),
        subject=lambda wc: optional("--subject", SAMPLES[wc.video]["subject"]),
        gt=lambda wc, input: optional("--gt", input.gt[0] if input.gt else ""),
    conda:
        CONDA_ENV
    log:
        "logs/objects/{video}.log",
    benchmark:
        "benchmarks/objects/{video}.tsv"
    threads: rule_threads("objects")
    resources:
        **rule_resources("objects"),
    shell:
        "{SUBSCENE} objects {input.merged:q} --out {output:q} {params.options:q}"
        " {params.subject:q} {params.gt:q} > {log:q} 2>&1"
