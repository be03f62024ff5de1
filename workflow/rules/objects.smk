# objects (checkpoint): which merged IDs become subscenes is known only after merging.


checkpoint objects:
    input:
        merged="results/{video}/merged.txt",
        gt=gt_input,
    output:
        "results/{video}/objects.csv",
    params:
        min_frames=config["objects"]["min_frames"],
        # attached with '=': an empty list must still reach the stage as an empty value
        classes="--classes=" + ",".join(config["objects"]["classes"]),
        exclude="--exclude=" + ",".join(config["objects"]["exclude"]),
        subject=lambda wc: optional("--subject", SAMPLES[wc.video]["subject"]),
        gt=lambda wc, input: optional("--gt", input.gt[0] if input.gt else ""),
    conda:
        CONDA_ENV
    log:
        "logs/objects/{video}.log",
    benchmark:
        "benchmarks/objects/{video}.tsv"
    shell:
        "{SUBSCENE} objects {input.merged:q} --out {output:q} --min-frames {params.min_frames:q}"
        " {params.classes:q} {params.exclude:q} {params.subject:q} {params.gt:q} > {log:q} 2>&1"
