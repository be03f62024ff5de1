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
        options=lambda wc: stage_args("mask", samples=mask_samples(wc.video)),
    conda:
        CONDA_ENV
    log:
        "logs/mask/{video}/{object}.log",
    benchmark:
        "benchmarks/mask/{video}/{object}.tsv"
    threads: rule_threads("mask")
    resources:
        **rule_resources("mask"),
    shell:
        "{SUBSCENE} mask {input.video:q} --tracks {input.merged:q} --id {params.track_id:q}"
        " --out {output:q} {params.options:q} > {log:q} 2>&1"
