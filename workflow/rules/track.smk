# track: Deep SORT over the detections (MOT text).


rule track:
    input:
        video=video_file,
        detections="results/{video}/detections.txt",
    output:
        mot="results/{video}/tracks.txt",
        labels="results/{video}/tracks.labels.csv",
        embeddings="results/{video}/tracks.embeddings.npz",
    params:
        options=stage_args("track"),
    conda:
        CONDA_ENV
    log:
        "logs/track/{video}.log",
    benchmark:
        "benchmarks/track/{video}.tsv"
    threads: rule_threads("track")
    resources:
        **rule_resources("track"),
    shell:
        "{SUBSCENE} track {input.video:q} --detections {input.detections:q} --out {output.mot:q}"
        " {params.options:q} --threads {threads:q} > {log:q} 2>&1"
