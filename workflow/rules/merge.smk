# merge: the paper's correction of re-identified and duplicated IDs.


rule merge:
    input:
        "results/{video}/tracks.txt",
    output:
        mot="results/{video}/merged.txt",
        log="results/{video}/merges.csv",
    params:
        gaps=",".join(map(str, config["merge"]["gaps"])),
        iou=config["merge"]["iou"],
    conda:
        CONDA_ENV
    log:
        "logs/merge/{video}.log",
    benchmark:
        "benchmarks/merge/{video}.tsv"
    shell:
        "{SUBSCENE} merge {input:q} --out {output.mot:q} --gaps {params.gaps:q} --iou {params.iou:q}"
        " --log {output.log:q} > {log:q} 2>&1"
