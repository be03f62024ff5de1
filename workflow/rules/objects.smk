# The per-object fan-out: which merged IDs become subscenes is known only after merging.


checkpoint objects:
    input:
        merged="results/{video}/merged.txt",
        gt=gt_input,
    output:
        "results/{video}/objects.csv",
    params:
        min_frames=config["objects"]["min_frames"],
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
        " --subject '{params.subject}' {params.gt} > {log} 2>&1"


rule mask:
    input:
        video=video_file,
        merged="results/{video}/merged.txt",
        objects="results/{video}/objects.csv",
    output:
        directory("results/{video}/objects/{object}"),
    params:
        track_id=lambda wc: wc.object.removeprefix("id"),
        samples=config["mask"]["samples"],
        pad=config["mask"]["pad"],
        refine=config["mask"]["refine"],
    conda:
        CONDA_ENV
    log:
        "logs/mask/{video}/{object}.log",
    benchmark:
        "benchmarks/mask/{video}/{object}.tsv"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=20,
    shell:
        "subscene mask {input.video} --tracks {input.merged} --id {params.track_id}"
        " --out {output} --samples {params.samples} --pad {params.pad}"
        " --refine {params.refine} > {log} 2>&1"
