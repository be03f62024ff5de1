# track: Deep SORT over the detections (MOT text).


rule track:
    input:
        video=video_file,
        detections="results/{video}/detections.txt",
    output:
        mot="results/{video}/tracks.txt",
        labels="results/{video}/tracks.labels.csv",
    params:
        max_age=config["track"]["max_age"],
        n_init=config["track"]["n_init"],
        max_iou_distance=config["track"]["max_iou_distance"],
        max_cosine_distance=config["track"]["max_cosine_distance"],
        nn_budget=config["track"]["nn_budget"],
        appearance=[] if config["track"]["appearance"] else ["--no-appearance"],
    conda:
        CONDA_ENV
    log:
        "logs/track/{video}.log",
    benchmark:
        "benchmarks/track/{video}.tsv"
    threads: 1
    resources:
        mem_mb=3000,
        runtime=60,
    shell:
        "{SUBSCENE} track {input.video:q} --detections {input.detections:q} --out {output.mot:q}"
        " --max-age {params.max_age:q} --n-init {params.n_init:q}"
        " --max-iou-distance {params.max_iou_distance:q}"
        " --max-cosine-distance {params.max_cosine_distance:q} --nn-budget {params.nn_budget:q}"
        " {params.appearance:q} --threads {threads:q} > {log:q} 2>&1"
