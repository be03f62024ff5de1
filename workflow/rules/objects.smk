# objects (checkpoint): which merged IDs become subscenes is known only after merging.


checkpoint objects:
    input:
        merged="results/{video}/merged.txt",
        gt=gt_input,
    output:
        "results/{video}/objects.csv",
    params:
        min_frames=config["objects"]["min_frames"],
        classes=",".join(config["objects"]["classes"]),
        exclude=",".join(config["objects"]["exclude"]),
        subject=lambda wc: samples.loc[wc.video, "subject"],
        gt=lambda wc, input: f"--gt {input.gt[0]}" if input.gt else "",
    conda:
        CONDA_ENV
    log:
        "logs/objects/{video}.log",
    benchmark:
        "benchmarks/objects/{video}.tsv"
    shell:
        "subscene objects {input.merged} --out {output} --min-frames {params.min_frames}"
        " --classes={params.classes:q} --exclude={params.exclude:q}"
        " --subject '{params.subject}' {params.gt} > {log} 2>&1"
