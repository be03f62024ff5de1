# mask: sample the frames of one object and black out everything else.


rule mask:
    input:
        video=video_file,
        merged="results/{video}/merged.txt",
        objects="results/{video}/objects.csv",
    output:
        directory("results/{video}/objects/{object}"),
    params:
        track_id=lambda wc: wc.object.removeprefix("id"),
        samples=lambda wc: mask_samples(wc.video),
        pad=config["mask"]["pad"],
        refine=config["mask"]["refine"],
        adaptive=config["mask"]["adaptive"],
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
        "{SUBSCENE} mask {input.video:q} --tracks {input.merged:q} --id {params.track_id:q}"
        " --out {output:q} --samples {params.samples:q} --pad {params.pad:q}"
        " --refine {params.refine:q} --adaptive {params.adaptive:q} > {log:q} 2>&1"
